"""Test maps for merging with a known transform: crops of a floor plan, each rendered straight from
the wall segments at its own resolution and pose, with free space from a flood fill or ray casting.

A crop's map frame is its map_server frame with origin (0, 0, 0); ``pose`` (x, y, theta) places
that frame in the floor plan's world frame: p_world = R(theta) p_map + (x, y). The true transform
of map b into map a's frame is ``truth(pose_a, pose_b)`` = inv(pose_a) * pose_b (scale 1).

Used by tests/test_merge_* and benchmarks/merge*.py. Floor plans come from
``sim.floorplans.floorplan_walls`` when that exists, else from ``synthetic_floorplan``.
"""

from __future__ import annotations

import cv2
import numpy as np

from fleetslam.merge.result import Similarity2D
from fleetslam.slam import se2
from fleetslam.slam.occupancy_map import OccupancyMap

SHIFT = 4  # cv2 sub-pixel bits: walls are drawn at 1/16 cell precision


def synthetic_floorplan(
    rng: np.random.Generator, width: float = 20.0, height: float = 14.0, clutter: float = 0.04
) -> np.ndarray:
    """Wall segments (N, 4) as x0, y0, x1, y1 in metres: an outer wall, a corridor and rooms with
    doors, plus boxes, shelves and slanted walls at random places (``clutter`` per square metre)
    so that no two places look alike."""
    segs = [
        (0, 0, width, 0),
        (width, 0, width, height),
        (width, height, 0, height),
        (0, height, 0, 0),
    ]
    door = 1.0

    def wall_with_door(x0, y0, x1, y1):
        length = np.hypot(x1 - x0, y1 - y0)
        a = rng.uniform(0.15, 0.85 - door / length)
        b = a + door / length
        segs.append((x0, y0, x0 + a * (x1 - x0), y0 + a * (y1 - y0)))
        segs.append((x0 + b * (x1 - x0), y0 + b * (y1 - y0), x1, y1))

    corridor = rng.uniform(0.4, 0.6) * height
    wall_with_door(0, corridor - 1.0, width, corridor - 1.0)
    wall_with_door(width, corridor + 1.0, 0, corridor + 1.0)
    xs = np.sort(rng.uniform(0.1, 0.9, size=3)) * width
    for x in xs:
        wall_with_door(x, 0, x, corridor - 1.0)
    for x in np.sort(rng.uniform(0.1, 0.9, size=2)) * width:
        wall_with_door(x, corridor + 1.0, x, height)
    for _ in range(int(width * height * clutter)):
        cx, cy = rng.uniform(1.0, width - 1.0), rng.uniform(1.0, height - 1.0)
        if abs(cy - corridor) < 1.4:
            continue
        kind = rng.integers(3)
        if kind == 0:  # a box
            w, h = rng.uniform(0.3, 1.2, size=2)
            segs += [
                (cx, cy, cx + w, cy),
                (cx + w, cy, cx + w, cy + h),
                (cx + w, cy + h, cx, cy + h),
                (cx, cy + h, cx, cy),
            ]
        elif kind == 1:  # a slanted wall
            a, length = rng.uniform(0, np.pi), rng.uniform(0.8, 2.0)
            segs.append((cx, cy, cx + length * np.cos(a), cy + length * np.sin(a)))
        else:  # an L-shaped shelf
            length = rng.uniform(0.6, 1.5)
            segs += [(cx, cy, cx + length, cy), (cx, cy, cx, cy + 0.6 * length)]
    return np.clip(np.asarray(segs, float), 0.0, [width, height, width, height])


def floorplan(name: str = "office", rng: np.random.Generator | None = None) -> np.ndarray:
    """Wall segments (N, 4) in metres of the named sim floor plan, or a synthetic plan drawn with
    ``rng`` when sim has no floor plans yet."""
    try:
        from fleetslam.sim.floorplans import floorplan_walls
    except ImportError:
        return synthetic_floorplan(rng or np.random.default_rng(0))
    walls = floorplan_walls(name)
    return np.asarray([np.ravel(w)[:4] for w in walls], float)


