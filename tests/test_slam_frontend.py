"""Grid SLAM front end: log-odds grid, correlative scan matcher, GridSlam gating and robustness."""

import numpy as np
import pytest

from fleetslam.slam import se2
from fleetslam.slam.grid import LOG_ODDS_HIT, LOG_ODDS_MISS, LogOddsGrid
from fleetslam.slam.grid_slam import GridSlam, make_grid_slam
from fleetslam.slam.scan_matcher import CorrelativeScanMatcher, field_for_scan, voxel_filter
from tests.conftest import data_file

# a 10 m x 6 m room with a box and a slanted wall: (x1, y1, x2, y2) segments, metres
ROOM = np.array(
    [
        [-5, -3, 5, -3],
        [5, -3, 5, 3],
        [5, 3, -5, 3],
        [-5, 3, -5, -3],
        [1, -1, 2, -1],
        [2, -1, 2, 0.5],
        [2, 0.5, 1, 0.5],
        [1, 0.5, 1, -1],
        [-3, 1, -2, 2],
    ],
    float,
)


def cast(pose, n=800, walls=ROOM, max_range=12.0, noise=0.0, rng=None):
    """Ranges (n,) of a 360-degree lidar at ``pose`` against wall segments (inf: no hit)."""
    ang = np.linspace(-np.pi, np.pi, n, endpoint=False)
    d = np.stack([np.cos(ang + pose[2]), np.sin(ang + pose[2])], 1)
    best = np.full(n, np.inf)
    for x1, y1, x2, y2 in walls:
        e = np.array([x2 - x1, y2 - y1])
        w = np.array([x1, y1]) - pose[:2]
        den = -d[:, 0] * e[1] + d[:, 1] * e[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-w[0] * e[1] + w[1] * e[0]) / den
            u = (d[:, 0] * w[1] - d[:, 1] * w[0]) / den
        ok = (t > 0) & (u >= 0) & (u <= 1) & (t < best)
        best = np.where(ok, t, best)
    best[best > max_range] = np.inf
    if noise:
        best = best + rng.normal(0, noise, n)
    return best, ang


def points_of(ranges, ang):
    ok = np.isfinite(ranges)
    return np.stack([ranges[ok] * np.cos(ang[ok]), ranges[ok] * np.sin(ang[ok])], 1)


# --- grid -------------------------------------------------------------------------------------
def test_grid_update_matches_an_analytic_ray():
    g = LogOddsGrid(0.1)
    # sensor at the centre of cell (0, 0), a return 1 m along +x: cells 0..9 passed, 10 hit
    g.integrate([0.05, 0.05], [[1.05, 0.05]], [True])
    m = g.to_occupancy_map(crop=False)
    lo = m.log_odds()
    rows, cols = m.world_to_cell(np.array([[0.05 + 0.1 * k, 0.05] for k in range(12)]))
    values = lo[rows, cols]
    assert np.allclose(values[:10], LOG_ODDS_MISS, atol=1e-5)
    assert values[10] == pytest.approx(LOG_ODDS_HIT, abs=1e-5)
    assert np.isnan(m.probability[rows[11], cols[11]])  # beyond the return: never seen
    assert m.known.sum() == 11
    # a beam with no return clears space but marks no obstacle
    g.integrate([0.05, 0.05], [[0.05, -0.95]], [False])
    m = g.to_occupancy_map(crop=False)
    r, c = m.world_to_cell(np.array([[0.05, -0.95]]))
    assert m.log_odds()[r[0], c[0]] == pytest.approx(LOG_ODDS_MISS, abs=1e-5)


def test_grid_grows_and_keeps_what_it_had():
    g = LogOddsGrid(0.05, grow_margin_m=0.5)
    g.integrate([0.0, 0.0], [[1.01, 0.01]], [True])
    before = g.to_occupancy_map(crop=False)
    r0, c0 = before.world_to_cell(np.array([[1.01, 0.01]]))
    assert before.occupied[r0[0], c0[0]]
    g.integrate([20.0, -15.0], [[22.01, -15.01]], [True])
    after = g.to_occupancy_map(crop=False)
    assert after.shape[0] > before.shape[0] and after.shape[1] > before.shape[1]
    for p in ([1.01, 0.01], [22.01, -15.01]):
        r, c = after.world_to_cell(np.array([p]))
        assert after.occupied[r[0], c[0]]
    assert after.occupied.sum() == 2


