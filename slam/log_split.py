"""Cutting one laser log into the logs of N robots (``fleetslam dataset split``, issue 14).

A log is cut into N consecutive windows of equal numbers of scans (+-1): scans, not seconds,
because logs thin their scans unevenly (GMapping's corrected logs keep a scan only when the
robot has moved, so an equal count is about an equal distance and an equal map), and because
some logs have no usable time at all (csail-corrected: every stamp reads 1.13486e+09). With
``overlap`` seconds, window k > 1 also takes the scans of the ``overlap`` seconds before it,
so consecutive parts share some of the building and their maps can be merged.

Each part is written as a CARMEN log ``<stem>_part<k>.log`` that ``read_carmen`` reads back to
the same scans: FLASER lines when the beams are the FLASER convention (``logs.flaser_angles``),
else ROBOTLASER1 lines carrying the first angle and the field of view, one ODOM line per scan
(its odometry pose: the log's own faster ODOM stream is not copied, the replay reads only the
scans' poses), the log's PARAM lines and a ``robot_front_laser_max`` PARAM so that no-return
beams read back as no return. Ranges, poses and stamps are written with every digit (stamps
exactly as in the source log, so a relations file still applies). The odometry is re-based
so that each part starts at the origin: what N robots switched on at unknown places would have
recorded.

Frames: part k's frame is its re-based odometry frame, i.e. the source odometry pose of its
first scan. When the log gives the laser's mount on the robot (a bag's /tf_static), the poses
written are the laser's (odometry * mount), since ``read_carmen`` reads no mount: a part then
replays as its source does (the SLAM follows the laser, which moves rigidly with the robot),
but a relations file, which relates robot poses, then differs from the laser's relative poses
by the mount's lever arm (4 cm turned by 0.1 rad: 4 mm). Where the source odometry is a
reference trajectory (the GMapping-corrected logs), ``truth.json`` gives each part's frame
as a pose in the first part's frame (p_first = R(theta) p_part + (x, y); metres, radians),
which is the transform a merge of the parts' maps should find (a replayed map's frame is its
odometry frame: slam.grid_slam).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.evaluation import Relations, read_relations
from fleetslam.slam.inputs import MIN_T, number, read_text_file
from fleetslam.slam.logs import LaserLog, LaserRecord, flaser_angles, read_log
from fleetslam.slam.output import OutputFolder, prepare_out_dir

# the endings a log's name loses to become its stem, longest first (".log.gz" before ".gz")
LOG_EXTENSIONS = (".log.gz", ".log", ".clf", ".bag", ".json", ".dat", ".gz")
MAX_STEM_CHARS = 100
MAX_PARTS = 10_000
HOST = "fleetslam"  # the host field of the lines written
REFERENCES = ("auto", "odometry", "none")
# logs whose odometry is a SLAM-corrected trajectory (SOURCES.md sec. 1: GMapping's output)
REFERENCE_NAME_MARKS = ("corrected", ".gfs")
TRUTH_FRAME = (
    "each part's map frame (its odometry re-based to start at the origin) as a pose in the "
    "first part's frame: p_first = R(theta) p_part + (x, y), x and y in m, theta in rad"
)


def log_stem(path: str | Path) -> str:
    """A log's name without its log extensions (``.log.gz``, ``.log``, ``.clf``, ``.bag``,
    ``.json``, ``.dat``, ``.gz``, removed repeatedly), made a safe file name: characters other
    than letters, digits, ``.``, ``_`` and ``-`` become ``_``, leading dots are dropped, at
    most 100 characters, ``log`` if nothing is left. A ROS 2 bag folder's stem is its name."""
    name = Path(path).name
    if not _is_dir(path):
        stripped = True
        while stripped:
            stripped = False
            for ext in LOG_EXTENSIONS:
                if name.lower().endswith(ext) and len(name) > len(ext):
                    name, stripped = name[: -len(ext)], True
                    break
    name = re.sub(r"[^A-Za-z0-9._-]", "_", name).lstrip(".")[:MAX_STEM_CHARS]
    return name or "log"


