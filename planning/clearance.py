"""Clearance of cells and points from the obstacles of an occupancy grid.

Obstacles are whole cells: closed squares of side ``resolution`` in the map frame. Two measures:

- ``cell_clearance``: for every cell, the distance (metres) from the *nearest point of that cell*
  to the nearest blocked cell. It is a lower bound for every point inside the cell, so a validity
  test "clearance of the cell holding p >= r" guarantees that p itself is at least r away, with
  no discretisation error to hide in a margin.
- ``point_clearance``: the exact distance (metres) from given points to the nearest occupied
  square, for reporting and verification.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from fleetslam.slam.occupancy_map import OccupancyMap

# A square of unit side whose centre is d away contains a point at distance <= d - 1/2, and every
# square at distance D has its centre within D + sqrt(2)/2: candidates lie within d + this slack.
_CANDIDATE_SLACK = np.sqrt(2.0) / 2.0 - 0.5 + 1e-9


def blocked_cells(grid: OccupancyMap, allow_unknown: bool = False) -> np.ndarray:
    """Cells a robot may not touch (H, W) bool: occupied ones, plus every cell that is not
    confidently free (unknown or undecided) unless ``allow_unknown``."""
    return grid.occupied if allow_unknown else ~grid.free


def cell_clearance(blocked: np.ndarray, resolution: float) -> np.ndarray:
    """Square-to-square clearance (H, W) float32 in metres: the distance between each cell and
    the nearest blocked cell, both taken as closed squares (0 on and next to blocked cells;
    +inf everywhere when nothing is blocked).

    Two unit squares whose centres differ by the integer offset d are ||max(|d| - 1, 0)|| apart,
    which is the centre-to-centre distance to the blocked set dilated by one cell (3x3): one exact
    Euclidean distance transform gives it.
    """
    blocked = np.asarray(blocked, bool)
    if not blocked.any():
        return np.full(blocked.shape, np.inf, np.float32)
    dilated = cv2.dilate(blocked.astype(np.uint8), np.ones((3, 3), np.uint8))
    dist = cv2.distanceTransform(
        (dilated == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    )
    return (dist * resolution).astype(np.float32)


def point_clearance(grid: OccupancyMap, obstacles: np.ndarray, points) -> np.ndarray:
    """Exact Euclidean distance (N,) in metres from map-frame points (N, 2) to the nearest cell
    of ``obstacles`` ((H, W) bool), cells taken as closed squares; +inf if there is none.
    Points inside an obstacle cell get 0."""
    obstacles = np.asarray(obstacles, bool)
    pixels = grid.world_to_pixel(points)
    tree = _boundary_tree(obstacles)
    if tree is None:
        return np.full(len(pixels), np.inf)
    return _exact(grid, obstacles, tree, pixels, tree.query(pixels)[0]) * grid.resolution


def min_clearance(grid: OccupancyMap, obstacles: np.ndarray, points) -> float:
    """``point_clearance(grid, obstacles, points).min()`` (metres), measuring exactly only the
    points that can hold the minimum: a square whose centre is d away is between d - sqrt(2)/2
    and d - 1/2 cells away."""
    obstacles = np.asarray(obstacles, bool)
    pixels = grid.world_to_pixel(points)
    tree = _boundary_tree(obstacles)
    if tree is None:
        return float("inf")
    nearest = tree.query(pixels)[0]
    upper = np.maximum(nearest - 0.5, 0.0).min()
    may = nearest - np.sqrt(2.0) / 2 <= upper + 1e-9
    return float(_exact(grid, obstacles, tree, pixels[may], nearest[may]).min() * grid.resolution)


def _boundary_tree(obstacles: np.ndarray) -> cKDTree | None:
    """KD-tree of the pixel-frame centres of the obstacle cells that have a free 8-neighbour
    (None without obstacles). Only those can be nearest to a free point: the straight line to
    the nearest obstacle enters it from a free neighbour, across an edge or a corner. Outside
    the map counts as free, so points beyond the map edge are exact too."""
    free = np.pad(~obstacles, 1, constant_values=True).astype(np.uint8)
    free_near = cv2.dilate(free, np.ones((3, 3), np.uint8))[1:-1, 1:-1] > 0
    rows, cols = np.nonzero(obstacles & free_near)
    if rows.size == 0:
        return None
    return cKDTree(np.stack([cols + 0.5, rows + 0.5], -1))


def _exact(grid, obstacles, tree: cKDTree, pixels: np.ndarray, nearest: np.ndarray) -> np.ndarray:
    """Exact distance in pixels from pixel-frame points to the nearest obstacle square, given
    the distance to the nearest obstacle centre."""
    centres = tree.data
    # The k nearest centres hold the nearest square unless the k-th is still within the slack
    # band of the nearest ("crowded": far from a straight wall, many centres are nearly as
    # close); those points try more neighbours, and the last few an exhaustive ball query.
    best = np.empty(len(pixels))
    todo = np.arange(len(pixels))
    for k in (8, 64):
        k = min(k, len(centres))
        dist, idx = tree.query(pixels[todo], k=k)
        dist, idx = dist.reshape(len(todo), k), idx.reshape(len(todo), k)
        best[todo] = _square_distance(centres[idx], pixels[todo, None, :]).min(1)
        if k == len(centres):
            todo = todo[:0]
            break
        todo = todo[dist[:, -1] <= dist[:, 0] + _CANDIDATE_SLACK]
    for i in todo:
        near = tree.query_ball_point(pixels[i], nearest[i] + _CANDIDATE_SLACK)
        best[i] = _square_distance(centres[near], pixels[i]).min()
    cell = np.floor(pixels).astype(np.int64)
    inside = grid.contains(cell[:, 1], cell[:, 0])
    best[inside] = np.where(obstacles[cell[inside, 1], cell[inside, 0]], 0.0, best[inside])
    return best


def _square_distance(centres: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance (pixels) from points to unit squares with the given centres (broadcasting)."""
    gap = np.maximum(np.abs(centres - points) - 0.5, 0.0)
    return np.sqrt((gap**2).sum(-1))


def inflated_obstacles(
    grid: OccupancyMap, radius: float, margin: float = 0.05, allow_unknown: bool = False
) -> np.ndarray:
    """Cells (H, W) bool where a disk robot of ``radius`` + ``margin`` metres may not put its
    centre: some point of the cell is closer than that to a blocked cell. What the planner
    avoids, for display next to the map and the path."""
    return cell_clearance(blocked_cells(grid, allow_unknown), grid.resolution) < radius + margin
