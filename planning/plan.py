"""Plan a collision-free path on an occupancy grid with OMPL.

The robot is a disk of ``radius`` that keeps ``margin`` more from every blocked cell (occupied,
and unknown unless allowed); cells are closed squares. OMPL's validity test is per cell and
conservative: a cell is valid when all of it is at least ``radius + margin + slack`` from every
blocked cell (``clearance.cell_clearance``, no discretisation error). OMPL checks motions every
half cell, and the slack (half that step, plus the sagitta of the chords that stand for arcs in
the car spaces) makes every point of a checked motion, not only the checked states, at least
``radius + margin`` away. The final, simplified path is then verified independently of OMPL:
sampled every quarter cell and measured with exact point-to-square distances; if it fails, the
unsimplified path is tried, else the request is rejected.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from fleetslam.planning.clearance import blocked_cells, cell_clearance, min_clearance
from fleetslam.planning.planners import PLANNERS
from fleetslam.planning.spaces import QCAR_TURNING_RADIUS_M, SPACES, SpaceKind, make_space
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.inputs import number
from fleetslam.slam.map_server import read_map
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.output import OutputFolder, prepare_out_dir

PLAN_FAILED = 3  # exit code of a well-formed request that cannot be met
MOTION_STEP_CELLS = 0.5  # OMPL checks states this far apart along motions, in cells
VERIFY_STEP_CELLS = 0.25  # the final path is verified and measured this densely, in cells
MAX_TIME_S = 3600.0  # a planning time limit beyond an hour is a typo, not a request
MAX_ITERATIONS = 10**8  # planner iterations: hours of search
MAX_LENGTH_M = 1000.0  # radius, margin, turning radius: larger is no robot on any map
MAX_COORDINATE = 1e6  # m (and rad for a yaw): a start or goal beyond it is a typo, not a place


@dataclass
class PlanResult:
    """A planned path in the map frame: ``path`` (N, 2) x, y or (N, 3) x, y, yaw (metres,
    radians), consecutive points joined by straight segments. ``length_m`` is the metric length
    of that polyline, ``min_clearance_m`` the smallest exact distance to an occupied cell of
    points sampled every quarter cell along it (+inf without obstacles), ``seconds`` the wall
    time of the whole ``plan_path`` call."""

    found: bool
    planner: str
    space: str
    length_m: float
    min_clearance_m: float
    seconds: float
    path: np.ndarray

    def to_json(self) -> dict:
        """The ``fleetslam plan`` output; ``min_clearance_m`` is null on a map without obstacles."""
        clearance = self.min_clearance_m if math.isfinite(self.min_clearance_m) else None
        return {
            "found": bool(self.found),
            "planner": self.planner,
            "space": self.space,
            "length_m": round(float(self.length_m), 4),
            "min_clearance_m": None if clearance is None else round(float(clearance), 4),
            "seconds": round(float(self.seconds), 4),
            "path": [[round(float(v), 5) for v in p] for p in self.path],
        }


def plan_path(
    grid: OccupancyMap,
    start,
    goal,
    planner: str = "rrt",
    space: str = "r2",
    radius: float = 0.25,
    margin: float = 0.05,
    time_limit: float = 1.0,
    seed: int = 0,
    allow_unknown: bool = False,
    turning_radius: float = QCAR_TURNING_RADIUS_M,
    planner_range: float | None = None,
    iterations: int | None = None,
    clearance: np.ndarray | None = None,
) -> PlanResult:
    """Plan from ``start`` to ``goal`` ((x, y) or (x, y, yaw), map frame, metres and radians;
    yaw is ignored in ``r2``; in the other spaces a start or goal without yaw gets the heading
    of the first or last leg of a quick R^2 plan) for a disk robot of ``radius`` metres kept
    ``margin`` metres further from blocked cells. Unknown cells block unless ``allow_unknown``.
    ``turning_radius`` (metres) is used by the car spaces only. ``planner_range`` (metres) is
    the longest motion the tree grows in one step (None: OMPL's default, a fifth of the map's
    extent). Deterministic for a given ``seed`` as long as the planner stops at its first
    solution (rrt, rrtconnect) before ``time_limit``; rrtstar improves its path until then.
    ``iterations`` (None: unbounded) stops each planner call after that many iterations
    instead of after ``time_limit`` s: the same plan for the same seed however loaded the
    machine is (runs use it: a plan cut short by a busy CPU would change a run).
    ``clearance``: the grid's ``cell_clearance`` (H, W) metres from the blocked cells (as
    ``allow_unknown`` decides), when the caller already has it for the same grid (None: computed
    here).

    Raises FleetslamError with exit code 3 when the start or goal is outside the map, blocked or
    too close to an obstacle, or when no path is found within ``time_limit`` seconds; exit code 2
    for invalid arguments.
    """
    t0 = time.perf_counter()
    kind = check_planner_space(planner, space)
    start, goal = _pose(start, "start"), _pose(goal, "goal")
    radius, margin, time_limit = check_plan_numbers(radius, margin, time_limit)
    turning_radius = number(turning_radius, "turning radius", 0, MAX_LENGTH_M, True, " m")
    if not (isinstance(seed, int | np.integer) and 0 <= seed < 2**31 - 1):
        raise FleetslamError(f"seed must be an integer 0..2147483646, got {seed!r}")
    if planner_range is not None:
        planner_range = number(planner_range, "planner range", 0, MAX_LENGTH_M, True, " m")
    if iterations is not None and not (
        isinstance(iterations, int | np.integer) and 0 < iterations <= MAX_ITERATIONS
    ):
        raise FleetslamError(
            f"iterations must be an integer 1..{MAX_ITERATIONS}, got {iterations!r}"
        )

    required = radius + margin
    step = VERIFY_STEP_CELLS * grid.resolution
    blocked = blocked_cells(grid, allow_unknown)
    if clearance is None:
        cell_clear = cell_clearance(blocked, grid.resolution)
    elif np.shape(clearance) == grid.shape:
        cell_clear = np.asarray(clearance)
    else:
        raise FleetslamError(
            f"clearance must be one value per map cell {grid.shape}, got {np.shape(clearance)}"
        )
    limit = _valid_clearance(grid.resolution, radius, margin, kind, turning_radius)
    valid = cell_clear >= limit
    for name, pose in (("start", start), ("goal", goal)):
        _check_endpoint(grid, cell_clear, limit, pose, name, allow_unknown)
    _check_connected(grid, valid, start, goal, required)

    within = f"{time_limit:g} s" if iterations is None else f"{iterations} iterations"
    no_path = FleetslamError(
        f"no path from start to goal found by {planner} in {space} within {within}; "
        "raise --time, lower --radius, or try --planner rrtconnect",
        PLAN_FAILED,
    )
    if kind.has_yaw and (len(start) == 2 or len(goal) == 2):
        stop = _stop(time_limit, iterations)
        start, goal = _guess_headings(grid, valid, start, goal, stop, seed, planner_range)
        if start is None:
            raise no_path
    remaining = time_limit - (time.perf_counter() - t0)
    options = (_stop(remaining, iterations), seed, turning_radius, planner_range)
    go = remaining > 0 or iterations is not None
    candidates = _solve(grid, valid, kind, planner, start, goal, *options) if go else []
    if not candidates:
        raise no_path
    path = next((p for p in candidates if _clear(grid, blocked, p, step, required)), None)
    if path is None:
        raise FleetslamError(
            f"the {planner} path comes closer than radius + margin to an obstacle between its "
            "checked states; raise --margin or --time",
            PLAN_FAILED,
        )
    samples = densify(path[:, :2], step)
    clearance = min_clearance(grid, grid.occupied, samples)
    return PlanResult(
        found=True,
        planner=planner,
        space=space,
        length_m=polyline_length(path[:, :2]),
        min_clearance_m=clearance,
        seconds=time.perf_counter() - t0,
        path=path if kind.has_yaw else path[:, :2],
    )


def valid_cells(
    grid: OccupancyMap,
    radius: float = 0.25,
    margin: float = 0.05,
    space: str = "r2",
    allow_unknown: bool = False,
    turning_radius: float = QCAR_TURNING_RADIUS_M,
    clearance: np.ndarray | None = None,
) -> np.ndarray:
    """(H, W) bool over ``grid``'s cells (rows and columns of its map frame): where
    ``plan_path`` with the same arguments lets the centre of a disk robot of ``radius`` metres
    be, kept ``margin`` metres further from blocked cells (occupied, and unknown unless
    ``allow_unknown``). A cell is valid when all of it is at least radius + margin + a slack
    from every blocked cell: half OMPL's motion step, plus in the car spaces the sagitta of a
    chord one cell long on an arc of ``turning_radius`` metres. ``clearance``: the grid's
    ``cell_clearance`` (metres) from those blocked cells, when the caller has it (None:
    computed here). Pure: reads its arguments only."""
    if clearance is None:
        clearance = cell_clearance(blocked_cells(grid, allow_unknown), grid.resolution)
    kind = SPACES.lookup(space)
    return clearance >= _valid_clearance(grid.resolution, radius, margin, kind, turning_radius)


def _valid_clearance(resolution, radius, margin, kind: SpaceKind, turning_radius) -> float:
    """Metres every point of a valid cell keeps from blocked cells: radius + margin + slack.
    States OMPL checks are <= a motion step apart along the motion, and the returned path of a
    curved space is made of chords of its arcs: with this slack (half a step plus the chords'
    sagitta) every point of the returned path is >= radius + margin from blocked cells."""
    motion_step = MOTION_STEP_CELLS * resolution
    sagitta = resolution**2 / (8 * turning_radius) if kind.curved else 0.0
    return radius + margin + (motion_step / 2 + sagitta)


def polyline_length(points: np.ndarray) -> float:
    """Length (metres) of the polyline through (N, 2) points."""
    return float(np.linalg.norm(np.diff(np.asarray(points, float), axis=0), axis=1).sum())


def densify(points: np.ndarray, step: float) -> np.ndarray:
    """Points every at most ``step`` metres along the polyline through (N, 2) points, its
    vertices included: each segment of length d is cut into ceil(d / step) equal pieces, as
    OMPL's discrete motion validator does."""
    pts = np.asarray(points, float)
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        n = max(1, math.ceil(np.linalg.norm(b - a) / step))
        out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.concatenate(out)