def check_log_path(path: str | Path) -> Path:
    """``path`` as a Path when it names something that exists (a log file or a bag folder);
    FleetslamError otherwise, also for a name the file system refuses (too long, ...)."""
    path = Path(path)
    try:
        found = path.exists()
    except OSError as e:
        raise FleetslamError(f"cannot use log file {str(path)[:80]}...: {e.strerror}") from None
    if not found:
        raise FleetslamError(f"log file not found: {path}")
    return path


def _is_dir(path) -> bool:
    try:
        return Path(path).is_dir()
    except OSError:  # a name too long for the file system is no folder
        return False


@dataclass
class SplitPart:
    """One part written: its ``name`` (the file stem, ``<stem>_part<k>``), ``path``, the
    source scans ``first``..``last`` (indices into the kept scans, inclusive), ``frame`` the
    source odometry pose of its first scan (x, y, theta; m, rad) and its relations file with
    the number of relations in it (None, 0 when none was asked for or none joins its scans)."""

    name: str
    path: Path
    first: int
    last: int
    first_stamp: str
    last_stamp: str
    frame: np.ndarray
    relations: Path | None = None
    relations_count: int = 0

    @property
    def scans(self) -> int:
        return self.last - self.first + 1


@dataclass
class SplitResult:
    """What a split wrote: the parts, ``truth.json`` (or None) and why (``reference_note``)."""

    source: Path
    scans_in_log: int
    scans_kept: int
    parts: list[SplitPart]
    truth: Path | None
    reference: str
    reference_note: str
    restamped: bool = False
    files: list[Path] = field(default_factory=list)


def part_windows(stamps: np.ndarray, parts: int, overlap: float) -> list[tuple[int, int]]:
    """(first, last) scan indices (inclusive) of ``parts`` consecutive windows of equal numbers
    of scans (+-1) over scans at ``stamps`` s; window k > 0 reaches back to the first scan at
    most ``overlap`` s before its own first scan."""
    n = len(stamps)
    bounds = [round(k * n / parts) for k in range(parts + 1)]
    windows = []
    for k in range(parts):
        start, end = bounds[k], bounds[k + 1] - 1
        if k > 0 and overlap > 0:
            start = int(np.searchsorted(stamps, stamps[start] - overlap, side="left"))
        windows.append((start, end))
    return windows


def rebased(poses: np.ndarray, frame) -> np.ndarray:
    """Poses (N, 3) of the source odometry frame expressed in ``frame`` (a pose of that frame):
    inv(frame) * pose, the first of a part exactly (0, 0, 0) when ``frame`` is its pose."""
    out = se2.relative(np.asarray(frame, float), np.asarray(poses, float).reshape(-1, 3))
    out[np.all(np.asarray(poses) == np.asarray(frame), axis=-1)] = 0.0
    return out


def laser_poses(odom: np.ndarray, mount) -> np.ndarray:
    """The laser's poses (N, 3) from the robot's odometry poses and the laser's ``mount`` (its
    pose in the robot frame, e.g. a bag's /tf_static): the parts carry the laser's odometry,
    since a CARMEN log as ``read_carmen`` reads it has no mount, so they replay as the source
    did (the SLAM follows the laser, which moves rigidly with the robot)."""
    mount = np.asarray(mount, float)
    return odom if not mount.any() else se2.compose(odom, mount)


def _num(x: float) -> str:
    # repr is the shortest text that reads back as the same float
    return repr(float(x))


def _nums(values) -> str:
    return " ".join(map(repr, np.asarray(values, float).tolist()))


def laser_line(rec: LaserRecord, pose, no_return: float) -> str:
    """A CARMEN line for a scan at odometry ``pose`` (x, y, theta; m, rad) that ``read_carmen``
    reads back to the same ranges, angles, pose and stamp text: FLASER when the angles are
    the FLASER convention, else ROBOTLASER1 (first angle, field of view, evenly spaced beams).
    No-return beams (inf) are written as ``no_return`` m. FleetslamError for beams that are
    not evenly spaced (no CARMEN line can carry them)."""
    n = len(rec.ranges)
    ranges = _nums(np.where(np.isfinite(rec.ranges), rec.ranges, no_return))
    p = _nums(pose)
    if np.array_equal(rec.angles, flaser_angles(n)):
        return f"FLASER {n} {ranges} {p} {p} {rec.stamp_text} {HOST} {rec.stamp_text}"
    start, fov = float(rec.angles[0]), float(rec.angles[-1] - rec.angles[0])
    spaced = start + fov * np.arange(n) / max(n - 1, 1)
    if not np.allclose(spaced, rec.angles, rtol=0.0, atol=1e-9):
        raise FleetslamError(
            f"the scan at {rec.stamp_text} s has beams that are not evenly spaced: a CARMEN "
            "log cannot carry them"
        )
    res = fov / max(n - 1, 1)
    head = f"ROBOTLASER1 0 {_num(start)} {_num(fov)} {_num(res)} {_num(no_return)} 0.01 0"
    motion = "0 0 0 0 0"  # tv rv forward_safety side_safety turn_axis: not known here
    return f"{head} {n} {ranges} 0 {p} {p} {motion} {rec.stamp_text} {HOST} {rec.stamp_text}"


