"""Running the grid SLAM on a real laser log: trajectory, map and metrics in one folder."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.evaluation import RelationsScore, ate_rmse, read_relations, relations_error
from fleetslam.slam.grid_slam import GridSlam, make_grid_slam
from fleetslam.slam.inputs import MIN_R, MIN_T, number
from fleetslam.slam.logs import LaserLog, read_log
from fleetslam.slam.map_server import write_map
from fleetslam.slam.occupancy_map import check_grid_size
from fleetslam.slam.output import OutputFolder, prepare_out_dir
from fleetslam.slam.trajectory import write_tum


@dataclass
class ReplayResult:
    """What a replay produced: the SLAM object, the log's stamp texts of the used scans, the
    metrics written to metrics.json, the relations score (if any) and the output paths."""

    slam: GridSlam
    stamp_texts: list[str]
    metrics: dict
    relations: RelationsScore | None
    paths: dict = field(default_factory=dict)

    def log_pose_error(self, scans, align: bool = False) -> float:
        """ATE RMSE (m) of the SLAM trajectory (map frame) against the poses the log's own
        odometry gives at the used scans (``scans``: the log's records; for a corrected log,
        its reference poses), without or with (``align``) the best SE2 alignment."""
        odom = {rec.stamp_text: rec.odom for rec in scans}
        reference = np.array([odom[t] for t in self.stamp_texts], float).reshape(-1, 3)
        return ate_rmse(self.slam.trajectory()[1], reference, align=align)


MAX_R = 1000.0  # cells per metre (1 mm cells): beyond it no log's map fits any grid limit
MAX_RANGE_M = 1000.0  # metres: no laser of a log sees further
GROW_MARGIN_M = 5.0  # slam.grid.LogOddsGrid pads this much around what a scan reaches


def check_replay_options(r, T, max_range, no_return_range) -> tuple[float, float, float, float]:
    """The replay's numbers checked (FleetslamError naming the option): r in [MIN_R, MAX_R]
    cells/m, T >= MIN_T Hz, max_range in (0, MAX_RANGE_M] m, no_return_range in [0, max_range]
    m."""
    r = number(r, "--r", MIN_R, MAX_R, unit=" cells per metre")
    T = number(T, "--T", MIN_T, unit=" scans per second")
    max_range = number(max_range, "--max-range", 0, MAX_RANGE_M, low_open=True, unit=" m")
    no_return_range = number(no_return_range, "no_return_range", 0, max_range, unit=" m")
    return r, T, max_range, no_return_range


def check_map_size(log: LaserLog, path, r: float, max_range: float, no_return_range: float):
    """Refuse, before any grid is allocated, a replay whose map would exceed the grid size
    limit: the map spans about the odometry's bounding box plus the farthest used return (and
    the traced no-return range) on every side, plus the grid's growth margin, at r cells/m."""
    odom = np.array([rec.odom[:2] for rec in log.scans])
    finite = [rec.ranges[np.isfinite(rec.ranges)] for rec in log.scans]
    longest = max((float(f.max()) for f in finite if len(f)), default=0.0)
    reach = max(min(longest, max_range), no_return_range) + GROW_MARGIN_M
    width, height = odom.max(0) - odom.min(0) + 2 * reach
    check_grid_size(height * r, width * r, f"{path} at --r {r:g}")


def replay_log(
    path,
    r: float = 20.0,
    T: float = 2.5,
    relations=None,
    out_dir=None,
    max_range: float = 40.0,
    no_return_range: float = 0.0,
    backend="graph",
    max_scans: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    keep_partial: bool = True,
    **slam_options,
) -> ReplayResult:
    """Replay the log at ``path`` (CARMEN .log/.gz, intel_gfs .json, exp2 .dat, or a ROS bag:
    ``scan_topic`` LaserScans with ``odom_topic`` odometry, see ``slam.bags.read_bag``) through
    GridSlam at ``r`` cells/m and ``T`` Hz; ranges beyond ``max_range`` m are treated as no
    return. The laser's mount read from the log (a bag's /tf_static) is the SLAM's
    ``sensor_offset`` (x m, y m, yaw rad in the robot frame) unless ``slam_options`` give one.
    Writes ``trajectory.tum`` (the log's timestamps, exactly as written), ``map.yaml`` +
    ``map.pgm`` and ``metrics.json`` (strict JSON) into ``out_dir`` (if given; checked before
    the SLAM runs). With a ``relations`` file the trajectory is scored by the Kuemmerle et al.
    2009 metric. ``backend`` as in ``make_grid_slam`` ('graph', 'none', or a dict of back-end
    settings). ``no_return_range`` m of free space is traced along beams without a return (0:
    none; real logs' max readings are often glass or open doors). ``progress(done, total)`` is
    called after every scan of the log fed to the SLAM (total = the scans to be fed).

    Raises FleetslamError for invalid options, an unreadable log or relations file, a map that
    would exceed the grid size limit, and relations of which none matches the log (the output
    files are written first in that last case, so the SLAM's work is not lost). A
    KeyboardInterrupt (Ctrl-C, or SIGTERM under the CLI) is raised again once ``out_dir`` holds
    what was done so far (with ``keep_partial``): metrics.json with ``"interrupted": true`` and
    the scans fed, and the trajectory and map of the scans used (``write_interrupted``).
    """
    r, T, max_range, no_return_range = check_replay_options(r, T, max_range, no_return_range)
    out = OutputFolder(prepare_out_dir(out_dir)) if out_dir is not None else None
    state = {"log": None, "slam": None, "texts": [], "fed": 0}
    try:
        return _replay(
            path, r, T, relations, out, max_range, no_return_range, backend, max_scans,
            progress, scan_topic, odom_topic, slam_options, state,
        )  # fmt: skip
    except KeyboardInterrupt:
        if out is not None and keep_partial:
            write_interrupted(out, path, r, T, **state)
        raise


