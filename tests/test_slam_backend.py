"""Pose-graph back end: loop correction, outlier closures, loop detection on a synthetic drive."""

import numpy as np
import pytest

from fleetslam.slam import se2
from fleetslam.slam.backend import LoopClosure, SlamBackend, make_backend
from fleetslam.slam.errors import FleetslamError
from tests.slam_loop_world import ROOM, loop_path, scan

ODOM_INFO = np.diag([400.0, 400.0, 2500.0])


def _drifting(truth, rng, bias=(0.02, 0.0, 0.01)):
    """Front-end poses: true increments with a systematic bias and a little noise."""
    est = [truth[0]]
    for k in range(1, len(truth)):
        d = se2.relative(truth[k - 1], truth[k])
        d = d + np.array(bias) * [d[0], 1, 1] + rng.normal(0, [0.003, 0.003, 0.001])
        est.append(se2.compose(est[-1], d))
    return np.array(est)


def _circle(n=60, radius=5.0):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([radius * np.cos(a), radius * np.sin(a), se2.wrap_angle(a + np.pi / 2)], 1)


def _graph_only(truth, est):
    """A backend fed with the drifting poses and no scans (so it never detects closures)."""
    b = SlamBackend(attempt_travel=1e9)
    for k, p in enumerate(est):
        b.add_node(float(k), p, np.zeros((0, 2)), ODOM_INFO)
    return b


def _closure(truth, i, j, offset=(0.0, 0.0, 0.0)):
    rel = se2.compose(se2.relative(truth[j], truth[i]), offset)
    return LoopClosure(i, j, rel, 0.9, np.diag([400.0, 400.0, 2500.0]))


def test_one_correct_closure_removes_loop_drift():
    rng = np.random.default_rng(0)
    truth = _circle()
    est = _drifting(truth, rng)
    b = _graph_only(truth, est)
    before = np.hypot(*(b.poses()[-1, :2] - truth[-1, :2]))
    assert before > 0.5
    assert b.add_loop_closure(_closure(truth, len(truth) - 1, 0))
    after = np.hypot(*(b.poses()[:, :2] - truth[:, :2]).T)
    assert b.changed and after[-1] < 0.05 and after.max() < 0.2 * before
    assert b.edges[-1] == (0, len(truth) - 1, "loop")


def test_wrong_closure_is_rejected_and_graph_stays_right():
    rng = np.random.default_rng(1)
    truth = _circle()
    est = _drifting(truth, rng)
    b = _graph_only(truth, est)
    for i, j in [(59, 0), (45, 15), (50, 10)]:
        assert b.add_loop_closure(_closure(truth, i, j))
    good = b.poses()
    # a closure 2 m and 40 deg off (perceptual aliasing) between nodes 40 and 20
    accepted = b.add_loop_closure(_closure(truth, 40, 20, (2.0, 0.5, 0.7)))
    err = np.hypot(*(b.poses()[:, :2] - truth[:, :2]).T)
    assert not accepted and len(b.loop_closures) == 3
    np.testing.assert_allclose(b.poses(), good)
    drift = np.hypot(*(est[:, :2] - truth[:, :2]).T)
    assert err.max() < 0.25 * drift.max()


def test_robust_kernel_limits_a_wrong_closure_that_slips_through():
    rng = np.random.default_rng(2)
    truth = _circle()
    est = _drifting(truth, rng)
    b = _graph_only(truth, est)
    for i, j in [(59, 0), (45, 15), (50, 10), (30, 5)]:
        assert b.add_loop_closure(_closure(truth, i, j))
    wrong = _closure(truth, 40, 20, (1.5, 0.0, 0.3))
    err = np.hypot(*(b.optimise([wrong])[:, :2] - truth[:, :2]).T)
    assert err.max() < 0.15


