"""Several real logs mapped and merged in one go: ``fleetslam replay LOG [LOG ...]`` (issue 14).

Each log is replayed through the grid SLAM (``slam.replay.replay_log``) at its own r (cells/m)
and T (Hz) into ``DIR/<stem>/`` (trajectory.tum, map.yaml/pgm, metrics.json); one log without
``merge`` writes into ``DIR`` itself, as ``fleetslam replay`` always did. With ``merge`` the
written maps are merged by ``merge.pipeline.merge_files``, exactly as ``fleetslam merge`` does
(the same default options; the first log's map is the reference), into ``DIR/merge/``
(merge.json, global.yaml/pgm); with a ``truth`` file the merge is scored into
``DIR/merge/metrics.json``. ``DIR/replay.json`` says which logs were mapped (rewritten after
each one), so a run stopped midway (Ctrl-C, SIGTERM) keeps the logs already mapped, listed.

Folders: a log's stem is its file name without its log extensions, made a safe file name
(``slam.log_split.log_stem``); a stem met before (compared ignoring case, for case-insensitive
file systems) or ``merge`` gets ``_2``, ``_3``, ... in the order the logs are given.

Frames: a replayed log's map frame is the frame of its odometry as recorded: the SLAM puts its
first used scan at that scan's odometry pose (``slam.grid_slam``) and the map's YAML is written
in that frame (its origin is the lower-left cell's pose in it). A transform in merge.json
(x, y, theta, scale; ``merge.result``) maps points of a map's metric frame, not its grid cells,
into the reference map's frame: p_ref = scale R(theta) p + (x, y), metres and radians. Here
that is the pose of a log's odometry frame in the first log's odometry frame (scale 1 when the
merge is right), which is what a split's ``truth.json`` gives (``slam.log_split``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.pipeline import map_names, merge_files
from fleetslam.merge.prior import MapPrior, read_priors
from fleetslam.merge.result import MergeResult, Similarity2D
from fleetslam.scenarios.signals import StopRequest, signals_held
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.evaluation import read_relations
from fleetslam.slam.log_split import check_log_path, log_stem, read_truth
from fleetslam.slam.map_server import read_map
from fleetslam.slam.output import OutputFolder, prepare_out_dir
from fleetslam.slam.registry import did_you_mean
from fleetslam.slam.replay import ReplayResult, check_replay_options, replay_log

MERGE_FOLDER = "merge"
# A merge is a success when the map's frame is within these of the truth: the rule by which
# Hess et al. 2016 (Real-Time Loop Closure in 2D LIDAR SLAM, Table IV) count a loop-closure
# constraint a true positive (20 cm / 1 deg; ../shared/data/SOURCES.md sec. 5a).
SUCCESS_TRANSLATION_M = 0.2
SUCCESS_ROTATION_DEG = 1.0
SUCCESS_RULE = (
    "translation error (at the map's centre) <= 0.2 m and rotation error <= 1 deg: the true "
    "positive rule of Hess et al. 2016, Table IV"
)


@dataclass
class LogReplay:
    """One log of the run: its stem, file, r (cells/m), T (Hz), relations file, output folder,
    its merge name (``merge.pipeline.map_names`` of its map.yaml) and, once mapped, the
    replay's result and wall time (s)."""

    stem: str
    log: Path
    r: float
    T: float
    relations: Path | None
    folder: Path
    merge_name: str
    result: ReplayResult | None = None
    seconds: float = 0.0

    def to_json(self) -> dict:
        m = self.result.metrics if self.result is not None else {}
        return {
            "stem": self.stem,
            "log": str(self.log),
            "r": self.r,
            "T": self.T,
            "relations": None if self.relations is None else str(self.relations),
            "folder": str(self.folder),
            "merge_name": self.merge_name,
            "mapped": self.result is not None,
            "scans_used": m.get("scans_used"),
            "map_shape": m.get("map_shape"),
            "replay_seconds": self.seconds if self.result is not None else None,
        }