def odom_line(rec: LaserRecord, pose) -> str:
    """A CARMEN ODOM line for the odometry ``pose`` at the scan (velocities not known: 0)."""
    return f"ODOM {_nums(pose)} 0 0 0 {rec.stamp_text} {HOST} {rec.stamp_text}"


def no_return_reading(log: LaserLog) -> float:
    """The reading (m) that stands for "no return" in the parts: the log's own maximum reading
    when every finite range is below it, else a value above the longest finite range."""
    finite = (rec.ranges[np.isfinite(rec.ranges)] for rec in log.scans)
    longest = max((float(f.max(initial=0.0)) for f in finite), default=0.0)
    if math.isfinite(log.max_range) and log.max_range > longest:
        return float(log.max_range)
    return max(80.0, math.ceil(longest) + 1.0)


def _printable(text: str) -> str:
    # a file name with a newline must not start a line of its own in the written log
    return "".join(c if c.isprintable() else "?" for c in text)


def carmen_text(
    records: list[LaserRecord], poses: np.ndarray, params: dict, no_return: float, note: str
) -> str:
    """A CARMEN log of ``records`` at odometry ``poses`` (N, 3): a comment, the PARAM lines
    (``robot_front_laser_max`` set to ``no_return``), then ODOM and laser lines per scan."""
    params = {**params, "robot_front_laser_max": _num(no_return)}
    lines = [f"# {_printable(note)}"]
    lines += [f"PARAM {k} {v} {HOST} 0" for k, v in params.items() if _token(k) and _token(v)]
    for rec, pose in zip(records, poses, strict=True):
        lines.append(odom_line(rec, pose))
        lines.append(laser_line(rec, pose, no_return))
    return "\n".join(lines) + "\n"


def _token(text) -> bool:
    return isinstance(text, str) and bool(text) and text.isprintable() and len(text.split()) == 1


def _millis(text: str) -> int:
    # relations are matched to the millisecond, as slam.evaluation.relations_error does
    return int(round(float(text) * 1000.0))


def relations_text(relations: Relations, stamp_texts: list[str]) -> tuple[str, int]:
    """The relations (``t1 t2 x y z roll pitch yaw`` lines, stamps as written) whose both
    stamps are among ``stamp_texts`` (to the millisecond), and how many there are."""
    keys = {_millis(t) for t in stamp_texts}
    lines = [
        f"{t1} {t2} {_num(x)} {_num(y)} 0 0 0 {_num(yaw)}"
        for (t1, t2), (x, y, yaw) in zip(relations.stamps, relations.poses, strict=True)
        if _millis(t1) in keys and _millis(t2) in keys
    ]
    return "".join(line + "\n" for line in lines), len(lines)


def reference_of(path: Path, reference: str) -> tuple[bool, str]:
    """Whether the log's odometry is taken as reference poses, and a sentence saying why.
    ``auto``: yes for a log whose file name contains "corrected" or ".gfs" (GMapping's output:
    its odometry is the corrected trajectory, SOURCES.md sec. 1), else no; ``odometry``:
    always; ``none``: never."""
    if reference not in REFERENCES:
        raise FleetslamError(f"--reference is one of {', '.join(REFERENCES)}, got {reference!r}")
    if reference == "odometry":
        return True, "the log's odometry taken as reference poses (--reference odometry)"
    if reference == "none":
        return False, "no truth.json (--reference none)"
    if any(mark in path.name.lower() for mark in REFERENCE_NAME_MARKS):
        return True, (
            "the log's odometry taken as reference poses: its name says it is a corrected log "
            "(--reference none to skip truth.json)"
        )
    return False, (
        "no truth.json: the log's name does not say its odometry is corrected "
        "(--reference odometry to take it as reference poses anyway)"
    )


