"""The target search in a run (image-stitching paper, section 4.2; issue 15): once the global
map is built, searchers with lidars of their own but no SLAM are localized by the central node
against it and look for a target together, steered by an improved PSO (or at random).

What the decisions see: only the central node's estimates. The map is the merged global map
frozen when the searchers switch on (the paper's "global map that has been obtained before"),
in its own frame (the reference car's map frame). Each searcher's pose comes from the central
localization service (``merge.localization``: global relocalization from its scan, then
scan-to-map tracking with its odometry); the search (``planning.pso``) gets the readings of the
target's signal at those poses and gives goals on reachable free space; OMPL plans the paths
(``plan_path``). A searcher drives its path by pure pursuit on its *localized* pose
(``LocalizedPursuit``), never on the truth; one that is not localized stays parked.

What only the scoring sees: the truth. The signal is measured at the searcher's true position
(it is a sensor, ``sim.signal``), and the target is found when a searcher's true position is
within ``detect_range`` of it in line of sight. The localization error is the distance between
the localized pose brought into the world (through the reference car's start pose, which the
operator knows) and the true pose. The switch-on without ``after`` uses the truth too (the
exploration stage's ``CoverageMeter``): 90 % of the reachable free space is mapped, or the
global map's known free area has stopped growing (less than 1 % in 20 s).

Iterations are asynchronous (each particle moves on its own clock, as robots of a swarm do:
Pugh & Martinoli 2007): a searcher that has reached its goal or given up on it
(``GOAL_TIMEOUT``) gets its next one at once, from the swarm's bests as they are then, instead
of waiting for the slowest searcher. ``iterations`` counts the goals given divided by the
searchers localized (PSO steps per particle).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fleetslam.merge.localization import MapLocalizer, ScanTracker
from fleetslam.planning.following import waypoints
from fleetslam.planning.plan import plan_path, polyline_length
from fleetslam.planning.pso import FreeSpace, make_search
from fleetslam.scenarios.exploration import CoverageMeter
from fleetslam.scenarios.schema import Scenario, SearchSpec
from fleetslam.sim.drivers import PurePursuit
from fleetslam.sim.signal import SignalParams, TargetSignal
from fleetslam.sim.world import SensorFrame, Simulation
from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap

SWITCH_COVERAGE = 0.9  # share of the reachable free space mapped that switches the search on
STALL_SECONDS = 20.0  # s: the global map's free area growing less than STALL_GROWTH in this
STALL_GROWTH = 0.01  # long also switches it on
SWITCH_PERIOD = 1.0  # s between switch-on checks
GOAL_CLEARANCE = 0.35  # m from walls and unknown space of every goal (a car is 0.42 x 0.19 m)
PLAN_RADIUS = 0.2  # m: the disk OMPL keeps clear (plus PLAN_MARGIN)
PLAN_MARGIN = 0.05
PLAN_ITERATIONS = 20_000  # OMPL iterations per plan: counted, so a busy CPU changes nothing
RETRY_SECONDS = 1.0  # s before a searcher whose plans failed is given another goal
GOAL_TOLERANCE = 0.4  # m: arrived
GOAL_TIMEOUT = (1.5, 5.0)  # a goal is given up after 1.5 x (path length / speed) + 5 s,
MAX_LEG_SECONDS = 40.0  # and after 40 s at most, so that one slow car does not stall the swarm
SIGNAL_STREAM, SEARCH_STREAM = 1501, 1502  # seed streams of the signal noise and the search


@dataclass
class GlobalMap:
    """The map the search runs on and the pose (x, y, theta) of its frame in the world (the
    reference car's start pose: for the scoring and the viewer only)."""

    grid: OccupancyMap
    frame_to_world: np.ndarray


class LocalizedPursuit:
    """Pure pursuit along a route in the global frame, steered by the pose the localization
    service gives (``pose()``, global frame, None when lost: the car stops), not by the true
    pose the simulator hands every driver."""

    def __init__(self, route, speed: float, pose: Callable[[], np.ndarray | None]):
        self.inner = PurePursuit(route, speed)
        self.pose = pose

    @property
    def finished(self) -> bool:
        return self.inner.finished

    def command(self, t: float, true_pose) -> tuple[float, float]:
        estimate = self.pose()
        if estimate is None:
            return 0.0, 0.0
        return self.inner.command(t, estimate)


@dataclass
class Searcher:
    """One searcher as the central node runs it; poses in the global frame."""

    name: str
    index: int
    speed: float
    mount: np.ndarray
    tracker: ScanTracker | None = None
    errors: list = field(default_factory=list)  # localization error per localized scan (m)
    localized_at: float | None = None
    goal: np.ndarray | None = None
    deadline: float = 0.0
    retry_at: float = 0.0  # no new goal before this time (s) after failed plans
    goals: int = 0
    plan_failures: int = 0
    distance_at_on: float = 0.0
    signal: float = float("nan")  # the latest reading (dBm)

    @property
    def localized(self) -> bool:
        return self.tracker is not None and self.tracker.state.localized


def coarse_free_area(grid: OccupancyMap) -> float:
    """Known free area (m^2) of a map."""
    return float(np.count_nonzero(grid.free)) * grid.resolution**2


class SwitchOn:
    """When the searchers switch on: at ``after`` s, or (None) once the coverage ``meter`` gives
    SWITCH_COVERAGE or the map's free area stalls (less than STALL_GROWTH in STALL_SECONDS)."""

    def __init__(self, after: float | None, meter: CoverageMeter | None):
        self.after = after
        self.meter = meter  # needed without ``after``
        self.areas: list[tuple[float, float]] = []  # (t, free area m^2)
        self.next_check = 0.0
        self.reason: str | None = None

    def due(self, t: float, latest: Callable[[], GlobalMap | None]) -> GlobalMap | None:
        """The map to switch on with at ``t`` s, or None (not yet). ``latest()`` gives the
        global map now; it is asked only every SWITCH_PERIOD (rendering a car's map is not
        for every physics step)."""
        if t + 1e-9 < self.next_check:
            return None
        global_map = latest()
        if global_map is None:
            return None
        self.next_check = t + SWITCH_PERIOD
        if self.after is not None:
            self.reason = f"after {self.after:g} s"
            return global_map if t + 1e-9 >= self.after else None
        coverage = self.meter.measure([(global_map.grid, global_map.frame_to_world)])
        if coverage >= SWITCH_COVERAGE:
            self.reason = f"coverage {coverage:.0%}"
            return global_map
        area = coarse_free_area(global_map.grid)
        self.areas.append((t, area))
        old = [a for s, a in self.areas if s <= t - STALL_SECONDS + 1e-9]
        if old and area < (1.0 + STALL_GROWTH) * old[-1]:
            self.reason = f"the global map stopped growing at {coverage:.0%} coverage"
            return global_map
        return None


class SearchStage:
    """The target search: takes its searchers' lidar turns (``take``), switches on, localizes,
    steers and scores them (``step``); ``finished`` once the target is found (with
    ``stop_when_found``)."""

    def __init__(self, spec: SearchSpec, seed: int, sim: Simulation, walls: np.ndarray,
                 mapper_starts: list):  # fmt: skip
        self.spec, self.sim, self.seed = spec, sim, int(seed)
        self.signal = TargetSignal(
            spec.target, walls, SignalParams(), np.random.default_rng([seed, SIGNAL_STREAM])
        )
        self.searchers = {
            r.name: Searcher(r.name, i, r.speed, np.asarray(r.lidar.mount, float))
            for i, r in enumerate(spec.robots)
        }
        self.search = make_search(
            spec.algorithm, len(spec.robots), np.random.default_rng([seed, SEARCH_STREAM])
        )
        # the truth raster is only needed when no ``after`` is given
        meter = CoverageMeter(walls, mapper_starts) if spec.after is None else None
        self.switch = SwitchOn(spec.after, meter)
        self.map: GlobalMap | None = None
        self.free: FreeSpace | None = None
        self.switched_on_at: float | None = None
        self.found_by: str | None = None
        self.found_at: float | None = None
        self.goals_given = 0
        self.plans = 0
        self._turns: list[SensorFrame] = []

    @classmethod
    def of(cls, scenario: Scenario, sim: Simulation, walls: np.ndarray) -> SearchStage | None:
        """The stage of ``scenario.search``, or None without one."""
        if scenario.search is None:
            return None
        starts = [r.start for r in scenario.robots]
        return cls(scenario.search, scenario.seed, sim, walls, starts)

    @property
    def finished(self) -> bool:
        return self.found_at is not None and self.spec.stop_when_found

    def take(self, frames: list[SensorFrame]) -> list[SensorFrame]:
        """Keep the searchers' turns for ``step``; return the mapping cars' ones."""
        mine = [f for f in frames if f.robot in self.searchers]
        self._turns += mine
        return [f for f in frames if f.robot not in self.searchers] if mine else frames

    # --- the step ------------------------------------------------------------------------------
    def step(self, t: float, latest_map: Callable[[], GlobalMap | None], rec) -> None:
        """Switch on when due (``latest_map()``: the global map now), then each turn of a
        searcher through the localization service and the signal, then new goals for the
        searchers done with theirs."""
        turns, self._turns = self._turns, []
        if self.found_at is not None:
            return
        if self.switched_on_at is None:
            global_map = self.switch.due(t, latest_map)
            if global_map is None:
                return  # parked and silent until then
            self.switch_on(t, global_map, rec)
        for frame in turns:
            self.observe(t, frame, rec)
            if self.found_at is not None:
                self.stop_all()
                return
        idle = self.idle(t)
        if idle:
            self.next_goals(t, idle, rec)

    def switch_on(self, t: float, global_map: GlobalMap, rec) -> None:
        """Freeze the global map, set up the localization service and the free space."""
        self.map, self.switched_on_at = global_map, t
        localizer = MapLocalizer(global_map.grid)
        self.free = FreeSpace(global_map.grid, GOAL_CLEARANCE)
        for s in self.searchers.values():
            s.tracker = ScanTracker(localizer)
            s.distance_at_on = self.sim.cars[s.name].distance_m
        rec.search_start(self.spec.target, list(self.searchers))
        rec.search_event(f"search on at {t:.1f} s ({self.switch.reason}), {self.spec.algorithm}")

    def observe(self, t: float, frame: SensorFrame, rec) -> None:
        """One lidar turn of a searcher: localize it, read the signal, check for the target."""
        s = self.searchers[frame.robot]
        points = se2.transform_points(s.mount, frame.scan.points())  # sensor -> car frame
        was_localized = s.localized
        pose = s.tracker.update(points, frame.odom_pose)
        true = np.asarray(frame.true_pose, float)
        s.signal = self.signal.measure(true)  # a sensor: at the true position
        world = None
        if pose is None:
            if was_localized:  # lost: it must not drive on blindly
                self.park(s)
                rec.search_event(f"{s.name}: localization lost, parked", "WARN")
        else:
            if s.localized_at is None:
                s.localized_at = t
                found = s.tracker.state.last_global
                rec.search_event(f"{s.name}: localized at {t:.1f} s (score {found.score:.2f})")
            world = se2.compose(self.map.frame_to_world, pose)
            s.errors.append(float(np.hypot(*(world[:2] - true[:2]))))
            self.search.observe(s.index, pose[:2], s.signal)
        error = s.errors[-1] if world is not None else float("nan")
        rec.searcher(s.name, true, world, s.signal, error)
        if self.signal.detects(true, self.spec.detect_range):
            self.found_by, self.found_at = s.name, t
            rec.search_event(f"{s.name} found the target at {t:.1f} s")

    # --- the iterations ------------------------------------------------------------------------
    def idle(self, t: float) -> list[Searcher]:
        """The localized searchers without a goal, once those that arrived (or whose time
        ran out) are parked; not those waiting to retry after failed plans."""
        for s in self.searchers.values():
            if not s.localized or s.goal is None:
                continue
            pose = s.tracker.state.pose
            driver = self.sim.cars[s.name].driver
            arrived = np.hypot(*(pose[:2] - s.goal)) <= GOAL_TOLERANCE or (
                driver is not None and driver.finished
            )
            if arrived or t >= s.deadline:
                self.park(s)
        return [
            s
            for s in self.searchers.values()
            if s.localized and s.goal is None and t + 1e-9 >= s.retry_at
        ]

    @property
    def iterations(self) -> int:
        """PSO steps per particle: goals given over the searchers ever localized."""
        localized = sum(s.localized_at is not None for s in self.searchers.values())
        return self.goals_given // max(localized, 1)

    def next_goals(self, t: float, idle: list[Searcher], rec) -> None:
        """Goals for the ``idle`` searchers, from every localized searcher's position (the
        others are on their way), planned and sent."""
        positions = np.zeros((len(self.searchers), 2))
        active = np.zeros(len(self.searchers), bool)
        for s in self.searchers.values():
            if s.localized:
                positions[s.index] = s.tracker.state.pose[:2]
        for s in idle:
            active[s.index] = True
        busy = [s.goal for s in self.searchers.values() if s.goal is not None]
        goals = self.search.next_goals(positions, self.free, active, np.array(busy).reshape(-1, 2))
        self.goals_given += len(idle)
        for s in idle:
            self.send(s, goals[s.index], t)
            if s.goal is None:
                s.retry_at = t + RETRY_SECONDS
        sent = [s.goal for s in self.searchers.values() if s.goal is not None]
        if sent:
            world = se2.transform_points(self.map.frame_to_world, np.array(sent))
            best = self.search.best.position
            best = se2.transform_points(self.map.frame_to_world, best[None]) if np.isfinite(
                best).all() else np.zeros((0, 2))  # fmt: skip
            rec.search_goals(world, best)

    def send(self, s: Searcher, goal: np.ndarray, t: float) -> None:
        """Plan from the searcher's localized pose to ``goal`` and drive it; on failure a
        random reachable goal is tried once, then the searcher sits this iteration out."""
        pose = s.tracker.state.pose
        rng = np.random.default_rng([self.seed, self.plans, s.index])

        def targets():  # the random goal is drawn only if the first cannot be driven
            yield goal
            yield self.free.sample(rng, origin=pose[:2])

        for target in targets():
            if target is None or np.hypot(*(target - pose[:2])) <= GOAL_TOLERANCE:
                continue
            path = self.plan(pose, target)
            if path is None:
                s.plan_failures += 1
                continue
            length = polyline_length(path)
            s.goal, s.goals = np.asarray(target, float), s.goals + 1
            leg = min(GOAL_TIMEOUT[0] * length / s.speed + GOAL_TIMEOUT[1], MAX_LEG_SECONDS)
            s.deadline = t + leg
            route = waypoints(path, spacing=0.2)
            self.sim.set_driver(s.name, LocalizedPursuit(route, s.speed, self.pose_source(s)))
            return

    def pose_source(self, s: Searcher) -> Callable[[], np.ndarray | None]:
        """The searcher's pose now as the service predicts it from the car's odometry."""
        tracker, car = s.tracker, self.sim.cars[s.name]
        return lambda: tracker.predict(car.odom_pose)

    def plan(self, pose: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
        """An OMPL path (N, 2) in the global frame from ``pose`` to ``goal``, or None. A start
        too close to a wall (or on the car's own outline, which the mapping cars saw while it
        was parked) is planned from the nearest valid cell, which the path then starts with."""
        start = pose[:2]
        if not self.free.is_valid(start):
            start = self.free.project(start, origin=start)
            if start is None:
                return None
        self.plans += 1
        try:
            result = plan_path(
                self.map.grid, tuple(start), tuple(goal), planner="rrtconnect", space="r2",
                radius=PLAN_RADIUS, margin=PLAN_MARGIN, iterations=PLAN_ITERATIONS,
                seed=(self.seed * 7919 + self.plans) % (2**31 - 2),
                clearance=self.free.clearance_m,
            )  # fmt: skip
        except FleetslamError:
            return None
        return np.vstack([pose[None, :2], result.path[:, :2]])

    def park(self, s: Searcher) -> None:
        s.goal = None
        self.sim.set_driver(s.name, None)

    def stop_all(self) -> None:
        for s in self.searchers.values():
            self.park(s)

    # --- the scores ----------------------------------------------------------------------------
    def metrics(self) -> dict:
        """The ``search`` entry of metrics.json (non-finite values become null when written)."""
        found = self.found_at is not None
        on = self.switched_on_at
        distance = {n: self.sim.cars[n].distance_m - s.distance_at_on
                    for n, s in self.searchers.items()}  # fmt: skip

        def median(values) -> float | None:
            return float(np.median(values)) if values else None

        return {
            "algorithm": self.spec.algorithm,
            "target": list(self.spec.target),
            "switched_on_s": on,
            "switch_reason": self.switch.reason if on is not None else None,
            "found": found,
            "found_by": self.found_by,
            "found_at_s": self.found_at,
            "time_s": self.found_at - on if found else None,
            "iterations": self.iterations,
            "distance_m": float(sum(distance.values())) if on is not None else 0.0,
            "best_signal_dbm": float(self.search.best.value),
            # pso: times the swarm re-drew its velocities (no progress); random has none
            "restarts": self.search.restarts if self.spec.algorithm == "pso" else None,
            "localization_error_m": {n: median(s.errors) for n, s in self.searchers.items()},
            "searchers": {
                n: self.searcher_metrics(s, distance[n]) for n, s in self.searchers.items()
            },
        }

    def searcher_metrics(self, s: Searcher, distance: float) -> dict:
        state = s.tracker.state if s.tracker is not None else None
        last = state.last_global if state is not None else None
        return {
            "localized": s.localized,
            "localized_at_s": s.localized_at,
            "relocalization_score": last.score if last is not None else None,
            "relocalization_ambiguity": last.ambiguity if last is not None else None,
            "relocalization_failure": last.reason if last is not None else None,
            "lost": state.lost if state is not None else 0,
            "relocalizations": state.relocalizations if state is not None else 0,
            "last_score": state.last_score if state is not None else None,
            "localized_scans": len(s.errors),
            "localization_error_max_m": max(s.errors) if s.errors else None,
            "goals": s.goals,
            "plan_failures": s.plan_failures,
            "distance_m": float(distance) if self.switched_on_at is not None else 0.0,
            "collisions": int(self.sim.cars[s.name].collisions),
        }
