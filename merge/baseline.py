"""The baseline pair method "baseline": the approach of the widely used ROS multirobot_map_merge
(m-explore map_merge): AKAZE features on the raw grids at their own resolutions, OpenCV's
RANSAC partial-affine estimate in pixels, and acceptance on the stitching confidence
c = inliers / (8 + 0.3 matches) >= 1 only; no common resolution, no map-level verification.
Its maps are composited by taking the most occupied value (``fuse_maps(..., mode="max")``)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from fleetslam.merge.estimation import fit_similarity
from fleetslam.merge.methods import options_of, register_pair_method
from fleetslam.merge.occupancy_image import occupancy_image
from fleetslam.merge.result import PairResult, confidence
from fleetslam.slam.occupancy_map import OccupancyMap


def ros_image(grid: OccupancyMap) -> np.ndarray:
    """The grid as map_merge sees it: nav_msgs values as bytes (free 0, occupied 100, unknown
    -1 = 255)."""
    m = grid.occupancy_matrix()
    return np.where(m == 1, 100, np.where(m == 0, 0, 255)).astype(np.uint8)


@dataclass(frozen=True)
class BaselineOptions:
    """Acceptance at stitching confidence >= ``min_confidence``; ``match_conf`` 0.3 is OpenCV's
    AffineBestOf2NearestMatcher default (nearest < 0.7 x second nearest)."""

    min_confidence: float = 1.0
    match_conf: float = 0.3


@register_pair_method("baseline", BaselineOptions)
def baseline_pair(
    a: OccupancyMap,
    b: OccupancyMap,
    name_a: str = "a",
    name_b: str = "b",
    rng: np.random.Generator | None = None,
    options: BaselineOptions | None = None,
    **given: object,
) -> PairResult:
    """b's frame -> a's frame the map_merge way (see the module docstring), with ``options``
    (default ``BaselineOptions()``) and the ``given`` keywords replacing its fields."""
    o = options_of(BaselineOptions, options, given, "baseline")
    min_confidence, match_conf = o.min_confidence, o.match_conf
    t0 = time.perf_counter()
    if rng is not None:
        cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    result = PairResult(name_a, name_b, None, method="baseline")
    akaze = cv2.AKAZE_create()
    ia, ib = ros_image(a), ros_image(b)
    ka, da = akaze.detectAndCompute(ia, None)
    kb, db = akaze.detectAndCompute(ib, None)
    t1 = time.perf_counter()
    result.t_detection = t1 - t0
    result.keypoints_a, result.keypoints_b = len(ka), len(kb)

    def finish(reason: str | None) -> PairResult:
        result.accepted, result.reason = reason is None, reason
        result.seconds = time.perf_counter() - t0
        return result

    if da is None or db is None or len(ka) < 2 or len(kb) < 2:
        return finish(f"too few keypoints ({len(ka)} in {name_a}, {len(kb)} in {name_b})")
    knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(db, da, k=2)
    # OpenCV stitching's BestOf2NearestMatcher: keep m0 when d0 < (1 - match_conf) d1
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < (1 - match_conf) * m[1].distance]
    result.matches = len(good)
    result.t_matching = time.perf_counter() - t1
    if len(good) < 3:
        return finish(f"only {len(good)} matches")
    src = np.float32([kb[m.queryIdx].pt for m in good])
    dst = np.float32([ka[m.trainIdx].pt for m in good])
    t2 = time.perf_counter()
    affine, mask = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC)
    result.t_estimation = time.perf_counter() - t2
    if affine is None or not np.isfinite(affine).all() or abs(np.linalg.det(affine[:, :2])) < 1e-9:
        return finish("no transform found")
    inl = mask.ravel().astype(bool)
    result.inliers = int(inl.sum())
    result.confidence = confidence(result.inliers, result.matches)
    # the pixel transform as a metric one: map b's corners through it
    pa_img, pb_img = occupancy_image(a, pad=0), occupancy_image(b, pad=0)
    h, w = b.shape
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], float)
    moved = corners @ affine[:, :2].T + affine[:, 2]
    result.transform = fit_similarity(
        pa_img.pixel_to_world(moved), pb_img.pixel_to_world(corners), with_scale=True
    )
    result.inlier_points_a = pa_img.pixel_to_world(dst[inl])
    result.inlier_points_b = pb_img.pixel_to_world(src[inl])
    if result.confidence < min_confidence:
        return finish(f"confidence {result.confidence:.2f} below {min_confidence:.2f}")
    return finish(None)