def kept_scans(log: LaserLog, max_scans: int | None, until: float | None) -> list[LaserRecord]:
    """The first ``max_scans`` scans of the log, of those at most ``until`` s after the first."""
    scans = log.scans if max_scans is None else log.scans[:max_scans]
    if until is not None:
        end = scans[0].stamp + until
        scans = [rec for rec in scans if rec.stamp <= end]
    return scans


def restamped(scans: list[LaserRecord], rate: float) -> list[LaserRecord]:
    """The scans with new stamps k / ``rate`` s (k = 0, 1, ...), for logs whose stamps lost
    their precision; text with microseconds."""
    return [
        LaserRecord(k / rate, f"{k / rate:.6f}", rec.ranges, rec.angles, rec.odom)
        for k, rec in enumerate(scans)
    ]


def check_split_options(parts, overlap, max_scans, until, rate) -> tuple:
    """The options of a split checked: ``parts`` an integer in 1..MAX_PARTS, ``overlap`` >= 0 s,
    ``max_scans`` a positive integer or None, ``until`` > 0 s or None, ``rate`` in [MIN_T, 1e6]
    Hz or None; FleetslamError naming the option otherwise."""
    if isinstance(parts, bool) or not isinstance(parts, (int, np.integer)) or parts < 1:
        raise FleetslamError(f"--parts must be an integer >= 1, got {parts!r}")
    if parts > MAX_PARTS:
        raise FleetslamError(f"--parts must be at most {MAX_PARTS}, got {parts}")
    overlap = number(overlap, "--overlap", 0, unit=" s")
    whole = isinstance(max_scans, (int, np.integer)) and not isinstance(max_scans, bool)
    if max_scans is not None and not (whole and max_scans >= 1):
        raise FleetslamError(f"--max-scans must be an integer >= 1, got {max_scans!r}")
    until = None if until is None else number(until, "--until", 0, low_open=True, unit=" s")
    rate = None if rate is None else number(rate, "--rate", MIN_T, 1e6, unit=" Hz")
    return int(parts), overlap, max_scans, until, rate