# --- checks ----------------------------------------------------------------------------------
def check_plan_numbers(radius, margin, time_limit) -> tuple[float, float, float]:
    """``radius`` and ``margin`` in [0, MAX_LENGTH_M] metres and ``time_limit`` in
    (0, MAX_TIME_S] seconds, as floats; FleetslamError (exit 2) naming the option otherwise."""
    return (
        number(radius, "--radius", 0, MAX_LENGTH_M, unit=" m"),
        number(margin, "--margin", 0, MAX_LENGTH_M, unit=" m"),
        number(time_limit, "--time (the time limit)", 0, MAX_TIME_S, low_open=True, unit=" s"),
    )


def check_planner_space(planner: str, space: str) -> SpaceKind:
    """The state space ``space`` after checking that both names are registered and that the
    planner works in that space (FleetslamError, exit 2, otherwise)."""
    kind = SPACES.lookup(space)
    if PLANNERS.lookup(planner).needs_symmetric_space and not kind.symmetric:
        raise FleetslamError(
            f"{planner} needs a state space whose motions reverse, not {space}; "
            "use rrt or rrtconnect with it"
        )
    return kind


def _pose(value, name: str) -> tuple[float, ...]:
    """``value`` as a pose (x, y[, yaw]): finite numbers (not booleans) between
    -MAX_COORDINATE and MAX_COORDINATE m (rad); FleetslamError naming ``name`` otherwise."""
    try:
        if any(isinstance(v, bool) for v in value):
            raise TypeError("a boolean is not a coordinate")
        pose = tuple(float(v) for v in value)
    except (TypeError, ValueError, OverflowError):
        raise FleetslamError(f"{name} must be numbers X,Y or X,Y,YAW, got {value!r}") from None
    if len(pose) not in (2, 3) or not all(math.isfinite(v) for v in pose):
        raise FleetslamError(f"{name} must be finite X,Y or X,Y,YAW, got {value!r}")
    if max(abs(v) for v in pose) > MAX_COORDINATE:
        raise FleetslamError(
            f"{name} must be X,Y or X,Y,YAW between -{MAX_COORDINATE:.0f} and "
            f"{MAX_COORDINATE:.0f} m (rad), got {value!r}"
        )
    return pose


