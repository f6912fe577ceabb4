"""The ROS m-explore ``map_merge`` approach as a fleetslam merge plugin: AKAZE features on each
grid at its own resolution, OpenCV's RANSAC partial-affine estimate in pixels, accepted on the
stitching confidence inliers / (8 + 0.3 matches) >= 1 alone (no map-level verification).

The plugin protocol: ``pair(a, b, *, rng, **options) -> PairEstimate`` whose transform maps b's
map frame into a's (p_a = s R(theta) p_b + t; metres, radians), or None with the reason.
"""

from __future__ import annotations

import cv2
import numpy as np

from fleetslam import OccupancyMap, PairEstimate, Similarity2D


def pair(
    a: OccupancyMap,
    b: OccupancyMap,
    *,
    rng: np.random.Generator,
    min_confidence: float = 1.0,
    match_conf: float = 0.3,
) -> PairEstimate:
    """b's map frame -> a's; ``match_conf`` as OpenCV's BestOf2NearestMatcher (0.3)."""
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    akaze = cv2.AKAZE_create()
    ka, da = akaze.detectAndCompute(_image(a), None)
    kb, db = akaze.detectAndCompute(_image(b), None)
    if da is None or db is None or len(ka) < 2 or len(kb) < 2:
        return PairEstimate(None, reason=f"too few keypoints ({len(ka)} and {len(kb)})")
    knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(db, da, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < (1 - match_conf) * m[1].distance]
    if len(good) < 3:
        return PairEstimate(None, reason=f"only {len(good)} matches")
    src = np.float32([kb[m.queryIdx].pt for m in good])
    dst = np.float32([ka[m.trainIdx].pt for m in good])
    affine, mask = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC)
    if affine is None or not np.isfinite(affine).all():
        return PairEstimate(None, reason="no transform found")
    confidence = float(mask.sum()) / (8 + 0.3 * len(good))
    if confidence < min_confidence:
        return PairEstimate(None, confidence, f"confidence {confidence:.2f} < {min_confidence}")
    pixels = np.vstack([affine, [0.0, 0.0, 1.0]])
    metric = _pixel_to_map(a) @ pixels @ np.linalg.inv(_pixel_to_map(b))
    return PairEstimate(Similarity2D.from_matrix(metric), confidence)


def _image(grid: OccupancyMap) -> np.ndarray:
    """The grid as map_merge sees it: free 0, occupied 100, unknown 255."""
    m = grid.occupancy_matrix()
    return np.where(m == 1, 100, np.where(m == 0, 0, 255)).astype(np.uint8)


def _pixel_to_map(grid: OccupancyMap) -> np.ndarray:
    """3x3 matrix from pixel coordinates (column, row; centres at integers, row 0 the top) to
    the map frame (metres)."""
    res, h = grid.resolution, grid.shape[0]
    local = np.array([[res, 0.0, 0.5 * res], [0.0, -res, (h - 0.5) * res], [0.0, 0.0, 1.0]])
    x, y, yaw = grid.origin
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]]) @ local