def _replay(path, r, T, relations, out, max_range, no_return_range, backend, max_scans,
            progress, scan_topic, odom_topic, slam_options, state) -> ReplayResult:  # fmt: skip
    """``replay_log`` once its options are checked; ``state`` holds the log, the SLAM, the
    stamp texts of the used scans and the count of scans fed, for ``write_interrupted``."""
    log = state["log"] = read_log(path, scan_topic=scan_topic, odom_topic=odom_topic)
    rel = read_relations(relations) if relations is not None else None
    max_range = min(max_range, log.max_range)
    check_map_size(log, path, r, max_range, no_return_range)
    if rel is not None:  # a wrong relations file is found before the SLAM runs
        relations_error([rec.stamp_text for rec in log.scans], _placeholder(log), rel)
    slam_options.setdefault("sensor_offset", log.mount)
    slam = make_grid_slam(
        r,
        T,
        backend=backend,
        max_range=max_range,
        no_return_range=no_return_range,
        **slam_options,
    )
    state["slam"], texts = slam, state["texts"]
    scans = log.scans[:max_scans]
    for done, rec in enumerate(scans, 1):
        if slam.add_scan(rec.stamp, rec.ranges, rec.angles, rec.odom):
            texts.append(rec.stamp_text)
        state["fed"] = done
        if progress is not None:
            progress(done, len(scans))
    _, poses = slam.trajectory()
    grid = slam.map()
    metrics = {
        "log": str(path),
        "r": r,
        "T": T,
        "scans_in_log": len(log.scans),
        "scans_used": slam.scans_used,
        "key_scans": slam.key_scans,
        "map_shape": list(grid.shape),
        "slam_seconds": slam.seconds,
        "ms_per_used_scan": 1e3 * slam.seconds / max(slam.scans_used, 1),
        "loop_closures": len(slam.loop_closures),
        "matches_rejected": slam.stats.rejected,
        "odometry_jumps": slam.stats.jumps,
        "skipped_lines": log.skipped_lines,
        "scans_without_odometry": log.scans_without_odometry,
        "sensor_offset": [float(v) for v in slam.sensor_offset],
    }
    score, failure = None, None
    if rel is not None:
        try:
            score = relations_error(texts, poses, rel)
        except FleetslamError:  # the log matched: too few scans were used at this T
            failure = FleetslamError(
                f"no relation of {rel.source} joins two of the {len(texts)} scans the SLAM used "
                f"at --T {T:g}: raise --T to use more scans"
            )  # written into metrics.json, raised once the files exist
            metrics.update(relations_used=0, relations_error=str(failure))
        else:
            metrics.update(
                relations_used=score.used,
                trans_error_mean_m=score.trans_mean,
                trans_error_std_m=score.trans_std,
                rot_error_mean_deg=score.rot_mean_deg,
                rot_error_std_deg=score.rot_std_deg,
            )
    paths = {}
    if out is not None:
        paths["trajectory"] = write_tum(out.path("trajectory.tum"), texts, poses)
        paths["map"] = write_map(grid, out.path("map.yaml"))
        paths["metrics"] = out.write_json(metrics, "metrics.json")
    if failure is not None:
        raise failure
    return ReplayResult(slam, texts, metrics, score, paths)


def write_interrupted(out: OutputFolder, path, r: float, T: float, log: LaserLog | None,
                      slam: GridSlam | None, texts: list[str], fed: int) -> None:  # fmt: skip
    """The folder of a replay stopped midway: metrics.json (``"interrupted": true``, the scans
    fed so far and, once the SLAM has used some, its counts) and the trajectory.tum and map of
    the scans used. Best effort: the SLAM may have been stopped inside a scan, so a file that
    cannot be made from its state is left out (``partial_files_skipped``)."""
    metrics = {
        "log": str(path),
        "r": r,
        "T": T,
        "interrupted": True,
        "scans_in_log": None if log is None else len(log.scans),
        "scans_fed": fed,
        "scans_used": 0 if slam is None else slam.scans_used,
    }
    skipped = []
    if slam is not None and slam.scans_used:
        try:
            _, poses = slam.trajectory()
            write_tum(out.path("trajectory.tum"), texts, poses[: len(texts)])
        except FleetslamError:
            raise
        except Exception as e:  # a scan cut short: its pose may be missing
            skipped.append(f"trajectory.tum ({type(e).__name__})")
        try:
            grid = slam.map()
            write_map(grid, out.path("map.yaml"))
            metrics["map_shape"] = list(grid.shape)
        except FleetslamError:
            raise
        except Exception as e:
            skipped.append(f"map.yaml ({type(e).__name__})")
        metrics.update(slam_seconds=slam.seconds, loop_closures=len(slam.loop_closures))
    if skipped:
        metrics["partial_files_skipped"] = skipped
    out.write_json(metrics, "metrics.json")


def _placeholder(log: LaserLog) -> np.ndarray:
    """Identity poses, one per scan of the log: enough to see whether relations match it."""
    return np.zeros((len(log.scans), 3))
