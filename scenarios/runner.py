"""The runner: the one place that knows sim, slam, merge and planning.

``run_scenario`` builds the world and the cars from a validated Scenario, steps the simulation
at a fixed step, hands each car's scans and odometry to its consumers, and writes the run folder:
``scenario.yaml`` (resolved), ``recording.rrd``, ``metrics.json``, ``trajectories/`` and, when
asked, ``bag/`` (a ROS 2 bag of every car's turns, ``bag_export``). Whatever happens midway
(Ctrl-C, an exception), the folder is written with ``"interrupted": true``; the first
``metrics.json`` checkpoint is written before the first step, so even a SIGKILL leaves one. A
write that fails (disk full, I/O error) ends the run: the files that can still be written are,
``metrics.json`` says which failed (``write_errors``) and whether the recording and the bag are
complete, and ``run`` raises ``OutputError`` (exit 5).

Three kinds of process work at once: this one (simulation, recording, planning), the cars' SLAM
workers (``car_workers``, one per core when there are several cars) and the merger
(``merging``). Every hand-off between them happens at a fixed point of the simulated clock, so a
run gives the same numbers however many processes it uses.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from fleetslam.merge.result import Similarity2D
from fleetslam.planning.clearance import inflated_obstacles
from fleetslam.scenarios.bag_export import NullBag, RunBag, check_bag_folder
from fleetslam.scenarios.car_workers import car_slams, worker_count
from fleetslam.scenarios.exploration import ExplorationStage
from fleetslam.scenarios.faults import FaultSchedule
from fleetslam.scenarios.merge_scoring import MergeScoring
from fleetslam.scenarios.merging import MergeStage, merge_options
from fleetslam.scenarios.plan_stage import PlanStage
from fleetslam.scenarios.recording import NullRecording, Recording
from fleetslam.scenarios.robot import RobotRun
from fleetslam.scenarios.schema import Scenario
from fleetslam.scenarios.search import GlobalMap, SearchStage
from fleetslam.scenarios.signals import StopRequest, signals_held
from fleetslam.scenarios.world import build_world
from fleetslam.sim.drivers import PurePursuit
from fleetslam.sim.lidar import LaserScan
from fleetslam.sim.occupancy import rasterize
from fleetslam.sim.world import SensorFrame
from fleetslam.slam import se2
from fleetslam.slam.errors import PluginError
from fleetslam.slam.map_server import write_map
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.output import (
    OutputError,
    OutputFolder,
    claim_out_dir,
    prepare_out_dir,
    release_out_dir,
)
from fleetslam.slam.trajectory import write_tum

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


# --- the run ---------------------------------------------------------------------------------
def points_to_world(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N, 2) of a frame at ``pose`` (x, y, theta; world frame) in the world frame (m).
    Written out rather than a (N, 2) @ (2, 2) product: numpy hands that to multi-threaded
    OpenBLAS, whose threads make it cost up to a millisecond when the cores are busy."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    x, y = points[:, 0], points[:, 1]
    return np.stack([pose[0] + c * x - s * y, pose[1] + s * x + c * y], axis=1)


def seen_turn(robot: RobotRun, frame: SensorFrame) -> tuple[float, LaserScan] | None:
    """(stamp s, scan) of a turn as the car's SLAM gets it (``RobotRun.observe``): stamped at
    the turn's end, blind during a dropout burst (NaN ranges); None while the car is parked
    before it joins (silent)."""
    stamp = frame.scan.stamp + frame.scan.scan_time
    if not robot.faults.joined(stamp):
        return None
    if not robot.faults.blind(stamp):
        return stamp, frame.scan
    return stamp, replace(frame.scan, ranges=np.full_like(frame.scan.ranges, np.nan))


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

    def __init__(self, scenario: Scenario, out_dir: Path, base_dir: Path, record: bool = True,
                 slam_workers: int | None = None, bag: bool = False):  # fmt: skip
        """``slam_workers``: processes for the cars' SLAM (None: one per core when there are
        two cars with SLAM or more; 0: in this process); ``bag``: write ``bag/``, a ROS 2 bag
        of every car's turns (``bag_export``)."""
        # build (and so validate) everything before the run folder is created
        self.scenario = scenario
        self.walls, self.sim = build_world(scenario, base_dir)
        self.robots = {r.name: RobotRun.of(r) for r in scenario.robots}
        slams = {name: r.slam for name, r in self.robots.items() if r.slam is not None}
        worker_count(slam_workers, len(slams))  # a bad number is refused before any fork
        self.faults = FaultSchedule(scenario.robots)
        spec = scenario.merge
        self.merger = MergeStage(merge_options(spec), scenario.seed) if spec else None
        self.scoring = MergeScoring(self.merger) if spec else None
        self.merge_clock = Every(spec.every, first=spec.every) if spec else None
        self.out_dir = prepare_out_dir(out_dir, "run folder")
        self.claimed = claim_out_dir(self.out_dir, "run folder")  # False: the CLI holds it
        self.out = OutputFolder(self.out_dir)
        self.bag = NullBag()
        self.rec = NullRecording()
        self.finished: dict | None = None  # the metrics written by finish()
        self.start: float | None = None  # perf_counter() when run() started
        self.write_errors: list[str] = []  # outputs that could not be written
        try:
            if bag:
                check_bag_folder(self.out.path("bag"), self.robots)
        except BaseException:
            self.release()
            raise
        # the processes are forked before the recording starts its threads
        self.cars = car_slams(slams, slam_workers)
        for name, slam in self.cars.slams.items():
            self.robots[name].slam = slam  # its proxy, when it runs in a worker
        try:
            if self.merger is not None:
                self.merger.start()
            if bag:  # opened after the forks: a child must not inherit its buffered file
                lidars = {name: car.lidar.params for name, car in self.sim.cars.items()}
                self.bag = RunBag(self.out.path("bag"), lidars)
            path = self.out.path("recording.rrd")
            self.rec = Recording(path, list(self.robots)) if record else NullRecording()
        except BaseException:
            self.bag.close()
            self.close_processes()
            self.release()
            raise
        self.path_clock = Every(PATH_LOG_PERIOD)
        self.series_clock = Every(SERIES_PERIOD)
        self.map_clock = Every(MAP_LOG_PERIOD, first=MAP_LOG_PERIOD)
        self.plan_clock = Every(PLAN_CHECK_PERIOD)
        self.checkpoint_clock = Every(CHECKPOINT_PERIOD, first=CHECKPOINT_PERIOD)
        self.events: dict[tuple[str, str], float] = {}
        self.stopwatch = Stopwatch()
        self.planner = PlanStage(scenario.plan, scenario.seed) if scenario.plan else None
        self.explorer = ExplorationStage.of(
            scenario, self.robots, self.sim, self.walls, self.global_placement, self.merger
        )
        self.search = SearchStage.of(scenario, self.sim, self.walls)
        self.wall_seconds = 0.0
        self.error: str | None = None
        self._raster_cache: dict[float, tuple] = {}

    def run(self, progress: Callable[[float, float, float], None] | None = None) -> RunResult:
        """Step to the end (or until interrupted); ``progress(t, duration, rtf)`` is called
        after every step. The run folder is written whatever happens; an output that could not
        be written then raises OutputError (exit 5)."""
        progress = progress or (lambda t, duration, rtf: None)
        interrupted = True
        self.start = time.perf_counter()
        try:
            self.checkpoint()  # t = 0: a run killed before its first step leaves metrics.json
            with StopRequest() as stop:
                self.steps(progress, self.start, stop)
                for robot in self.robots.values():  # a plug-in failing here is the run's error
                    robot.check_plugin_outputs()
            interrupted = False
        except (PluginError, OutputError) as e:  # the run ends, its folder says why
            self.error = str(e)
            raise
        finally:
            metrics = self.finish(interrupted)
        if self.output_error() is not None:
            raise OutputError(self.output_error())
        return RunResult(self.out_dir, metrics, interrupted)

    def finish(self, interrupted: bool) -> dict:
        """Close the merger, the bag and the recording, write the run folder and end the
        processes; returns the metrics written. Done once (``run`` calls it whatever happens;
        a caller whose run was stopped before ``run`` got going calls it itself)."""
        if self.finished is not None:
            return self.finished
        with signals_held():  # a second Ctrl-C must not cut the run folder short
            try:
                if self.merger is not None:
                    self.merger.close()
                if self.start is not None:
                    self.wall_seconds = time.perf_counter() - self.start
                self.cars.settle()  # a step cut short by an interrupt
                for closing in (self.bag, self.rec):  # closed first: metrics.json says how
                    try:
                        closing.close()  # an interrupted run leaves a readable bag
                    except Exception as e:  # its status says so (and output_error)
                        if not closing.error:
                            self.write_errors.append(f"{type(closing).__name__}: {e}")
                self.finished = self.write_outputs(interrupted)
            finally:
                try:
                    self.rec.close()
                    self.bag.close()
                finally:
                    self.close_processes()
                    self.release()
        return self.finished

    def output_error(self) -> str | None:
        """Why an output is incomplete (the first failed write: the recording, the bag or a
        file), or None."""
        errors = [e for e in (self.rec.error, self.bag.error) if e] + self.write_errors
        if not errors:
            return None
        more = f" (and {len(errors) - 1} more failed writes)" if len(errors) > 1 else ""
        return errors[0] + more

    def release(self) -> None:
        """Give up the claim on the run folder (when this runner took it)."""
        if self.claimed:
            release_out_dir(self.out_dir)
            self.claimed = False

    def close_processes(self) -> None:
        """End the merger's and the SLAM workers' processes (no orphan is left)."""
        if self.merger is not None:
            self.merger.close()
        self.cars.close()

    def steps(self, progress: Callable[[float, float, float], None], start: float,
              stop: StopRequest) -> None:  # fmt: skip
        """The main loop: every physics step, the stages of the pipeline in data-flow order;
        a signal stops it between steps."""
        self.rec.start(self.walls)
        timed = self.stopwatch
        while self.sim.t < self.scenario.duration - 1e-9:
            with timed("simulation"):
                frames = self.sim.step()
            self.rec.set_time(self.sim.t)
            if self.search is not None:
                frames = self.search.take(frames)  # the searchers' turns go to the search
            self.observe(frames)
            if self.explorer is not None:
                self.explorer.see(frames)  # for its safety stop
            with timed("recording"):
                self.record_paths_and_maps()
            self.apply_faults()
            with timed("merging"):
                self.merge_if_due()
            with timed("planning"):
                if self.plan_clock.due(self.sim.t):
                    self.plan_if_ready()
            with timed("exploring"):
                if self.explorer is not None:
                    self.explorer.step(self.sim.t, self.rec)
            with timed("search"):
                if self.search is not None:
                    self.search.step(self.sim.t, self.search_map, self.rec)
            with timed("checkpoint"):
                if self.checkpoint_clock.due(self.sim.t):
                    self.checkpoint()
            if self.rec.error or self.bag.error:  # a full disk: stop, keep what is written
                raise OutputError(self.rec.error or self.bag.error)
            self.wall_seconds = time.perf_counter() - start
            progress(self.sim.t, self.scenario.duration, self.realtime_factor())
            stop.check()
            if self.explorer is not None and self.explorer.finished:
                break  # explore.until_coverage reached
            if self.search is not None and self.search.finished:
                break  # the target is found (search.stop_when_found)
        if self.merger is not None:
            self.collect_merge()  # the merge started at the last tick

    # --- the steps ---------------------------------------------------------------------------
    def observe(self, frames: list[SensorFrame]) -> None:
        """Hand each new lidar turn to its car's consumers, and record it: the true pose and
        the scan every turn, the SLAM estimate at every scan SLAM used, odometry and speeds
        every SERIES_PERIOD. The cars' SLAM works on the step's scans (in its workers) while
        the turns are recorded; ``collect`` waits for it."""
        if not frames:
            return
        series_due = self.series_clock.due(self.sim.t)
        with self.stopwatch("slam"):
            offers = [self.robots[frame.robot].observe(frame) for frame in frames]
            self.cars.send([offer for offer in offers if offer is not None])
        for frame in frames:
            robot, car = self.robots[frame.robot], self.sim.cars[frame.robot]
            if self.planner is not None and robot.name == self.planner.spec.robot:
                self.planner.check_arrival(self.sim.t, frame.true_pose)
            with self.stopwatch("recording"):
                scan_pose = se2.compose(frame.true_pose, car.lidar.params.mount)
                scan = points_to_world(scan_pose, frame.scan.points())
                self.rec.turn(robot.name, frame.true_pose, scan)
                if series_due:
                    odometry = robot.to_world(frame.odom_pose)[0]
                    self.rec.odometry(robot.name, odometry, car.speed, robot.odometry_error())
        with self.stopwatch("bag"):
            self.write_bag(frames)
        with self.stopwatch("slam"):
            used = iter(self.cars.collect())
        with self.stopwatch("recording"):
            for offer in offers:
                if offer is not None and next(used):
                    robot = self.robots[offer.robot]
                    estimate = robot.to_world(robot.slam.pose)[0]
                    self.rec.estimate(robot.name, estimate, robot.slam_error())

    def write_bag(self, frames: list[SensorFrame]) -> None:
        """Each turn into the bag as the car's consumers got it (``seen_turn``), in time order
        (cars' turns ending within one step may come out of order)."""
        seen = [(turn, frame) for frame in frames
                if (turn := seen_turn(self.robots[frame.robot], frame)) is not None]  # fmt: skip
        for (stamp, scan), frame in sorted(seen, key=lambda item: item[0][0]):
            self.bag.write_turn(frame.robot, stamp, scan, frame.odom_pose, frame.true_pose)

    def record_paths_and_maps(self) -> None:
        """Whole paths every PATH_LOG_PERIOD and maps every MAP_LOG_PERIOD simulated seconds
        (re-logging them every turn would make the recording quadratic)."""
        if self.path_clock.due(self.sim.t):
            for name, robot in self.robots.items():
                mapped = robot.slam is not None and robot.slam.scans_used
                estimate = robot.to_world(robot.slam.trajectory()[1]) if mapped else None
                truth = np.array(robot.truth).reshape(-1, 3)
                self.rec.paths(name, truth, robot.to_world(robot.odometry), estimate)
        if self.map_clock.due(self.sim.t):
            for name, robot in self.robots.items():
                grid = robot.map()
                if grid is not None:
                    nodes, edges = robot.slam.pose_graph()
                    self.rec.robot_map(name, grid, robot.to_world(nodes), edges)

    def apply_faults(self) -> None:
        """Scheduled faults: late joiners start their route, kidnapped cars are carried off,
        links are lost."""
        for e in self.faults.apply(self.sim.t, self.sim):
            self.events[(e.kind, e.robot)] = e.t
            self.rec.event(e.robot, e.message, "INFO" if e.kind == "join" else "WARN")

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
            if r.faults.late_joiner and not self.merger.relocalized(r.name)
        )
        for name in waiting:
            robot = self.robots[name]
            if (found := self.merger.relocalize(robot, self.sim.t)) is not None:
                score = self.scoring.score_relocalization(robot, found)
                level = "INFO" if found.accepted else "WARN"
                self.rec.merge_event(f"{name} relocalization: {score}", level)
        held = {name for name in waiting if not self.merger.relocalized(name)}
        for robot in self.robots.values():
            robot.publish(self.sim.t)
        received = [
            (r, r.received_map(self.sim.t)) for r in self.robots.values() if r.name not in held
        ]
        self.merger.submit([(r, grid) for r, grid in received if grid is not None])

    def collect_merge(self) -> None:
        """Take the pending merge result, score it against the truth and record it."""
        result = self.merger.collect()
        if result is None:
            return
        scores = self.scoring.score_merge(self.robots)
        positions = {m.name: self.robots[m.name].slam.pose for m in result.maps}
        self.rec.merge_result(result, self.merger.inputs, positions, scores)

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
        if path_world is None:
            self.rec.plan_event(f"no plan yet: {stage.failure}", "WARN")
            return
        stage.planned_at, stage.collisions_before = self.sim.t, car.collisions
        self.sim.set_driver(name, PurePursuit(stage.route(path_world), stage.spec.speed))
        inflated = inflated_obstacles(grid, stage.spec.radius)
        shown = np.where(inflated, 1.0, np.where(grid.known, 0.0, np.nan))
        shown = OccupancyMap(shown, grid.resolution, grid.origin)
        self.rec.plan(name, stage.result, path_world, stage.goal_world, shown, reference_start)

    def global_placement(self, name: str):
        """(global map, the car's map -> global transform, the reference car's start pose), or
        None while the car is not placed. Without a merger, the car's own map is global."""
        if self.merger is None:
            grid = self.robots[name].map()
            return None if grid is None else (grid, Similarity2D(), self.robots[name].start_pose)
        place = self.merger.placement(name)
        if place is None or not place.merged:
            return None
        return self.merger.result.global_map, place.transform, self.merger.reference.start_pose

    def search_map(self) -> GlobalMap | None:
        """The map the target search would start on: the latest global map (without a merger,
        the first car's own map), with its frame's pose in the world; None before there is one."""
        if self.merger is None:
            robot = next(iter(self.robots.values()))
            grid = robot.map()
            return None if grid is None else GlobalMap(grid, robot.start_pose)
        if self.merger.result is None:
            return None
        return GlobalMap(self.merger.result.global_map, self.merger.reference.start_pose)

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
            **robot.faults.metrics(),
        }
        if robot.slam is not None and robot.slam.failure:
            metrics["slam_failure"] = robot.slam.failure  # its outputs are left out
        elif robot.slam is not None and robot.slam.scans_used:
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
            **({"error": self.error} if self.error else {}),
            "stage_seconds": dict(self.stopwatch.seconds),
            "robots": {n: self.robot_metrics(r, score_maps) for n, r in self.robots.items()},
            "events": [{"kind": k, "robot": r, "at_s": t} for (k, r), t in self.events.items()],
        }
        if self.planner is not None:
            car = self.sim.cars[self.planner.spec.robot]
            metrics["plan"] = self.planner.metrics(car.true_pose, car.collisions)
        if self.explorer is not None:
            metrics["exploration"] = self.explorer.metrics()
        if self.search is not None:
            metrics["search"] = self.search.metrics()
        if self.merger is not None:
            spec = self.scenario.merge
            metrics["merge"] = {
                **self.scoring.metrics(spec.method, raster),
                "topology": spec.topology,
            }
        for name, part in (("recording", self.rec), ("bag", self.bag)):
            if (status := part.status()) is not None:
                metrics[name] = status  # complete: false in a checkpoint, or after a failure
        if self.write_errors:
            metrics["write_errors"] = list(self.write_errors)
        return metrics

    def write_metrics(self, metrics: dict) -> None:
        """metrics.json, strict JSON (a value that could not be computed is null), replaced
        atomically: a run killed at any moment leaves the last complete one."""
        self.out.write_json(metrics, "metrics.json")

    def checkpoint(self) -> None:
        """scenario.yaml (at t = 0) and metrics.json as they stand, without the map scores."""
        if self.sim.t == 0:
            write_scenario(self.out, self.scenario)
        self.write_metrics(self.metrics(interrupted=True, score_maps=False))

    def write_outputs(self, interrupted: bool) -> dict:
        """scenario.yaml, TUM trajectories, SLAM maps, the merge and metrics.json (last, so a
        complete metrics.json means a complete folder); returns the metrics. A file that
        cannot be written (OutputError) is listed in ``write_errors`` and the next one is still
        tried, metrics.json last."""
        for write in self.file_writers():
            try:
                write()
            except OutputError as e:
                self.write_errors.append(str(e))
        metrics = self.metrics(interrupted)
        try:
            self.write_metrics(metrics)
        except OutputError as e:
            self.write_errors.append(str(e))
        return metrics

    def file_writers(self) -> list[Callable[[], object]]:
        """One call per group of output files (metrics.json aside), in the order written."""
        writers: list[Callable[[], object]] = [lambda: write_scenario(self.out, self.scenario)]
        for robot in self.robots.values():
            writers.append(lambda robot=robot: self.write_robot(robot))
        if self.merger is not None and self.merger.result is not None:
            result = self.merger.result
            writers.append(
                lambda: write_map(result.global_map, self.out.path("merge", "global.yaml"))
            )
            writers.append(lambda: self.out.write_json(result.to_json(), "merge", "merge.json"))
        return writers

    def write_robot(self, robot: RobotRun) -> None:
        """A car's TUM trajectories and its SLAM map."""
        name = robot.name
        write_tum(self.out.path("trajectories", f"{name}.gt.tum"), robot.stamps,
                  np.array(robot.truth))  # fmt: skip
        write_tum(self.out.path("trajectories", f"{name}.odom.tum"), robot.stamps,
                  np.array(robot.odometry))  # fmt: skip
        # truth in the frame the car's SLAM estimates in: evo_ape against slam.tum without
        # alignment gives ate_rmse_m
        write_tum(self.out.path("trajectories", f"{name}.gt_local.tum"), robot.stamps,
                  robot.truth_local())  # fmt: skip
        grid = robot.map()
        if grid is not None:
            write_tum(self.out.path("trajectories", f"{name}.slam.tum"),
                      *robot.slam.trajectory())  # fmt: skip
            write_map(grid, self.out.path("maps", f"{name}.yaml"))


