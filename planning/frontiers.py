"""Frontiers of an occupancy grid, travel distances over its free space, and the coordinated
assignment of frontiers to cars (Burgard, Moors, Stachniss, Schneider: Coordinated multi-robot
exploration, IEEE T-RO 2005).

Conventions: grids are OccupancyMaps (map_server: row 0 is the top row, ``origin`` the pose of
the lower-left corner of the lower-left cell, ``resolution`` metres per cell); cells are
(row, col) indices; positions are (x, y) metres in the grid's map frame; areas are m^2 and
distances metres. Every function is pure: no state, nothing about the simulator or the run.

A frontier (Yamauchi 1997) is a connected set of known-free cells that touch unknown cells:
driving there shows what lies beyond. Its goal is a cell a car can stand on (free, with the
car's clearance from every cell that is not known free) within ``reach_m`` of the frontier
through free space, nearest the frontier's centroid: the centroid itself is often unknown or
in a wall. The expected gain of a frontier is the unknown area (m^2) in a square window round
its goal, and its cost a car's path length to the goal through passable cells.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from fleetslam.merge.result import Similarity2D
from fleetslam.planning.clearance import cell_clearance
from fleetslam.slam.occupancy_map import OccupancyMap

# cell categories of a fused decision grid, in the order in which they win a cell
UNKNOWN, UNDECIDED, FREE, OCCUPIED = 0, 1, 2, 3
_CATEGORY_PROBABILITY = np.array([np.nan, 0.5, 0.0, 1.0], np.float32)
_NEIGHBOURS_8 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class Frontier:
    """One frontier of a grid: ``cells`` frontier cells (``size_m2`` their area, m^2), their
    ``centroid`` (x, y m, map frame), the ``goal_cell`` (row, col) a car drives to, at
    ``goal`` (x, y m, map frame), and ``gain_m2``, the unknown area round the goal."""

    cells: int
    size_m2: float
    centroid: tuple[float, float]
    goal_cell: tuple[int, int]
    goal: tuple[float, float]
    gain_m2: float


# --- grids -------------------------------------------------------------------------------------
def categories(grid: OccupancyMap, free_below: float | None = None) -> np.ndarray:
    """(H, W) uint8 category of every cell: UNKNOWN (never seen), OCCUPIED (above the map's
    occupied threshold), FREE (below ``free_below``, default the map's free threshold) or
    UNDECIDED (seen, in between)."""
    out = np.full(grid.shape, UNDECIDED, np.uint8)
    out[~grid.known] = UNKNOWN
    with np.errstate(invalid="ignore"):
        out[grid.probability < (grid.free_thresh if free_below is None else free_below)] = FREE
    out[grid.occupied] = OCCUPIED
    return out


def fuse_coarse(
    sources: Sequence[tuple[OccupancyMap, Similarity2D]],
    resolution: float,
    free_below: float | None = None,
) -> OccupancyMap:
    """The grids ``sources`` (each with its transform from its own map frame into a common
    frame) fused into one axis-aligned grid of ``resolution`` m/cell in that frame, covering
    them all. Each source is first reduced to blocks of k x k cells (k the largest whole
    number of its cells per half coarse cell; a block larger than that is sampled at several
    points), each block taking the strongest category of its cells: occupied over free over
    undecided over unknown (``categories`` with ``free_below``); every sample is then dropped
    into the coarse cell it falls in, which again keeps the strongest category it received.
    So a wall one fine cell thick stays closed (8-connected) at any coarser resolution and
    under any rotation (samples are at most half a coarse cell apart), and a car's newer map
    opens what an older global map still has unknown; a free cell is free in at least one
    source and occupied in none. Returns probabilities 1 (occupied), 0 (free), 0.5
    (undecided) and NaN (unknown)."""
    clouds = [_known_blocks(grid, transform, resolution, free_below) for grid, transform in sources]
    x = np.concatenate([c[0] for c in clouds] + [np.zeros(0)])
    y = np.concatenate([c[1] for c in clouds] + [np.zeros(0)])
    cats = np.concatenate([c[2] for c in clouds] + [np.zeros(0, np.uint8)])
    if len(x) == 0:
        return OccupancyMap(np.full((1, 1), np.nan, np.float32), resolution)
    # the coarse grid's lines fall on multiples of the resolution: the same cells every time
    x0 = math.floor(x.min() / resolution) * resolution
    y0 = math.floor(y.min() / resolution) * resolution
    cols = np.floor((x - x0) / resolution).astype(np.int64)
    rows_up = np.floor((y - y0) / resolution).astype(np.int64)
    w, h = int(cols.max()) + 1, int(rows_up.max()) + 1
    flat = (h - 1 - rows_up) * w + cols
    best = np.zeros(h * w, np.uint8)
    for category in (UNDECIDED, FREE, OCCUPIED):  # ascending: the strongest is written last
        best[np.bincount(flat[cats == category], minlength=h * w) > 0] = category
    return OccupancyMap(_CATEGORY_PROBABILITY[best].reshape(h, w), resolution, (x0, y0, 0.0))


def _known_blocks(
    grid: OccupancyMap, transform: Similarity2D, resolution: float, free_below: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, category) of the known blocks of ``grid`` (``fuse_coarse``), x and y the blocks'
    centres in the common frame (metres)."""
    # samples at most half a coarse cell apart: a square lattice of spacing d leaves no empty
    # square wider than d sqrt(2), so every coarse cell inside the map gets one, turned or not
    k = max(1, math.floor(resolution / (2 * grid.resolution) + 1e-9))
    m = math.ceil(k * grid.resolution / (resolution / 2) - 1e-9)  # samples a block, per axis
    cats = categories(grid, free_below)
    h, w = cats.shape
    padded = np.zeros((-(-h // k) * k, -(-w // k) * k), np.uint8)  # UNKNOWN beyond the edge
    padded[:h, :w] = cats
    blocks = padded[::k, ::k].copy()
    for i in range(k):  # strided maxima: much faster than a reduction over reshaped axes
        for j in range(k):
            np.maximum(blocks, padded[i::k, j::k], out=blocks)
    rows, cols = np.nonzero(blocks)
    # block centres in the grid's frame, then the common frame: written out, not as a matrix
    # product (numpy hands small products to multi-threaded BLAS, slow on busy cores)
    offsets = ((np.arange(m) + 0.5) / m - 0.5) * k  # in cells, round the block's centre
    du, dv = (np.repeat(offsets, m), np.tile(offsets, m)) if m > 1 else (np.zeros(1),) * 2
    u = ((cols[:, None] * k + k / 2 + du) * grid.resolution).ravel()
    v = ((h - rows[:, None] * k - k / 2 + dv) * grid.resolution).ravel()
    ox, oy, yaw = grid.origin
    gx = ox + math.cos(yaw) * u - math.sin(yaw) * v
    gy = oy + math.sin(yaw) * u + math.cos(yaw) * v
    c, s = transform.scale * math.cos(transform.theta), transform.scale * math.sin(transform.theta)
    cats = np.repeat(blocks[rows, cols], len(du))
    return transform.x + c * gx - s * gy, transform.y + s * gx + c * gy, cats


def with_obstacles(grid: OccupancyMap, points, radius: float) -> OccupancyMap:
    """A copy of ``grid`` with disks of ``radius`` m round ``points`` (N, 2; map frame) marked
    occupied: the other cars, which a path must not run through."""
    probability = grid.probability.copy()
    k = math.ceil(radius / grid.resolution) + 1
    for p in np.asarray(points, float).reshape(-1, 2):
        (row,), (col,) = grid.world_to_cell(p[None])
        r0, c0 = max(0, row - k), max(0, col - k)
        r1, c1 = min(grid.shape[0], row + k + 1), min(grid.shape[1], col + k + 1)
        if r0 >= r1 or c0 >= c1:
            continue  # off the map
        rows, cols = np.mgrid[r0:r1, c0:c1]
        centres = grid.cell_to_world(rows, cols)
        disk = np.hypot(centres[..., 0] - p[0], centres[..., 1] - p[1]) <= radius
        probability[r0:r1, c0:c1][disk] = 1.0
    return OccupancyMap(probability, grid.resolution, grid.origin)


def passable(grid: OccupancyMap, clearance_m: float) -> np.ndarray:
    """(H, W) bool: known-free cells all of whose points are at least ``clearance_m`` metres
    from every cell that is not known free (walls, unknown, undecided): where a disk car of
    that radius may put its centre without touching the unknown (as ``plan_path`` decides)."""
    return grid.free & (cell_clearance(~grid.free, grid.resolution) >= clearance_m)


def frontier_mask(grid: OccupancyMap) -> np.ndarray:
    """(H, W) bool: known-free cells with an unknown 8-neighbour (outside the grid counts as
    unknown)."""
    unknown = np.pad(~grid.known, 1, constant_values=True).astype(np.uint8)
    near_unknown = cv2.dilate(unknown, _NEIGHBOURS_8)[1:-1, 1:-1] > 0
    return grid.free & near_unknown


def unknown_area(grid: OccupancyMap, radius_m: float) -> np.ndarray:
    """(H, W) float: the unknown area (m^2) in the square of half-side ``radius_m`` centred on
    each cell (outside the grid counts as unknown)."""
    k = max(1, round(radius_m / grid.resolution))
    unknown = np.pad((~grid.known).astype(np.float32), k, constant_values=1.0)
    window = cv2.boxFilter(unknown, -1, (2 * k + 1, 2 * k + 1), normalize=False)
    return window[k:-k, k:-k] * grid.resolution**2


def find_frontiers(
    grid: OccupancyMap,
    standable: np.ndarray,
    min_cells: int = 3,
    reach_m: float = 1.0,
    gain_radius_m: float = 2.0,
    mask: np.ndarray | None = None,
) -> list[Frontier]:
    """The frontiers of ``grid`` (8-connected components of ``frontier_mask`` of at least
    ``min_cells`` cells) that have a goal: a ``standable`` cell ((H, W) bool, e.g. ``passable``)
    joined to the frontier through free cells within ``reach_m`` metres, the one nearest the
    frontier's centroid. Frontiers without one are left out (a car could not get near them).
    ``gain_m2`` is ``unknown_area(grid, gain_radius_m)`` at the goal. Largest first. ``mask``:
    ``frontier_mask(grid)`` when the caller has it already."""
    mask = frontier_mask(grid) if mask is None else mask
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask.astype(np.uint8), 8)
    gain = unknown_area(grid, gain_radius_m)
    free = grid.free.astype(np.uint8)
    steps = max(1, math.ceil(reach_m / grid.resolution))
    out = []
    for label in range(1, n):
        x, y, w, h, cells = stats[label]
        if cells < min_cells:
            continue
        # a window round the frontier, grown by the reach
        r0, c0 = max(0, y - steps), max(0, x - steps)
        r1, c1 = min(grid.shape[0], y + h + steps), min(grid.shape[1], x + w + steps)
        near = (labels[r0:r1, c0:c1] == label).astype(np.uint8)
        window_free = free[r0:r1, c0:c1]
        for _ in range(steps):  # through free cells only: not across a wall
            near = cv2.dilate(near, _NEIGHBOURS_8) & window_free
        rows, cols = np.nonzero(near.astype(bool) & standable[r0:r1, c0:c1])
        if rows.size == 0:
            continue
        cx, cy = centroids[label]  # (col, row) pixel coordinates of the cells' centres
        best = int(np.argmin((cols + c0 - cx) ** 2 + (rows + r0 - cy) ** 2))
        goal_cell = (int(rows[best] + r0), int(cols[best] + c0))
        centre = grid.cell_to_world(cy, cx)
        goal = grid.cell_to_world(*goal_cell)
        out.append(
            Frontier(
                cells=int(cells),
                size_m2=float(cells * grid.resolution**2),
                centroid=(float(centre[0]), float(centre[1])),
                goal_cell=goal_cell,
                goal=(float(goal[0]), float(goal[1])),
                gain_m2=float(gain[goal_cell]),
            )
        )
    return sorted(out, key=lambda f: -f.cells)


def nearest_cell(mask: np.ndarray, cell: tuple[int, int], max_cells: int) -> tuple[int, int] | None:
    """The True cell of ``mask`` nearest (Euclidean, in cells) to ``cell`` within ``max_cells``
    cells of it, or None."""
    r, c = cell
    r0, c0 = max(0, r - max_cells), max(0, c - max_cells)
    rows, cols = np.nonzero(mask[r0 : r + max_cells + 1, c0 : c + max_cells + 1])
    if rows.size == 0:
        return None
    d = (rows + r0 - r) ** 2 + (cols + c0 - c) ** 2
    best = int(np.argmin(d))
    if d[best] > max_cells**2:
        return None
    return int(rows[best] + r0), int(cols[best] + c0)


def travel_distances(
    walkable: np.ndarray, resolution: float, sources: Sequence[tuple[int, int]]
) -> np.ndarray:
    """(S, H, W) path length (metres) from each source cell (row, col) to every cell through
    ``walkable`` cells ((H, W) bool), 8-connected (a diagonal step only where both cells it
    cuts past are walkable too); +inf where unreachable, and everywhere for a source that is
    not walkable. Dijkstra over the grid graph (scipy.sparse.csgraph)."""
    walkable = np.asarray(walkable, bool)
    h, w = walkable.shape
    index = np.arange(h * w).reshape(h, w)
    rows, cols, weights = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        # cell (r, c) and its neighbour (r + dr, c + dc), for every r, c where both exist
        c0, size = max(0, -dc), (h - dr, w - abs(dc))
        here, there = _window(walkable, 0, c0, size), _window(walkable, dr, c0 + dc, size)
        ok = here & there
        if dr and dc:  # no corner cutting: the two cells the diagonal passes walkable too
            ok &= _window(walkable, 0, c0 + dc, size) & _window(walkable, dr, c0, size)
        rows.append(_window(index, 0, c0, size)[ok])
        cols.append(_window(index, dr, c0 + dc, size)[ok])
        weights.append(np.full(int(ok.sum()), math.hypot(dr, dc) * resolution))
    graph = coo_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w,) * 2
    ).tocsr()
    out = np.full((len(sources), h, w), np.inf)
    for i, (r, c) in enumerate(sources):
        if 0 <= r < h and 0 <= c < w and walkable[r, c]:
            out[i] = dijkstra(graph, directed=False, indices=int(index[r, c])).reshape(h, w)
    return out


def _window(grid: np.ndarray, row: int, col: int, size: tuple[int, int]) -> np.ndarray:
    """The ``size`` (rows, cols) block of ``grid`` whose top-left cell is (row, col)."""
    return grid[row : row + size[0], col : col + size[1]]


# --- coordination (Burgard et al. 2005) -------------------------------------------------------
def discounted_gains(gains, goals, taken, spread: float) -> np.ndarray:
    """Gains (F,) of frontiers with goals (F, 2) lowered near goals already ``taken`` (K, 2),
    metres: U(t) <- U(t) (1 - P(d)) for each taken goal at distance d, with P(d) = 1 - d /
    ``spread`` within ``spread`` metres (the sensor range: what a car there will see) and 0
    beyond. A frontier at a taken goal keeps nothing."""
    gains = np.array(gains, float)
    goals = np.asarray(goals, float).reshape(-1, 2)
    for p in np.asarray(taken, float).reshape(-1, 2):
        d = np.linalg.norm(goals - p, axis=1)
        gains *= np.where(d < spread, d / spread, 1.0)
    return gains


def best_pair(gains, costs, goals, beta: float, spread: float, taken=()) -> tuple[int, int] | None:
    """The (car, frontier) pair of highest utility, or None if no car can reach any frontier:
    utility is the frontier's gain (``gains`` (F,), m^2) discounted round the goals already
    ``taken`` (K, 2) (``discounted_gains``; ``goals`` (F, 2) and ``taken`` are (x, y) metres,
    all in one map frame) minus ``beta`` (m^2 per m) times the car's travel cost (``costs``
    (C, F) metres, inf where it cannot get there). Ties go to the first pair in row-major
    order (car, then frontier). One step of the greedy assignment (``assign_frontiers``)."""
    costs = np.asarray(costs, float).reshape(len(costs), -1)
    if costs.size == 0:
        return None
    utility = discounted_gains(gains, goals, taken, spread)[None, :] - beta * costs
    utility[~np.isfinite(costs)] = -np.inf
    car, frontier = np.unravel_index(int(np.argmax(utility)), utility.shape)
    if not np.isfinite(utility[car, frontier]):
        return None
    return int(car), int(frontier)


def assign_frontiers(
    gains, costs, goals, beta: float, spread: float, taken=()
) -> list[tuple[int, int]]:
    """Greedy coordinated assignment: repeatedly give the (car, frontier) pair of highest
    utility (``best_pair``), starting with the goals ``taken`` (K, 2) and adding each goal
    given, until every car has one or none is left reachable. ``costs`` (C, F) metres.
    Returns (car, frontier) pairs in the order given."""
    costs = np.array(costs, float).reshape(len(costs), -1)  # a copy: served cars' rows go inf
    goals = np.asarray(goals, float).reshape(-1, 2)
    taken = [p for p in np.asarray(taken, float).reshape(-1, 2)]
    out = []
    while (pair := best_pair(gains, costs, goals, beta, spread, taken)) is not None:
        car, frontier = pair
        out.append(pair)
        costs[car] = np.inf
        taken.append(goals[frontier])
    return out
