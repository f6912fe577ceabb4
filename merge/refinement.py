"""Dense refinement of a pair transform: trimmed point-to-point ICP of b's wall cells onto a's.

Our addition to the feature-based merging paper's least-squares refit on the feature inliers
(section 4.6): keypoints on occupancy images are localised to about a pixel of the coarser map,
which leaves rotation errors of several tenths of a degree on small maps; all wall cells of the
overlap pin the transform down to a fraction of a cell.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from fleetslam.merge.estimation import fit_similarity
from fleetslam.merge.result import Similarity2D
from fleetslam.slam.occupancy_map import OccupancyMap


def wall_points(grid: OccupancyMap) -> np.ndarray:
    """Centres (N, 2) of the occupied cells in the map's frame (metres)."""
    rows, cols = np.nonzero(grid.occupied)
    return grid.cell_to_world(rows, cols).reshape(-1, 2)


class WallICP:
    """Trimmed point-to-point ICP of b's wall cell centres onto a's (b -> a), with a's k-d tree
    built once for the many hypotheses of a pair; b's walls are thinned to ``max_points``."""

    def __init__(self, a: OccupancyMap, b: OccupancyMap, max_points: int = 2000):
        self.pa, pb = wall_points(a), wall_points(b)
        self.pb = pb[:: max(1, int(np.ceil(len(pb) / max_points)))]
        self.tree = cKDTree(self.pa) if len(self.pa) else None
        self.cell = max(a.resolution, b.resolution)

    def refine(
        self,
        transform: Similarity2D,
        radius: float,
        with_scale: bool = False,
        iterations: int = 30,
        min_points: int = 10,
    ) -> Similarity2D:
        """``transform`` refined: b's wall points within ``radius`` metres of a's nearest wall
        point are paired and the transform refit by least squares; the radius shrinks to a
        cell of the coarser map. Returns the input when too few points pair up."""
        if self.tree is None or len(self.pa) < min_points or len(self.pb) < min_points:
            return transform
        pb, cell, current = self.pb, self.cell, transform
        r = max(radius, cell)
        for _ in range(iterations):
            moved = current.apply(pb)
            d, idx = self.tree.query(moved, distance_upper_bound=r)
            near = np.isfinite(d)
            if near.sum() < min_points:
                break
            updated = fit_similarity(self.pa[idx[near]], pb[near], with_scale)
            step = np.max(np.linalg.norm(updated.apply(pb[near]) - moved[near], axis=1))
            current = updated
            if step < 1e-3 * cell:
                if r <= cell * 1.01:
                    break
                r = max(cell, 0.5 * r)
        return current


def refine_icp(
    a: OccupancyMap,
    b: OccupancyMap,
    transform: Similarity2D,
    radius: float,
    with_scale: bool = False,
) -> Similarity2D:
    """``transform`` (b -> a) refined by ICP on the maps' walls (see ``WallICP.refine``)."""
    return WallICP(a, b).refine(transform, radius, with_scale)
