"""Certainty grid fusion (feature-based merging paper, section 4.7.2): every accepted map is
carried into one global grid by its transform and the maps' evidence is added in log-odds
(Bayes' rule for independent observations), so the fused map does not depend on the order of
merging. Hierarchical fusion (section 5.1) fuses groups first and the group maps after; in
log-odds that equals the flat fusion up to rounding. ``max`` compositing (the ROS
multirobot_map_merge way) is kept for the baseline."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fleetslam.merge.result import Similarity2D
from fleetslam.slam.occupancy_map import LOG_ODDS_CLAMP, OccupancyMap


def global_frame(
    maps: Sequence[OccupancyMap], transforms: Sequence[Similarity2D], resolution: float
) -> tuple[tuple[float, float, float], tuple[int, int]]:
    """Origin (x, y, 0) and shape (rows, cols) of an axis-aligned grid of ``resolution`` metres
    per cell covering every map's corners after its transform (map -> global)."""
    corners = []
    for m, t in zip(maps, transforms, strict=True):
        h, w = m.shape
        c = m.cell_to_world(np.array([-0.5, -0.5, h - 0.5, h - 0.5]), np.array([-0.5, w - 0.5] * 2))
        corners.append(t.apply(c))
    pts = np.concatenate(corners)
    lo, hi = pts.min(0), pts.max(0)
    lo = np.floor(lo / resolution) * resolution
    cols = int(np.ceil((hi[0] - lo[0]) / resolution - 1e-9))
    rows = int(np.ceil((hi[1] - lo[1]) / resolution - 1e-9))
    return (float(lo[0]), float(lo[1]), 0.0), (max(rows, 1), max(cols, 1))


def _footprint(
    grid: OccupancyMap, transform: Similarity2D, target: OccupancyMap
) -> tuple[tuple[int, int], tuple[int, int]]:
    """(row range, column range), half-open, of the target cells that ``grid`` carried by
    ``transform`` can cover: its transformed corners' bounding box, a cell of margin."""
    h, w = grid.shape
    corners = grid.cell_to_world(np.array([-0.5, -0.5, h - 0.5, h - 0.5]),
                                 np.array([-0.5, w - 0.5] * 2))  # fmt: skip
    r, c = target.world_to_cell(transform.apply(corners))
    th, tw = target.shape
    rows = (int(np.clip(r.min() - 1, 0, th)), int(np.clip(r.max() + 2, 0, th)))
    cols = (int(np.clip(c.min() - 1, 0, tw)), int(np.clip(c.max() + 2, 0, tw)))
    return rows, cols


def map_evidence(
    grid: OccupancyMap, transform: Similarity2D, target: OccupancyMap, clamp: float = LOG_ODDS_CLAMP
) -> np.ndarray:
    """Log-odds (H, W) float64 of ``grid`` carried into ``target``'s cells by ``transform``
    (grid's frame -> target's frame); 0 where the grid says nothing. A target cell takes the
    grid cell under its centre (upsampling) or, when grid cells are finer, the most occupied
    known grid cell whose centre falls in it, so thin walls survive downsampling."""
    lo = grid.log_odds(clamp).astype(np.float64)
    known = grid.known
    th, tw = target.shape
    # gather at the centres of the target cells under the grid's footprint only: with many
    # maps on a large global grid, gathering at every target cell made fusion the whole cost
    # of an incremental merge
    (r0, r1), (c0, c1) = _footprint(grid, transform, target)
    rows, cols = np.mgrid[r0:r1, c0:c1]
    window = (rows * tw + cols).ravel()
    centres = target.cell_to_world(rows.ravel(), cols.ravel())
    r, c = grid.world_to_cell(transform.inverse().apply(centres))
    inside = grid.contains(r, c)
    ok = np.zeros(len(window), bool)
    ok[inside] = known[r[inside], c[inside]]
    out = np.zeros(th * tw)
    hit = np.zeros(th * tw, bool)
    out[window[ok]] = lo[r[ok], c[ok]]
    hit[window[ok]] = True
    # scatter known grid cells (only matters when they are finer than the target's)
    if grid.resolution * transform.scale < target.resolution:
        gr, gc = np.nonzero(known)
        tr, tc = target.world_to_cell(transform.apply(grid.cell_to_world(gr, gc)))
        inside = target.contains(tr, tc)
        flat = tr[inside] * tw + tc[inside]
        best = np.full(th * tw, -np.inf)
        np.maximum.at(best, flat, lo[gr[inside], gc[inside]])
        seen = np.isfinite(best)
        out[seen] = np.where(hit[seen], np.maximum(out[seen], best[seen]), best[seen])
        hit |= seen
    return out.reshape(th, tw), hit.reshape(th, tw)


