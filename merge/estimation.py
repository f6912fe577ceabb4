"""Robust estimation of a rigid or similarity transform from 2D point correspondences
(feature-based merging paper, section 4.6 and Algorithm 1): MSAC (truncated quadratic score,
Torr & Zisserman) or RANSAC (inlier count) over 2-point minimal samples, with an adaptive trial
count for a target confidence, then a least-squares refit on the inliers.

Points are metric (metres) in each map's frame; the model maps b's points onto a's:
p_a = s * R(theta) * p_b + t, with s = 1 for the rigid model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fleetslam.merge.result import Similarity2D
from fleetslam.slam.registry import Registry, one_of

MODELS = ("rigid", "similarity")  # a fixed choice of the mathematics, not a plug-in


@dataclass
class Estimate:
    """The best transform (b -> a), its inlier mask over the correspondences and its score."""

    transform: Similarity2D | None
    inliers: np.ndarray
    score: float
    trials: int

    @property
    def inlier_count(self) -> int:
        return int(self.inliers.sum())


def fit_similarity(pa: np.ndarray, pb: np.ndarray, with_scale: bool) -> Similarity2D:
    """Least-squares p_a = s R p_b + t (Umeyama 1991) over (N, 2) point sets, N >= 2."""
    ca, cb = pa.mean(0), pb.mean(0)
    qa, qb = pa - ca, pb - cb
    # 2D closed form: the rotation angle maximises sum qa . R qb
    sxx = np.sum(qb[:, 0] * qa[:, 0] + qb[:, 1] * qa[:, 1])
    sxy = np.sum(qb[:, 0] * qa[:, 1] - qb[:, 1] * qa[:, 0])
    theta = float(np.arctan2(sxy, sxx))
    var_b = float(np.sum(qb**2))
    scale = float(np.hypot(sxx, sxy) / var_b) if with_scale and var_b > 0 else 1.0
    c, s = np.cos(theta), np.sin(theta)
    t = ca - scale * np.array([c * cb[0] - s * cb[1], s * cb[0] + c * cb[1]])
    return Similarity2D(float(t[0]), float(t[1]), theta, scale)


def _minimal_hypotheses(pa, pb, idx, with_scale):
    """Vectorised 2-point hypotheses for index pairs idx (K, 2): arrays theta, scale, tx, ty."""
    da = pa[idx[:, 1]] - pa[idx[:, 0]]
    db = pb[idx[:, 1]] - pb[idx[:, 0]]
    theta = np.arctan2(da[:, 1], da[:, 0]) - np.arctan2(db[:, 1], db[:, 0])
    la, lb = np.hypot(da[:, 0], da[:, 1]), np.hypot(db[:, 0], db[:, 1])
    scale = la / np.maximum(lb, 1e-12) if with_scale else np.ones(len(idx))
    c, s = np.cos(theta) * scale, np.sin(theta) * scale
    # through the midpoints, which averages the two points' residuals
    ma, mb = 0.5 * (pa[idx[:, 0]] + pa[idx[:, 1]]), 0.5 * (pb[idx[:, 0]] + pb[idx[:, 1]])
    tx = ma[:, 0] - (c * mb[:, 0] - s * mb[:, 1])
    ty = ma[:, 1] - (s * mb[:, 0] + c * mb[:, 1])
    valid = (lb > 1e-9) & (la > 1e-9)
    return c, s, tx, ty, valid


def _squared_residuals(pa, pb, c, s, tx, ty):
    """(K, N) squared distances between a's points and each hypothesis' image of b's."""
    x = c[:, None] * pb[None, :, 0] - s[:, None] * pb[None, :, 1] + tx[:, None]
    y = s[:, None] * pb[None, :, 0] + c[:, None] * pb[None, :, 1] + ty[:, None]
    return (x - pa[None, :, 0]) ** 2 + (y - pa[None, :, 1]) ** 2


def msac_cost(r2: np.ndarray, threshold: float) -> np.ndarray:
    """MSAC: sum over correspondences of min(r^2, T^2) (lower is better)."""
    return np.minimum(r2, threshold**2).sum(-1)