def _wall_raster(walls: np.ndarray, pose, shape, resolution: float) -> np.ndarray:
    """uint8 raster (255 = wall) of the walls seen from a map frame at ``pose``."""
    h, w = shape
    ends = se2.transform_points(se2.inverse(pose), walls.reshape(-1, 2)) / resolution
    # continuous corner coordinates minus half a pixel: cv2 puts pixel centres at integers
    px = np.stack([ends[:, 0], h - ends[:, 1]], -1).reshape(-1, 2, 2) - 0.5
    img = np.zeros(shape, np.uint8)
    fixed = np.round(px * (1 << SHIFT)).astype(np.int64)
    keep = np.all(np.abs(fixed) < 2**30, axis=(1, 2))
    for (x0, y0), (x1, y1) in fixed[keep]:
        cv2.line(img, (int(x0), int(y0)), (int(x1), int(y1)), 255, 1, cv2.LINE_4, SHIFT)
    return img


def render(
    walls: np.ndarray,
    pose,
    size,
    resolution: float,
    viewpoints=None,
    free: str = "flood",
    max_range: float = 8.0,
    rays: int = 2048,
) -> OccupancyMap:
    """An occupancy map (origin 0) of ``size`` (width, height) metres at ``resolution`` m/cell
    whose frame sits at ``pose`` in the world. ``viewpoints`` (K, 2) world points inside the
    building seed the free space: ``free="flood"`` marks every wall-free cell reachable from
    them (a complete map of what the crop holds) and keeps all walls; ``free="rays"`` casts
    ``rays`` beams up to ``max_range`` metres from each, like a lidar, and keeps only the walls it
    hits. Without viewpoints the map is walls only (no free space)."""
    h, w = int(round(size[1] / resolution)), int(round(size[0] / resolution))
    occ = _wall_raster(np.asarray(walls, float), pose, (h, w), resolution) > 0
    prob = np.full((h, w), np.nan, np.float32)
    if viewpoints is None:
        prob[occ] = 1.0
        return OccupancyMap(prob, resolution)
    vp = se2.transform_points(se2.inverse(pose), np.asarray(viewpoints, float).reshape(-1, 2))
    cols, rows = vp[:, 0] / resolution, h - vp[:, 1] / resolution
    if free == "flood":
        mask = np.zeros((h + 2, w + 2), np.uint8)
        mask[1:-1, 1:-1][occ] = 1
        for c, r in zip(cols.astype(int), rows.astype(int), strict=True):
            if 0 <= r < h and 0 <= c < w and mask[r + 1, c + 1] == 0:
                cv2.floodFill(np.zeros((h, w), np.uint8), mask, (c, r), 0, flags=4 | (2 << 8))
        prob[mask[1:-1, 1:-1] == 2] = 0.0
        prob[occ] = 1.0
    elif free == "rays":
        # rays stop at a band one cell around the walls, so none slips between the cells of a
        # slanted wall; the wall cell just behind the band edge is the return
        band = cv2.dilate(occ.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        steps = np.arange(0.0, max_range / resolution, 0.3)
        angles = np.linspace(0.0, 2 * np.pi, rays, endpoint=False)
        dirs = np.stack([np.cos(angles), -np.sin(angles)], -1)
        reach = int(np.ceil(2.0 / 0.3))  # samples to cross the band
        for c, r in zip(cols, rows, strict=True):
            ic = np.floor(c + dirs[:, None, 0] * steps).astype(int)
            ir = np.floor(r + dirs[:, None, 1] * steps).astype(int)
            inside = (ic >= 0) & (ic < w) & (ir >= 0) & (ir < h)
            in_band, on_wall = np.zeros_like(inside), np.zeros_like(inside)
            in_band[inside] = band[ir[inside], ic[inside]]
            on_wall[inside] = occ[ir[inside], ic[inside]]
            edge = np.where(in_band.any(1), in_band.argmax(1), steps.size)
            seen = (np.arange(steps.size) < edge[:, None]) & inside
            free_cells = np.isnan(prob[ir[seen], ic[seen]])
            prob[ir[seen][free_cells], ic[seen][free_cells]] = 0.0
            window = (np.arange(steps.size) >= edge[:, None]) & (
                np.arange(steps.size) < edge[:, None] + reach
            )
            hits = on_wall & window
            k = np.nonzero(hits.any(1))[0]
            first = hits[k].argmax(1)
            before = window[k] & (np.arange(steps.size) < first[:, None])
            rr, cc = ir[k][before], ic[k][before]
            unknown = np.isnan(prob[rr, cc])
            prob[rr[unknown], cc[unknown]] = 0.0
            prob[ir[k, first], ic[k, first]] = 1.0
    else:
        raise ValueError("free is 'flood' or 'rays'")
    return OccupancyMap(prob, resolution)


def truth(pose_a, pose_b) -> Similarity2D:
    """The true transform of map b's frame into map a's frame: inv(pose_a) * pose_b."""
    x, y, theta = se2.relative(pose_a, pose_b)
    return Similarity2D(float(x), float(y), float(theta), 1.0)


def crop_pose(centre, size, theta: float) -> np.ndarray:
    """The pose (x, y, theta) of a crop of ``size`` (width, height) metres rotated by ``theta``
    whose centre is the world point ``centre``."""
    half = np.asarray(size, float) / 2.0
    return np.array([*(np.asarray(centre, float) - se2.rotation(theta) @ half), theta])


def free_point(walls: np.ndarray, rng: np.random.Generator, near, radius: float) -> np.ndarray:
    """A world point within ``radius`` of ``near`` at least 0.3 m from every wall."""
    a, b = walls[:, :2], walls[:, 2:]
    for _ in range(1000):
        p = np.asarray(near, float) + rng.uniform(-radius, radius, size=2)
        t = np.clip(
            np.einsum("ij,ij->i", p - a, b - a) / np.maximum(np.sum((b - a) ** 2, 1), 1e-12), 0, 1
        )
        if np.min(np.linalg.norm(a + t[:, None] * (b - a) - p, axis=1)) > 0.3:
            return p
    raise ValueError("no free point found near the requested place")


def resample(grid: OccupancyMap, to_grid: Similarity2D, shape, resolution: float) -> OccupancyMap:
    """``grid`` seen from another frame: a map (origin 0) of ``shape`` (rows, cols) cells of
    ``resolution`` metres whose frame maps into grid's frame by ``to_grid``. Each cell votes over
    k x k sub-samples (nearest cell of ``grid``): occupied if any sub-sample is, free if most are
    free, else unknown, so thin walls survive a coarser resolution."""
    h, w = shape
    k = int(np.ceil(resolution / grid.resolution)) + 1
    sub = (np.arange(k) + 0.5) / k
    rows, cols = np.mgrid[0:h, 0:w]
    m = grid.occupancy_matrix()
    occ = np.zeros((h, w), np.int32)
    free = np.zeros((h, w), np.int32)
    for su in sub:
        for sv in sub:
            pts = np.stack([(cols + su) * resolution, (h - rows - sv) * resolution], -1)
            r, c = grid.world_to_cell(to_grid.apply(pts.reshape(-1, 2)))
            inside = grid.contains(r, c)
            v = np.full(r.shape, -1, np.int8)
            v[inside] = m[r[inside], c[inside]]
            occ += (v == 1).reshape(h, w)
            free += (v == 0).reshape(h, w)
    prob = np.full((h, w), np.nan, np.float32)
    prob[free * 2 >= k * k] = 0.0
    prob[occ > 0] = 1.0
    return OccupancyMap(prob, resolution)


def moved_copy(grid: OccupancyMap, theta: float, shift, factor: float = 1.0, pad: int = 10):
    """A complete copy of ``grid`` in another frame: turned by ``theta`` about its centre, moved by
    ``shift`` (metres) and resampled to ``factor`` times its cell size, with origin 0.
    Returns (copy, truth) where truth maps the copy's frame into grid's frame."""
    from fleetslam.merge.evaluation import map_centre

    res = grid.resolution * factor
    h, w = (int(np.ceil(n / factor)) + 2 * pad for n in grid.shape)
    centre_copy = np.array([w * res / 2.0, h * res / 2.0])
    target = map_centre(grid) + np.asarray(shift, float)
    turn = Similarity2D(0.0, 0.0, float(theta))
    t = target - turn.apply(centre_copy)[0]
    true = Similarity2D(float(t[0]), float(t[1]), float(theta))
    return resample(grid, true, (h, w), res), true
