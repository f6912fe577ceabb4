"""Autonomous exploration in a run (issue 15): cars with ``route: explore`` drive to frontiers
chosen by the central node, coordinated so that they do not chase the same one (Burgard et al.
2005, ``planning.frontiers``), until no frontier is left that they can reach.

What the decisions see: only estimates. A car explores on its own SLAM map until the merger has
placed it on the global map, then on the global map. Between merges (every ``merge.every`` s,
one period late) the global map lags behind what the cars see, so the central node fuses it with
the merged cars' latest own maps, placed by the merger's transforms (``fuse_coarse``, at
DECISION_RESOLUTION). Cars' positions are their SLAM poses brought through the same transforms.
Paths are planned by OMPL (``plan_path``) through known free space only, kept CAR_RADIUS +
MARGIN from every cell that is not known free (and from the other cars), so a car never drives
into the unknown.

What drives the simulated car: its pure-pursuit driver works in the world frame on the true pose
(it stands for the car's own controller). A path planned in the global frame goes back into the
car's own map frame through the inverse of the merger's transform, then into the world through
the car's start pose (its map frame, which only the simulator knows): so merge and SLAM errors
move the path in the world exactly as they would move a real car's.

Coverage, the score, uses the truth (``CoverageMeter``): the share of the free cells reachable
from the starts that the global map marks free (without a merger, any car's map).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.result import Similarity2D
from fleetslam.planning.clearance import blocked_cells, cell_clearance
from fleetslam.planning.following import waypoints
from fleetslam.planning.frontiers import (
    best_pair,
    find_frontiers,
    frontier_mask,
    fuse_coarse,
    nearest_cell,
    travel_distances,
    with_obstacles,
)
from fleetslam.planning.plan import plan_path, valid_cells
from fleetslam.scenarios.robot import RobotRun
from fleetslam.scenarios.schema import Scenario
from fleetslam.sim.drivers import PurePursuit
from fleetslam.sim.occupancy import free_space_mask, rasterize
from fleetslam.sim.world import Simulation
from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap

EXPLORE_PERIOD = 1.0  # simulated s between the central node's decisions
PLACEMENT_AGREE_M = 0.3  # m: two merges place a car alike (its placement is trusted)
PLACEMENT_AGREE_DEG = 2.0  # degrees
GUARD_PERIOD = 0.2  # simulated s between checks that no car drives into another
GUARD_AHEAD = 2.5  # m of a car's path ahead that must keep GUARD_GAP from the other cars
GUARD_GAP = 0.7  # m between path and another car's centre (two half-lengths and a margin)
# the safety stop on the car's own lidar: returns in the strip ahead of its front (QCar: half
# length 0.21 m, half width 0.095 m) that it would reach within the next guard period or two
STOP_AHEAD = (0.21, 0.5)  # m: the strip from the car's centre along its heading
STOP_HALF_WIDTH = 0.15  # m
STOP_RETURNS = 2  # returns in the strip that stop it (one can be noise)
COVERAGE_PERIOD = 2.0  # simulated s between coverage measurements
DECISION_RESOLUTION = 0.1  # m/cell of the fused map the decisions are made on
COVERAGE_RESOLUTION = 0.1  # m/cell of the truth raster coverage is scored on
# a cell one beam has passed (p = 0.32, SLAM's free threshold needs two) is more likely free
# than not: enough to drive on, and a car that has not moved yet has nothing better
DECISION_FREE = 0.5
CAR_RADIUS = 0.3  # m: the disk the planner keeps clear (a QCar is 0.42 x 0.19 m)
MARGIN = 0.05  # m: kept beyond the radius, as plan_path's default
# m: the margin tried first, for the merge and SLAM errors that move a path in the world
COMFORT_MARGIN = 0.15
OTHER_CAR_RADIUS = 0.45  # m: the disk round another car's estimated position that is blocked
BETA = 0.3  # m^2 of expected new area a metre of travel is worth less
GAIN_RADIUS = 2.0  # m: half-side of the square whose unknown area is a frontier's gain
REACH = 1.5  # m: a frontier's goal is at most this far from it through free space
MIN_FRONTIER_CELLS = 3  # smaller frontiers (0.3 m) are noise at the edge of a wall
SNAP = 0.6  # m: a car too near a wall or another car starts from a valid cell this near
# OMPL iterations per attempt (a few hundredths of a second here): counted, not timed, so that
# a busy CPU does not change the run
PLAN_ITERATIONS = 20_000
PLAN_TRIES = 4  # planning attempts per car and decision (then the next decision)
STUCK_SECONDS = 8.0  # a car that moved less than STUCK_DISTANCE in this long is stuck
STUCK_DISTANCE = 1.0  # m
BLACKLIST_SECONDS = 30.0  # a goal a car got stuck at or bumped on is skipped this long
SEEN_BLACKLIST_SECONDS = 120.0  # a goal reached whose frontier did not go away: this long
BLACKLIST_RADIUS = 1.0  # m round a blacklisted goal
BACK_OFF_SECONDS = 1.0  # after a bump the car backs off this long
BACK_OFF_SPEED = 0.3  # m/s
GOAL_SPACING = 0.2  # m between the pure-pursuit waypoints of a path
TIME_TO_COVERAGE = 0.9  # time_to_90_s: the first time coverage reaches this


class BackUp:
    """A driver that backs straight off what the car bumped into: BACK_OFF_SECONDS at
    BACK_OFF_SPEED, reversing (``backwards``) after a bump driving forwards, else forwards."""

    def __init__(self, backwards: bool = True):
        self.sign = -1.0 if backwards else 1.0
        self.until: float | None = None
        self.finished = False

    def command(self, t: float, pose) -> tuple[float, float]:
        if self.until is None:
            self.until = t + BACK_OFF_SECONDS
        self.finished = t >= self.until
        return (0.0, 0.0) if self.finished else (self.sign * BACK_OFF_SPEED, 0.0)


@dataclass
class Mission:
    """A car's current goal: ``goal`` (x, y) in its own map frame (metres), chosen in decision
    frame ``frame`` (``"global"`` or the car's name) at ``since`` s, when the car had ``bumps``
    collisions; ``path`` (N, 2), the path it drives, in its own map frame."""

    goal: np.ndarray
    frame: str
    since: float
    bumps: int
    path: np.ndarray


@dataclass
class Explorer:
    """One exploring car: its mission (None: holding still) and its recent SLAM positions
    (t s, x, y in its own map frame) for the stuck test."""

    name: str
    speed: float
    lidar_range: float
    mission: Mission | None = None
    holding: bool = False
    track: deque = field(default_factory=lambda: deque(maxlen=64))
    goals: int = 0
    replans: int = 0

    def stuck(self, t: float) -> bool:
        """Driving a mission for STUCK_SECONDS without getting STUCK_DISTANCE anywhere."""
        if self.mission is None or t - self.mission.since < STUCK_SECONDS:
            return False
        old = [xy for s, xy in self.track if s <= t - STUCK_SECONDS]
        return bool(old) and np.hypot(*(self.track[-1][1] - old[-1])) < STUCK_DISTANCE


@dataclass
class Blacklisted:
    """A goal not to try again before ``until`` s: ``where`` (x, y) in car ``owner``'s map frame."""

    owner: str
    where: np.ndarray
    until: float


@dataclass(eq=False)  # compared by identity
class CarView:
    """An exploring car as a decision frame sees it: the transform from its own map frame into
    that frame, its estimated pose (x, y, theta) there, and its collisions so far."""

    explorer: Explorer
    robot: RobotRun
    to_frame: Similarity2D
    pose: np.ndarray
    bumps: int


@dataclass
class DecisionFrame:
    """Cars deciding on one map: the merged cars on the global map (``key`` "global"), or one
    unmerged car on its own. ``world`` places the frame in the world (the reference car's start
    pose or the car's own), for the driver and the recording only; ``sources`` are the maps
    fused for the decisions, each with its transform into the frame."""

    key: str
    world: np.ndarray
    sources: list[tuple[OccupancyMap, Similarity2D]]
    cars: list[CarView]


def agree(a: Similarity2D, b: Similarity2D) -> bool:
    """Whether two placements of a map agree: their translations within PLACEMENT_AGREE_M
    metres (the translation parameters: the maps' origins) and their rotations within
    PLACEMENT_AGREE_DEG degrees."""
    error = transform_error(a, b)
    return error.parameter_m <= PLACEMENT_AGREE_M and error.rotation_deg <= PLACEMENT_AGREE_DEG


def path_ahead(path: np.ndarray, position: np.ndarray, distance: float) -> np.ndarray:
    """The points (M, 2) of ``path`` (N, 2) from the one nearest ``position`` (x, y) on, up
    to ``distance`` metres along it (one frame, metres)."""
    start = int(np.argmin(np.linalg.norm(path - position, axis=1)))
    rest = path[start:]
    along = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(rest, axis=0), axis=1))]
    return rest[along <= distance]


