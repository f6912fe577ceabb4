"""The heterogeneous map data set of the cooperative SLAM paper (Sunil et al., "Lidar-Based
Cooperative SLAM with Different Parameters", ICMERR 2022, sec. II.A.1 and Table I).

A scenario is driven ONCE and every car's 10 Hz lidar turns are stored with their odometry and
ground truth (``drive``). Then, for every grid resolution r (cells/m) and scan rate T (Hz), a
fresh GridSlam consumes the stored turns (``map_log``) and yields the map M{r,T}, the number of
scans used Ns, the map size m x n, the computation time Ct and the errors against ground truth.

Failure (the paper saw "inaccurate maps" at T ~ 1.25 Hz with r >= 14 cells/m, judged by eye):
here a mapping fails, measurably, when its ATE RMSE exceeds ``FAIL_ATE_M`` or its wall
precision (the fraction of its occupied cells within 0.1 m, at least one cell, of a true wall,
``map_precision``)
falls below ``FAIL_PRECISION``: a map drawn from wrong poses has doubled, smeared walls. The IoU
against the ground-truth raster is reported too, but it also counts walls the car never saw
within the map's extent, so it measures coverage as much as accuracy and is not the criterion.
"""

from __future__ import annotations

import csv
import functools
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from fleetslam.scenarios.schema import Scenario, load_scenario
from fleetslam.scenarios.world import build_world
from fleetslam.sim.occupancy import rasterize
from fleetslam.slam import se2
from fleetslam.slam.backend import make_backend
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.evaluation import align_se2, map_score, trajectory_errors
from fleetslam.slam.grid_slam import make_grid_slam
from fleetslam.slam.map_server import write_map
from fleetslam.slam.output import OutputFolder, prepare_out_dir

RS = (8, 10, 12, 14, 16, 18, 20)  # cells per metre, the paper's Table I
TS = (2.5, 2.0, 1.66, 1.25)  # Hz, the paper's Table I and Fig. 1
FAIL_ATE_M = 0.15  # three times issue 3's accuracy target of 0.05 m
FAIL_PRECISION = 0.8  # fraction of occupied cells within PRECISION_TOLERANCE_M of a true wall
PRECISION_TOLERANCE_M = 0.1  # metres (at least one cell)


@dataclass
class RobotLog:
    """One car's stored drive: ``stamps`` (N,) s at the end of each turn, ``ranges`` (N, B)
    float32 m (inf = no return), ``angles`` (B,) rad in the sensor frame, ``odometry`` (N, 3) in
    its odometry frame, ``truth`` (N, 3) in the world frame, ``start_pose`` its world pose at
    t = 0 (the SLAM map frame), ``sensor_offset`` the lidar's pose on the car, ``max_range`` m."""

    name: str
    start_pose: np.ndarray
    stamps: np.ndarray
    ranges: np.ndarray
    angles: np.ndarray
    odometry: np.ndarray
    truth: np.ndarray
    sensor_offset: np.ndarray
    max_range: float

    def truth_local(self) -> np.ndarray:
        """Ground truth (N, 3) in the car's map frame (its start pose)."""
        return se2.relative(self.start_pose, self.truth)


@dataclass
class Drive:
    """A stored drive: the world's wall segments (K, 4) m and every car's log."""

    scenario: str
    seed: int
    duration: float
    walls: np.ndarray
    logs: dict[str, RobotLog]


def drive(scenario: Scenario, base_dir: str | Path = ".", robots=None, progress=None) -> Drive:
    """Step ``scenario`` to its end and store every lidar turn of the cars named in ``robots``
    (default: all), with odometry and truth. No SLAM, no recording. ``progress(t, duration)``
    is called before the first step and after every step (simulated seconds)."""
    names = [r.name for r in scenario.robots]
    wanted = names if robots is None else list(robots)
    unknown = [n for n in wanted if n not in names]
    if unknown:
        raise FleetslamError(f"unknown robot {unknown[0]!r}; the scenario has {', '.join(names)}")
    walls, sim = build_world(scenario, Path(base_dir))
    buf = {n: {"stamps": [], "ranges": [], "odom": [], "truth": [], "angles": None} for n in wanted}
    progress = progress or (lambda t, duration: None)
    progress(0.0, float(scenario.duration))
    while sim.t < scenario.duration - 1e-9:
        for frame in sim.step():
            if frame.robot not in buf:
                continue
            b = buf[frame.robot]
            b["stamps"].append(frame.scan.stamp + frame.scan.scan_time)
            b["ranges"].append(np.asarray(frame.scan.ranges, np.float32))
            b["odom"].append(np.asarray(frame.odom_pose, float))
            b["truth"].append(np.asarray(frame.true_pose, float))
            if b["angles"] is None:
                b["angles"] = frame.scan.angles()
        progress(min(float(sim.t), float(scenario.duration)), float(scenario.duration))
    specs = {r.name: r for r in scenario.robots}
    logs = {}
    for n in wanted:
        b = buf[n]
        if not b["stamps"]:
            raise FleetslamError(f"{n} produced no lidar turn: give a longer --duration")
        logs[n] = RobotLog(
            n,
            np.array(specs[n].start, float),
            np.array(b["stamps"]),
            np.stack(b["ranges"]),
            np.asarray(b["angles"], float),
            np.array(b["odom"]),
            np.array(b["truth"]),
            np.array(specs[n].lidar.mount, float),
            float(specs[n].lidar.max_range),
        )
    return Drive(scenario.name, scenario.seed, float(scenario.duration), walls, logs)