def _cell(grid: OccupancyMap, pose) -> tuple[int, int]:
    rows, cols = grid.world_to_cell(np.array([pose[:2]]))
    return int(rows[0]), int(cols[0])


def _check_endpoint(grid, cell_clear, required, pose, name, allow_unknown):
    x, y = pose[:2]
    row, col = _cell(grid, pose)
    where = f"{name} ({x:g}, {y:g})"
    if not grid.contains(row, col):
        xmin, xmax, ymin, ymax = grid.extent()
        raise FleetslamError(
            f"{where} is outside the map (x {xmin:g}..{xmax:g}, y {ymin:g}..{ymax:g}); "
            f"pick a {name} inside it",
            PLAN_FAILED,
        )
    if grid.occupied[row, col]:
        raise FleetslamError(f"{where} is on an occupied cell; pick a free {name}", PLAN_FAILED)
    if not allow_unknown and not grid.free[row, col]:
        raise FleetslamError(
            f"{where} is on an unknown cell; pick a {name} in mapped free space "
            "or allow unknown cells",
            PLAN_FAILED,
        )
    if not cell_clear[row, col] >= required:
        raise FleetslamError(
            f"{where} is within {cell_clear[row, col]:.2f} m of an obstacle, and radius + margin "
            f"need {required:.2f} m; move the {name} away from walls or lower --radius",
            PLAN_FAILED,
        )


