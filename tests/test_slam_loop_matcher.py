"""Wide-window loop matcher: large offsets on synthetic and real scans, ambiguity rejection."""

import numpy as np
import pytest

from fleetslam.scenarios.experiments.loop_protocol import loop_pairs, robustness_trial
from fleetslam.slam import se2
from fleetslam.slam.logs import read_carmen
from fleetslam.slam.loop_matcher import WideWindowMatcher, max_pyramid, render_submap
from tests.slam_loop_world import CORRIDOR, ROOM, scan


def _room_submap(rng):
    ref = np.array([[2.0, 1.5, 0.0], [3.0, 1.5, 0.0], [4.0, 1.5, 0.1], [2.0, 6.8, 0.0]])
    return render_submap(ref, [scan(ROOM, p, noise=0.01, rng=rng) for p in ref], 0.05)


def test_pyramid_cells_bound_their_blocks():
    rng = np.random.default_rng(3)
    values = rng.random((37, 51)).astype(np.float32)
    pyr, pad = max_pyramid(values, 4)
    base = pyr[0]
    for h in range(1, 4):
        s = 1 << h
        y, x = 10, 17
        assert pyr[h][y, x] == base[y : y + s, x : x + s].max()
    assert pyr[0][pad, pad] == round(255 * float(values[0, 0]))


def test_recovers_2m_90deg_offset_in_synthetic_room():
    rng = np.random.default_rng(0)
    grid = _room_submap(rng)
    truth = np.array([3.2, 1.8, 0.4])
    pts = scan(ROOM, truth, noise=0.01, rng=rng)
    initial = se2.compose(truth, [0.0, 0.0, 0.0]) + np.array([1.6, -1.2, np.pi / 2])
    m = WideWindowMatcher(search_xy=3.0, search_theta=np.pi).match(grid, pts, initial)
    err = se2.relative(truth, m.pose)
    assert np.hypot(*err[:2]) < 0.03 and abs(err[2]) < np.deg2rad(0.5)
    assert m.passed and m.score > 0.7


def test_wrong_place_scores_low():
    rng = np.random.default_rng(1)
    grid = _room_submap(rng)
    pts = scan(CORRIDOR, np.array([0.0, 1.0, 0.0]))
    m = WideWindowMatcher(search_xy=3.0).match(grid, pts, np.array([3.0, 1.5, 0.0]))
    assert not m.passed


def test_featureless_corridor_is_ambiguous():
    ref = np.array([[x, 1.0, 0.0] for x in (-3.0, -1.5, 0.0, 1.5, 3.0)])
    grid = render_submap(ref, [scan(CORRIDOR, p, max_range=6.0) for p in ref], 0.05)
    truth = np.array([0.3, 1.0, 0.05])
    pts = scan(CORRIDOR, truth, max_range=6.0)
    m = WideWindowMatcher(search_xy=2.0, search_theta=0.3).match(grid, pts, truth + [1.0, 0, 0])
    assert m.score > 0.7  # it fits ...
    assert m.ambiguity > 0.9 and not m.passed  # ... but equally well elsewhere along the corridor


def test_empty_and_tiny_scans_do_not_match():
    grid = _room_submap(np.random.default_rng(2))
    m = WideWindowMatcher().match(grid, np.zeros((0, 2)), np.zeros(3))
    assert not m.passed and m.score == 0.0


@pytest.fixture
def intel(data_dir):
    log = read_carmen(data_dir / "carmen" / "intel.gfs.log")
    stamps = np.array([s.stamp for s in log.scans])
    poses = np.array([s.odom for s in log.scans])
    scans = []
    for s in log.scans:
        ok = np.isfinite(s.ranges) & (s.ranges < 30.0)
        scans.append(
            np.stack([s.ranges[ok] * np.cos(s.angles[ok]), s.ranges[ok] * np.sin(s.angles[ok])], 1)
        )
    return stamps, poses, scans


def test_real_intel_revisit_from_large_error(intel):
    stamps, poses, scans = intel
    rng = np.random.default_rng(5)
    pairs = loop_pairs(stamps, poses, scans, rng, n_pairs=12)
    assert len(pairs) == 12
    trials = [robustness_trial(p, 2.0, np.deg2rad(90), rng) for p in pairs]
    assert sum(t.success for t in trials) >= 9
    assert not any(t.false_accept for t in trials)