@dataclass
class LogsReplay:
    """What ``replay_logs`` did: the logs, the merge (None without one), its wall time (s), the
    truth scores written to merge/metrics.json (None without a truth file) and whether it was
    interrupted."""

    out_dir: Path
    logs: list[LogReplay]
    merge: MergeResult | None = None
    merge_seconds: float = 0.0
    scores: dict | None = None
    interrupted: bool = False
    files: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The content of ``replay.json``."""
        merge = None
        if self.merge is not None:
            merge = {
                "folder": str(self.out_dir / MERGE_FOLDER),
                "merged": len(self.merge.merged),
                "total": len(self.merge.maps),
                "merge_seconds": self.merge_seconds,
            }
        return {
            "logs": [run.to_json() for run in self.logs],
            "merge": merge,
            "interrupted": self.interrupted,
        }


def per_log(values, count: int, option: str) -> list:
    """``values`` (one value, or a list of them) as one value per log: a single value applies
    to all ``count`` logs; a list of another length is a FleetslamError naming ``option``."""
    values = list(values) if isinstance(values, (list, tuple)) else [values]
    if len(values) == 1:
        return values * count
    if len(values) != count:
        raise FleetslamError(
            f"{option} gives {len(values)} values for {count} logs: give one value for all "
            "logs or one per log, in the order of the logs"
        )
    return values


def log_folders(paths: Sequence[str | Path]) -> list[str]:
    """Distinct folder names for the logs: their stems (``log_stem``); a stem met before
    (ignoring case) or ``merge`` (the merge's folder) gets ``_2``, ``_3``, ... in order."""
    taken = {MERGE_FOLDER}
    names = []
    for p in paths:
        name = base = log_stem(p)
        k = 2
        while name.lower() in taken:
            name, k = f"{base}_{k}", k + 1
        taken.add(name.lower())
        names.append(name)
    return names


def truth_transforms(path, stems: Sequence[str]) -> dict[str, Similarity2D]:
    """The truth file at ``path`` (``slam.log_split.read_truth``: each log's frame as a pose in
    one common frame) as each log's frame in the first log's frame. FleetslamError when it
    names a map that is no log of the run or gives no pose for one of them (names are stems)."""
    poses = read_truth(path)
    for name in poses:
        if name not in stems:
            raise FleetslamError(
                f"{path}: map {name!r:.60} is no log of this run ({did_you_mean(name, stems)}"
                f"the logs' stems: {', '.join(stems)}); remove it or replay that log"
            )
    missing = [s for s in stems if s not in poses]
    if missing:
        raise FleetslamError(
            f"{path}: no pose for {', '.join(missing)}: give one for every log of the run "
            f"(by its stem: {', '.join(stems)})"
        )
    frame = {s: Similarity2D(*map(float, poses[s])) for s in stems}
    first = frame[stems[0]].inverse()
    return {s: first.compose(frame[s]) for s in stems}


def log_priors(path, stems: Sequence[str], names: Sequence[str]) -> dict[str, MapPrior]:
    """The priors file at ``path`` (``merge.prior.read_priors``) keyed by the merge's map names:
    a prior may name its log by stem or by merge name; any other name is a FleetslamError."""
    by_stem = dict(zip(stems, names, strict=True))
    priors = {}
    for key, prior in read_priors(path).items():
        name = by_stem.get(key, key)
        if name not in names:
            raise FleetslamError(
                f"{path}: prior for {key!r:.60}, which is no log of this run "
                f"({did_you_mean(key, stems)}the logs' stems: {', '.join(stems)})"
            )
        priors[name] = prior
    return priors


def score_against_truth(
    result: MergeResult,
    truth: dict[str, Similarity2D],
    runs: Sequence[LogReplay],
    max_translation_m: float = SUCCESS_TRANSLATION_M,
    max_rotation_deg: float = SUCCESS_ROTATION_DEG,
) -> dict:
    """Scores of a merge of the ``runs``' maps against ``truth`` (stem -> the log's frame in
    the first log's frame): per map (by stem) merged or not and why, the translation error
    (m, at the map's centre, in the global frame), the rotation error (deg) and success
    (within ``max_translation_m`` and ``max_rotation_deg``); totals over all maps, the
    reference included (placed by definition, error 0). The global frame is the frame of
    ``result.reference`` (the first map's, unless the matching graph kept another's)."""
    by_name = {run.merge_name: run for run in runs}
    into_global = truth[by_name[result.reference].stem].inverse()
    maps = {}
    for place in result.maps:
        run = by_name[place.name]
        true = into_global.compose(truth[run.stem])
        score = {
            "merge_name": place.name,
            "reference": place.name == result.reference,
            "merged": bool(place.merged),
            "reason": place.reason,
            "true": _pose(true),
            "estimated": _pose(place.transform) if place.merged else None,
            "translation_error_m": None,
            "rotation_error_deg": None,
            "success": False,
        }
        if place.merged and place.transform is not None:
            err = transform_error(place.transform, true, read_map(run.folder / "map.yaml"))
            score.update(
                translation_error_m=err.translation_m,
                rotation_error_deg=err.rotation_deg,
                scale_ratio=err.scale_ratio,
                success=bool(
                    err.translation_m <= max_translation_m and err.rotation_deg <= max_rotation_deg
                ),
            )
        maps[run.stem] = score
    errors = [s for s in maps.values() if s["merged"] and not s["reference"]]
    return {
        "reference": by_name[result.reference].stem,
        "success_rule": {
            "max_translation_m": max_translation_m,
            "max_rotation_deg": max_rotation_deg,
            "rule": SUCCESS_RULE,
        },
        "maps": maps,
        "total": len(maps),
        "merged": sum(s["merged"] for s in maps.values()),
        "successes": sum(s["success"] for s in maps.values()),
        "max_translation_error_m": max((s["translation_error_m"] for s in errors), default=None),
        "max_rotation_error_deg": max((s["rotation_error_deg"] for s in errors), default=None),
    }


def _pose(t: Similarity2D | None) -> dict | None:
    if t is None:
        return None
    return {"x": t.x, "y": t.y, "theta": t.theta, "theta_deg": float(np.degrees(t.theta))}


def plan_runs(
    logs: Sequence[str | Path],
    out_dir: str | Path,
    r,
    T,
    relations,
    merge: bool,
    max_range,
    no_return_range: float = 0.0,
) -> tuple[list[LogReplay], bool]:
    """The runs of ``replay_logs`` (one per log: stem, r, T, relations, folder, merge name)
    and whether each log has its own folder; FleetslamError for bad or mismatched options."""
    paths = [Path(p) for p in logs]
    n = len(paths)
    if n == 0:
        raise FleetslamError("give at least one log to replay")
    rs, Ts = per_log(r, n, "--r"), per_log(T, n, "--T")
    rels = [None if v in (None, "") else Path(v) for v in per_log(relations, n, "--relations")]
    for rk, Tk in zip(rs, Ts, strict=True):
        check_replay_options(rk, Tk, max_range, no_return_range)
    if merge and n < 2:
        raise FleetslamError("--merge needs two logs or more")
    own_folders = merge or n > 1
    stems = log_folders(paths) if own_folders else [log_stem(paths[0])]
    folders = [Path(out_dir) / s for s in stems] if own_folders else [Path(out_dir)]
    names = map_names([f / "map.yaml" for f in folders])
    fields = zip(stems, paths, map(float, rs), map(float, Ts), rels, folders, names, strict=True)
    runs = [LogReplay(*f) for f in fields]
    return runs, own_folders


def replay_logs(
    logs: Sequence[str | Path],
    out_dir: str | Path,
    r: float | Sequence[float] = 20.0,
    T: float | Sequence[float] = 2.5,
    relations: str | Path | None | Sequence[str | Path | None] = None,
    merge: bool = False,
    truth: str | Path | None = None,
    prior: str | Path | None = None,
    backend: str = "graph",
    max_range: float = 40.0,
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    progress: Callable[[str], AbstractContextManager] | None = None,
    no_return_range: float = 0.0,
) -> LogsReplay:
    """Replay each of ``logs`` at its own ``r`` cells/m and ``T`` Hz (one value for all, or one
    per log) with its ``relations`` file (None to skip a log) and, with ``merge``, merge the
    maps as ``fleetslam merge`` does (see the module docstring for the folders and frames).
    ``truth``: a truth.json (``slam.log_split.read_truth``, keyed by the logs' stems) to score
    the merge against (``score_against_truth``) into DIR/merge/metrics.json; ``prior``: a
    priors YAML (``merge.prior.read_priors``, keyed by stem or merge name) for the merge.
    ``backend``, ``max_range`` (m), ``no_return_range`` (m), ``scan_topic`` and ``odom_topic``
    as in ``replay_log``. ``progress(label)``: a context manager yielding ``update(done,
    total)`` for a log's scans (e.g. scenarios.progress.replay_progress).

    Everything is checked before the first SLAM runs: the options, one value or one per log,
    truth and prior only with ``merge``, ``merge`` only with two logs or more, the truth and
    priors files and their names, ``out_dir``, that every log exists, the relations files.
    A KeyboardInterrupt (Ctrl-C, or SIGTERM under ``sigterm_as_interrupt``) or an error midway
    is raised again once replay.json lists the logs mapped so far (``interrupted`` true for
    an interrupt); the unfinished log's folder is removed when it is empty."""
    if not merge and (truth is not None or prior is not None):
        raise FleetslamError(f"{'--truth' if truth is not None else '--prior'} needs --merge")
    runs, own_folders = plan_runs(logs, out_dir, r, T, relations, merge, max_range, no_return_range)
    stems, names = [run.stem for run in runs], [run.merge_name for run in runs]
    truth_t = truth_transforms(truth, stems) if truth is not None else None
    priors = log_priors(prior, stems, names) if prior is not None else None
    out = OutputFolder(prepare_out_dir(out_dir))
    for run in runs:  # a missing log is found before the first SLAM runs, not an hour into it
        check_log_path(run.log)
        if run.relations is not None:
            read_relations(run.relations)
    done = LogsReplay(Path(out_dir), runs)
    options = dict(backend=backend, max_range=max_range, no_return_range=no_return_range)
    options.update(scan_topic=scan_topic, odom_topic=odom_topic, progress=progress)
    for run in runs:
        with _kept_so_far(done, out, run, own_folders):
            replay_run(run, own_folders, **options)
    if merge:
        with _kept_so_far(done, out, None, own_folders):
            merge_runs(done, out, priors, truth_t, truth)
    return done


def replay_run(run: LogReplay, own_folder: bool, progress=None, **options) -> None:
    """Replay one run's log into its folder (``replay_log`` with ``options``), with a progress
    bar labelled by its stem (by its file name when the log writes into DIR itself). SIGINT
    and SIGTERM stop it between two scans (a second one at once), never inside a SLAM update; a
    log replayed into DIR itself then keeps the scans so far (``replay_log``), one of several
    leaves its folder as it was (replay.json lists it as not mapped)."""
    label = run.stem if own_folder else run.log.name
    bar = progress(label) if progress is not None else nullcontext(None)
    with StopRequest() as stop, bar as update:

        def step(done: int, total: int) -> None:
            if update is not None:
                update(done, total)
            stop.check()  # a safe point: the scan is in the SLAM

        start = time.perf_counter()
        run.result = replay_log(
            run.log,
            r=run.r,
            T=run.T,
            relations=run.relations,
            out_dir=run.folder,
            progress=step,
            keep_partial=not own_folder,
            **options,
        )
        run.seconds = time.perf_counter() - start
    stop.check()  # a signal while the files were written: the next log is not started


def merge_runs(done: LogsReplay, out: OutputFolder, priors, truth_t, truth) -> None:
    """Merge the runs' maps into ``out/merge/`` (``merge_files``, default options, the first
    map the reference) and, with ``truth_t``, write the scores to ``out/merge/metrics.json``."""
    start = time.perf_counter()
    maps = [run.folder / "map.yaml" for run in done.logs]
    done.merge = merge_files(maps, done.out_dir / MERGE_FOLDER, priors=priors)
    done.merge_seconds = time.perf_counter() - start
    if truth_t is not None:
        scores = score_against_truth(done.merge, truth_t, done.logs)
        done.scores = {"truth": str(truth), **scores, "merge_seconds": done.merge_seconds}
        done.files["scores"] = out.write_json(done.scores, MERGE_FOLDER, "metrics.json")


@contextmanager
def _kept_so_far(done: LogsReplay, out: OutputFolder, run: LogReplay | None, listed: bool):
    """One step of ``replay_logs``: afterwards, and when it fails or is interrupted,
    ``replay.json`` (when ``listed``) says what was done; an unfinished ``run``'s folder that
    the step created and left empty is removed."""
    existed = run is not None and run.folder.exists()
    try:
        yield
    except BaseException as e:
        done.interrupted = isinstance(e, KeyboardInterrupt)
        if run is not None and listed and not existed:
            _remove_if_empty(run.folder)
        _write_list(done, out, listed)
        raise
    _write_list(done, out, listed)


def _write_list(done: LogsReplay, out: OutputFolder, listed: bool) -> None:
    if listed:
        with signals_held():  # a second Ctrl-C must not cut the list short
            done.files["replay"] = out.write_json(done.to_json(), "replay.json")


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass  # not empty (a file was written before the interrupt) or already gone