def test_drive_around_room_detects_correct_closures_and_fixes_drift():
    rng = np.random.default_rng(3)
    truth = loop_path(150, laps=1.25)
    est = _drifting(truth, rng, bias=(0.01, 0.0, 0.004))
    b = SlamBackend()
    for k in range(len(truth)):
        pts = scan(ROOM, truth[k], noise=0.01, rng=rng)
        # the front end tracks from the back end's latest corrected pose
        pose = est[0] if k == 0 else se2.compose(b.poses()[-1], se2.relative(est[k - 1], est[k]))
        b.add_node(0.4 * k, pose, pts, ODOM_INFO)
        b.changed = False
    assert len(b.loop_closures) >= 2
    for c in b.loop_closures:
        err = se2.relative(se2.relative(truth[c.j], truth[c.i]), c.relative_pose)
        assert np.hypot(*err[:2]) < 0.1 and abs(err[2]) < np.deg2rad(2)
    # one loop of biased odometry: closures pin the revisited part, the far side keeps some error
    drift = np.hypot(*(est[:, :2] - truth[:, :2]).T)
    err = np.hypot(*(b.poses()[:, :2] - truth[:, :2]).T)
    assert drift[-1] > 1.0 and err[-1] < 0.1 * drift[-1]
    assert err.mean() < 0.2 * drift.mean() and err.max() < 0.35


def test_robot_that_does_not_move():
    rng = np.random.default_rng(4)
    b = SlamBackend()
    pose = np.array([2.0, 2.0, 0.3])
    for k in range(100):
        b.add_node(0.1 * k, pose, scan(ROOM, pose, noise=0.01, rng=rng), ODOM_INFO)
    b.add_node(10.0, pose, np.zeros((0, 2)), np.zeros((3, 3)))  # no returns, no information
    assert len(b.poses()) == 101 and np.allclose(b.poses(), pose)
    assert b.loop_closures == [] and b.stats.attempts == 0


def test_make_backend_checks_option_names():
    assert make_backend({"loop_radius": 2.0}).loop_radius == 2.0
    with pytest.raises(FleetslamError, match="did you mean 'loop_radius'"):
        make_backend({"loop_radus": 2.0})
    with pytest.raises(FleetslamError, match="robust_kernel"):
        make_backend(robust_kernel="tukeyy")


def test_large_heading_drift_still_closes_correctly():
    """40+ degrees of heading drift before the revisit: the detection radius and search window
    grow with the travel since the last closure, and large corrections need a second,
    consistent closure before they enter the graph. This robot drifts 4.3 m in 37 m (12 %/m),
    so its back end is told a drift rate of 10 %/m: with the default 5 %/m the true pose lies
    outside a one-drift window and a wrong closure 4-5 m off wins (measured on seeds 3-5)."""
    rng = np.random.default_rng(3)
    truth = loop_path(150, laps=1.25)
    est = _drifting(truth, rng, bias=(0.01, 0.0, 0.008))
    b = SlamBackend(drift_rate=0.1)
    for k in range(len(truth)):
        pose = est[0] if k == 0 else se2.compose(b.poses()[-1], se2.relative(est[k - 1], est[k]))
        b.add_node(0.4 * k, pose, scan(ROOM, truth[k], noise=0.01, rng=rng), ODOM_INFO)
    assert b.stats.confirmed >= 1 and len(b.loop_closures) >= 5
    for c in b.loop_closures:
        # the right place, though matched against a submap the drift has bent by several deg
        err = se2.relative(se2.relative(truth[c.j], truth[c.i]), c.relative_pose)
        assert np.hypot(*err[:2]) < 0.3 and abs(err[2]) < np.deg2rad(5)
    drift = np.hypot(*(est[-1, :2] - truth[-1, :2]))
    final = np.hypot(*(b.poses()[-1, :2] - truth[-1, :2]))
    assert drift > 4.0 and final < 0.15 * drift


# --- issue 13: the incremental solver, the candidate budget, the submap cache -------------------