def test_success_rates_on_simulated_revisits():
    from fleetslam.scenarios.experiments.loop_protocol import success_rates
    from tests.slam_loop_world import loop_path

    rng = np.random.default_rng(7)
    lap1 = loop_path(60)
    lap2 = loop_path(60) + [0.0, 0.15, 0.05]  # a second pass, shifted and turned a little
    poses = np.vstack([lap1, lap2])
    stamps = np.arange(len(poses), dtype=float)
    scans = [scan(ROOM, p, noise=0.01, rng=rng) for p in poses]
    pairs = loop_pairs(stamps, poses, scans, rng, n_pairs=6, min_gap_s=30.0)
    assert len(pairs) == 6 and all(abs(p.i - p.j) >= 30 for p in pairs)
    rows = success_rates(pairs, [(0.0, 0.0), (2.0, np.deg2rad(90))], 6, rng)
    assert [r.trials for r in rows] == [6, 6]
    assert rows[0].success == 1.0 and rows[1].success >= 5 / 6
    assert all(r.false_accept == 0.0 for r in rows)


def test_match_covariance_is_large_along_a_corridor():
    from fleetslam.slam.loop_matcher import match_covariance

    ref = np.array([[x, 1.0, 0.0] for x in (-1.5, 0.0, 1.5)])
    grid = render_submap(ref, [scan(CORRIDOR, p, max_range=6.0) for p in ref], 0.05)
    truth = np.array([0.3, 1.0, 0.0])
    cov = match_covariance(grid, scan(CORRIDOR, truth, max_range=6.0), truth)
    assert cov[0, 0] > 25 * cov[1, 1]  # x runs along the corridor, y across it
    room = _room_submap(np.random.default_rng(4))
    pose = np.array([3.2, 1.8, 0.4])
    cov = match_covariance(room, scan(ROOM, pose), pose)
    assert np.sqrt(cov[0, 0]) < 0.05 and np.sqrt(cov[1, 1]) < 0.05 and np.sqrt(cov[2, 2]) < 0.01


def test_likelihood_field_is_the_exact_distance_field_near_the_walls():
    import cv2

    from fleetslam.slam.loop_matcher import render_likelihood_grid

    rng = np.random.default_rng(8)
    pts = scan(ROOM, np.array([3.2, 1.8, 0.4]), noise=0.01, rng=rng)
    grid = render_likelihood_grid(pts, 0.05)
    # the same cells by an exact Euclidean distance transform
    lo = np.asarray(grid.origin)
    ix, iy = ((pts - lo) / 0.05).astype(int).T
    free = np.full(grid.values.shape, 255, np.uint8)
    free[iy, ix] = 0
    d = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    exact = np.exp(-0.5 * d**2)
    near = d <= 4.0  # four sigmas (one cell each); beyond, the field is 0 (exp(-8) before)
    np.testing.assert_allclose(grid.values[near], exact[near], atol=1e-6)
    assert grid.values[~near].max() <= np.exp(-8.0) and exact[~near].max() <= np.exp(-8.0)


def test_prepared_grid_and_early_exits_change_no_result():
    rng = np.random.default_rng(0)
    grid = _room_submap(rng)
    truth = np.array([3.2, 1.8, 0.4])
    pts = scan(ROOM, truth, noise=0.01, rng=rng)
    initial = truth + np.array([0.6, -0.4, 0.2])
    plain = WideWindowMatcher(search_xy=1.0, search_theta=0.5)
    fast = WideWindowMatcher(
        search_xy=1.0, search_theta=0.5, score_floor=0.8, runner_up_fraction=0.8
    )
    a = plain.match(grid, pts, initial)
    prepared = fast.prepare(grid)
    b = fast.match(prepared, pts, initial)
    assert fast.match(prepared, pts, initial).pose.tolist() == b.pose.tolist()  # reusable
    np.testing.assert_allclose(a.pose, b.pose, atol=1e-9)
    assert a.passed and b.passed and a.score == b.score
    # a scan from elsewhere: the floor stops the search before any pose is refined
    wrong = scan(CORRIDOR, np.array([0.0, 1.0, 0.0]))
    m = fast.match(prepared, wrong, np.array([3.0, 1.5, 0.0]))
    assert not m.passed and m.score == 0.0