def test_a_wall_hit_survives_grazing_rays_of_the_same_scan():
    g = LogOddsGrid(0.1)
    g.integrate([0.05, 0.05], [[2.05, 0.05], [3.05, 0.15]], [True, True])
    m = g.to_occupancy_map(crop=False)
    r, c = m.world_to_cell(np.array([[2.05, 0.05]]))
    assert m.occupied[r[0], c[0]]


# --- scan matcher -------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_scan_matcher_recovers_a_known_offset(seed):
    rng = np.random.default_rng(seed)
    res = 0.05
    matcher = CorrelativeScanMatcher()
    truth = np.array([rng.uniform(-2, 0), rng.uniform(-1, 1), rng.uniform(-1, 1)])
    ref_pose = truth + np.array([*rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.2, 0.2)])
    ref = se2.transform_points(ref_pose, points_of(*cast(ref_pose, noise=0.01, rng=rng)))
    scan = voxel_filter(points_of(*cast(truth, noise=0.01, rng=rng)), res)
    offset = np.array([0.25, -0.2, np.deg2rad(8.0)]) * rng.choice([-1, 1], 3)
    prior = truth + offset
    field = field_for_scan(ref, prior, scan, res, res, 0.6)
    result = matcher.match(field, scan, prior, 0.4, np.deg2rad(15))
    err = se2.relative(truth, result.pose)
    assert np.hypot(err[0], err[1]) < 0.02  # sub-cell (cell = 5 cm)
    assert abs(err[2]) < np.deg2rad(0.5)
    assert result.score > 0.6
    assert np.all(np.linalg.eigvalsh(result.information) > 0)
    # the prior alone is far off: its score is much lower
    far = matcher.match(field, scan, prior, 0.0, 0.0)
    assert far.search_score < result.search_score


def _intel_gfs_scans(n):
    from fleetslam.slam.logs import read_carmen

    log = read_carmen(data_file("carmen/intel.gfs.log"))
    return log.scans[:n]


def test_scan_matcher_on_real_intel_scans():
    """GMapping-corrected poses of consecutive Intel scans as truth; start each match 0.2 m and
    5 degrees off and require agreement with the corrected relative pose."""
    scans = _intel_gfs_scans(40)
    res = 0.05
    matcher = CorrelativeScanMatcher()
    errs = []
    for a, b in zip(scans[:-1], scans[1:], strict=True):
        ref = se2.transform_points(a.odom, points_of(a.ranges, a.angles))
        pts = voxel_filter(points_of(b.ranges, b.angles), res)
        prior = se2.compose(b.odom, [0.2, -0.15, np.deg2rad(5)])
        field = field_for_scan(ref, prior, pts, res, res, 0.6)
        m = matcher.match(field, pts, prior, 0.4, np.deg2rad(15))
        errs.append(se2.relative(b.odom, m.pose))
    errs = np.abs(np.array(errs))
    assert np.median(np.hypot(errs[:, 0], errs[:, 1])) < 0.03
    assert np.median(errs[:, 2]) < np.deg2rad(0.7)
    assert np.mean(np.hypot(errs[:, 0], errs[:, 1]) < 0.1) > 0.9


# --- GridSlam ---------------------------------------------------------------------------------
def drive(slam, poses, stamps, odom=None, noise=0.0, rng=None, **cast_kw):
    used = []
    for k, (t, p) in enumerate(zip(stamps, poses, strict=True)):
        ranges, ang = cast(p, noise=noise, rng=rng, **cast_kw)
        used.append(slam.add_scan(t, ranges, ang, p if odom is None else odom[k]))
    return np.array(used)