def _check_connected(grid, valid, start, goal, required):
    """Fail fast when no path can exist: every valid point lies in a valid cell, so a path joins
    8-connected valid cells only."""
    _, labels = cv2.connectedComponents(valid.astype(np.uint8), connectivity=8)
    if labels[_cell(grid, start)] != labels[_cell(grid, goal)]:
        raise FleetslamError(
            f"the goal cannot be reached from the start: no free corridor {2 * required:.2f} m "
            "wide joins them; lower --radius or move the goal",
            PLAN_FAILED,
        )


def _clear(grid, blocked, path, step, required) -> bool:
    """Every point sampled every ``step`` metres along the path lies in the map and at least
    ``required`` metres from every blocked cell."""
    samples = densify(path[:, :2], step)
    rows, cols = grid.world_to_cell(samples)
    if not grid.contains(rows, cols).all():
        return False
    return min_clearance(grid, blocked, samples) >= required


def _stop(seconds: float, iterations: int | None):
    """What OMPL's solve stops on: ``seconds`` of wall-clock time, or, given ``iterations``,
    a condition that becomes true at its ``iterations``-th evaluation (the planners evaluate it
    once per iteration)."""
    if iterations is None:
        return float(seconds)
    left = [int(iterations)]

    def done() -> bool:
        left[0] -= 1
        return left[0] < 0

    return ob.PlannerTerminationCondition(done)


def _guess_headings(grid, valid, start, goal, stop, seed, reach):
    """Start and goal with a heading each: one given without is set along the first or last
    leg of a quick R^2 plan (rrtconnect), the way a car would naturally leave or arrive.
    (None, None) when the R^2 plan fails."""
    guide = _solve(grid, valid, SPACES["r2"], "rrtconnect", start, goal, stop, seed, 1.0, reach)
    if not guide:
        return None, None
    first, last = guide[0][1] - guide[0][0], guide[0][-1] - guide[0][-2]
    if len(start) == 2:
        start = (*start, math.atan2(first[1], first[0]))
    if len(goal) == 2:
        goal = (*goal, math.atan2(last[1], last[0]))
    return start, goal


# --- OMPL ------------------------------------------------------------------------------------
def _seed_ompl(seed: int) -> None:
    """Seed OMPL's seed generator before any OMPL object exists in this plan. OMPL refuses 0,
    hence +1. Re-seeding between plans does make the next plan deterministic (its planner and
    samplers draw fresh seeds from the generator); OMPL logs an error about it anyway. OMPL's
    log stays off: its warnings and errors (an invalid start, no solution) reach the user as
    our own one-line reasons, not as raw C++ log lines on the terminal."""
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed) + 1)