def write_scenario(out: OutputFolder, scenario: Scenario) -> None:
    """scenario.yaml: the scenario as resolved (every default filled in)."""
    resolved = scenario.model_dump(mode="json")
    out.write_text(yaml.safe_dump(resolved, sort_keys=False), "scenario.yaml")


def write_unstarted(scenario: Scenario, out_dir: Path, wall_seconds: float,
                    error: str | None = None) -> dict:  # fmt: skip
    """The run folder of a run stopped before its Runner was built (a signal during start-up):
    scenario.yaml and metrics.json (``interrupted``, ``started`` false, no robot data yet);
    ``wall_seconds`` since the folder was claimed. Returns the metrics; OutputError when they
    cannot be written."""
    out = OutputFolder(out_dir)
    metrics = {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "sim_seconds": 0.0,
        "wall_seconds": float(wall_seconds),
        "realtime_factor": 0.0,
        "interrupted": True,
        "started": False,
        **({"error": error} if error else {}),
        "robots": {},
        "events": [],
    }
    write_scenario(out, scenario)
    out.write_json(metrics, "metrics.json")
    return metrics


def run_scenario(
    scenario: Scenario,
    out_dir: str | Path,
    base_dir: str | Path = ".",
    record: bool = True,
    progress=None,
    slam_workers: int | None = None,
    bag: bool = False,
) -> RunResult:
    """Run a validated scenario and write its run folder ``out_dir``; ``base_dir`` resolves
    relative paths in the scenario (its file's folder); ``slam_workers`` processes run the
    cars' SLAM (None: one per core when there are several cars; 0: in this process; the
    numbers are the same either way); ``bag`` also writes ``bag/``, a ROS 2 bag (MCAP) of every
    car's scans, odometry, tf and ground truth (``bag_export``). Returns the metrics."""
    runner = Runner(scenario, Path(out_dir), Path(base_dir), record, slam_workers, bag)
    return runner.run(progress)