def straight_path(n, step=0.05):
    return np.array([[-3.5 + step * k, -1.8, 0.02 * k] for k in range(n)])


def test_scan_rate_gate_uses_one_scan_every_1_over_T_seconds():
    slam = GridSlam(r=10, T=2.5)
    stamps = np.arange(25) * 0.1
    used = drive(slam, straight_path(25), stamps)
    assert np.flatnonzero(used).tolist() == [0, 4, 8, 12, 16, 20, 24]
    assert slam.scans_used == 7
    t, poses = slam.trajectory()
    assert np.allclose(t, stamps[used]) and poses.shape == (7, 3)
    slam = GridSlam(r=10, T=1.25)  # 0.8 s
    used = drive(slam, straight_path(25), stamps)
    assert np.flatnonzero(used).tolist() == [0, 8, 16, 24]
    slam = GridSlam(r=10, T=1.66)  # the papers' rounded 10/6 Hz: every 6th scan
    used = drive(slam, straight_path(25), stamps)
    assert np.flatnonzero(used).tolist() == [0, 6, 12, 18, 24]


def test_tracking_a_drive_with_noisy_odometry_stays_accurate():
    rng = np.random.default_rng(3)
    truth = straight_path(60)
    steps = se2.relative(truth[:-1], truth[1:])
    odom = [truth[0]]
    for s in steps:  # 5 % translation, 1 degree per step heading noise
        odom.append(se2.compose(odom[-1], s * [1.05, 1.0, 1.0] + [0, 0, rng.normal(0, 0.017)]))
    slam = make_grid_slam(20, 10)
    drive(slam, truth, np.arange(60) * 0.1, odom=np.array(odom), noise=0.01, rng=rng)
    _, est = slam.trajectory()
    err = np.hypot(*(est[:, :2] - truth[:, :2]).T)
    assert err.max() < 0.05
    odom_err = np.hypot(*(np.array(odom)[-1, :2] - truth[-1, :2]))
    assert odom_err > 3 * err[-1]
    grid = slam.map()
    assert grid.resolution == pytest.approx(0.05)
    m = slam.occupancy_matrix()
    assert set(np.unique(m)) <= {-1, 0, 1} and (m == 1).any() and (m == 0).any()


def test_scans_with_no_returns_do_not_crash_or_write_the_map():
    slam = GridSlam(r=10, T=10)
    ang = np.linspace(-np.pi, np.pi, 100, endpoint=False)
    assert slam.add_scan(0.0, np.full(100, np.inf), ang, np.zeros(3))
    assert slam.add_scan(0.1, np.full(100, np.nan), ang, np.array([0.1, 0, 0]))
    assert slam.key_scans == 0 and slam.scans_used == 2
    assert slam.map().known.sum() == 0
    ranges, ang2 = cast(np.array([0.2, 0.0, 0.0]))
    assert slam.add_scan(0.2, ranges, ang2, np.array([0.2, 0, 0]))
    assert slam.key_scans == 1 and slam.map().occupied.any()
    assert slam.add_scan(0.3, np.full(800, np.inf), ang2, np.array([0.3, 0, 0]))
    assert np.allclose(slam.pose, [0.3, 0, 0])


def test_a_robot_that_does_not_move_adds_no_redundant_key_scans():
    slam = GridSlam(r=20, T=10)
    pose = np.array([0.0, -1.0, 0.3])
    rng = np.random.default_rng(0)
    drive(slam, [pose] * 30, np.arange(30) * 0.1, noise=0.01, rng=rng)
    assert slam.scans_used == 30 and slam.key_scans == 1
    assert slam.map().occupied.sum() > 100
    assert np.hypot(*(slam.pose[:2] - pose[:2])) < 0.02
    nodes, edges = slam.pose_graph()
    assert len(nodes) == 1 and edges == []