def fuse_maps(
    maps: Sequence[OccupancyMap],
    transforms: Sequence[Similarity2D],
    resolution: float | None = None,
    mode: str = "bayes",
    clamp: float = LOG_ODDS_CLAMP,
) -> OccupancyMap:
    """The global map of ``maps`` placed by ``transforms`` (map -> global frame), at
    ``resolution`` metres per cell (default: the finest map's). ``mode="bayes"`` sums log-odds
    (order independent); ``mode="max"`` keeps the most occupied value per cell."""
    if not maps:
        raise ValueError("fuse needs at least one map")
    if resolution is None:
        resolution = min(m.resolution * t.scale for m, t in zip(maps, transforms, strict=True))
    origin, shape = global_frame(maps, transforms, resolution)
    target = OccupancyMap(np.full(shape, np.nan, np.float32), resolution, origin)
    total = np.zeros(shape) if mode == "bayes" else np.full(shape, -np.inf)
    seen = np.zeros(shape, bool)
    for m, t in zip(maps, transforms, strict=True):
        evidence, hit = map_evidence(m, t, target, clamp)
        if mode == "bayes":
            total += evidence
        elif mode == "max":
            total = np.where(hit, np.maximum(total, evidence), total)
        else:
            raise ValueError(f"unknown fusion mode {mode!r}")
        seen |= hit
    total = np.where(seen, total, 0.0)
    p = 1.0 / (1.0 + np.exp(-np.clip(total, -clamp, clamp)))
    return OccupancyMap(np.where(seen, p, np.nan).astype(np.float32), resolution, origin)


def fuse_hierarchical(
    groups: Sequence[Sequence[int]],
    maps: Sequence[OccupancyMap],
    transforms: Sequence[Similarity2D],
    resolution: float | None = None,
) -> OccupancyMap:
    """Hierarchical fusion (paper 5.1): each group of map indices is fused into a group map in
    the global frame, then the group maps are fused. Log-odds are summed without clamping the
    intermediate group maps, so the result equals the flat ``fuse_maps`` of all maps."""
    if resolution is None:
        resolution = min(m.resolution * t.scale for m, t in zip(maps, transforms, strict=True))
    flat = [i for g in groups for i in g]
    if sorted(flat) != list(range(len(maps))):
        raise ValueError("groups must cover every map exactly once")
    origin, shape = global_frame(maps, transforms, resolution)
    target = OccupancyMap(np.full(shape, np.nan, np.float32), resolution, origin)
    total, seen = np.zeros(shape), np.zeros(shape, bool)
    for g in groups:
        group_total, group_seen = np.zeros(shape), np.zeros(shape, bool)
        for i in g:
            evidence, hit = map_evidence(maps[i], transforms[i], target)
            group_total += evidence
            group_seen |= hit
        total += group_total
        seen |= group_seen
    p = 1.0 / (1.0 + np.exp(-np.clip(total, -LOG_ODDS_CLAMP, LOG_ODDS_CLAMP)))
    return OccupancyMap(np.where(seen, p, np.nan).astype(np.float32), resolution, origin)
