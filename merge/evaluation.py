"""Ground-truth evaluation of map merges: pure functions used by tests, the runner and sweeps.

The measures are those of the papers behind fleetslam:

- rotation and translation error of an estimated map-to-map transform against the true one;
- inlier precision (#inliers / #correspondences), inlier cardinality (#inliers) and keypoint
  detectability (#keypoints), the cooperative SLAM paper (Sunil et al., ICMERR 2022, II.B);
- the average time t_detection + t_description + t_matching + t_MSAC (that paper, eq. 4) and the
  rotation RMSE over N Monte Carlo runs (that paper, eq. 3);
- pixel coverage: occupied pixels unique to each source and overlapping (histogram map fusion
  paper, Tables I-II).

Transforms are ``merge.result.Similarity2D``: p_target = scale * R(theta) * p_source + (x, y).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from fleetslam.merge.result import PairResult, Similarity2D
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.se2 import wrap_angle


@dataclass(frozen=True)
class TransformError:
    """Errors of an estimated transform against the truth.

    ``rotation_deg``: |wrap(theta_est - theta_true)| in degrees. ``translation_m``: distance in
    the target frame (metres) between where the estimate and the truth put the evaluation point
    (by default the source map's centre: that is where a rotation error shows up as
    displacement of the map, so it is the error that matters for a merged map).
    ``parameter_m``: |(x, y)_est - (x, y)_true|, the plain difference of the translation
    parameters, which depends on where the source frame's origin lies (a small rotation error
    about a far origin gives a large parameter error). ``scale_ratio``: scale_est / scale_true.
    """

    rotation_deg: float
    translation_m: float
    parameter_m: float
    scale_ratio: float


def rotation_error_deg(estimate: Similarity2D, truth: Similarity2D) -> float:
    """Absolute rotation error in degrees, wrapped to [0, 180]."""
    return float(abs(np.degrees(wrap_angle(estimate.theta - truth.theta))))


def translation_error_m(estimate: Similarity2D, truth: Similarity2D, at=(0.0, 0.0)) -> float:
    """Distance (metres, target frame) between the images of the source-frame point ``at``
    (metres) under the estimate and under the truth."""
    p = np.asarray(at, float).reshape(1, 2)
    return float(np.linalg.norm(estimate.apply(p) - truth.apply(p)))


def map_centre(grid: OccupancyMap) -> np.ndarray:
    """Centre (x, y) of a map's raster in its own frame (metres)."""
    h, w = grid.shape
    return grid.cell_to_world([(h - 1) / 2.0], [(w - 1) / 2.0]).reshape(2)


def transform_error(
    estimate: Similarity2D, truth: Similarity2D, source: OccupancyMap | None = None, at=None
) -> TransformError:
    """All errors of ``estimate`` against ``truth``; the translation error is measured at ``at``
    (source frame, metres), else at the centre of ``source``, else at the source origin."""
    if at is None:
        at = map_centre(source) if source is not None else (0.0, 0.0)
    return TransformError(
        rotation_deg=rotation_error_deg(estimate, truth),
        translation_m=translation_error_m(estimate, truth, at),
        parameter_m=float(np.hypot(estimate.x - truth.x, estimate.y - truth.y)),
        scale_ratio=float(estimate.scale / truth.scale),
    )


def displacement_error_m(
    estimate: Similarity2D, truth: Similarity2D, points
) -> tuple[float, float]:
    """(mean, max) distance in metres (target frame) between where the estimate and the truth
    put the source-frame ``points`` (N, 2), e.g. the source map's occupied cells: the error of a
    merged map as a whole, which a rotation error alone does not give (one degree moves a wall
    10 m away by 17 cm and one 1 m away by 2 cm)."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) == 0:
        raise ValueError("displacement error needs at least one point")
    d = np.linalg.norm(estimate.apply(pts) - truth.apply(pts), axis=1)
    return float(d.mean()), float(d.max())


def rotation_from_matrix(m) -> float:
    """The rotation theta = atan2(lambda sin theta, lambda cos theta) of a 2x2/2x3/3x3 similarity
    matrix, independent of its scale lambda (cooperative SLAM paper, eq. 3), radians."""
    m = np.asarray(m, float)
    return float(np.arctan2(m[1, 0], m[0, 0]))


def rotation_rmse_deg(estimated_theta: Iterable[float], true_theta: float) -> float:
    """Rotation RMSE over N Monte Carlo runs, sqrt(1/N sum (theta_n - theta)^2), in degrees, with
    each difference wrapped to [-180, 180) (cooperative SLAM paper, II.B.2). Inputs in radians."""
    est = np.asarray(list(estimated_theta), float)
    if est.size == 0:
        raise ValueError("rotation RMSE needs at least one run")
    d = np.degrees(wrap_angle(est - true_theta))
    return float(np.sqrt(np.mean(d**2)))


def inlier_precision(inliers: int, correspondences: int) -> float:
    """#inliers / #correspondences (putative matches); 0 when there are no correspondences."""
    if correspondences < 0 or inliers < 0 or inliers > correspondences:
        raise ValueError("need 0 <= inliers <= correspondences")
    return float(inliers) / correspondences if correspondences else 0.0


