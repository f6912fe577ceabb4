"""The runner: the one place that knows sim, slam, merge and planning.

``run_scenario`` builds the world and the cars from a validated Scenario, steps the simulation
at a fixed step, hands each car's scans and odometry to its consumers, and writes the run folder:
``scenario.yaml`` (resolved), ``recording.rrd``, ``metrics.json`` and ``trajectories/``. Whatever
happens midway (Ctrl-C, an exception), the folder is written with ``"interrupted": true``.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from merge.result import Similarity2D
from planning.clearance import inflated_obstacles
from scenarios.merging import MergeStage, merge_options
from scenarios.plan_stage import PlanStage
from scenarios.recording import NullRecording, Recording
from scenarios.robot import RobotRun, make_robot_slam
from scenarios.schema import RobotSpec, Scenario, check_against_world
from scenarios.signals import StopRequest
from sim.drivers import PurePursuit, Teleop
from sim.floorplans import floorplan_walls, rasterize, walls_bounds, walls_from_occupancy
from sim.lidar import LidarParams
from sim.qcar import QCarParams
from sim.world import SensorFrame, Simulation
from slam import se2
from slam.errors import FleetslamError
from slam.map_server import read_world_map, write_map
from slam.occupancy_map import OccupancyMap
from slam.output import OutputFolder, prepare_out_dir
from slam.trajectory import write_tum

PATH_LOG_PERIOD = 1.0  # simulated s between re-logging whole paths
SERIES_PERIOD = 0.5  # simulated s between samples of odometry and speed in the recording
MAP_LOG_PERIOD = 5.0  # simulated s between logging the maps
PLAN_CHECK_PERIOD = 1.0  # simulated s between checks whether the plan can be made
CHECKPOINT_PERIOD = 10.0  # simulated s between metrics.json checkpoints (for a SIGKILL)


@dataclass
class RunResult:
    """What a run produced: its folder and the metrics written to ``metrics.json``."""

    out_dir: Path
    metrics: dict
    interrupted: bool


# --- building the world ---------------------------------------------------------------------
def world_walls(scenario: Scenario, base_dir: Path) -> np.ndarray:
    """Wall segments (N, 4) in metres for the scenario's world (floor plan, walls or map)."""
    world = scenario.world
    if world.floorplan is not None:
        try:
            return floorplan_walls(world.floorplan)
        except (KeyError, ValueError) as e:
            raise FleetslamError(f"world.floorplan: {e}") from None
    if world.walls is not None:
        walls = np.asarray(world.walls, float).reshape(-1, 4)
        if len(walls) == 0:
            raise FleetslamError("world.walls is empty: give at least one [x1, y1, x2, y2]")
        return walls
    path = Path(world.map)
    grid = read_world_map(path if path.is_absolute() else base_dir / path)
    return walls_from_occupancy(grid.occupied, grid.resolution, grid.origin[:2])


def car_params(spec: RobotSpec) -> QCarParams:
    """QCar parameters with the scenario's overrides."""
    overrides = {k: v for k, v in spec.car.model_dump().items() if v is not None}
    return QCarParams(**overrides)


def lidar_params(spec: RobotSpec) -> LidarParams:
    """RPLIDAR parameters from the scenario entry."""
    return LidarParams(**spec.lidar.model_dump())


def driver_for(spec: RobotSpec, parked: bool = False):
    """The car's driver: pure pursuit on its route, a teleop timeline, or standing still
    (``parked``: a late joiner waits where it starts)."""
    if parked:
        return PurePursuit([spec.start[:2]], spec.speed)
    if spec.teleop is not None:
        return Teleop(spec.teleop)
    route = spec.route if spec.route is not None else [spec.start[:2]]
    return PurePursuit(route, spec.speed, loop=spec.loop_route)


def build_simulation(scenario: Scenario, walls: np.ndarray) -> Simulation:
    """The pymunk world with every car; a car that cannot start where asked is a user error."""
    sim = Simulation(walls, dt=scenario.dt, rng=np.random.default_rng(scenario.seed))
    for spec in scenario.robots:
        try:
            sim.add_car(
                spec.name,
                np.array(spec.start, float),
                car_params(spec),
                lidar_params(spec),
                driver_for(spec, parked=spec.join_at > 0),
            )
            if spec.faults.kidnap is not None:
                sim.check_pose_free(spec.name, spec.faults.kidnap.to)
        except ValueError as e:
            raise FleetslamError(str(e)) from None
    return sim


