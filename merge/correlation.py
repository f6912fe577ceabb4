"""Dense hypotheses for a pair of maps when features find none: rotation candidates from the
cross-correlation of the maps' wall-orientation histograms (a Hough-spectrum idea, Carpin 2008,
"Fast and accurate map merging for multi-robot systems"), and for each the translation that
lays the most walls of b on walls of a, by FFT cross-correlation. Not in the feature-based
merging paper: a fallback for sparse, self-similar buildings where keypoints are few; every
hypothesis is refined and verified like the feature ones."""

from __future__ import annotations

import cv2
import numpy as np

from fleetslam.merge.estimation import fit_similarity
from fleetslam.merge.occupancy_image import resample_matrix
from fleetslam.merge.result import Similarity2D
from fleetslam.merge.verification import pixel_affine
from fleetslam.slam.occupancy_map import OccupancyMap

BINS = 180  # orientation histogram over [0, pi): 1 degree per bin


def orientation_histogram(walls: np.ndarray) -> np.ndarray:
    """Gradient-magnitude weighted histogram (BINS,) of wall directions mod pi, image frame."""
    f = cv2.GaussianBlur(walls.astype(np.float32), (0, 0), 1.0)
    gx, gy = cv2.Sobel(f, cv2.CV_32F, 1, 0), cv2.Sobel(f, cv2.CV_32F, 0, 1)
    mag, ang = cv2.cartToPolar(gx, gy)
    idx = (np.floor((ang % np.pi) / np.pi * BINS).astype(np.int64)) % BINS
    return np.bincount(idx.ravel(), mag.ravel(), BINS)


def rotation_candidates(wa: np.ndarray, wb: np.ndarray, peaks: int = 4) -> list[float]:
    """Rotations (radians, b's image -> a's image, counter-clockwise in image coordinates with
    rows down) at the ``peaks`` best circular correlations of the orientation histograms, each
    also turned by pi."""
    ha, hb = orientation_histogram(wa), orientation_histogram(wb)
    corr = np.real(np.fft.ifft(np.fft.fft(ha) * np.conj(np.fft.fft(hb))))
    local = (corr >= np.roll(corr, 1)) & (corr >= np.roll(corr, -1))
    order = [i for i in np.argsort(-corr) if local[i]][:peaks]
    out = []
    for i in order:
        # parabolic refinement of the peak
        left, mid, right = corr[(i - 1) % BINS], corr[i], corr[(i + 1) % BINS]
        denom = left - 2 * mid + right
        shift = 0.5 * (left - right) / denom if denom != 0 else 0.0
        theta = (i + shift) * np.pi / BINS
        out += [theta, theta + np.pi]
    return out


def correlate_shift(target: np.ndarray, moving: np.ndarray) -> tuple[np.ndarray, float]:
    """The integer shift (drow, dcol) maximising sum target[x] * moving[x - shift] (FFT, zero
    padded), and that score."""
    h = target.shape[0] + moving.shape[0]
    w = target.shape[1] + moving.shape[1]
    ft = np.fft.rfft2(target, (h, w))
    fm = np.fft.rfft2(moving, (h, w))
    corr = np.fft.irfft2(ft * np.conj(fm), (h, w))
    k = int(np.argmax(corr))
    dr, dc = divmod(k, w)
    # indices past the middle are negative shifts
    dr = dr - h if dr > target.shape[0] else dr
    dc = dc - w if dc > target.shape[1] else dc
    return np.array([dr, dc]), float(corr.ravel()[k])


def dense_hypotheses(
    a: OccupancyMap, b: OccupancyMap, pixel_size: float, peaks: int = 4, tolerance: int = 1
) -> list[tuple[Similarity2D, float]]:
    """Candidate transforms b -> a (metric) with their wall-overlap scores, best first: one per
    rotation candidate, its translation by cross-correlation on a's grid resampled to
    ``pixel_size`` metres."""
    ma, mb = resample_matrix(a, pixel_size), resample_matrix(b, pixel_size)
    wa, wb = ma == 1, mb == 1
    if wa.sum() < 10 or wb.sum() < 10:
        return []
    kernel = np.ones((2 * tolerance + 1, 2 * tolerance + 1), np.uint8)
    target = cv2.dilate(wa.astype(np.uint8), kernel).astype(np.float32)
    to_a, to_b = pixel_affine(a, pixel_size), pixel_affine(b, pixel_size)
    rows, cols = np.nonzero(wb)
    pb_px = np.stack([cols, rows, np.ones_like(rows)], 0).astype(float)
    pb = (to_b @ pb_px)[:2].T  # b's wall centres, b's frame (metres)
    from_a = np.linalg.inv(to_a)
    out = []
    for theta_img in rotation_candidates(wa, wb, peaks):
        # an image rotation with rows down is a metric rotation by -theta (up to the maps' yaw)
        for sign in (1.0, -1.0):
            rot = Similarity2D(0.0, 0.0, sign * theta_img)
            q = (from_a @ np.vstack([rot.apply(pb).T, np.ones(len(pb))]))[:2].T  # (col, row)
            lo = np.floor(q.min(0)).astype(int)
            idx = np.round(q - lo).astype(int)
            canvas = np.zeros((idx[:, 1].max() + 1, idx[:, 0].max() + 1), np.float32)
            canvas[idx[:, 1], idx[:, 0]] = 1.0
            (dr, dc), score = correlate_shift(target, canvas)
            moved = q + np.array([dc, dr]) - lo  # b's walls in a's pixel coordinates
            pa = (to_a @ np.vstack([moved.T, np.ones(len(moved))]))[:2].T
            out.append((fit_similarity(pa, pb, with_scale=False), score))
    out.sort(key=lambda c: -c[1])
    return out
