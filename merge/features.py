"""Keypoint detectors, descriptors and matching for occupancy images (feature-based merging
paper, sections 4.2-4.4): KAZE keypoints (nonlinear diffusion scale space) described by SIFT by
default, as the paper does, with AKAZE, SIFT and ORB as alternatives, and SuperPoint trained on
the simulator's floor plans (merge.superpoint; needs the optional torch). Two registries
(slam.registry) by name; each factory turns plain options into an OpenCV object (or, for
superpoint, an object with the same detect and compute calls)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.registry import Registry

DETECTORS: Registry[Callable[[], cv2.Feature2D]] = Registry("detector")


@dataclass(frozen=True)
class Descriptor:
    """A descriptor: ``factory() -> cv2.Feature2D`` and the OpenCV norm its vectors match by."""

    factory: Callable[[], cv2.Feature2D]
    norm: int


DESCRIPTORS: Registry[Descriptor] = Registry("descriptor")


def register_detector(name: str):
    """Decorator adding a detector factory ``() -> cv2.Feature2D`` under ``name``."""
    return DETECTORS.register(name)


def register_descriptor(name: str, norm: int):
    """Decorator adding a descriptor factory under ``name``, matched with OpenCV ``norm``."""

    def add(factory):
        DESCRIPTORS.add(name, Descriptor(factory, norm))
        return factory

    return add


def check_combination(detector: str, descriptor: str) -> None:
    """Refuse a detector and descriptor pair that cannot work (FleetslamError): both must be
    registered, and AKAZE descriptors need AKAZE's own keypoints (their class_id and size);
    SuperPoint's descriptors come from the same network pass as its keypoints, so they need
    them (its keypoints may be described by others, e.g. SIFT); both need torch (one line
    saying how to install it)."""
    DETECTORS.lookup(detector)
    DESCRIPTORS.lookup(descriptor)
    if descriptor == "akaze" and detector != "akaze":
        raise FleetslamError(
            "the akaze descriptor needs akaze keypoints: choose the akaze detector"
        )
    if descriptor == "superpoint" and detector != "superpoint":
        raise FleetslamError(
            "the superpoint descriptor needs superpoint keypoints (one network pass gives "
            "both): choose the superpoint detector"
        )
    if "superpoint" in (detector, descriptor):
        from fleetslam.merge.superpoint import require_torch

        require_torch()


@register_detector("kaze")
def _kaze_detector():
    return cv2.KAZE_create(threshold=0.001, nOctaves=3, nOctaveLayers=4)


@register_detector("akaze")
def _akaze_detector():
    return cv2.AKAZE_create(threshold=0.001)


@register_detector("sift")
def _sift_detector():
    return cv2.SIFT_create()


@register_detector("orb")
def _orb_detector():
    return cv2.ORB_create(nfeatures=2000)


@register_detector("superpoint")
def _superpoint_detector():
    from fleetslam.merge.superpoint import SuperPointFeature2D  # torch only when chosen

    return SuperPointFeature2D()


@register_descriptor("sift", cv2.NORM_L2)
def _sift_descriptor():
    return cv2.SIFT_create()


@register_descriptor("kaze", cv2.NORM_L2)
def _kaze_descriptor():
    return cv2.KAZE_create()


@register_descriptor("orb", cv2.NORM_HAMMING)
def _orb_descriptor():
    return cv2.ORB_create()


@register_descriptor("akaze", cv2.NORM_HAMMING)
def _akaze_descriptor():
    return cv2.AKAZE_create()


@register_descriptor("superpoint", cv2.NORM_L2)
def _superpoint_descriptor():
    # unused: FeatureExtractor describes with the detector object itself when the names match
    return _superpoint_detector()


@dataclass
class Features:
    """Keypoint positions (N, 2) in OpenCV pixel coordinates (x=col, y=row) and descriptors."""

    points: np.ndarray
    descriptors: np.ndarray | None
    t_detection: float = 0.0
    t_description: float = 0.0

    def __len__(self) -> int:
        return len(self.points)


class FeatureExtractor:
    """Detects keypoints with one registered detector and describes them with one registered
    descriptor (paper 4.2-4.3: KAZE detection, SIFT description)."""

    def __init__(self, detector: str = "kaze", descriptor: str = "sift", mask_border: int = 0):
        check_combination(detector, descriptor)
        self.detector_name, self.descriptor_name = detector, descriptor
        self.detector = DETECTORS.lookup(detector)()
        kind = DESCRIPTORS.lookup(descriptor)
        self.descriptor = self.detector if detector == descriptor else kind.factory()
        self.norm = kind.norm

    def extract(self, image: np.ndarray, mask: np.ndarray | None = None) -> Features:
        """Features of a uint8 image; ``mask`` (uint8, nonzero = allowed) limits detection."""
        import time

        t0 = time.perf_counter()
        keypoints = self.detector.detect(image, mask)
        t1 = time.perf_counter()
        if self.descriptor_name == "sift" and self.detector_name != "sift":
            # KAZE's detect leaves every angle 0 (its compute assigns them) and SIFT's compute
            # trusts the given angle, so orientations are assigned here, as SIFT does.
            keypoints = assign_orientations(image, keypoints)
        if keypoints:
            keypoints, desc = self.descriptor.compute(image, keypoints)
        else:
            desc = None
        t2 = time.perf_counter()
        pts = np.array([kp.pt for kp in keypoints], float).reshape(-1, 2)
        if desc is None or len(keypoints) == 0:
            pts, desc = np.zeros((0, 2)), None
        return Features(pts, desc, t1 - t0, t2 - t1)


def assign_orientations(
    image: np.ndarray, keypoints, peak_ratio: float = 0.8, bins: int = 36
) -> list[cv2.KeyPoint]:
    """Keypoints with dominant gradient orientations (Lowe 2004, section 5): a 36-bin histogram
    of gradient directions weighted by magnitude and a Gaussian of 1.5 keypoint scales; one
    keypoint per peak within ``peak_ratio`` of the highest. ``octave`` is reset to 0 because
    SIFT's compute unpacks it as its own pyramid index, which other detectors fill differently;
    the descriptor then reads the base image at the keypoint's own size. Angles in degrees in
    OpenCV's convention (the direction of the gradient with rows pointing down, which is
    360 minus SIFT's internal angle with rows flipped)."""
    if not keypoints:
        return []
    f = cv2.GaussianBlur(image.astype(np.float32), (0, 0), 1.0)
    gx, gy = cv2.Sobel(f, cv2.CV_32F, 1, 0), cv2.Sobel(f, cv2.CV_32F, 0, 1)
    mag, ang = cv2.cartToPolar(gx, gy)  # ang in radians in [0, 2 pi), rows pointing down
    h, w = image.shape
    pts = np.array([kp.pt for kp in keypoints], float)
    sigma = 1.5 * np.maximum(np.array([kp.size for kp in keypoints]) / 2.0, 1.0)
    radius = np.clip(np.round(3 * sigma), 2, 24).astype(int)
    hist = np.zeros((len(pts), bins))
    for r in np.unique(radius):  # one patch size per radius: vectorised over its keypoints
        sel = np.nonzero(radius == r)[0]
        off = np.arange(-r, r + 1)
        xx = np.round(pts[sel, 0]).astype(int)[:, None, None] + off[None, None, :]
        yy = np.round(pts[sel, 1]).astype(int)[:, None, None] + off[None, :, None]
        inside = (xx >= 0) & (xx < w) & (yy >= 0) & (yy < h)
        xc, yc = np.clip(xx, 0, w - 1), np.clip(yy, 0, h - 1)
        d2 = (xx - pts[sel, 0, None, None]) ** 2 + (yy - pts[sel, 1, None, None]) ** 2
        weight = np.exp(-d2 / (2 * sigma[sel, None, None] ** 2)) * inside
        idx = (np.floor(ang[yc, xc] * bins / (2 * np.pi)).astype(np.int64)) % bins
        flat = (np.arange(len(sel))[:, None, None] * bins + idx).ravel()
        votes = (mag[yc, xc] * weight).ravel()
        hist[sel] = np.bincount(flat, votes, len(sel) * bins).reshape(len(sel), bins)
    hist = (np.roll(hist, 1, 1) + 2 * hist + np.roll(hist, -1, 1)) / 4.0  # smooth as SIFT does
    left, right = np.roll(hist, 1, 1), np.roll(hist, -1, 1)
    top = hist.max(1, keepdims=True)
    peaks = (hist >= peak_ratio * top) & (hist > left) & (hist >= right) & (top > 0)
    out = []
    for k, i in zip(*np.nonzero(peaks), strict=True):
        # parabolic interpolation of the peak position
        denom = left[k, i] - 2 * hist[k, i] + right[k, i]
        shift = 0.5 * (left[k, i] - right[k, i]) / denom if denom != 0 else 0.0
        direction = (i + 0.5 + shift) * 360.0 / bins
        kp = keypoints[k]
        out.append(
            cv2.KeyPoint(
                kp.pt[0], kp.pt[1], kp.size, direction % 360.0, kp.response, 0, kp.class_id
            )
        )
    return out


def match_features(
    fa: Features, fb: Features, norm: int, ratio: float = 0.8, cross_check: bool = False
) -> np.ndarray:
    """Nearest-neighbour matches (paper 4.4) as index pairs (M, 2) into (fa, fb): Lowe's ratio
    test on the two nearest neighbours of each b descriptor among a's; with ``cross_check`` a
    pair also has to be mutual nearest neighbours."""
    if fa.descriptors is None or fb.descriptors is None or len(fa) < 2 or len(fb) < 1:
        return np.zeros((0, 2), np.int64)
    matcher = cv2.BFMatcher(norm)
    knn = matcher.knnMatch(fb.descriptors, fa.descriptors, k=2)
    pairs = [
        (m[0].trainIdx, m[0].queryIdx)
        for m in knn
        if len(m) == 2 and m[0].distance < ratio * m[1].distance
    ]
    out = np.array(pairs, np.int64).reshape(-1, 2)
    if cross_check and len(out):
        back = matcher.match(fa.descriptors, fb.descriptors)
        nn_b = np.array([m.trainIdx for m in back])
        out = out[nn_b[out[:, 0]] == out[:, 1]]
    return out