def _closed_circle(solver: str, closures, **options):
    """The drifting circle of 60 nodes with the given true closures (i, j) added one by one."""
    truth = _circle()
    b = SlamBackend(attempt_travel=1e9, solver=solver, **options)
    for k, p in enumerate(_drifting(truth, np.random.default_rng(0))):
        b.add_node(float(k), p, np.zeros((0, 2)), ODOM_INFO)
    for i, j in closures:
        assert b.add_loop_closure(_closure(truth, i, j))
    return b, truth


def test_isam2_and_batch_reach_the_same_optimum():
    closures = [(59, 0), (45, 15), (50, 10), (30, 5)]
    batch, _ = _closed_circle("batch", closures)
    isam2, _ = _closed_circle("isam2", closures)
    assert isam2.settings["graph"].solver == "isam2"  # the default
    gap = se2.relative(batch.poses(), isam2.poses())
    assert np.abs(gap).max() < 1e-4
    assert batch.stats.optimisations == isam2.stats.optimisations == 4


def test_rejected_closure_leaves_the_graph_as_if_never_added():
    truth = _circle()
    b, _ = _closed_circle("isam2", [(59, 0), (45, 15)])
    before = b.poses()
    wrong = _closure(truth, 40, 20, (2.0, 0.5, 0.7))
    assert not b.add_loop_closure(wrong)
    np.testing.assert_array_equal(b.poses(), before)
    assert len(b.loop_closures) == 2 and b.edges.count((20, 40, "loop")) == 0
    # later closures see the graph without it: the same result as a graph that never tried it
    for i, j in [(50, 10), (30, 5)]:
        assert b.add_loop_closure(_closure(truth, i, j))
    never, _ = _closed_circle("isam2", [(59, 0), (45, 15), (50, 10), (30, 5)])
    assert b.edges == never.edges
    assert np.abs(se2.relative(b.poses(), never.poses())).max() < 1e-4
    # a what-if optimisation changes nothing either, and the graph is still at its optimum
    kept = b.poses()
    assert np.abs(b.optimise([wrong]) - kept).max() > 1e-3
    np.testing.assert_array_equal(b.poses(), kept)
    assert np.abs(se2.relative(b.optimise(), kept)).max() < 1e-4


def test_candidate_budget_per_attempt_is_respected():
    rng = np.random.default_rng(5)
    truth = loop_path(120, laps=1.4)
    est = _drifting(truth, rng, bias=(0.01, 0.0, 0.004))
    for budget in (1, 2):
        # a wide radius and every travelled metre an attempt: many candidates compete
        b = SlamBackend(max_candidates=budget, loop_radius=6.0, min_gain=0.0)
        per_attempt = []
        original = b.detector.candidates

        def counted(*args, _original=original, _seen=per_attempt):
            chosen = _original(*args)
            _seen.append(len(chosen))
            return chosen

        b.detector.candidates = counted
        for k in range(len(truth)):
            pose = (
                est[0] if k == 0 else se2.compose(b.poses()[-1], se2.relative(est[k - 1], est[k]))
            )
            attempts = b.stats.attempts
            b.add_node(0.4 * k, pose, scan(ROOM, truth[k], noise=0.01, rng=rng), ODOM_INFO)
            assert b.stats.attempts - attempts <= budget
        assert max(per_attempt) == budget and b.stats.attempts == sum(per_attempt)