@functools.lru_cache(maxsize=4)
def cached_drive(scenario: str, seed: int, duration: float) -> Drive:
    """``drive`` of a built-in scenario (or file) with seed and duration, memoised per process
    so that the cases of a sweep that share a drive simulate it once per worker."""
    spec, path = load_scenario(scenario, seed=seed, duration=duration)
    return drive(spec, path.parent)


@dataclass
class MapRun:
    """One map of the data set: robot, r (cells/m), T (Hz; ``T_used`` the gate given to the
    SLAM), Ns, m x n (rows, cols), Ct (s of SLAM computation, wall clock, as GridSlam counts
    it), CPU s of this process for the whole run (steadier than Ct on a shared machine), wall
    time (s), ATE / RPE RMSE (m), map IoU, loop closures, key scans,
    and whether the mapping failed (see the module docstring)."""

    robot: str
    r: float
    T: float
    T_used: float
    scans_used: int
    rows: int
    cols: int
    ct_s: float
    cpu_s: float
    wall_s: float
    ate_m: float
    rpe_m: float
    map_iou: float
    precision: float
    loop_closures: int
    key_scans: int
    failed: bool


def is_failure(ate_m: float, precision: float) -> bool:
    """The measurable failure of a mapping: ATE above FAIL_ATE_M or wall precision below
    FAIL_PRECISION (or either not a number)."""
    return not (ate_m <= FAIL_ATE_M) or not (precision >= FAIL_PRECISION)


def map_precision(grid, truth_occupied, truth_origin, map_to_world, tolerance_cells: int = 1):
    """Fraction of ``grid``'s occupied cells (map frame) whose centre, placed in the world by
    ``map_to_world`` (x, y, theta), lies within ``tolerance_cells`` cells of an occupied cell of
    the ground-truth raster (bool, row 0 = top, same resolution as grid, lower-left corner
    ``truth_origin`` (x, y) m). NaN for a map without occupied cells."""
    import cv2

    rows, cols = np.nonzero(grid.occupied)
    if rows.size == 0:
        return float("nan")
    world = se2.transform_points(np.asarray(map_to_world, float), grid.cell_to_world(rows, cols))
    k = np.ones((2 * tolerance_cells + 1,) * 2, np.uint8)
    near = cv2.dilate(np.asarray(truth_occupied, np.uint8), k).astype(bool)
    h, w = near.shape
    c = np.floor((world[:, 0] - truth_origin[0]) / grid.resolution).astype(int)
    r = h - 1 - np.floor((world[:, 1] - truth_origin[1]) / grid.resolution).astype(int)
    inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    hits = np.zeros(len(world), bool)
    hits[inside] = near[r[inside], c[inside]]
    return float(hits.mean())


def gate_rate(T: float, stamps: np.ndarray) -> float:
    """The scan rate given to GridSlam for the paper's T on a stream of turns at ``stamps``:
    the paper's T values (2.5, 2, 1.66, 1.25 Hz) are approximations ("T ~ 1.66") of using every
    k-th turn of the 10 Hz stream (k = 4, 5, 6, 8, consistent with its Ns 204/164/136); a gate
    of exactly 1/1.66 s = 0.602 s would skip to every 7th turn. So T becomes
    stream / round(stream / T)."""
    dt = float(np.median(np.diff(stamps))) if len(stamps) > 1 else 0.1
    stream = 1.0 / dt
    return stream / max(1, round(stream / T))


_warm = []


def warm_up(log: RobotLog, walls: np.ndarray) -> None:
    """Run a small SLAM once per process so that numba's compilation is not counted in the Ct
    of the first map."""
    if not _warm:
        short = RobotLog(
            **{
                **log.__dict__,
                **{k: getattr(log, k)[:12] for k in ("stamps", "ranges", "odometry", "truth")},
            }
        )
        _map(short, walls, 10.0, 10.0)
        _warm.append(True)


