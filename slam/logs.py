"""Readers for real laser logs: CARMEN (FLASER / ROBOTLASER1 / ODOM, plain or .gz), the
``intel_gfs.json`` preprocessed Intel scans, and the BreezySLAM Hokuyo log ``exp2.dat``; ROS
bags are read by ``fleetslam.slam.bags`` (``read_log`` dispatches to it).

Every reader returns a ``LaserLog``: plain ``LaserRecord``s in time order (ranges in metres,
angles in radians in the laser frame, odometry (x, y, theta) in m/rad) and the number of lines
it skipped as malformed. A line is malformed when it does not parse, when its beam count does
not match its ranges, or when a range, angle, pose or stamp is NaN (or -inf): such a line is a
corrupted record, not a scan without returns, so it is skipped and counted rather than guessed
at. A +inf range is read as "no return" (ROS LaserScan's convention, which converted logs keep),
like 0 and the format's own maximum reading. A log with no valid scan is an error.

``stamp_text`` keeps each timestamp exactly as written so results can
be written back with the same digits (see ../shared/data/SOURCES.md for each file's quirks).
"""

from __future__ import annotations

import gzip
import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fleetslam.slam.errors import FleetslamError

# CARMEN FLASER: 180 degrees starting at -90 (SOURCES.md sec. 1)
FLASER_FOV = np.pi

# bags: first bytes of a ROS 1 bag and of an MCAP file, and the suffixes of bag files
ROS1_MAGIC = b"#ROSBAG V2.0"
MCAP_MAGIC = b"\x89MCAP"
BAG_SUFFIXES = {".bag": "ros1", ".mcap": "mcap", ".db3": "sqlite3"}


@dataclass
class LaserRecord:
    """One scan: ``stamp`` s (float), ``stamp_text`` as in the file, ``ranges`` (N,) m with
    inf for no return, ``angles`` (N,) rad in the laser frame, ``odom`` (x, y, theta) the
    odometry pose at the scan (CARMEN: the second pose triple)."""

    stamp: float
    stamp_text: str
    ranges: np.ndarray
    angles: np.ndarray
    odom: np.ndarray


@dataclass
class LaserLog:
    """Scans in time order, odometry records (stamp s, x m, y m, theta rad) from ODOM lines (a
    bag's odometry messages), the number of malformed lines (messages) skipped, PARAM values (a
    bag's topics and frames), the range (m) at and beyond which a reading is no return, the
    laser's ``mount`` (x m, y m, yaw rad: its pose in the robot frame, from a bag's /tf_static),
    and the number of a bag's scans dropped because its odometry does not cover their stamps."""

    scans: list[LaserRecord]
    odometry: np.ndarray
    skipped_lines: int = 0
    params: dict = field(default_factory=dict)
    max_range: float = float("inf")
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scans_without_odometry: int = 0


def flaser_angles(n: int) -> np.ndarray:
    """Beam angles (rad) of an n-beam FLASER scan: from -90 deg at 1, 0.5 or 0.25 deg steps for
    180/181, 360/361 and 720/721 beams (so 180 beams end at +89 deg, as GMapping's CARMEN
    reader has them), else 180 deg spread evenly over the n beams."""
    step = {180: 1.0, 181: 1.0, 360: 0.5, 361: 0.5, 720: 0.25, 721: 0.25}.get(n)
    if step is None:
        return -FLASER_FOV / 2 + FLASER_FOV * np.arange(n) / max(n - 1, 1)
    return np.deg2rad(-90.0 + step * np.arange(n))


def _open_text(path: Path):
    with path.open("rb") as f:
        gz = f.read(2) == b"\x1f\x8b"
    return gzip.open(path, "rt", errors="replace") if gz else path.open("r", errors="replace")


def _check(path) -> Path:
    path = Path(path)
    if path.is_dir():
        raise FleetslamError(f"log file {path} is a folder: give the log file itself")
    if not path.is_file():
        raise FleetslamError(f"log file not found: {path}")
    return path


def _flaser(tok: list[str], max_reading: float) -> LaserRecord:
    n = int(tok[1])
    if n <= 0 or len(tok) < 2 + n + 6 + 3:
        raise ValueError("short FLASER line")
    ranges = np.array(tok[2 : 2 + n], float)
    rest = tok[2 + n :]
    odom = np.array(rest[3:6], float)
    stamp_text = rest[6]
    return _record(stamp_text, ranges, flaser_angles(n), odom, max_reading)


def _robotlaser1(tok: list[str], max_reading: float) -> LaserRecord:
    # ROBOTLASER1 type start fov res max_range accuracy remission_mode n r1..rn m rem1..remm
    #   laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv fwd side turn ts host ts
    start, fov, max_range = float(tok[2]), float(tok[3]), float(tok[5])
    n = int(tok[8])
    if n <= 0 or not max_range > 0:
        raise ValueError("bad ROBOTLASER1 beam count or max range")
    ranges = np.array(tok[9 : 9 + n], float)
    m = int(tok[9 + n])
    rest = tok[10 + n + m :]
    if len(rest) < 12:
        raise ValueError("short ROBOTLASER1 line")
    odom = np.array(rest[3:6], float)
    stamp_text = rest[11]
    angles = start + fov * np.arange(n) / max(n - 1, 1)
    return _record(stamp_text, ranges, angles, odom, min(max_reading, max_range))