def inlier_cardinality(inliers) -> int:
    """#inliers, from a count, a boolean inlier mask or an index array."""
    a = np.asarray(inliers)
    if a.ndim == 0:
        return int(a)
    return int(a.sum()) if a.dtype == bool else int(a.shape[0])


def keypoint_detectability(keypoints) -> int:
    """#keypoints detected (a count or a sequence of keypoints)."""
    return int(keypoints) if np.isscalar(keypoints) else len(keypoints)


def pipeline_seconds(pair: PairResult) -> float:
    """t_detection + t_description + t_matching + t_MSAC of one pair (cooperative SLAM paper,
    eq. 4), seconds; ``t_estimation`` holds the MSAC (or RANSAC) time."""
    return float(pair.t_detection + pair.t_description + pair.t_matching + pair.t_estimation)


def average_time(pairs: Iterable[PairResult]) -> float:
    """Mean over runs of t_detection + t_description + t_matching + t_MSAC (eq. 4), seconds."""
    t = [pipeline_seconds(p) for p in pairs]
    if not t:
        raise ValueError("average time needs at least one run")
    return float(np.mean(t))


@dataclass(frozen=True)
class PixelCoverage:
    """Occupied-pixel coverage of two fused maps (histogram map fusion paper, Tables I-II):
    pixels occupied only in ``a``, only in ``b``, in both, and their total; fractions of the
    total."""

    only_a: int
    only_b: int
    overlap: int
    total: int

    @property
    def fractions(self) -> tuple[float, float, float]:
        """(only_a, only_b, overlap) as fractions of the total (0 when empty)."""
        if self.total == 0:
            return 0.0, 0.0, 0.0
        return self.only_a / self.total, self.only_b / self.total, self.overlap / self.total


def occupied_pixels(
    grid: OccupancyMap, to_frame: Similarity2D, frame_origin, resolution: float
) -> set[tuple[int, int]]:
    """The set of integer pixels (i, j) of a raster with lower-left corner ``frame_origin``
    (x, y metres) and ``resolution`` (metres per pixel) in the target frame that hold the centre
    of an occupied cell of ``grid`` placed by ``to_frame`` (grid frame -> target frame)."""
    rows, cols = np.nonzero(grid.occupied)
    if rows.size == 0:
        return set()
    pts = to_frame.apply(grid.cell_to_world(rows, cols).reshape(-1, 2))
    ij = np.floor((pts - np.asarray(frame_origin, float)[:2]) / resolution).astype(np.int64)
    return set(map(tuple, np.unique(ij, axis=0).tolist()))


def pixel_coverage(
    a: OccupancyMap,
    b: OccupancyMap,
    b_to_a: Similarity2D,
    resolution: float | None = None,
    tolerance: int = 0,
) -> PixelCoverage:
    """Pixel coverage of ``a`` and ``b`` fused with ``b_to_a`` (b's frame -> a's frame), on a
    raster anchored at a's origin at ``resolution`` (default a's; with a's origin yaw 0 its pixels
    are a's cells). A finer map is counted at the raster's pixels, so counts compare like with
    like. ``tolerance`` (pixels, Chebyshev): an occupied pixel counts as only-a (only-b) when no
    occupied pixel of the other map lies within it; the overlap is the rest of the union. With 0
    (the paper's exact count) a one-pixel wall half a cell off falls beside its twin."""
    res = a.resolution if resolution is None else float(resolution)
    pa = occupied_pixels(a, Similarity2D(), a.origin[:2], res)
    pb = occupied_pixels(b, b_to_a, a.origin[:2], res)
    offsets = [
        (di, dj)
        for di in range(-tolerance, tolerance + 1)
        for dj in range(-tolerance, tolerance + 1)
    ]

    def alone(pixels, other):
        return sum(all((i + di, j + dj) not in other for di, dj in offsets) for i, j in pixels)

    only_a, only_b, total = alone(pa, pb), alone(pb, pa), len(pa | pb)
    return PixelCoverage(only_a, only_b, total - only_a - only_b, total)


def occupied_iou(
    estimate: OccupancyMap, truth: OccupancyMap, estimate_to_truth: Similarity2D | None = None
) -> float:
    """Intersection over union of the occupied pixels of ``estimate`` (placed in the truth's
    frame by ``estimate_to_truth``, default identity) and of ``truth``, on the truth's raster."""
    c = pixel_coverage(truth, estimate, estimate_to_truth or Similarity2D())
    return c.overlap / c.total if c.total else 0.0
