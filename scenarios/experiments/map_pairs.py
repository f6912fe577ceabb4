"""Map pairs with a known transform for the merging experiments.

Two sources:

* ``window_maps``: windows cut out of a sim floor plan's ground truth. Each window has its own
  pose in the world and its own resolution; its walls are rasterised exactly in its own frame
  (``sim.occupancy.rasterize``, so thin walls never break at any angle or resolution) and its
  free space is the flood fill from the floor plan's route points inside it.
* ``turned_copy``: a map (e.g. a SLAM map M{r,T}) turned and shifted by a known transform, cell
  by cell (nearest neighbour on the occupancy matrix), for Monte Carlo runs over rotations.

A map's frame is its map_server frame (origin (0, 0, 0) here). Transforms are
``merge.result.Similarity2D`` from the second map's frame into the first's.
"""

from __future__ import annotations

import numpy as np

from fleetslam.merge.result import Similarity2D
from fleetslam.sim.floorplans import ROUTES, floorplan_walls
from fleetslam.sim.occupancy import free_space_from_seeds, rasterize, walls_bounds
from fleetslam.slam import se2
from fleetslam.slam.occupancy_map import OccupancyMap


def crop_pose(centre, size, theta: float) -> np.ndarray:
    """World pose (x, y, theta) of the lower-left corner of a window of ``size`` (w, h) m whose
    centre is the world point ``centre`` and which is turned by ``theta`` rad."""
    half = np.asarray(size, float) / 2.0
    return np.array([*(np.asarray(centre, float) - se2.rotation(theta) @ half), theta])


def route_points(name: str, spacing: float = 0.25) -> np.ndarray:
    """Points (K, 2) every ``spacing`` m along the floor plan's route (closed): free space."""
    route = np.asarray(ROUTES[name] + [ROUTES[name][0]], float)
    pts = []
    for a, b in zip(route[:-1], route[1:], strict=True):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / spacing)))
        pts.append(a + (b - a) * (np.arange(n)[:, None] / n))
    return np.vstack(pts)


def window_map(walls: np.ndarray, pose, size, resolution: float, seeds: np.ndarray) -> OccupancyMap:
    """The ground truth seen through a window at world ``pose`` of ``size`` (w, h) m at
    ``resolution`` m/cell: walls occupied, the cells reachable from the world points ``seeds``
    free, the rest unknown. Origin (0, 0, 0) = the window's lower-left corner."""
    local = se2.transform_points(se2.inverse(np.asarray(pose, float)), walls.reshape(-1, 2))
    occ, origin = rasterize(local.reshape(-1, 4), resolution, bounds=(0.0, size[0], 0.0, size[1]))
    local_seeds = se2.transform_points(se2.inverse(np.asarray(pose, float)), seeds)
    free = free_space_from_seeds(occ, resolution, origin, local_seeds)
    prob = np.full(occ.shape, np.nan, np.float32)
    prob[free] = 0.0
    prob[occ] = 1.0
    return OccupancyMap(prob, resolution)


def window_maps(
    floorplan: str,
    resolutions,
    overlap: float,
    rng: np.random.Generator,
    size_fraction: float = 0.6,
    max_turn: float = np.pi,
) -> tuple[list[OccupancyMap], list[Similarity2D]]:
    """Windows in a row across a floor plan, one per resolution (m/cell) in ``resolutions``:
    each of ``size_fraction`` of the plan's extent, its centre ``(1 - overlap)`` window widths
    beyond the previous one's along a random direction (so ``overlap`` is the shared fraction
    of neighbouring windows before their turns), the first turned by 0, the others by a random
    angle in [-max_turn, max_turn) rad. Returns the maps and the true transforms of every map
    into the first one's frame."""
    walls = floorplan_walls(floorplan)
    xmin, xmax, ymin, ymax = walls_bounds(walls)
    size = np.array([xmax - xmin, ymax - ymin]) * size_fraction
    k = len(resolutions)
    direction = np.array([1.0, 0.0]) if rng.random() < 0.5 else np.array([0.0, 1.0])
    step = (1.0 - overlap) * size * direction
    span = step * (k - 1)
    centre0 = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2]) - span / 2
    centre0 += rng.uniform(-0.05, 0.05, 2) * size
    seeds = route_points(floorplan)
    maps, poses = [], []
    for i, res in enumerate(resolutions):
        theta = 0.0 if i == 0 else float(rng.uniform(-max_turn, max_turn))
        pose = crop_pose(centre0 + i * step, size, theta)
        maps.append(window_map(walls, pose, size, float(res), seeds))
        poses.append(pose)
    truths = [pose_to_similarity(se2.relative(poses[0], p)) for p in poses]
    return maps, truths


def pose_to_similarity(pose) -> Similarity2D:
    """An SE2 pose (x, y, theta) as a Similarity2D of scale 1."""
    x, y, theta = (float(v) for v in pose)
    return Similarity2D(x, y, theta, 1.0)


def turned_copy(
    grid: OccupancyMap, theta: float, shift=(0.0, 0.0), pad: int = 10
) -> tuple[OccupancyMap, Similarity2D]:
    """``grid`` turned by ``theta`` rad about its centre and moved by ``shift`` (m), resampled
    at its own resolution (nearest cell), origin (0, 0, 0), with ``pad`` unknown cells around.
    Returns (copy, truth) with truth mapping the copy's frame into ``grid``'s frame."""
    h, w = grid.shape
    res = grid.resolution
    c, s = abs(np.cos(theta)), abs(np.sin(theta))
    nw, nh = int(np.ceil(w * c + h * s)) + 2 * pad, int(np.ceil(w * s + h * c)) + 2 * pad
    # metric: p_grid = R(theta) (p_copy - centre_copy) + centre_grid + shift
    centre_grid = np.array(grid.cell_to_world([(h - 1) / 2.0], [(w - 1) / 2.0])).reshape(2)
    centre_copy = np.array([nw * res / 2.0, nh * res / 2.0])
    t = centre_grid + np.asarray(shift, float) - se2.rotation(theta) @ centre_copy
    truth = Similarity2D(float(t[0]), float(t[1]), float(theta), 1.0)
    # sample: for each copy cell centre, the grid cell it falls in
    rows, cols = np.mgrid[0:nh, 0:nw]
    pts = np.stack([(cols.ravel() + 0.5) * res, (nh - rows.ravel() - 0.5) * res], -1)
    gr, gc = grid.world_to_cell(truth.apply(pts))
    inside = grid.contains(gr, gc)
    m = np.full(nh * nw, -1, np.int8)
    m[inside] = grid.occupancy_matrix()[gr[inside], gc[inside]]
    prob = np.where(m == 1, 1.0, np.where(m == 0, 0.0, np.nan)).astype(np.float32)
    return OccupancyMap(prob.reshape(nh, nw), res), truth


def grid_from_raster(
    occupied: np.ndarray, free: np.ndarray, resolution: float, origin
) -> OccupancyMap:
    """An OccupancyMap from bool rasters (row 0 = top) with lower-left corner ``origin`` (x, y)."""
    prob = np.full(occupied.shape, np.nan, np.float32)
    prob[free] = 0.0
    prob[occupied] = 1.0
    return OccupancyMap(prob, resolution, (float(origin[0]), float(origin[1]), 0.0))