def test_an_odometry_jump_neither_moves_the_estimate_nor_corrupts_the_map():
    truth = straight_path(40)
    odom = truth.copy()
    odom[20:] = se2.compose([3.0, 2.0, 1.0], truth[20:])  # the odometry frame jumps
    clean = GridSlam(r=20, T=10)
    drive(clean, truth, np.arange(40) * 0.1, noise=0.01, rng=np.random.default_rng(5))
    jumped = GridSlam(r=20, T=10)
    drive(jumped, truth, np.arange(40) * 0.1, odom=odom, noise=0.01, rng=np.random.default_rng(5))
    assert jumped.stats.jumps == 1
    _, est = jumped.trajectory()
    assert np.hypot(*(est[:, :2] - truth[:, :2]).T).max() < 0.1
    a, b = clean.map(), jumped.map()
    assert a.shape == pytest.approx(b.shape, abs=2)
    occ_a, occ_b = a.occupied.sum(), b.occupied.sum()
    assert abs(occ_a - occ_b) < 0.03 * occ_a


def test_low_scoring_matches_are_not_written_into_the_map():
    slam = GridSlam(r=20, T=10, max_rejections=3)
    drive(slam, straight_path(5), np.arange(5) * 0.1)
    keys = slam.key_scans
    p = straight_path(6)[5]
    x, y = p[:2]
    box = [[x - 1.2, y - 0.7, x + 0.9, y - 0.7], [x + 0.9, y - 0.7, x + 0.9, y + 1.1]]
    box += [[x + 0.9, y + 1.1, x - 1.2, y + 1.1], [x - 1.2, y + 1.1, x - 1.2, y - 0.7]]
    ranges, ang = cast(p, walls=np.array(box))  # a different world
    slam.add_scan(0.5, ranges, ang, p)
    assert slam.stats.rejected == 1 and slam.key_scans == keys


def test_with_the_graph_back_end_a_loop_closes_and_the_map_follows():
    rng = np.random.default_rng(11)
    a = np.linspace(0, 2.4 * np.pi, 80)  # a lap and a fifth round the box, 0.2 m steps
    truth = np.stack([1.5 + 2.2 * np.cos(a), -0.25 + 2.2 * np.sin(a), a + np.pi / 2], 1)
    steps = se2.relative(truth[:-1], truth[1:])
    odom = [truth[0]]
    for s in steps:  # biased odometry: 3 % long, 0.5 degree per step to the left
        odom.append(se2.compose(odom[-1], s * [1.03, 1.0, 1.0] + [0, 0, np.deg2rad(0.5)]))
    slam = make_grid_slam(20, 10, backend={"loop_min_travel": 5.0, "loop_radius": 3.0})
    drive(slam, truth, np.arange(80) * 0.1, odom=np.array(odom), noise=0.01, rng=rng)
    assert len(slam.loop_closures) >= 1
    nodes, edges = slam.pose_graph()
    assert {k for _, _, k in edges} == {"odom", "loop"} and len(nodes) == slam.key_scans
    _, est = slam.trajectory()
    assert np.sqrt(np.mean(np.sum((est[:, :2] - truth[:, :2]) ** 2, 1))) < 0.05
    grid = slam.map()  # re-rendered from the optimised poses
    assert grid.occupied.sum() > 200


def test_factory_rejects_an_unknown_back_end():
    from fleetslam.slam.errors import FleetslamError

    with pytest.raises(FleetslamError, match="back end"):
        make_grid_slam(20, 2.5, backend="magic")
    assert make_grid_slam(20, 2.5, backend="none").backend is None


def test_dropped_and_too_close_beams_clear_no_space():
    slam = GridSlam(r=10, T=10)
    ranges, ang = cast(np.array([-3.0, 0.0, 0.0]))
    ranges = ranges.copy()
    ranges[:100], ranges[100:200], ranges[200:300] = np.nan, -np.inf, np.inf
    endpoints, hit = slam._beams(ranges, ang)
    assert len(endpoints) == len(ranges) - 200  # NaN and -inf dropped, +inf kept as a miss
    assert (~hit).sum() == 100 and np.allclose(np.hypot(*endpoints[~hit].T), slam.max_range)