def _record(stamp_text, ranges, angles, odom, max_reading) -> LaserRecord:
    """A checked LaserRecord; ValueError (the line is malformed) for NaN or -inf ranges, a
    non-finite angle, pose or stamp, or a beam count that does not match the ranges."""
    stamp = float(stamp_text)
    if not (np.all(np.isfinite(odom)) and np.isfinite(stamp) and np.all(np.isfinite(angles))):
        raise ValueError("non-finite pose, angle or stamp")
    if len(ranges) == 0 or len(ranges) != len(angles):
        raise ValueError("beam count does not match the ranges")
    if np.isnan(ranges).any() or (ranges == -np.inf).any():
        raise ValueError("NaN or -inf range")
    ranges = np.where((ranges <= 0) | (ranges >= max_reading), np.inf, ranges)
    return LaserRecord(stamp, stamp_text, ranges, angles, odom)


def _no_scans(path: Path, what: str, lines: int, skipped: int) -> FleetslamError:
    """The error for a log without one valid scan, with the counts that say why."""
    return FleetslamError(
        f"{path}: no {what} in this log ({lines} lines read, {skipped} malformed): "
        "is it a laser log of a supported format (CARMEN, intel_gfs .json, exp2 .dat)?"
    )


def _max_reading(params: dict) -> float:
    """The log's ``robot_front_laser_max`` PARAM (m) when it is a positive number, else 80 m."""
    try:
        value = float(params.get("robot_front_laser_max", 80.0))
    except ValueError:
        return 80.0
    return value if np.isfinite(value) and value > 0 else 80.0


def read_carmen(path, max_reading: float | None = None) -> LaserLog:
    """Read a CARMEN log (plain or gzip). FLASER and ROBOTLASER1 lines become scans, ODOM lines
    odometry; comments and other message types are ignored; a line of a known type that does
    not parse is skipped and counted. Ranges >= ``max_reading`` (default: the log's
    ``robot_front_laser_max`` PARAM, else 80 m, the SICK "no return" value) become inf."""
    path = _check(path)
    lines = []
    params: dict[str, str] = {}
    try:
        with _open_text(path) as f:
            for line in f:
                tok = line.split()
                if not tok or tok[0].startswith("#"):
                    continue
                if tok[0] == "PARAM" and len(tok) >= 3:
                    params[tok[1]] = tok[2]
                lines.append(tok)
    except (OSError, EOFError, zlib.error, gzip.BadGzipFile) as e:
        raise FleetslamError(f"{path}: cannot read the log ({e}); is it truncated?") from None
    if max_reading is None:
        max_reading = _max_reading(params)
    scans, odometry, skipped = [], [], 0
    for tok in lines:
        try:
            if tok[0] == "FLASER":
                scans.append(_flaser(tok, max_reading))
            elif tok[0] == "ROBOTLASER1":
                scans.append(_robotlaser1(tok, max_reading))
            elif tok[0] == "ODOM":
                odo = [float(tok[7]), float(tok[1]), float(tok[2]), float(tok[3])]
                if not np.all(np.isfinite(odo)):
                    raise ValueError("non-finite odometry")
                odometry.append(odo)
        except (ValueError, IndexError):
            skipped += 1
    if not scans:
        raise _no_scans(path, "FLASER or ROBOTLASER1 scans", len(lines), skipped)
    scans.sort(key=lambda s: s.stamp)
    odo = np.array(odometry, float).reshape(-1, 4)
    return LaserLog(scans, odo, skipped, params, max_reading)


def read_intel_json(path) -> LaserLog:
    """Read ``intel_gfs.json`` ({"map": {"<unix stamp>": {"range": [180], "x", "y", "theta"}}}):
    180 beams over 180 degrees from -90, raw odometry poses, unix timestamps (the keys)."""
    path = _check(path)
    try:
        data = json.loads(path.read_bytes())["map"]
        items = list(data.items())
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError) as e:
        kind = type(e).__name__
        raise FleetslamError(f"{path}: not an intel_gfs JSON file ({kind}: {e})") from None
    scans, skipped = [], 0
    for key, v in items:
        try:
            ranges = np.asarray(v["range"], float)
            n = len(ranges)
            angles = flaser_angles(n)
            odom = np.array([v["x"], v["y"], v["theta"]], float)
            scans.append(_record(key, ranges, angles, odom, 80.0))
        except (ValueError, KeyError, TypeError):
            skipped += 1
    if not scans:
        raise _no_scans(path, "valid scans", len(items), skipped)
    scans.sort(key=lambda s: s.stamp)
    return LaserLog(scans, np.zeros((0, 4)), skipped, {}, 80.0)