def map_log(log: RobotLog, walls: np.ndarray, r: float, T: float):
    """Run a fresh GridSlam (pose-graph back end) at ``r`` cells/m and ``T`` Hz over a stored
    log; returns (MapRun, the map as an OccupancyMap in the car's map frame). Compilation is
    done beforehand (``warm_up``), so Ct is the SLAM's own time."""
    warm_up(log, walls)
    run, grid, _ = _map(log, walls, r, T)
    return run, grid


def map_log_aligned(log: RobotLog, walls: np.ndarray, r: float, T: float):
    """``map_log`` plus the SE2 pose (x, y, theta) of the SLAM map frame in the car's true
    start frame, fitted on the whole trajectory (``slam.evaluation.align_se2``): a SLAM map is
    slightly turned and shifted against the truth, and comparing two maps of the same drive
    needs that, not the identity."""
    warm_up(log, walls)
    return _map(log, walls, r, T)


def _map(log: RobotLog, walls: np.ndarray, r: float, T: float):
    t0, c0 = time.perf_counter(), time.process_time()
    slam = make_grid_slam(
        r,
        gate_rate(T, log.stamps),
        backend=make_backend(),
        sensor_offset=log.sensor_offset,
        max_range=log.max_range,
    )
    for stamp, ranges, odom in zip(log.stamps, log.ranges, log.odometry, strict=True):
        slam.add_scan(float(stamp), ranges, log.angles, odom)
    grid = slam.map()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    stamps, est = slam.trajectory()
    index = {float(s): i for i, s in enumerate(log.stamps)}
    truth = log.truth_local()[[index[float(s)] for s in stamps]]
    occupied, origin = rasterize(walls, grid.resolution)
    iou = map_score(grid, occupied, origin, log.start_pose)
    ate, rpe = trajectory_errors(est, truth)
    tolerance = max(1, int(round(PRECISION_TOLERANCE_M * r)))
    precision = map_precision(grid, occupied, origin, log.start_pose, tolerance)
    run = MapRun(
        log.name,
        float(r),
        float(T),
        slam.T,
        slam.scans_used,
        int(grid.shape[0]),
        int(grid.shape[1]),
        float(slam.seconds),
        float(cpu),
        float(wall),
        ate,
        rpe,
        iou,
        precision,
        len(slam.loop_closures),
        slam.key_scans,
        is_failure(ate, precision),
    )
    return run, grid, align_se2(est, truth)


@dataclass
class DatasetResult:
    """What ``build_heterogeneous_dataset`` wrote: its folder, one row per (robot, r, T), and
    the paths of the tables."""

    out_dir: Path
    rows: list[MapRun]
    csv_path: Path
    markdown_path: Path

    @property
    def failures(self) -> list[MapRun]:
        return [row for row in self.rows if row.failed]


def map_stem(robot: str, r: float, T: float) -> str:
    """File stem of M{r,T} of a robot, e.g. ``qcar1_r20_T2.5``."""
    return f"{robot}_r{r:g}_T{T:g}"


def _map_job(args):
    log, walls, r, T, out_dir = args
    run, grid = map_log(log, walls, r, T)
    folder, stem = OutputFolder(out_dir), map_stem(log.name, r, T)
    # f-strings, not with_suffix: "T2.5" would lose its ".5"
    write_map(grid, folder.path("maps", f"{stem}.yaml"))
    np.save(folder.path("maps", f"{stem}.npy"), grid.occupancy_matrix())
    return run


