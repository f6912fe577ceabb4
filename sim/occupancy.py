"""Walls and occupancy grids: a grid's occupied cells as wall segments (a map_server map becomes
a world), the exact ground-truth raster of wall segments at any resolution, and free space.

Walls are an (N, 4) float64 array of segments ``x1, y1, x2, y2`` in metres, in the world frame.
Occupancy grids are bool (H, W) arrays with row 0 at the TOP (largest y); ``origin`` is the
(x, y) of the lower-left corner of the lower-left cell and ``resolution`` is metres per cell,
the map_server convention (see ../shared/DESIGN.md).
"""

from __future__ import annotations

import numpy as np


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of True along axis 1 of a 2-D bool array: (line index, start, stop) half-open."""
    padded = np.zeros((mask.shape[0], mask.shape[1] + 2), np.int8)
    padded[:, 1:-1] = mask
    d = np.diff(padded, axis=1)
    line_s, start = np.nonzero(d == 1)
    line_e, stop = np.nonzero(d == -1)
    # np.nonzero scans row by row, so starts and stops pair up in order
    assert np.array_equal(line_s, line_e)
    return line_s, start, stop


def walls_from_occupancy(
    occupied: np.ndarray, resolution: float, origin: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """Wall segments along the boundary between occupied and free cells of a grid.

    ``occupied`` is bool (H, W), row 0 the top row; ``resolution`` metres per cell; ``origin``
    the (x, y) of the lower-left corner of the lower-left cell. Cells outside the grid count as
    free, so occupied cells on the border are closed too. Collinear neighbouring cell edges are
    merged into one segment, so a map gives one segment per straight run of boundary.
    Returns (N, 4) float64 ``x1, y1, x2, y2`` in metres.
    """
    occ = np.asarray(occupied, bool)
    if occ.ndim != 2:
        raise ValueError("occupied must be a 2-D bool grid")
    if not resolution > 0:
        raise ValueError("resolution must be > 0 metres per cell")
    h, w = occ.shape
    ox, oy = float(origin[0]), float(origin[1])
    pad = np.pad(occ, 1)
    # horizontal boundary line i (0..H) lies between grid rows i-1 and i, at y = oy + (H-i)*res
    hb = pad[:-1, 1:-1] != pad[1:, 1:-1]
    line, a, b = _runs(hb)
    y = oy + (h - line) * resolution
    horiz = np.stack([ox + a * resolution, y, ox + b * resolution, y], axis=1)
    # vertical boundary line j (0..W) lies between columns j-1 and j, at x = ox + j*res;
    # runs go down the rows, so they map to y from the bottom of the lower row to the top
    vb = (pad[1:-1, :-1] != pad[1:-1, 1:]).T
    line, a, b = _runs(vb)
    x = ox + line * resolution
    vert = np.stack([x, oy + (h - b) * resolution, x, oy + (h - a) * resolution], axis=1)
    return np.concatenate([horiz, vert]).astype(np.float64)


def merge_collinear(walls: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Join axis-aligned segments that touch end to end on the same line; others pass through."""
    walls = np.asarray(walls, np.float64).reshape(-1, 4)
    horizontal = np.abs(walls[:, 1] - walls[:, 3]) < tol
    vertical = (np.abs(walls[:, 0] - walls[:, 2]) < tol) & ~horizontal
    out = [walls[~(horizontal | vertical)]]
    for mask, fixed, free in ((horizontal, 1, (0, 2)), (vertical, 0, (1, 3))):
        segs = walls[mask]
        lo = np.minimum(segs[:, free[0]], segs[:, free[1]])
        hi = np.maximum(segs[:, free[0]], segs[:, free[1]])
        order = np.lexsort((lo, segs[:, fixed]))
        merged = []
        for i in order:
            c, a, b = segs[i, fixed], lo[i], hi[i]
            if merged and abs(merged[-1][0] - c) < tol and a <= merged[-1][2] + tol:
                merged[-1][2] = max(merged[-1][2], b)
            else:
                merged.append([c, a, b])
        for c, a, b in merged:
            out.append(np.array([[a, c, b, c]] if fixed == 1 else [[c, a, c, b]]))
    return np.concatenate(out).reshape(-1, 4)


def walls_bounds(walls: np.ndarray) -> tuple[float, float, float, float]:
    """The bounding box (xmin, xmax, ymin, ymax) of the segments, metres."""
    walls = np.asarray(walls, np.float64).reshape(-1, 4)
    if len(walls) == 0:
        raise ValueError("no walls")
    xs, ys = walls[:, [0, 2]], walls[:, [1, 3]]
    return float(xs.min()), float(xs.max()), float(ys.min()), float(ys.max())


