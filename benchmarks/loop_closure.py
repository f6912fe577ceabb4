"""Success rate of the wide-window loop matcher against the initial error, beside the
loop-closure paper's tables (Corso & Zakhor 2013, Sec. 3.1; protocol in
scenarios/experiments/loop_protocol.py).

    .venv/bin/python benchmarks/loop_closure.py [--trials 100] [--pairs 60] [--seed 0]
        [--logs intel fr079 office loop]

For each real log with corrected poses, revisit pairs (query scan vs a submap of 11 scans from
another pass, <= 1 m apart, overlapping) are drawn; each level runs ``--trials`` perturbed
matches. The simulated sources (``office``, ``loop``: sim floor plans, two laps of the
plan's route 0.2 m apart, 800-beam 360 deg scans, 1 % range noise, 12 m range) use exact poses.
Columns: ``ours`` = returned pose within 0.2 m and 2 deg of the reference (the paper's
notion of success), ``acc`` = correct and passed verification (what would enter the graph),
``false`` = passed but wrong, ``ms`` = median match time.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from fleetslam.scenarios.experiments.loop_protocol import (
    JOINT_LEVELS,
    PAPER_JOINT,
    PAPER_SIGMA_T,
    PAPER_SIGMA_THETA,
    SIGMA_T_LEVELS,
    SIGMA_THETA_LEVELS_DEG,
    loop_pairs,
    success_rates,
)

DATA = Path(
    os.environ.get("FLEETSLAM_DATA", Path(__file__).resolve().parents[1] / "../shared/data")
)
LOGS = {
    "intel": DATA / "carmen/intel.gfs.log",
    "fr079": DATA / "carmen/freiburg-079-corrected.log.gz",
}

SIMULATED = ["office", "loop"]


def load_corrected(path: Path, max_range: float = 30.0):
    """Stamps (N,), corrected poses (N, 3) and scan points (robot frame) of a GMapping log."""
    from fleetslam.slam.logs import read_carmen

    log = read_carmen(path)
    stamps = np.array([s.stamp for s in log.scans])
    poses = np.array([s.odom for s in log.scans])
    scans = []
    for s in log.scans:
        ok = np.isfinite(s.ranges) & (s.ranges < max_range)
        r, a = s.ranges[ok], s.angles[ok]
        scans.append(np.stack([r * np.cos(a), r * np.sin(a)], axis=1))
    return stamps, poses, scans


def simulated_laps(name: str, rng: np.random.Generator, spacing: float = 0.25):
    """Stamps, true poses and 800-beam scan points of two laps of a sim floor plan's route,
    the second 0.2 m to the side of the first, heading jittered by 3 deg."""
    from fleetslam.sim.floorplans import ROUTES, floorplan_walls
    from fleetslam.sim.lidar import cast_fan

    walls = floorplan_walls(name)
    route = np.asarray(ROUTES[name] + [ROUTES[name][0]], float)
    poses = []
    for offset in (0.0, 0.2):
        for a, b in zip(route[:-1], route[1:], strict=True):
            d = b - a
            length = float(np.hypot(*d))
            heading = np.arctan2(d[1], d[0])
            normal = np.array([-d[1], d[0]]) / max(length, 1e-9)
            for f in np.arange(0.0, length, spacing) / max(length, 1e-9):
                xy = a + f * d + offset * normal
                poses.append([xy[0], xy[1], heading + rng.normal(0, np.deg2rad(3))])
    poses = np.array(poses)
    stamps = np.arange(len(poses)) * 1.0
    scans = []
    for p in poses:
        r = cast_fan(walls, p[:2], p[2] - np.pi, 800, 12.0).astype(float)
        r = np.where(np.isfinite(r), r * (1.0 + rng.normal(0, 0.01, r.shape)), r)
        a = np.linspace(-np.pi, np.pi, 800, endpoint=False)
        ok = np.isfinite(r) & (r > 0.15)
        scans.append(np.stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])], axis=1))
    return stamps, poses, scans


def _table(title, labels, rows, paper):
    print(f"\n{title}")
    head = f"{'level':>12} | {'ours':>5} {'acc':>5} {'false':>5} {'ms':>6} |"
    head += "".join(f" {k:>15}" for k in paper)
    print(head)
    print("-" * len(head))
    for k, (label, row) in enumerate(zip(labels, rows, strict=True)):
        line = f"{label:>12} | {100 * row.success:4.0f}% {100 * row.accepted:4.0f}% "
        line += f"{100 * row.false_accept:4.0f}% {1e3 * row.median_seconds:6.1f} |"
        line += "".join(f" {v[k]:>14}%" for v in paper.values())
        print(line)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--pairs", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    sources = list(LOGS) + SIMULATED
    ap.add_argument("--logs", nargs="+", default=sources, choices=sources)
    args = ap.parse_args()
    for name in args.logs:
        rng = np.random.default_rng(args.seed)
        if name in SIMULATED:
            stamps, poses, scans = simulated_laps(name, rng)
        elif LOGS[name].exists():
            stamps, poses, scans = load_corrected(LOGS[name])
        else:
            print(f"{name}: {LOGS[name]} absent, skipped")
            continue
        pairs = loop_pairs(stamps, poses, scans, rng, n_pairs=args.pairs)
        beams = int(np.median([len(s) for s in scans]))
        print(
            f"\n=== {name}: {len(pairs)} revisit pairs, median {beams} returns per scan, "
            f"{args.trials} trials per level ==="
        )
        rows = success_rates(pairs, [(s, 0.0) for s in SIGMA_T_LEVELS], args.trials, rng)
        _table("sigma_T (m)", SIGMA_T_LEVELS, rows, PAPER_SIGMA_T)
        levels = [(0.0, np.deg2rad(d)) for d in SIGMA_THETA_LEVELS_DEG]
        rows = success_rates(pairs, levels, args.trials, rng)
        _table("sigma_theta (deg)", SIGMA_THETA_LEVELS_DEG, rows, PAPER_SIGMA_THETA)
        levels = [(t, np.deg2rad(d)) for t, d in JOINT_LEVELS]
        rows = success_rates(pairs, levels, args.trials, rng)
        _table(
            "(sigma_T m, sigma_theta deg)",
            [f"({t}, {d})" for t, d in JOINT_LEVELS],
            rows,
            PAPER_JOINT,
        )


if __name__ == "__main__":
    main()