def test_candidates_nearest_first_and_only_where_a_closure_can_correct_something():
    from fleetslam.slam.backend import DetectionSettings, LoopDetector

    # 40 nodes 0.25 m apart along x, then node 40 back near node 5
    poses = np.array([[0.25 * k, 0.0, 0.0] for k in range(40)] + [[1.3, 0.2, np.pi]])
    travel = np.r_[0.25 * np.arange(40), 12.0]
    det = LoopDetector(DetectionSettings(max_candidates=2, submap_half_window=3, min_gain=0.1))
    path = np.abs(travel - travel[-1])  # no closures yet: the path is the travel
    chosen = det.candidates(poses, travel, 40, path)
    assert [j for j, _ in chosen] == [5, 12]  # nearest, then the nearest outside its window
    assert chosen[0][1] == pytest.approx(0.05 * (12.0 - 1.25))  # drift: 0.05 m per m of path
    # after a closure to node 6 the nodes around it are a short path away (less than 2 m, a
    # drift under min_gain): the nearest node worth matching is 14, 2.2 m away
    path = np.r_[np.abs(0.25 * np.arange(40) - 1.5) + 0.2, 0.0]
    assert [j for j, _ in det.candidates(poses, travel, 40, path)] == [14]


def test_submap_cache_survives_rigid_moves_and_rerenders_bent_windows():
    from fleetslam.slam.backend import SubmapCache
    from fleetslam.slam.loop_matcher import WideWindowMatcher

    rng = np.random.default_rng(6)
    truth = loop_path(30)
    scans = [scan(ROOM, p, noise=0.01, rng=rng) for p in truth]
    cache = SubmapCache(WideWindowMatcher(), 0.05, None, 0.025, 2**26)
    nodes = np.arange(2, 9)
    first = cache.get(5, nodes, truth, scans)
    assert cache.get(5, nodes, truth, scans) is first
    shifted = se2.compose([3.0, -1.0, 0.4], truth)  # the whole graph moved rigidly
    assert cache.get(5, nodes, shifted, scans) is first and cache.hits == 2
    bent = truth.copy()
    bent[8, 2] += 0.01  # 10 mrad at several metres of reach moves points by > half a cell
    assert cache.get(5, nodes, bent, scans) is not first
    assert (cache.renders, cache.stale) == (2, 1)


def test_confirm_drifts_trusts_distinct_matches_within_the_drift_and_drops_far_aliases():
    """``confirm_drifts``: a large correction from a distinct match (no rival pose) that the
    candidate's drift explains is verified at once; an ambiguous one beyond the drift (the
    warehouse alias one aisle over) is dropped, not held to be confirmed by its twin; an
    ambiguous one within the drift still waits for a second closure."""
    truth = _circle()
    est = _drifting(truth, np.random.default_rng(0), bias=(0.03, 0.0, 0.002))
    closure = _closure(truth, 59, 0)
    now = se2.relative(est[0], est[59])
    correction = se2.relative(closure.relative_pose, now)
    assert abs(correction[2]) < 0.15  # within confirm_theta: the position decides
    correction = float(np.hypot(*correction[:2]))
    assert correction > 0.5  # beyond confirm_xy: held by the fixed rule

    def offered(drift, distinct, **options):
        b = SlamBackend(attempt_travel=1e9, **options)
        for k, p in enumerate(est):
            b.add_node(float(k), p, np.zeros((0, 2)), ODOM_INFO)
        b.verifier.offer(closure, b.graph.travel[-1], drift, distinct)
        return b

    fixed = offered(2 * correction, True)  # default confirm_drifts 0: held whatever the drift
    assert fixed.stats.pending == 1 and not fixed.loop_closures
    trusted = offered(2 * correction, True, confirm_drifts=1.0)
    assert trusted.stats.pending == 0 and len(trusted.loop_closures) == 1
    assert np.hypot(*(trusted.poses()[-1, :2] - truth[-1, :2])) < 0.05
    alias = offered(0.5 * correction, False, confirm_drifts=1.0)
    assert alias.stats.dropped == 1 and alias.stats.pending == 0 and not alias.loop_closures
    held = offered(2 * correction, False, confirm_drifts=1.0)
    assert held.stats.pending == 1 and held.stats.dropped == 0 and not held.loop_closures
    # distinct, but beyond confirm_xy + the drift
    beyond = offered(0.1 * correction, True, confirm_drifts=1.0)
    assert beyond.stats.pending == 1 and not beyond.loop_closures