def rasterize(
    walls: np.ndarray,
    resolution: float,
    bounds: tuple[float, float, float, float] | None = None,
    margin: float = 1.0,
) -> tuple[np.ndarray, tuple[float, float]]:
    """The ground-truth occupancy grid of the walls: cells a wall passes through are True.

    ``resolution`` is metres per cell (0.02..0.125 for 8..50 cells per metre, any value > 0
    works); ``bounds`` (xmin, xmax, ymin, ymax) in metres, or None for the walls' bounding box
    grown by ``margin`` metres. Returns (occupied bool (H, W) with row 0 the top row, origin
    (x, y) of the lower-left corner of the lower-left cell). Each segment is traversed exactly
    (every grid line it crosses), so thin walls never leave gaps at any resolution.
    """
    walls = np.asarray(walls, np.float64).reshape(-1, 4)
    if not resolution > 0:
        raise ValueError("resolution must be > 0 metres per cell")
    if bounds is None:
        xmin, xmax, ymin, ymax = walls_bounds(walls)
        xmin, xmax, ymin, ymax = xmin - margin, xmax + margin, ymin - margin, ymax + margin
    else:
        xmin, xmax, ymin, ymax = (float(v) for v in bounds)
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(
                "bounds must be (xmin, xmax, ymin, ymax) with xmax > xmin, ymax > ymin"
            )
    w = max(1, int(np.ceil((xmax - xmin) / resolution - 1e-9)))
    h = max(1, int(np.ceil((ymax - ymin) / resolution - 1e-9)))
    grid = np.zeros((h, w), bool)
    # parameters where a segment crosses grid lines, plus its end points; the midpoints of
    # consecutive parameters lie inside each cell the segment passes through
    us, vs = [], []
    for x1, y1, x2, y2 in walls:
        u1, v1 = (x1 - xmin) / resolution, (y1 - ymin) / resolution
        du, dv = (x2 - x1) / resolution, (y2 - y1) / resolution
        ts = [np.array([0.0, 1.0])]
        for p, dp in ((u1, du), (v1, dv)):
            if abs(dp) > 1e-12:
                lines = np.arange(np.ceil(min(p, p + dp)), np.floor(max(p, p + dp)) + 1)
                ts.append((lines - p) / dp)
        t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
        t = np.concatenate([t, (t[:-1] + t[1:]) / 2])
        us.append(u1 + t * du)
        vs.append(v1 + t * dv)
    if us:
        u, v = np.concatenate(us), np.concatenate(vs)
        # a point on a grid line touches the cells on both sides of it
        on_u, on_v = np.abs(u - np.round(u)) < 1e-9, np.abs(v - np.round(v)) < 1e-9
        cu = np.where(on_u, np.round(u), np.floor(u)).astype(np.int64)
        cv = np.where(on_v, np.round(v), np.floor(v)).astype(np.int64)
        c = np.concatenate([cu, cu[on_u] - 1, cu[on_v], cu[on_u & on_v] - 1])
        r = np.concatenate([cv, cv[on_u], cv[on_v] - 1, cv[on_u & on_v] - 1])
        keep = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        grid[h - 1 - r[keep], c[keep]] = True
    return grid, (xmin, ymin)


def free_space_mask(
    occupied: np.ndarray,
    resolution: float,
    origin: tuple[float, float],
    seed_xy: tuple[float, float],
) -> np.ndarray:
    """Cells reachable from the world point ``seed_xy`` (metres) without crossing an occupied
    cell (4-connected flood fill): the inside of a building seen from a point in it.

    Same grid conventions as ``rasterize``; returns bool (H, W).
    """
    from scipy import ndimage

    occ = np.asarray(occupied, bool)
    h = occ.shape[0]
    c = int(np.floor((seed_xy[0] - origin[0]) / resolution))
    r = h - 1 - int(np.floor((seed_xy[1] - origin[1]) / resolution))
    if not (0 <= r < h and 0 <= c < occ.shape[1]) or occ[r, c]:
        raise ValueError(f"seed point {seed_xy} is outside the grid or on an occupied cell")
    labels, _ = ndimage.label(~occ)
    return labels == labels[r, c]


def free_space_from_seeds(
    occupied: np.ndarray, resolution: float, origin: tuple[float, float], seeds
) -> np.ndarray:
    """Cells reachable from any of the points ``seeds`` (N, 2; x, y metres, the grid's frame)
    without crossing an occupied cell: the union of ``free_space_mask`` from each, seeds
    outside the grid or on an occupied cell skipped (a route may leave a window). Same grid
    conventions as ``rasterize``; returns bool (H, W), all False without a usable seed."""
    occ = np.asarray(occupied, bool)
    free = np.zeros_like(occ)
    h, w = occ.shape
    for x, y in np.asarray(seeds, float).reshape(-1, 2):
        c = int(np.floor((x - origin[0]) / resolution))
        r = h - 1 - int(np.floor((y - origin[1]) / resolution))
        if 0 <= r < h and 0 <= c < w and not occ[r, c] and not free[r, c]:
            free |= free_space_mask(occ, resolution, origin, (float(x), float(y)))
    return free