def build_heterogeneous_dataset(
    scenario: str | Path | Scenario,
    out_dir: str | Path,
    rs=RS,
    Ts=TS,
    robots=None,
    workers: int = 1,
    duration: float | None = None,
    seed: int | None = None,
    progress: Callable[[str, float, float], None] | None = None,
) -> DatasetResult:
    """Drive ``scenario`` (built-in name, file or Scenario) once and build M{r,T} for every r in
    ``rs`` (cells/m) and T in ``Ts`` (Hz) for each robot (default: all). Writes into
    ``out_dir``: ``maps/<robot>_r<r>_T<T>.yaml/.pgm`` (map_server, resolution 1/r m) and
    ``.npy`` (M: occupied 1, free 0, unknown -1, row 0 = top), ``drive.npz`` (the stored 10 Hz
    turns), ``table.csv`` and ``table.md``. ``workers`` > 1 runs the SLAM runs in processes.
    ``progress(stage, done, total)`` reports the drive (stage ``"drive"``, simulated seconds)
    and then the maps (stage ``"maps"``, maps finished of all). Raises FleetslamError before
    anything runs if ``out_dir`` is a file or cannot be created."""
    rs, Ts = [float(r) for r in rs], [float(t) for t in Ts]
    if not rs or not Ts or min(rs) <= 0 or min(Ts) <= 0:
        raise FleetslamError("give at least one r > 0 (cells/m) and one T > 0 (Hz)")
    if workers < 1:
        raise FleetslamError(f"--workers must be >= 1, got {workers}")
    if isinstance(scenario, Scenario):
        spec, base = scenario, Path(".")
        if duration is not None or seed is not None:
            spec = spec.model_copy(
                update={k: v for k, v in (("duration", duration), ("seed", seed)) if v is not None}
            )
    else:
        spec, path = load_scenario(str(scenario), duration=duration, seed=seed)
        base = path.parent
    if robots is not None and not robots:
        robots = None
    out = prepare_out_dir(out_dir)
    folder = OutputFolder(out)
    report = progress or (lambda stage, done, total: None)
    recorded = drive(spec, base, robots, lambda t, d: report("drive", t, d))
    np.savez_compressed(
        folder.path("drive.npz"),
        **{
            f"{n}_{k}": getattr(log, k)
            for n, log in recorded.logs.items()
            for k in ("stamps", "ranges", "angles", "odometry", "truth", "start_pose")
        },
    )
    jobs = [
        (log, recorded.walls, r, T, str(out))
        for log in recorded.logs.values()
        for r in rs
        for T in Ts
    ]
    report("maps", 0, len(jobs))
    if workers == 1:
        rows = []
        for job in jobs:
            rows.append(_map_job(job))
            report("maps", len(rows), len(jobs))
    else:
        with ProcessPoolExecutor(workers) as pool:
            futures = [pool.submit(_map_job, job) for job in jobs]
            for done, _ in enumerate(as_completed(futures), 1):
                report("maps", done, len(jobs))
            rows = [f.result() for f in futures]  # in job order
    csv_path, md_path = folder.path("table.csv"), folder.path("table.md")
    write_csv(rows, csv_path)
    folder.write_text(
        dataset_markdown(rows, spec.name, spec.seed, float(spec.duration)), "table.md"
    )
    return DatasetResult(out, rows, csv_path, md_path)


def write_csv(rows: list[MapRun], path: Path) -> None:
    """One line per map run, columns as the MapRun fields."""
    with open(path, "w", newline="") as f:
        fields = list(asdict(rows[0])) if rows else list(MapRun.__dataclass_fields__)
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for row in rows:
            w.writerow(asdict(row))


def dataset_markdown(rows: list[MapRun], scenario: str, seed: int, duration: float) -> str:
    """The Markdown table of the data set (one line per map) with the failure rule and the
    paper's Table I observation beside ours."""
    lines = [
        f"# Heterogeneous maps M{{r,T}}: {scenario}, seed {seed}, {duration:g} s drive at 10 Hz",
        "",
        f"A mapping **fails** when ATE RMSE > {FAIL_ATE_M} m or wall precision < "
        f"{FAIL_PRECISION} (fraction of occupied cells within {PRECISION_TOLERANCE_M} m, at least "
        "one cell, of a true wall). IoU: "
        "occupied cells against the ground-truth raster at 1/r within the map's extent, one "
        "cell of tolerance (it also counts walls not yet seen).",
        "",
        "| robot | r (cells/m) | T (Hz) | T used (Hz) | Ns | m x n | Ct (s) | CPU (s) | ATE (m) "
        "| RPE (m) | IoU "
        "| precision | loops | failed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for x in rows:
        lines.append(
            f"| {x.robot} | {x.r:g} | {x.T:g} | {x.T_used:.4g} | {x.scans_used} "
            f"| {x.rows} x {x.cols} | {x.ct_s:.2f} | {x.cpu_s:.2f} | {x.ate_m:.3f} "
            f"| {x.rpe_m:.3f} | {x.map_iou:.2f} | {x.precision:.2f} "
            f"| {x.loop_closures} | {'**yes**' if x.failed else 'no'} |"
        )
    failed = [f"M{{{x.r:g},{x.T:g}}}" for x in rows if x.failed]
    lines += [
        "",
        "The paper (Sunil et al. 2022, sec. II.A.1, Fig. 2b) saw inaccurate maps at T ~ 1.25 Hz "
        "with r >= 14 cells/m.",
        f"Here: {', '.join(failed) if failed else 'no mapping failed'}.",
        "",
    ]
    return "\n".join(lines)