def split_log(
    path: str | Path,
    parts: int,
    out_dir: str | Path,
    overlap: float = 0.0,
    max_scans: int | None = None,
    until: float | None = None,
    reference: str = "auto",
    relations: str | Path | None = None,
    rate: float | None = None,
    **read_options,
) -> SplitResult:
    """Cut the log at ``path`` (any format ``read_log`` reads; ``read_options`` go to it, e.g.
    a bag's topics) into ``parts`` consecutive windows of equal numbers of scans, window k > 1
    reaching back ``overlap`` s into the one before, and write each as the CARMEN log
    ``out_dir/<stem>_part<k>.log`` (k from 1) with its odometry re-based to start at the origin.
    ``max_scans`` keeps only the log's first scans, ``until`` only those at most that many
    seconds after the first. ``rate`` Hz re-stamps the kept scans k / rate s (for a log whose
    stamps do not advance; refused with ``relations``). With ``relations`` (a Kuemmerle file)
    each part gets ``<stem>_part<k>.relations``: the relations joining two of its scans,
    stamps unchanged. ``reference`` (``reference_of``) says whether the log's odometry is a
    reference trajectory; if so ``out_dir/truth.json`` gives each part's frame as a pose in
    the first part's frame (``read_truth``). FleetslamError for bad options (checked before
    the log is read), an unreadable log, more parts than kept scans, and stamps that do not
    advance (give ``rate``)."""
    parts, overlap, max_scans, until, rate = check_split_options(
        parts, overlap, max_scans, until, rate
    )
    path = check_log_path(path)
    use_reference, note = reference_of(path, reference)
    if rate is not None and relations is not None:
        raise FleetslamError("--rate re-stamps the scans, so --relations would not apply: drop one")
    out = OutputFolder(prepare_out_dir(out_dir))
    log = read_log(path, **read_options)
    rel = read_relations(relations) if relations is not None else None
    scans = kept_scans(log, max_scans, until)
    if parts > len(scans):
        raise FleetslamError(
            f"--parts {parts} is more than the {len(scans)} scans kept of {path}: "
            "give fewer parts (or keep more scans)"
        )
    if rate is not None:
        scans = restamped(scans, rate)
    stamps = np.array([rec.stamp for rec in scans])
    if len(scans) > 1 and stamps[-1] <= stamps[0]:
        raise FleetslamError(
            f"the stamps of {path} do not advance ({len(scans)} scans, all at "
            f"{scans[0].stamp_text} s): give --rate HZ to re-stamp the scans (e.g. --rate 1)"
        )
    stem, no_return = log_stem(path), no_return_reading(log)
    odom = laser_poses(np.array([rec.odom for rec in scans], float), log.mount)
    result = SplitResult(
        path, len(log.scans), len(scans), [], None, reference, note, rate is not None
    )
    mounted = f", the laser's mount {tuple(log.mount)} folded in" if np.any(log.mount) else ""
    for k, (first, last) in enumerate(part_windows(stamps, parts, overlap), 1):
        name, records = f"{stem}_part{k}", scans[first : last + 1]
        frame = odom[first].copy()
        note_k = (
            f"fleetslam dataset split: part {k} of {parts} of {path.name}, scans {first}..{last}"
            f", odometry re-based to start at the origin{mounted}"
        )
        poses = rebased(odom[first : last + 1], frame)
        text = carmen_text(records, poses, log.params, no_return, note_k)
        written = out.write_text(text, f"{name}.log")
        stamps_k = (records[0].stamp_text, records[-1].stamp_text)
        part = SplitPart(name, written, first, last, *stamps_k, frame)
        result.files.append(part.path)
        if rel is not None:
            rel_text, part.relations_count = relations_text(rel, [r.stamp_text for r in records])
            if part.relations_count:  # an empty relations file would be refused by replay
                part.relations = out.write_text(rel_text, f"{name}.relations")
                result.files.append(part.relations)
        result.parts.append(part)
    if use_reference:
        result.truth = out.write_json(truth_json(result), "truth.json")
        result.files.append(result.truth)
    return result


def truth_json(result: SplitResult) -> dict:
    """The ``truth.json`` of a split: every part's frame as a pose in the first part's frame
    (x, y m, theta rad, theta_deg for humans), with the source and the frame convention."""
    first = result.parts[0].frame
    maps = {}
    for part in result.parts:
        x, y, theta = (
            (0.0, 0.0, 0.0) if part is result.parts[0] else se2.relative(first, part.frame)
        )
        maps[part.name] = {
            "x": float(x),
            "y": float(y),
            "theta": float(theta),
            "theta_deg": float(np.degrees(theta)),
            "scans": part.scans,
            "first_stamp": part.first_stamp,
        }
    return {
        "source": str(result.source),
        "reference": result.reference_note,
        "frame": TRUTH_FRAME,
        "reference_map": result.parts[0].name,
        "maps": maps,
    }


def read_truth(path: str | Path) -> dict[str, np.ndarray]:
    """Read a ``truth.json``: {"maps": {name: {"x": m, "y": m, "theta": rad, ...}}}, each map's
    frame as a pose (x, y, theta) in one common frame. FleetslamError naming the file and the
    entry for anything else (not JSON, no maps, a missing or non-finite number)."""
    path = Path(path)
    text = read_text_file(path, "truth file")
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as e:
        raise FleetslamError(f"{path}: not a JSON file ({e})") from None
    maps = data.get("maps") if isinstance(data, dict) else None
    if not isinstance(maps, dict) or not maps:
        raise FleetslamError(
            f'{path}: a truth file is {{"maps": {{name: {{"x": m, "y": m, "theta": rad}}}}}} '
            "with at least one map (as 'fleetslam dataset split' writes it)"
        )
    poses = {}
    for name, pose in maps.items():
        if not isinstance(pose, dict):
            raise FleetslamError(f"{path}: map {name!r} must be a mapping with x, y and theta")
        poses[name] = np.array(
            [number(pose.get(k), f"{path}: maps.{name}.{k}") for k in ("x", "y", "theta")]
        )
    return poses