# BreezySLAM examples/mines.py: Rover and URG04LX / MinesLaser (SOURCES.md sec. 4)
EXP2_BEAMS = 682
EXP2_FOV = np.deg2rad(240.0)
EXP2_WHEEL_RADIUS = 0.077
EXP2_HALF_AXLE = 0.165
EXP2_TICKS_TO_RAD = np.deg2rad(180.0 / 2000.0)  # mines.py: degrees = ticks * 180 / 2000
EXP2_NO_DETECTION = 4.0


def _exp2_row(tok: list[str]) -> tuple[str, float, float, np.ndarray]:
    """(microsecond stamp text, left count, right count, ranges mm) of an exp2 line; ValueError
    when it is short, not numbers, or not finite (see the module docstring)."""
    digits = tok[0].lstrip("-") if tok else ""
    if len(tok) < 24 + EXP2_BEAMS or not (digits.isascii() and digits.isdigit()):
        raise ValueError("short exp2 line or bad stamp")
    left, right = float(tok[2]), float(tok[3])
    mm = np.array(tok[24 : 24 + EXP2_BEAMS], float)
    if not (np.isfinite(left) and np.isfinite(right)) or np.isnan(mm).any():
        raise ValueError("non-finite wheel counts or ranges")
    return tok[0], left, right, mm


def read_exp2(path) -> LaserLog:
    """Read the BreezySLAM Hokuyo URG-04LX log ``exp2.dat``: token 0 microseconds, tokens 2, 3
    left / right wheel encoder counts, tokens 24..705 the 682 ranges in mm (0 = no return)
    over 240 degrees. Odometry is integrated from the wheel counts (differential drive,
    midpoint rule), starting at (0, 0, 0)."""
    path = _check(path)
    rows, skipped = [], 0
    try:
        with _open_text(path) as f:
            for line in f:
                tok = line.split()
                if not tok:
                    continue
                try:
                    rows.append(_exp2_row(tok))
                except ValueError:
                    skipped += 1
    except (OSError, EOFError, zlib.error, gzip.BadGzipFile) as e:
        raise FleetslamError(f"{path}: cannot read the log ({e}); is it truncated?") from None
    if not rows:
        raise _no_scans(path, "valid scan lines (706 tokens)", skipped, skipped)  # all skipped
    angles = -EXP2_FOV / 2 + EXP2_FOV * np.arange(EXP2_BEAMS) / (EXP2_BEAMS - 1)
    pose = np.zeros(3)
    scans = []
    prev = None
    for text, left, right, mm in rows:
        if prev is not None:
            dl = (left - prev[0]) * EXP2_TICKS_TO_RAD * EXP2_WHEEL_RADIUS
            dr = (right - prev[1]) * EXP2_TICKS_TO_RAD * EXP2_WHEEL_RADIUS
            ds, dth = 0.5 * (dl + dr), (dr - dl) / (2.0 * EXP2_HALF_AXLE)
            mid = pose[2] + 0.5 * dth
            pose = pose + np.array([ds * np.cos(mid), ds * np.sin(mid), dth])
        prev = (left, right)
        ranges = mm / 1000.0
        digits = text.lstrip("-").rjust(7, "0")
        text_s = ("-" if text.startswith("-") else "") + digits[:-6] + "." + digits[-6:]
        stamp = float(text_s)
        ranges = np.where(ranges <= 0, np.inf, ranges)
        scans.append(LaserRecord(stamp, text_s, ranges, angles.copy(), pose.copy()))
    return LaserLog(scans, np.zeros((0, 4)), skipped, {}, EXP2_NO_DETECTION + 2.0)


def bag_kind(path) -> str | None:
    """What ``path`` is: 'ros2' (a folder with metadata.yaml), 'ros1', 'mcap' or 'sqlite3' (a
    file, by its first bytes, else by its suffix .bag / .mcap / .db3), or None: not a bag."""
    path = Path(path)
    if path.is_dir():
        return "ros2" if (path / "metadata.yaml").is_file() else None
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except OSError:
        head = b""
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    return BAG_SUFFIXES.get(path.suffix.lower())


def read_log(path, scan_topic: str = "/scan", odom_topic: str = "/odom", **kw) -> LaserLog:
    """Read any supported log: a ROS bag (a ROS 2 bag folder with metadata.yaml, a ``.bag``,
    ``.mcap`` or ``.db3`` file, or a file that starts like a ROS 1 or MCAP bag) -> ``read_bag``
    with ``scan_topic`` and ``odom_topic``; by name ``*.json`` -> intel_gfs JSON, ``*.dat`` ->
    exp2, anything else -> CARMEN (``kw``: ``read_carmen``'s options). The topics are ignored
    for the text formats."""
    if bag_kind(path) is not None:
        from fleetslam.slam.bags import read_bag  # rosbags is imported only for a bag

        return read_bag(path, scan_topic=scan_topic, odom_topic=odom_topic)
    name = Path(path).name.lower()
    if name.endswith(".json"):
        return read_intel_json(path)
    if name.endswith(".dat"):
        return read_exp2(path)
    return read_carmen(path, **kw)