def ransac_cost(r2: np.ndarray, threshold: float) -> np.ndarray:
    """RANSAC: minus the number of correspondences with r < T (lower is better)."""
    return -(r2 < threshold**2).sum(-1).astype(float)


ESTIMATORS: Registry[Callable[[np.ndarray, float], np.ndarray]] = Registry("estimator")


def register_estimator(name: str, cost: Callable) -> None:
    """Add a sample-consensus cost ``cost(r2 (K, N), threshold) -> (K,)`` under ``name``."""
    ESTIMATORS.add(name, cost)


register_estimator("msac", msac_cost)
register_estimator("ransac", ransac_cost)


def required_trials(inlier_ratio: float, confidence: float, sample_size: int = 2) -> float:
    """Trials needed to draw one all-inlier sample with probability ``confidence``."""
    w = inlier_ratio**sample_size
    if w <= 0:
        return np.inf
    if w >= 1:
        return 1.0
    return np.log(1.0 - confidence) / np.log(1.0 - w)


class SampleConsensus:
    """MSAC or RANSAC over 2-point rigid / similarity hypotheses (paper Algorithm 1), adaptive
    in the number of trials (at most ``max_trials``) for the given ``confidence``."""

    def __init__(
        self,
        estimator: str = "msac",
        model: str = "rigid",
        threshold: float = 0.1,
        max_trials: int = 1000,
        confidence: float = 0.99,
        refits: int = 3,
        batch: int = 100,
    ):
        self.cost = ESTIMATORS.lookup(estimator)
        self.with_scale = one_of(model, MODELS, "model") == "similarity"
        self.threshold, self.max_trials, self.confidence = threshold, max_trials, confidence
        self.refits, self.batch = refits, batch

    def estimate(self, pa: np.ndarray, pb: np.ndarray, rng: np.random.Generator) -> Estimate:
        """Best transform b -> a for correspondences pa[i] <-> pb[i] (metres)."""
        pa, pb = np.asarray(pa, float).reshape(-1, 2), np.asarray(pb, float).reshape(-1, 2)
        n = len(pa)
        none = Estimate(None, np.zeros(n, bool), np.inf, 0)
        if n < 2:
            return none
        best_cost, best, trials, needed = np.inf, None, 0, float(self.max_trials)
        t2 = self.threshold**2
        while trials < min(needed, self.max_trials):
            k = int(min(self.batch, self.max_trials - trials))
            i = rng.integers(0, n, size=k)
            j = (i + rng.integers(1, n, size=k)) % n  # a second, different index
            c, s, tx, ty, valid = _minimal_hypotheses(pa, pb, np.stack([i, j], 1), self.with_scale)
            trials += k
            if not valid.any():
                continue
            c, s, tx, ty = c[valid], s[valid], tx[valid], ty[valid]
            r2 = _squared_residuals(pa, pb, c, s, tx, ty)
            cost = self.cost(r2, self.threshold)
            h = int(np.argmin(cost))
            if cost[h] < best_cost:
                best_cost, best = cost[h], r2[h] < t2
                needed = required_trials(best.sum() / n, self.confidence)
        if best is None or best.sum() < 2:
            return Estimate(None, np.zeros(n, bool), np.inf, trials)
        inliers, transform = best, None
        for _ in range(self.refits):
            transform = fit_similarity(pa[inliers], pb[inliers], self.with_scale)
            r2 = np.sum((transform.apply(pb) - pa) ** 2, 1)
            new = r2 < t2
            if new.sum() < 2 or np.array_equal(new, inliers):
                break
            inliers = new
        if not (np.isfinite(transform.scale) and transform.scale > 0):
            # inliers collapsed onto one point: the similarity is degenerate, not a model
            return Estimate(None, np.zeros(n, bool), np.inf, trials)
        r2 = np.sum((transform.apply(pb) - pa) ** 2, 1)
        return Estimate(transform, r2 < t2, float(self.cost(r2[None], self.threshold)[0]), trials)