def _validity_checker(grid: OccupancyMap, valid: np.ndarray, has_yaw: bool):
    """A fast pure-Python OMPL validity checker over the ``valid`` cells: it runs once per
    checked state, so it avoids numpy and nested calls."""
    flat = valid.astype(np.uint8).tobytes()
    h, w = valid.shape
    ox, oy, yaw = grid.origin
    c, s, inv = math.cos(yaw), math.sin(yaw), 1.0 / grid.resolution
    floor = math.floor

    def pose_valid(state) -> bool:
        dx, dy = state.getX() - ox, state.getY() - oy
        col = floor((c * dx + s * dy) * inv)
        row = floor(h - (c * dy - s * dx) * inv)
        return 0 <= row < h and 0 <= col < w and flat[row * w + col] == 1

    def point_valid(state) -> bool:
        dx, dy = state[0] - ox, state[1] - oy
        col = floor((c * dx + s * dy) * inv)
        row = floor(h - (c * dy - s * dx) * inv)
        return 0 <= row < h and 0 <= col < w and flat[row * w + col] == 1

    return pose_valid if has_yaw else point_valid


def _solve(grid, valid, kind: SpaceKind, planner, start, goal, stop, seed, rho, reach):
    """Candidate paths (M, 2 or 3) arrays, best first: the simplified solution, then the raw one;
    [] if no exact solution. ``stop``: seconds or a termination condition (``_stop``). All OMPL
    objects stay local so none outlives the call."""
    _seed_ompl(seed)
    space = make_space(kind, grid.extent(), rho)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(_validity_checker(grid, valid, kind.has_yaw))
    a, b = space.allocState(), space.allocState()
    kind.set_state(a, start)
    kind.set_state(b, goal)
    ss.setStartAndGoalStates(a, b)
    si = ss.getSpaceInformation()
    motion_step = MOTION_STEP_CELLS * grid.resolution
    si.setStateValidityCheckingResolution(motion_step / space.getMaximumExtent())
    algorithm = PLANNERS[planner].factory(si)
    if reach is not None:
        algorithm.setRange(float(reach))
    ss.setPlanner(algorithm)
    ss.solve(stop)
    if not ss.haveExactSolutionPath():
        return []
    raw = og.PathGeometric(ss.getSolutionPath())
    ss.simplifySolution()
    paths = [og.PathGeometric(ss.getSolutionPath()), raw]
    if kind.curved:
        # Curved motions: sample each path about once per cell, so that the returned polyline
        # (chords of arcs of radius >= rho) stays within a millimetre of the checked curve.
        for p in paths:
            p.interpolate(max(2, math.ceil(p.length() / grid.resolution) + 1))
    return [
        np.array([kind.get_pose(p.getState(i)) for i in range(p.getStateCount())]) for p in paths
    ]


# --- files -----------------------------------------------------------------------------------
def parse_pose(text: str, name: str) -> tuple[float, ...]:
    """Parse "X,Y" or "X,Y,YAW" (metres, radians) as typed on the command line."""
    try:
        return _pose(str(text).split(","), f"--{name}")
    except FleetslamError:  # the option's own message: how to type it
        raise FleetslamError(
            f"--{name} must be X,Y or X,Y,YAW in metres and radians, each between "
            f"-{MAX_COORDINATE:.0f} and {MAX_COORDINATE:.0f}, got {text!r}"
        ) from None


def plan_file(map_yaml, out_json, start, goal, **options) -> PlanResult:
    """Read a map_server map, plan on it with ``plan_path(grid, start, goal, **options)`` and
    write ``PlanResult.to_json()`` (strict JSON, atomically) to ``out_json``. The output path
    and the numbers are checked before the map is read. Unreadable or invalid input (the map
    file, options, ``out_json`` a folder or in a folder that cannot be created) raises
    FleetslamError with exit code 2, planning failures exit code 3 (nothing is written then)."""
    out = out_file(out_json)
    check_plan_numbers(
        options.get("radius", 0.25), options.get("margin", 0.05), options.get("time_limit", 1.0)
    )
    result = plan_path(read_map(map_yaml), start, goal, **options)
    out.write_json(result.to_json(), Path(out_json).name, indent=None)
    return result


def out_file(path) -> OutputFolder:
    """The folder of the output file ``path``, created (FleetslamError when ``path`` is a
    folder, or its folder cannot be created or written)."""
    path = Path(path)
    if path.is_dir():
        raise FleetslamError(f"--out {path} is a folder: give a file name such as {path}/path.json")
    return OutputFolder(prepare_out_dir(path.parent, "--out folder"))
