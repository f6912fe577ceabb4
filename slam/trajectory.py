"""Trajectories as TUM text files (t x y z qx qy qz qw), which evo and other tools read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.output import write_atomic


def write_tum(path: str | Path, stamps, poses) -> Path:
    """Write stamps (N,) in seconds and SE2 poses (N, 3) as TUM lines, full precision."""
    poses = np.asarray(poses, float).reshape(-1, 3)
    lines = []
    for t, (x, y, th) in zip(stamps, poses.tolist(), strict=True):
        t = t if isinstance(t, str) else repr(float(t))
        qz, qw = np.sin(th / 2).item(), np.cos(th / 2).item()
        lines.append(f"{t} {x!r} {y!r} 0.0 0.0 0.0 {qz!r} {qw!r}\n")
    return write_atomic(Path(path), "".join(lines))


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM file: (stamps (N,), SE2 poses (N, 3)); yaw from the quaternion about z."""
    path = Path(path)
    try:
        rows = [
            [float(v) for v in line.split()]
            for line in path.read_text().splitlines()
            if line.strip() and not line.startswith("#")
        ]
    except (OSError, ValueError) as e:
        raise FleetslamError(f"{path}: not a readable TUM trajectory ({e})") from None
    if any(len(r) != 8 for r in rows):
        raise FleetslamError(f"{path}: TUM lines need 8 numbers: t x y z qx qy qz qw")
    a = np.array(rows).reshape(-1, 8)
    yaw = 2.0 * np.arctan2(a[:, 6], a[:, 7])
    return a[:, 0], np.stack([a[:, 1], a[:, 2], (yaw + np.pi) % (2 * np.pi) - np.pi], -1)