# --- the run ---------------------------------------------------------------------------------
class Every:
    """A period on the simulated clock: ``due(t)`` is True once per ``period`` seconds."""

    def __init__(self, period: float, first: float = 0.0):
        self.period, self.next = period, first

    def due(self, t: float) -> bool:
        if t + 1e-9 < self.next:
            return False
        self.next += self.period * max(1, int((t - self.next) // self.period) + 1)
        return True


class Stopwatch:
    """Wall time spent per stage of the pipeline (seconds), for the speed benchmark."""

    def __init__(self):
        self.seconds: dict[str, float] = {}

    @contextmanager
    def __call__(self, stage: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - t0


class Runner:
    """Steps one scenario; ``run()`` reads as the list of steps of the pipeline."""

    def __init__(self, scenario: Scenario, out_dir: Path, base_dir: Path, record: bool = True):
        # build (and so validate) everything before the run folder is created
        self.scenario = scenario
        self.walls = world_walls(scenario, base_dir)
        check_against_world(scenario, walls_bounds(self.walls))
        self.sim = build_simulation(scenario, self.walls)
        self.robots = {
            r.name: RobotRun(
                r.name,
                np.array(r.start, float),
                make_robot_slam(r),
                join_at=r.join_at,
                faults=r.faults,
            )
            for r in scenario.robots
        }
        spec = scenario.merge
        self.merger = MergeStage(merge_options(spec), scenario.seed) if spec else None
        self.merge_clock = Every(spec.every, first=spec.every) if spec else None
        if self.merger is not None:
            self.merger.start()  # before the recording starts its threads
        self.out_dir = prepare_out_dir(out_dir, "run folder")
        self.out = OutputFolder(self.out_dir)
        names = list(self.robots)
        rrd = self.out.path("recording.rrd")
        self.rec = Recording(rrd, names) if record else NullRecording()
        self.path_clock = Every(PATH_LOG_PERIOD)
        self.series_clock = Every(SERIES_PERIOD)
        self.map_clock = Every(MAP_LOG_PERIOD, first=MAP_LOG_PERIOD)
        self.plan_clock = Every(PLAN_CHECK_PERIOD)
        self.checkpoint_clock = Every(CHECKPOINT_PERIOD, first=CHECKPOINT_PERIOD)
        self.events: dict[tuple[str, str], float] = {}
        self.stopwatch = Stopwatch()
        self.planner = PlanStage(scenario.plan, scenario.seed) if scenario.plan else None
        self.wall_seconds = 0.0
        self._raster_cache: dict[float, tuple] = {}

    def run(self, progress: Callable[[float, float, float], None] | None = None) -> RunResult:
        """Step to the end (or until interrupted); ``progress(t, duration, rtf)`` is called
        after every step. The run folder is written whatever happens."""
        progress = progress or (lambda t, duration, rtf: None)
        interrupted = True
        start = time.perf_counter()
        try:
            with StopRequest() as stop:
                self.steps(progress, start, stop)
            interrupted = False
        finally:
            with _signals_held():  # a second Ctrl-C must not cut the run folder short
                if self.merger is not None:
                    self.merger.close()
                self.wall_seconds = time.perf_counter() - start
                metrics = self.write_outputs(interrupted)
                self.rec.close()
        return RunResult(self.out_dir, metrics, interrupted)

    def steps(self, progress: Callable[[float, float, float], None], start: float,
              stop: StopRequest) -> None:  # fmt: skip
        """The main loop: every physics step, the stages of the pipeline in data-flow order;
        a signal stops it between steps."""
        self.record_static()
        timed = self.stopwatch
        while self.sim.t < self.scenario.duration - 1e-9:
            with timed("simulation"):
                frames = self.sim.step()
            self.observe(frames)
            with timed("recording"):
                self.record_paths_and_maps()
            self.apply_events()
            with timed("merging"):
                self.merge_if_due()
            with timed("planning"):
                if self.plan_clock.due(self.sim.t):
                    self.plan_if_ready()
            with timed("checkpoint"):
                if self.checkpoint_clock.due(self.sim.t):
                    self.write_metrics(self.metrics(interrupted=True, score_maps=False))
            self.wall_seconds = time.perf_counter() - start
            progress(self.sim.t, self.scenario.duration, self.realtime_factor())
            stop.check()
        if self.merger is not None:
            self.collect_merge()  # the merge started at the last tick

    # --- the steps ---------------------------------------------------------------------------
    def record_static(self) -> None:
        self.rec.walls(self.walls)
        for name in self.robots:
            for quantity in (
                "speed",
                "odom_error_m",
                "slam_error_m",
                "acceptance_index",
                "merge_rotation_error_deg",
                "merge_translation_error_m",
            ):
                self.rec.series_style(quantity, name)

    def observe(self, frames: list[SensorFrame]) -> None:
        """Hand each new lidar turn to its car's consumers, and record it: the true pose and
        the scan every turn, the SLAM estimate at every scan SLAM used, odometry and speeds
        every SERIES_PERIOD (a log call costs about half a millisecond)."""
        if not frames:
            return
        self.rec.set_time(self.sim.t)
        series_due = self.series_clock.due(self.sim.t)
        for frame in frames:
            robot, car = self.robots[frame.robot], self.sim.cars[frame.robot]
            with self.stopwatch("slam"):
                used = robot.observe(frame)
            if self.planner is not None and robot.name == self.planner.spec.robot:
                self.planner.check_arrival(self.sim.t, frame.true_pose)
            with self.stopwatch("recording"):
                self.rec.robot_pose(robot.name, frame.true_pose)
                scan_pose = se2.compose(frame.true_pose, car.lidar.params.mount)
                self.rec.scan(robot.name, se2.transform_points(scan_pose, frame.scan.points()))
                if series_due:
                    self.rec.robot_pose(robot.name, robot.to_world(frame.odom_pose)[0], "odometry")
                    self.rec.scalar("speed", robot.name, car.speed)
                    self.rec.scalar("odom_error_m", robot.name, robot.odometry_error())
                if used:
                    self.rec.robot_pose(robot.name, robot.to_world(robot.slam.pose)[0], "estimate")
                    self.rec.scalar("slam_error_m", robot.name, robot.slam_error())

    def record_paths_and_maps(self) -> None:
        """Whole paths every PATH_LOG_PERIOD and maps every MAP_LOG_PERIOD simulated seconds
        (re-logging them every turn would make the recording quadratic)."""
        if self.path_clock.due(self.sim.t):
            self.rec.set_time(self.sim.t)
            for name, robot in self.robots.items():
                self.rec.trajectory(name, np.array(robot.truth).reshape(-1, 3))
                self.rec.trajectory(name, robot.to_world(robot.odometry), "odometry_path")
                if robot.slam is not None and robot.slam.scans_used:
                    self.rec.trajectory(
                        name, robot.to_world(robot.slam.trajectory()[1]), "estimate_path"
                    )
        if self.map_clock.due(self.sim.t):
            self.rec.set_time(self.sim.t)
            for name, robot in self.robots.items():
                grid = robot.map()
                if grid is not None:
                    self.rec.grid_map(f"maps/{name}", grid)
                    nodes, edges = robot.slam.pose_graph()
                    self.rec.pose_graph(name, robot.to_world(nodes), edges)

    def apply_events(self) -> None:
        """Scheduled events: late joiners start their route, kidnapped cars are carried off."""
        t = self.sim.t
        for spec in self.scenario.robots:
            name, kidnap = spec.name, spec.faults.kidnap
            if spec.join_at > 0 and ("join", name) not in self.events and t >= spec.join_at:
                self.sim.set_driver(name, driver_for(spec))
                self.event("join", name, "joined the team")
            if kidnap is not None and ("kidnap", name) not in self.events and t >= kidnap.at:
                try:  # the target was checked against the walls; another car may stand there
                    self.sim.teleport(name, np.array(kidnap.to, float))
                    self.event("kidnap", name, f"carried to {list(kidnap.to)}")
                except ValueError as e:
                    self.event("kidnap", name, f"not carried off: {e}")
            lost = spec.faults.link_lost_at
            if lost is not None and ("link_lost", name) not in self.events and t >= lost:
                self.event("link_lost", name, "its map no longer reaches the merger")

    def event(self, kind: str, robot: str, message: str) -> None:
        self.events[(kind, robot)] = self.sim.t
        self.rec.set_time(self.sim.t)
        self.rec.text("events", f"{robot}: {message}", "WARN" if kind != "join" else "INFO")

    def merge_if_due(self) -> None:
        """Every merge.every seconds: take the merge started a period ago, relocalize late
        joiners against it, and start merging the maps the cars have sent since."""
        if self.merger is None or not self.merge_clock.due(self.sim.t):
            return
        self.collect_merge()
        # a late joiner is relocalized against the global map before its map is fused
        waiting = sorted(
            r.name
            for r in self.robots.values()
            if r.join_at > 0 and not self.merger.relocalized(r.name)
        )
        for name in waiting:
            if (found := self.merger.relocalize(self.robots[name], self.sim.t)) is not None:
                self.rec.set_time(self.sim.t)
                level = "INFO" if found["accepted"] else "WARN"
                self.rec.text("merge/events", f"{name} relocalization: {found}", level)
        held = {name for name in waiting if not self.merger.relocalized(name)}
        for robot in self.robots.values():
            robot.publish(self.sim.t)
        received = [
            (r, r.received_map(self.sim.t)) for r in self.robots.values() if r.name not in held
        ]
        self.merger.submit([(r, grid) for r, grid in received if grid is not None])

    def collect_merge(self) -> None:
        """Take the pending merge result and record it."""
        result = self.merger.collect()
        if result is None:
            return
        self.rec.set_time(self.sim.t)
        self.rec.grid_map("maps/global", result.global_map)
        placements = {m.name: m for m in result.maps}
        for name, place in placements.items():
            score = self.merger.scores[name]
            if score["acceptance_index"] is not None:
                self.rec.scalar("acceptance_index", name, score["acceptance_index"])
            if not place.merged:
                self.rec.text("merge/events", f"{name} not merged: {place.reason}", "WARN")
                continue
            t = place.transform
            self.rec.grid_map(
                f"merge/{name}/map",
                self.merger.inputs[name],
                (t.x, t.y, t.theta),
                t.scale,
                opacity=0.5,
            )
            self.rec.points(
                f"merge/{name}/pose",
                t.apply(self.robots[name].slam.pose[None, :2]),
                self.rec_colour(name),
                radius=0.15,
            )
            self.rec.scalar("merge_rotation_error_deg", name, score["rotation_error_deg"])
            self.rec.scalar("merge_translation_error_m", name, score["translation_error_m"])
        inliers = [
            placements[p.a].transform.apply(p.inlier_points_a)
            for p in result.pairs
            if p.accepted and placements[p.a].merged
        ]
        if inliers:
            self.rec.points("merge/inliers", np.vstack(inliers), (255, 0, 255), radius=0.06)

    def plan_if_ready(self) -> None:
        """Plan once the plan's car is placed on a global map and free to go (its route done,
        or ``plan.after``); then it drives the plan. Without a merger the car's own map is the
        global map. A failed attempt is retried at the next check, on a grown map."""
        stage = self.planner
        if stage is None or stage.result is not None:
            return
        name = stage.spec.robot
        car, robot = self.sim.cars[name], self.robots[name]
        free_to_go = (
            car.driver.finished if stage.spec.after is None else self.sim.t >= stage.spec.after
        )
        placed = self.global_placement(name)
        if placed is None or not free_to_go:
            return
        grid, t, reference_start = placed
        pose = robot.slam.pose
        start = (*t.apply(pose[None, :2])[0], pose[2] + t.theta)
        path_world = stage.plan(grid, start, reference_start)
        self.rec.set_time(self.sim.t)
        if path_world is None:
            self.rec.text("plan/events", f"no plan yet: {stage.failure}", "WARN")
            return
        stage.planned_at, stage.collisions_before = self.sim.t, car.collisions
        self.sim.set_driver(name, PurePursuit(stage.route(path_world), stage.spec.speed))
        self.rec.path("plan/path", path_world)
        self.rec.points("plan/goal", stage.goal_world[None, :2], (0, 160, 0), radius=0.2)
        self.rec.path("merge/plan_path", stage.result.path, radius=0.05)
        inflated = inflated_obstacles(grid, stage.spec.radius)
        shown = np.where(inflated, 1.0, np.where(grid.known, 0.0, np.nan))
        self.rec.grid_map(
            "plan/inflated",
            OccupancyMap(shown, grid.resolution, grid.origin),
            tuple(reference_start),
            opacity=0.4,
        )
        self.rec.text("plan/events", f"{name}: path of {stage.result.length_m:.1f} m found")

    def global_placement(self, name: str):
        """(global map, the car's map -> global transform, the reference car's start pose), or
        None while the car is not placed. Without a merger, the car's own map is global."""
        if self.merger is None:
            grid = self.robots[name].map()
            return None if grid is None else (grid, Similarity2D(), self.robots[name].start_pose)
        result = self.merger.result
        place = None if result is None else next((m for m in result.maps if m.name == name), None)
        if place is None or not place.merged:
            return None
        return result.global_map, place.transform, self.merger.reference.start_pose

    def rec_colour(self, name: str):
        return getattr(self.rec, "colours", {}).get(name, (0, 0, 0))

    def realtime_factor(self) -> float:
        return self.sim.t / self.wall_seconds if self.wall_seconds > 0 else 0.0

    def truth_raster(self, resolution: float) -> tuple[np.ndarray, tuple[float, float]]:
        """Ground-truth occupancy of the world at ``resolution`` m/cell (cached)."""
        if resolution not in self._raster_cache:
            self._raster_cache[resolution] = rasterize(self.walls, resolution)
        return self._raster_cache[resolution]

    # --- outputs -----------------------------------------------------------------------------
    def robot_metrics(self, robot: RobotRun, score_maps: bool = True) -> dict:
        car = self.sim.cars[robot.name]
        metrics = {
            "collisions": int(car.collisions),
            "car_collisions": int(car.car_collisions),
            "distance_m": float(car.distance_m),
            "odom_drift_m": robot.odometry_error(),
            "scans": len(robot.stamps),
            **robot.fault_metrics(),
        }
        if robot.slam is not None and robot.slam.scans_used:
            metrics.update(robot.slam_metrics(self.truth_raster if score_maps else None))
        return metrics

    def metrics(self, interrupted: bool, score_maps: bool = True) -> dict:
        """Everything ``metrics.json`` holds about the run so far; a checkpoint leaves out the
        map scores (``score_maps``: IoU against the truth costs about a second a car)."""
        raster = self.truth_raster if score_maps else None
        metrics = {
            "scenario": self.scenario.name,
            "seed": self.scenario.seed,
            "sim_seconds": float(self.sim.t),
            "wall_seconds": float(self.wall_seconds),
            "realtime_factor": float(self.realtime_factor()),
            "interrupted": bool(interrupted),
            "stage_seconds": dict(self.stopwatch.seconds),
            "robots": {n: self.robot_metrics(r, score_maps) for n, r in self.robots.items()},
            "events": [{"kind": k, "robot": r, "at_s": t} for (k, r), t in self.events.items()],
        }
        if self.planner is not None:
            car = self.sim.cars[self.planner.spec.robot]
            metrics["plan"] = self.planner.metrics(car.true_pose, car.collisions)
        if self.merger is not None:
            metrics["merge"] = self.merger.metrics(self.scenario.merge.method, raster)
        return metrics

    def write_metrics(self, metrics: dict) -> None:
        """metrics.json, strict JSON (a value that could not be computed is null), replaced
        atomically: a run killed at any moment leaves the last complete one."""
        self.out.write_json(metrics, "metrics.json")

    def write_outputs(self, interrupted: bool) -> dict:
        """scenario.yaml, TUM trajectories, SLAM maps, the merge and metrics.json (last, so a
        complete metrics.json means a complete folder); returns the metrics."""
        resolved = self.scenario.model_dump(mode="json")
        self.out.write_text(yaml.safe_dump(resolved, sort_keys=False), "scenario.yaml")
        for name, robot in self.robots.items():
            write_tum(self.out.path("trajectories", f"{name}.gt.tum"), robot.stamps,
                      np.array(robot.truth))  # fmt: skip
            write_tum(self.out.path("trajectories", f"{name}.odom.tum"), robot.stamps,
                      np.array(robot.odometry))  # fmt: skip
            grid = robot.map()
            if grid is not None:
                write_tum(self.out.path("trajectories", f"{name}.slam.tum"),
                          *robot.slam.trajectory())  # fmt: skip
                write_map(grid, self.out.path("maps", f"{name}.yaml"))
        if self.merger is not None and self.merger.result is not None:
            write_map(self.merger.result.global_map, self.out.path("merge", "global.yaml"))
            self.out.write_json(self.merger.result.to_json(), "merge", "merge.json")
        metrics = self.metrics(interrupted)
        self.write_metrics(metrics)
        return metrics


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def _signals_held():
    """Ignore SIGINT and SIGTERM within the block (main thread only: elsewhere the handlers
    cannot be changed, and signals are delivered to the main thread anyway)."""
    if not _main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run_scenario(
    scenario: Scenario,
    out_dir: str | Path,
    base_dir: str | Path = ".",
    record: bool = True,
    progress=None,
) -> RunResult:
    """Run a validated scenario and write its run folder ``out_dir``; ``base_dir`` resolves
    relative paths in the scenario (its file's folder). Returns the metrics."""
    return Runner(scenario, Path(out_dir), Path(base_dir), record).run(progress)
