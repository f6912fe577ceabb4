"""Transformation verification (feature-based merging paper, section 4.7.1): a merge is accepted
only with a minimum inlier cardinality well over the two of a minimal sample and an acceptance
index omega = agree / (agree + disagree) (Birk & Carpin) over cells known in both maps after the
transform. Shared by every pair method."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fleetslam.merge.occupancy_image import resample_matrix
from fleetslam.merge.result import Similarity2D
from fleetslam.slam.occupancy_map import OccupancyMap

# The one source of the two thresholds of the paper's verification (4.7.1), for every pair
# method: the values the feature method, and so every run's merger, has always used.
MIN_INLIERS = 6  # inliers: well over the two correspondences of a minimal sample
MIN_ACCEPTANCE = 0.9  # acceptance index omega over the cells known in both maps


@dataclass
class Verdict:
    """Whether a transform is accepted, why not, and the acceptance index (None: no overlap)."""

    accepted: bool
    reason: str | None
    acceptance_index: float | None
    overlap_cells: int
    wall_agreement: float | None = None
    overlap_fraction: float | None = None
    self_similarity: float | None = None
    wall_matches: int = 0


def pixel_affine(grid: OccupancyMap, pixel_size: float) -> np.ndarray:
    """3x3 matrix from OpenCV pixel coordinates (centres at integers) of ``grid`` resampled to
    ``pixel_size`` metres to the grid's metric frame."""
    k = pixel_size / grid.resolution
    px = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    world = grid.cell_to_world((px[:, 1] + 0.5) * k - 0.5, (px[:, 0] + 0.5) * k - 0.5)
    m = np.eye(3)
    m[:2, :2] = np.stack([world[1] - world[0], world[2] - world[0]], 1)
    m[:2, 2] = world[0]
    return m


def _warp(mb, b, transform, a_to_world, b_to_world, shape) -> np.ndarray:
    """b's resampled matrix ``mb`` on a's resampled grid (nearest cell), unknown outside."""
    # a's pixel -> a's frame -> b's frame -> b's pixel, one affine map
    m = np.linalg.inv(b_to_world) @ transform.inverse().matrix() @ a_to_world
    warped = cv2.warpAffine(
        (mb + 1).astype(np.uint8),
        m[:2],
        (shape[1], shape[0]),
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        borderValue=0,
    )
    return warped.astype(np.int8) - 1


def warp_matrix(
    b: OccupancyMap, transform: Similarity2D, a: OccupancyMap, pixel_size: float
) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy matrices (occupied 1, free 0, unknown -1) of a and of b carried into a's frame
    by ``transform`` (b -> a), both on a's grid resampled to ``pixel_size`` metres."""
    ma, mb = resample_matrix(a, pixel_size), resample_matrix(b, pixel_size)
    ta, tb = pixel_affine(a, pixel_size), pixel_affine(b, pixel_size)
    return ma, _warp(mb, b, transform, ta, tb, ma.shape)


def acceptance_index(
    ma: np.ndarray, mb: np.ndarray, tolerance: int = 1
) -> tuple[float | None, int]:
    """omega = agree / (agree + disagree) over cells known in both occupancy matrices (same
    grid). An occupied cell facing a free one counts as agreement when the other map has an
    occupied cell within ``tolerance`` cells: resampling two grids of different resolutions
    shifts thin walls by up to a cell, which is not a disagreement about the world."""
    both = (ma >= 0) & (mb >= 0)
    n = int(both.sum())
    if n == 0:
        return None, 0
    occ_a, occ_b = ma == 1, mb == 1
    if tolerance > 0:
        kernel = np.ones((2 * tolerance + 1, 2 * tolerance + 1), np.uint8)
        near_a = cv2.dilate(occ_a.astype(np.uint8), kernel).astype(bool)
        near_b = cv2.dilate(occ_b.astype(np.uint8), kernel).astype(bool)
    else:
        near_a, near_b = occ_a, occ_b
    disagree = both & ((occ_a & (mb == 0) & ~near_b) | (occ_b & (ma == 0) & ~near_a))
    d = int(disagree.sum())
    return (n - d) / n, n


def wall_agreement(ma: np.ndarray, mb: np.ndarray, tolerance: int = 1) -> tuple[float | None, int]:
    """Fraction of the occupied cells of either map, where the other map is known, that have an
    occupied cell of the other map within ``tolerance`` cells (None: no such cells). Free cells
    dominate omega, so a wrong transform of two sparse maps still scores omega ~0.9; walls
    landing on walls separate right from wrong much more sharply. Also returns the number of
    coinciding wall cells, the support of the transform."""
    kernel = np.ones((2 * tolerance + 1, 2 * tolerance + 1), np.uint8)
    occ_a, occ_b = ma == 1, mb == 1
    near_a = cv2.dilate(occ_a.astype(np.uint8), kernel).astype(bool)
    near_b = cv2.dilate(occ_b.astype(np.uint8), kernel).astype(bool)
    seen_a, seen_b = occ_a & (mb >= 0), occ_b & (ma >= 0)
    total = int(seen_a.sum() + seen_b.sum())
    if total == 0:
        return None, 0
    matched = int((seen_a & near_b).sum() + (seen_b & near_a).sum())
    return matched / total, matched


