"""Robust estimation (feature-based merging paper, 4.6 / Algorithm 1) and the Similarity2D
algebra: known transforms recovered from synthetic correspondences with outliers."""

import numpy as np
import pytest

from fleetslam.merge.estimation import SampleConsensus, fit_similarity, required_trials
from fleetslam.merge.result import Similarity2D
from fleetslam.slam.errors import FleetslamError


def correspondences(rng, truth, n=150, outliers=0.6, noise=0.01):
    pb = rng.uniform(-10, 10, (n, 2))
    pa = truth.apply(pb) + rng.normal(0, noise, (n, 2))
    bad = rng.random(n) < outliers
    pa[bad] = rng.uniform(-12, 12, (bad.sum(), 2))
    return pa, pb, ~bad


@pytest.mark.parametrize("estimator", ["msac", "ransac"])
@pytest.mark.parametrize("model,scale", [("rigid", 1.0), ("similarity", 1.7)])
def test_sample_consensus_recovers_transform_among_outliers(estimator, model, scale):
    for seed in range(5):
        rng = np.random.default_rng(seed)
        truth = Similarity2D(*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi), scale)
        pa, pb, good = correspondences(rng, truth)
        est = SampleConsensus(estimator, model, threshold=0.05).estimate(pa, pb, rng)
        t = est.transform
        assert abs(np.angle(np.exp(1j * (t.theta - truth.theta)))) < np.radians(0.1)
        assert np.hypot(t.x - truth.x, t.y - truth.y) < 0.02
        assert abs(t.scale - scale) < 1e-2
        # every true correspondence found, (almost) no outlier taken
        assert est.inliers[good].all()
        assert est.inliers[~good].sum() <= 2


def test_rigid_model_keeps_unit_scale_and_adapts_trials():
    rng = np.random.default_rng(1)
    truth = Similarity2D(1.0, 2.0, 0.4)
    pa, pb, _ = correspondences(rng, truth, outliers=0.0)
    est = SampleConsensus("msac", "rigid", 0.05, max_trials=1000).estimate(pa, pb, rng)
    assert est.transform.scale == 1.0
    assert est.trials <= 100  # all inliers: one batch is enough at 99 % confidence
    assert required_trials(0.5, 0.99) == pytest.approx(np.log(0.01) / np.log(0.75))


def test_estimation_gives_up_cleanly():
    rng = np.random.default_rng(0)
    est = SampleConsensus().estimate(np.zeros((1, 2)), np.zeros((1, 2)), rng)
    assert est.transform is None and est.inlier_count == 0
    with pytest.raises(FleetslamError):
        SampleConsensus(estimator="lmeds")
    with pytest.raises(FleetslamError):
        SampleConsensus(model="affine")


def test_least_squares_fit_is_exact_on_noise_free_points():
    rng = np.random.default_rng(2)
    truth = Similarity2D(-3.0, 0.5, 2.9, 0.8)
    pb = rng.uniform(-1, 1, (5, 2))
    fit = fit_similarity(truth.apply(pb), pb, with_scale=True)
    assert np.allclose(fit.matrix(), truth.matrix())


def test_similarity_compose_inverse_identity():
    rng = np.random.default_rng(3)
    for _ in range(20):
        t = Similarity2D(*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi), rng.uniform(0.3, 3))
        u = Similarity2D(*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi), rng.uniform(0.3, 3))
        assert np.allclose(t.compose(t.inverse()).matrix(), np.eye(3))
        assert np.allclose(t.inverse().compose(t).matrix(), np.eye(3))
        p = rng.uniform(-3, 3, (7, 2))
        assert np.allclose(t.compose(u).apply(p), t.apply(u.apply(p)))
        assert np.allclose(Similarity2D.from_matrix(t.matrix()).matrix(), t.matrix())


def test_collapsed_correspondences_give_no_similarity():
    """All of b's points on one spot: the scale would be 0, which is no model (not a crash)."""
    rng = np.random.default_rng(2)
    pa = rng.uniform(-5, 5, (20, 2))
    pb = np.repeat([[1.0, 2.0]], 20, axis=0)
    est = SampleConsensus("msac", "similarity", threshold=0.05).estimate(pa, pb, rng)
    assert est.transform is None