class CoverageMeter:
    """The share of the world's reachable free space that maps mark free, scored on the truth.

    Reachable free space: the cells of the ground-truth raster (COVERAGE_RESOLUTION) that a
    4-connected flood fill from the cars' starts reaches, less those next to a wall (a map's
    walls are a cell thick, and a free cell beside the wall is within a cell of it)."""

    def __init__(self, walls: np.ndarray, starts: list, resolution: float = COVERAGE_RESOLUTION):
        import cv2

        occupied, origin = rasterize(walls, resolution)
        reachable = np.zeros_like(occupied)
        for start in starts:
            reachable |= free_space_mask(occupied, resolution, origin, tuple(start[:2]))
        near_wall = cv2.dilate(occupied.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        rows, cols = np.nonzero(reachable & ~near_wall)
        h = occupied.shape[0]
        self.points = np.stack(
            [origin[0] + (cols + 0.5) * resolution, origin[1] + (h - rows - 0.5) * resolution], 1
        )

    def measure(self, maps: list[tuple[OccupancyMap, np.ndarray]]) -> float:
        """Coverage in [0, 1] by ``maps``, each with the pose (x, y, theta) placing its frame
        in the world: a cell counts when any map marks it free."""
        if len(self.points) == 0:
            return 0.0
        covered = np.zeros(len(self.points), bool)
        for grid, map_to_world in maps:
            local = se2.transform_points(se2.inverse(map_to_world), self.points)
            rows, cols = grid.world_to_cell(local)
            inside = grid.contains(rows, cols)
            covered[inside] |= grid.free[rows[inside], cols[inside]]
        return float(covered.mean())


class ExplorationStage:
    """The central node's exploration: every EXPLORE_PERIOD s, ``step`` checks each exploring
    car's mission (done, its frontier gone, stuck, bumped, moved onto the global map) and gives
    the cars that need one a new frontier by the coordinated greedy assignment, with a path;
    every COVERAGE_PERIOD s it measures coverage. ``finished``: the scenario's
    ``explore.until_coverage`` is reached."""

    def __init__(
        self,
        scenario: Scenario,
        robots: dict[str, RobotRun],
        sim: Simulation,
        walls: np.ndarray,
        placement: Callable[[str], tuple | None],
        merger=None,
    ):
        """``placement(name)`` is the runner's ``global_placement``: (global map, the car's
        map -> global transform, the reference car's start pose), or None before the car is
        merged; ``merger``: the runner's MergeStage, or None."""
        self.robots, self.sim, self.placement, self.merger = robots, sim, placement, merger
        self.explorers = {
            r.name: Explorer(r.name, r.speed, r.lidar.max_range)
            for r in scenario.robots
            if r.route == "explore"
        }
        self.until = scenario.explore.until_coverage if scenario.explore else None
        self.seed = int(scenario.seed) % (2**31 - 2)
        self.coverage_meter = CoverageMeter(walls, [r.start for r in scenario.robots])
        self.coverage, self.time_to_90 = 0.0, None
        self.finished_at: float | None = None
        self.blacklist: list[Blacklisted] = []
        self.next_decision, self.next_coverage, self.decisions = 0.0, 0.0, 0
        self.next_guard = 0.0
        self.mounts = {r.name: np.asarray(r.lidar.mount, float) for r in scenario.robots}
        self.scans: dict[str, np.ndarray] = {}  # by exploring car: its latest turn, car frame
        self.safety_stops = 0
        # by car: (the global map of the merge it was last seen in, its transform, trusted)
        self.placements: dict[str, tuple[OccupancyMap, Similarity2D, bool]] = {}

    @classmethod
    def of(cls, scenario: Scenario, *args, **kwargs) -> ExplorationStage | None:
        """The stage when a robot of ``scenario`` explores, else None."""
        if not any(r.route == "explore" for r in scenario.robots):
            return None
        return cls(scenario, *args, **kwargs)

    @property
    def finished(self) -> bool:
        return self.finished_at is not None

    # --- the step ------------------------------------------------------------------------------
    def see(self, frames) -> None:
        """Keep each exploring car's latest lidar turn (its points in the car's frame) for the
        safety stop: what the car itself sees, not what the maps say."""
        for frame in frames:
            if frame.robot in self.explorers:
                points = frame.scan.points()
                self.scans[frame.robot] = se2.transform_points(self.mounts[frame.robot], points)

    def step(self, t: float, rec) -> None:
        """Guard (every GUARD_PERIOD), decide (every EXPLORE_PERIOD) and measure coverage
        (every COVERAGE_PERIOD)."""
        if t + 1e-9 >= self.next_guard:
            self.next_guard = t + GUARD_PERIOD
            self.guard(rec)
        if t + 1e-9 >= self.next_decision:
            self.next_decision = t + EXPLORE_PERIOD
            self.decisions += 1
            self.blacklist = [b for b in self.blacklist if b.until > t]
            for frame in self.frames(t):
                self.decide(frame, t, rec)
        if t + 1e-9 >= self.next_coverage:
            self.next_coverage = t + COVERAGE_PERIOD
            self.measure(t)

    def guard(self, rec) -> None:
        """Stop a car about to run into what its own lidar sees ahead (``safety_stop``), and a
        car whose path runs into another car within GUARD_AHEAD metres: the central node knows
        where the merged cars are (their SLAM poses on the global map), and the next decision
        plans round the stopped one. Unmerged cars share no frame: no guard between them."""
        for explorer in self.explorers.values():
            self.safety_stop(explorer, rec)
        if self.merger is None:
            return
        placed = {}  # every merged car, exploring or not: its map -> global transform
        for name in self.robots:
            if (where := self.trusted_placement(name)) is not None:
                placed[name] = where[1]
        positions = {
            name: to_global.apply(np.asarray(self.robots[name].slam.pose[None, :2], float))[0]
            for name, to_global in placed.items()
        }
        for name in [n for n in self.explorers if n in placed]:
            to_global, mission = placed[name], self.explorers[name].mission
            others = [p for n, p in positions.items() if n != name]
            if mission is None or mission.frame != "global" or not others:
                continue
            ahead = path_ahead(to_global.apply(mission.path), positions[name], GUARD_AHEAD)
            gaps = np.linalg.norm(ahead[:, None, :] - np.array(others)[None], axis=2)
            if gaps.size and gaps.min() < GUARD_GAP:
                self.explorers[name].mission = None
                self.hold(self.explorers[name], rec, f"{name}: a car ahead, stopping")

    def safety_stop(self, explorer: Explorer, rec) -> None:
        """A car driving a mission forwards with STOP_RETURNS of its latest scan's returns in
        the strip STOP_AHEAD x STOP_HALF_WIDTH ahead of it backs off, its goal blacklisted,
        and re-plans, as after a bump but before it: merge and SLAM errors move a planned
        path in the world, and pure pursuit cuts corners."""
        scan = self.scans.get(explorer.name)
        car = self.sim.cars[explorer.name]
        if explorer.mission is None or scan is None or isinstance(car.driver, BackUp):
            return
        if car.speed <= 0:
            return
        near, far = STOP_AHEAD
        ahead = (scan[:, 0] > near) & (scan[:, 0] < far) & (np.abs(scan[:, 1]) < STOP_HALF_WIDTH)
        if int(np.count_nonzero(ahead)) < STOP_RETURNS:
            return
        self.safety_stops += 1
        why = f"{explorer.name}: obstacle ahead, backing off and re-planning"
        # set aside from the next guard check on (a guard period longer than after a bump)
        self.abandon(explorer, self.next_guard + BLACKLIST_SECONDS, why, rec, backwards=True)

    def abandon(self, explorer: Explorer, until: float, why: str, rec,
                backwards: bool | None = None) -> None:  # fmt: skip
        """Give up the car's goal: set aside until ``until`` s, a re-plan counted, the car
        backing off first unless ``backwards`` is None (True: reversing), and ``why`` said."""
        self.blacklist.append(Blacklisted(explorer.name, explorer.mission.goal, until))
        explorer.replans += 1
        if backwards is not None:
            self.sim.set_driver(explorer.name, BackUp(backwards))
        self.end_mission(explorer)
        rec.explore_event(why, "WARN")

    def trusted_placement(self, name: str) -> tuple | None:
        """The runner's placement of car ``name`` on the global map once two merges in a row
        agree on it (within PLACEMENT_AGREE_M and PLACEMENT_AGREE_DEG), else None: a false
        merge of small early maps (a symmetric hall) rarely repeats itself, and a car sent
        by a wrong placement drives blind."""
        placed = self.placement(name)
        if placed is None:
            self.placements.pop(name, None)
            return None
        global_map, transform, _ = placed
        seen = self.placements.get(name)
        if seen is None or seen[0] is not global_map:  # a new merge result
            trusted = seen is not None and agree(seen[1], transform)
            self.placements[name] = (global_map, transform, trusted)
        return placed if self.placements[name][2] else None

    def frames(self, t: float) -> list[DecisionFrame]:
        """The decision frames now: one for the merged cars (the global map and their own
        maps), one per unmerged car (its own map). Cars not joined or without a map wait."""
        shared: DecisionFrame | None = None
        out = []
        for name, explorer in self.explorers.items():
            robot = self.robots[name]
            grid = robot.map()
            if grid is None or not robot.faults.joined(t):
                continue
            explorer.track.append((t, np.asarray(robot.slam.pose[:2], float)))
            placed = self.trusted_placement(name) if self.merger is not None else None
            if placed is None:
                view = self.view(explorer, robot, Similarity2D())
                out.append(DecisionFrame(name, robot.start_pose, [(grid, Similarity2D())], [view]))
                continue
            global_map, to_global, reference_start = placed
            if shared is None:
                shared = DecisionFrame(
                    "global", reference_start, [(global_map, Similarity2D())], []
                )
                out.append(shared)
            shared.sources.append((grid, to_global))  # newer than the global map
            shared.cars.append(self.view(explorer, robot, to_global))
        return out

    def view(self, explorer: Explorer, robot: RobotRun, to_frame: Similarity2D) -> CarView:
        pose = np.asarray(robot.slam.pose, float)
        xy = to_frame.apply(pose[None, :2])[0]
        car = self.sim.cars[robot.name]
        bumps = int(car.collisions + car.car_collisions)
        return CarView(explorer, robot, to_frame, np.array([*xy, pose[2] + to_frame.theta]), bumps)

    def decide(self, frame: DecisionFrame, t: float, rec) -> None:
        """Check the missions of the frame's cars and give new ones where needed."""
        grid = fuse_coarse(frame.sources, DECISION_RESOLUTION, DECISION_FREE)
        frontier = frontier_mask(grid)
        needy = [car for car in frame.cars if self.needs_goal(car, frame, grid, frontier, t, rec)]
        if not needy:
            return
        standable = valid_cells(grid, CAR_RADIUS, MARGIN)  # where plan_path lets a car be
        found = find_frontiers(grid, standable, MIN_FRONTIER_CELLS, REACH, GAIN_RADIUS, frontier)
        frontiers = [f for f in found if not self.blacklisted(np.array(f.goal), frame)]
        goals = np.array([f.goal for f in frontiers], float).reshape(-1, 2)
        cells = grid.cell_to_world(*np.nonzero(frontier)).reshape(-1, 2)
        rec.exploration(frame.key, cells, goals, frame.world)
        busy = [car for car in frame.cars if car not in needy and car.explorer.mission]
        taken = [car.to_frame.apply(car.explorer.mission.goal[None])[0] for car in busy]
        # each needy car plans on the map with the other cars blocked (its clearance computed
        # once, for its frontier costs and every planning attempt)
        grids, clears, starts = [], [], []
        costs = np.full((len(needy), len(frontiers)), np.inf)
        for i, car in enumerate(needy):
            others = [c.pose[:2] for c in frame.cars if c is not car]
            own = with_obstacles(grid, others, OTHER_CAR_RADIUS)
            clear = cell_clearance(blocked_cells(own), own.resolution)
            walkable = valid_cells(own, CAR_RADIUS, MARGIN, clearance=clear)
            cell = tuple(int(v[0]) for v in own.world_to_cell(car.pose[None, :2]))
            start = (
                nearest_cell(walkable, cell, round(SNAP / grid.resolution))
                if own.contains(*cell)
                else None
            )
            grids.append(own)
            clears.append(clear)
            starts.append(start)
            if start is None or not frontiers:
                continue
            distance = travel_distances(walkable, grid.resolution, [start])[0]
            costs[i] = [distance[f.goal_cell] for f in frontiers]
        gains = np.array([f.gain_m2 for f in frontiers], float)
        spread = max(car.explorer.lidar_range for car in frame.cars)
        tries = 0
        waiting = list(range(len(needy)))
        while waiting and tries < PLAN_TRIES * len(needy):
            pair = best_pair(gains, costs[waiting], goals, BETA, spread, taken)
            if pair is None:
                break
            i, f = waiting[pair[0]], pair[1]
            tries += 1
            path = self.plan(grids[i], clears[i], needy[i], starts[i], frontiers[f].goal)
            if path is None:
                costs[i, f] = np.inf  # the next best frontier
                continue
            self.send(needy[i], frame, path, np.array(frontiers[f].goal), t, rec)
            taken.append(goals[f])
            waiting.remove(i)
        for i in waiting:
            self.hold(needy[i].explorer, rec)

    def needs_goal(self, car: CarView, frame: DecisionFrame, grid: OccupancyMap,
                   frontier: np.ndarray, t: float, rec) -> bool:  # fmt: skip
        """Whether ``car`` needs a new goal now: it has none; it arrived (a frontier still there
        is blacklisted: it stays unseen from its goal); its frontier is gone; it is stuck or
        bumped into something (the goal is blacklisted for a while; after a bump the car first
        backs off, ``BackUp``, and needs its goal when that is done); or its decision map
        changed (merged, or its placement no longer trusted)."""
        explorer, mission = car.explorer, car.explorer.mission
        driver = self.sim.cars[explorer.name].driver
        if mission is None:
            return not isinstance(driver, BackUp) or driver.finished
        if car.bumps > mission.bumps:  # off the wall (or car) first, then a new goal
            why = f"{explorer.name}: bumped, backing off and re-planning"
            backwards = self.sim.cars[explorer.name].speed >= 0
            self.abandon(explorer, t + BLACKLIST_SECONDS, why, rec, backwards)
            return False
        goal = car.to_frame.apply(mission.goal[None])[0]
        near = self.frontier_near(grid, frontier, goal)
        if mission.frame != frame.key:
            rec.explore_event(f"{explorer.name}: its decision map changed, re-planning", "WARN")
            return self.end_mission(explorer)
        if driver.finished:
            if near:
                self.blacklist.append(
                    Blacklisted(explorer.name, mission.goal, t + SEEN_BLACKLIST_SECONDS)
                )
            return self.end_mission(explorer)
        if not near:
            return self.end_mission(explorer)
        if explorer.stuck(t):
            self.abandon(
                explorer, t + BLACKLIST_SECONDS, f"{explorer.name}: stuck, re-planning", rec
            )
            return True
        return False

    @staticmethod
    def end_mission(explorer: Explorer) -> bool:
        explorer.mission = None
        return True

    @staticmethod
    def frontier_near(grid: OccupancyMap, frontier: np.ndarray, goal) -> bool:
        """Whether a frontier cell lies within REACH (and a cell) of ``goal`` (x, y, frame)."""
        k = round(REACH / grid.resolution) + 1
        row, col = (int(v[0]) for v in grid.world_to_cell(np.asarray(goal)[None]))
        if not grid.contains(row, col):
            return False
        return nearest_cell(frontier, (row, col), k) is not None

    def blacklisted(self, goal: np.ndarray, frame: DecisionFrame) -> bool:
        """Whether ``goal`` (x, y in the frame) is near a blacklisted goal of a car of it."""
        to_frame = {car.explorer.name: car.to_frame for car in frame.cars}
        for b in self.blacklist:
            if b.owner in to_frame:
                where = to_frame[b.owner].apply(b.where[None])[0]
                if np.hypot(*(where - goal)) < BLACKLIST_RADIUS:
                    return True
        return False

    def plan(
        self, grid: OccupancyMap, clear: np.ndarray, car: CarView, start, goal
    ) -> np.ndarray | None:
        """An OMPL path (N, 2) in the frame from the car (or the valid cell ``start``
        (row, col) nearest it) to ``goal`` through known free space, or None. ``clear``: the
        grid's ``cell_clearance`` from the cells not known free (metres). First a forward
        (Dubins) path from the car's heading, which pure pursuit follows without swinging its
        nose into a wall when the goal lies behind it, then a straight-line (R^2) one, which
        pure pursuit meets with a K-turn or a full-lock turn; both with COMFORT_MARGIN (a path
        in the world is off by the merge's error), and last an R^2 path with the plain MARGIN
        (a door, a narrow passage)."""
        cell = tuple(int(v[0]) for v in grid.world_to_cell(car.pose[None, :2]))
        begin = tuple(car.pose[:2] if cell == start else grid.cell_to_world(*start))
        attempts = (
            ("dubins", "rrt", (*begin, car.pose[2]), COMFORT_MARGIN),
            ("r2", "rrtconnect", begin, COMFORT_MARGIN),
            ("r2", "rrtconnect", begin, MARGIN),
        )
        seed = (self.seed + self.decisions) % (2**31 - 2)
        for space, planner, origin, margin in attempts:
            try:
                result = plan_path(grid, origin, tuple(goal), planner=planner, space=space,
                                   radius=CAR_RADIUS, margin=margin, iterations=PLAN_ITERATIONS,
                                   seed=seed, clearance=clear)  # fmt: skip
            except FleetslamError:
                continue
            return result.path[:, :2]
        return None

    def send(
        self, car: CarView, frame: DecisionFrame, path: np.ndarray, goal, t: float, rec
    ) -> None:
        """Give the car its path: into its own map frame (the inverse of the merger's
        transform), then the world (its start pose) for the driver."""
        back = car.to_frame.inverse()
        own_path = back.apply(path)
        path_world = se2.transform_points(car.robot.start_pose, own_path)  # the driver
        self.sim.set_driver(
            car.robot.name, PurePursuit(waypoints(path_world, GOAL_SPACING), car.explorer.speed)
        )
        explorer = car.explorer
        explorer.mission = Mission(back.apply(goal[None])[0], frame.key, t, car.bumps, own_path)
        explorer.holding = False
        explorer.goals += 1
        rec.explore_goal(explorer.name, path_world, se2.transform_points(frame.world, goal[None]))

    def hold(self, explorer: Explorer, rec, why: str | None = None) -> None:
        """Stop the car where it is: no frontier is left that it can reach (or ``why``)."""
        if explorer.holding:
            return
        car = self.sim.cars[explorer.name]
        self.sim.set_driver(explorer.name, PurePursuit([car.true_pose[:2]], explorer.speed))
        explorer.holding = True
        rec.explore_event(why or f"{explorer.name}: no frontier it can reach, holding", "INFO")

    # --- coverage --------------------------------------------------------------------------
    def global_maps(self) -> list[tuple[OccupancyMap, np.ndarray]]:
        """The maps coverage is scored on, each with its frame's pose in the world: the merged
        global map (placed by the reference car's start pose), or without a merger every
        car's own map (placed by its start pose)."""
        if self.merger is not None:
            result = self.merger.result
            if result is None:
                return []
            return [(result.global_map, self.merger.reference.start_pose)]
        return [(grid, r.start_pose) for r in self.robots.values() if (grid := r.map()) is not None]

    def measure(self, t: float) -> float:
        """Measure coverage now; note the first time it reaches 90 % and ``until_coverage``."""
        self.coverage = self.coverage_meter.measure(self.global_maps())
        if self.time_to_90 is None and self.coverage >= TIME_TO_COVERAGE:
            self.time_to_90 = t
        if self.until is not None and self.finished_at is None and self.coverage >= self.until:
            self.finished_at = t
        return self.coverage

    def metrics(self) -> dict:
        """The ``exploration`` entry of metrics.json (coverage measured again: the last merge
        may have come in since)."""
        self.measure(self.sim.t)
        return {
            "coverage": self.coverage,
            "time_to_90_s": self.time_to_90,
            "distance_m": float(sum(self.sim.cars[n].distance_m for n in self.explorers)),
            "until_coverage": self.until,
            "finished_at_s": self.finished_at,
            "safety_stops": self.safety_stops,
            "robots": {
                name: {
                    "goals": e.goals,
                    "replans": e.replans,
                    "holding": e.holding,
                    "distance_m": float(self.sim.cars[name].distance_m),
                }
                for name, e in self.explorers.items()
            },
        }