def _max_pool(mask: np.ndarray, factor: int) -> np.ndarray:
    h, w = mask.shape
    padded = np.pad(mask, ((0, -h % factor), (0, -w % factor)))
    return padded.reshape(padded.shape[0] // factor, factor, -1, factor).any(axis=(1, 3))


def self_similarity(
    ma: np.ndarray, mb: np.ndarray, tolerance: int = 1, min_shift: int = 8
) -> float | None:
    """How well b's walls in the overlap fit a's walls elsewhere: the best score, over shifts of
    at least ``min_shift`` cells and the four quarter turns, of the overlap's walls against a's
    walls (dilated by ``tolerance``), relative to their score in place. Near 1: the overlap is a
    corridor, a repeated or a symmetric piece and does not pin the transform down."""
    template = (mb == 1) & (ma >= 0)
    if template.sum() == 0:
        return None
    # correlation cost grows with the overlap's size: work on at most ~160 pixels a side
    factor = int(np.ceil(max(ma.shape) / 160))
    if factor > 1:
        template = _max_pool(template, factor)
        ma = np.where(_max_pool(ma == 1, factor), 1, np.where(_max_pool(ma >= 0, factor), 0, -1))
        min_shift = max(2, int(round(min_shift / factor)))
        tolerance = 0  # a pooled cell already spans the tolerance
    rows, cols = np.nonzero(template)
    t = template[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1].astype(np.float32)
    kernel = np.ones((2 * tolerance + 1, 2 * tolerance + 1), np.uint8)
    target = cv2.dilate((ma == 1).astype(np.uint8), kernel).astype(np.float32)
    r0, c0 = rows.min(), cols.min()
    here = float((t * target[r0 : r0 + t.shape[0], c0 : c0 + t.shape[1]]).sum())
    if here <= 0:
        return None
    best = 0.0
    for turn in range(4):
        tt = np.ascontiguousarray(np.rot90(t, turn))
        h, w = tt.shape
        pad = np.pad(target, ((h, h), (w, w)))
        score = cv2.matchTemplate(pad, tt, cv2.TM_CCORR)
        if turn == 0:
            # blank out the shifts near the found placement (at index r0 + h, c0 + w)
            rr, cc = np.ogrid[0 : score.shape[0], 0 : score.shape[1]]
            near = (rr - (r0 + h)) ** 2 + (cc - (c0 + w)) ** 2 < min_shift**2
            score = np.where(near, 0.0, score)
        best = max(best, float(score.max()))
    return best / here


class PairVerifier:
    """Verification of transforms between one pair of maps (b -> a), with the resampled grids
    computed once for the many hypotheses of a pair. Thresholds as in ``verify``; walls within
    ``tolerance`` cells or ``tolerance_m`` metres count as coinciding."""

    def __init__(
        self,
        a: OccupancyMap,
        b: OccupancyMap,
        pixel_size: float | None = None,
        min_inliers: int = MIN_INLIERS,
        min_acceptance: float = MIN_ACCEPTANCE,
        min_overlap_cells: int = 50,
        tolerance: int = 1,
        min_wall_agreement: float = 0.0,
        min_overlap_fraction: float = 0.0,
        max_self_similarity: float = np.inf,
        min_shift: float = 0.75,
        tolerance_m: float = 0.0,
        distinct_wall_agreement: float | None = None,
        distinct_self_similarity: float = 0.7,
    ):
        self.a, self.b = a, b
        self.pixel_size = max(a.resolution, b.resolution) if pixel_size is None else pixel_size
        # a wall may be off by a cell or, on fine grids, by ``tolerance_m`` metres (rasterising
        # a wall in two rotated frames) and still be the same wall
        tolerance = max(tolerance, int(np.ceil(tolerance_m / self.pixel_size - 1e-9)))
        self.ma = resample_matrix(a, self.pixel_size)
        self.mb = resample_matrix(b, self.pixel_size)
        self.a_to_world = pixel_affine(a, self.pixel_size)
        self.b_to_world = pixel_affine(b, self.pixel_size)
        self.known_a, self.known_b = int((self.ma >= 0).sum()), int((self.mb >= 0).sum())
        self.min_inliers, self.min_acceptance = min_inliers, min_acceptance
        self.min_overlap_cells, self.tolerance = min_overlap_cells, tolerance
        self.min_wall_agreement, self.min_overlap_fraction = (
            min_wall_agreement,
            min_overlap_fraction,
        )
        self.max_self_similarity = max_self_similarity
        self.distinct_wall_agreement = distinct_wall_agreement
        self.distinct_self_similarity = distinct_self_similarity
        self.min_shift_px = max(2, int(round(min_shift / self.pixel_size)))

    def wall_agreement_needed(self, similar: float | None, checked: bool) -> float:
        """The share of walls that must land on walls. A distinctive overlap (its walls fit
        nowhere else: self-similarity at most ``distinct_self_similarity``) may meet the lower
        ``distinct_wall_agreement``, because real SLAM maps are noisier than clean renders
        (correct pairs of SLAM maps score 0.92-0.95, transforms 0.5 m or 1 deg off <= 0.7),
        while a generic overlap, such as a bit of corridor, must meet ``min_wall_agreement``.
        Hypotheses screened without the self-similarity check meet the lower bar for now."""
        lower = self.distinct_wall_agreement
        if lower is None or lower >= self.min_wall_agreement:
            return self.min_wall_agreement
        distinct = similar is not None and similar <= self.distinct_self_similarity
        return lower if (distinct or not checked) else self.min_wall_agreement

    def warp(self, transform: Similarity2D) -> np.ndarray:
        """b's resampled occupancy matrix carried onto a's resampled grid."""
        return _warp(self.mb, self.b, transform, self.a_to_world, self.b_to_world, self.ma.shape)

    def verify(
        self,
        transform: Similarity2D | None,
        inliers: int | None,
        check_self_similarity: bool = True,
    ) -> Verdict:
        """The verdict on ``transform`` (b -> a) with ``inliers`` feature inliers (None: a dense
        hypothesis without feature evidence, judged on the maps alone)."""
        if transform is None:
            return Verdict(False, "no transform found", None, 0)
        ma, mb = self.ma, self.warp(transform)
        omega, n = acceptance_index(ma, mb, self.tolerance)
        walls, support = wall_agreement(ma, mb, self.tolerance)
        smaller = min(self.known_a, self.known_b)
        fraction = n / smaller if smaller > 0 else 0.0
        similar = None
        if check_self_similarity and np.isfinite(self.max_self_similarity):
            similar = self_similarity(ma, mb, self.tolerance, self.min_shift_px)

        def verdict(reason: str | None) -> Verdict:
            return Verdict(reason is None, reason, omega, n, walls, fraction, similar, support)

        if inliers is not None and inliers < self.min_inliers:
            return verdict(f"only {inliers} inliers (need {self.min_inliers})")
        if n < self.min_overlap_cells:
            return verdict(
                f"the maps overlap in {n} known cells only (need {self.min_overlap_cells})"
            )
        if omega < self.min_acceptance:
            return verdict(f"acceptance index {omega:.3f} below {self.min_acceptance:.2f}")
        need = self.wall_agreement_needed(similar, check_self_similarity)
        if need > 0 and (walls is None or walls < need):
            shown = "no walls" if walls is None else f"{walls:.0%} of the walls"
            return verdict(f"{shown} coincide after the transform (need {need:.0%})")
        if fraction < self.min_overlap_fraction:
            return verdict(
                f"the maps share {fraction:.0%} of the smaller map "
                f"(need {self.min_overlap_fraction:.0%})"
            )
        limit = self.max_self_similarity
        if similar is not None and similar >= limit:
            return verdict(
                f"ambiguous: the overlap's walls fit elsewhere {similar:.0%} as well "
                f"(corridor, repeated or symmetric structure; need < {limit:.0%})"
            )
        return verdict(None)


def verify(
    a: OccupancyMap,
    b: OccupancyMap,
    transform: Similarity2D | None,
    inliers: int,
    pixel_size: float | None = None,
    min_inliers: int = MIN_INLIERS,
    min_acceptance: float = MIN_ACCEPTANCE,
    min_overlap_cells: int = 50,
    tolerance: int = 1,
    min_wall_agreement: float = 0.0,
    min_overlap_fraction: float = 0.0,
    max_self_similarity: float = np.inf,
    min_shift: float = 0.75,
) -> Verdict:
    """Accept ``transform`` (b -> a) if it has at least ``min_inliers`` inliers, the maps share at
    least ``min_overlap_cells`` known cells after it, omega >= ``min_acceptance`` and at least
    ``min_wall_agreement`` of the walls facing known cells coincide (see ``wall_agreement``;
    0 turns that check off), the shared known cells are at least ``min_overlap_fraction`` of
    the smaller map's known cells, and the overlap's walls fit a's walls at shifts of
    ``min_shift`` metres or more (or a quarter turn) with less than ``max_self_similarity`` of
    their score in place (see ``self_similarity``). The last two are our additions for
    self-similar buildings: a room corner or a corridor piece fits many places equally well.
    Grids are compared on ``pixel_size`` metres (default: the coarser resolution)."""
    return PairVerifier(
        a,
        b,
        pixel_size,
        min_inliers,
        min_acceptance,
        min_overlap_cells,
        tolerance,
        min_wall_agreement,
        min_overlap_fraction,
        max_self_similarity,
        min_shift,
    ).verify(transform, inliers)
