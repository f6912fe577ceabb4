"""RPLIDAR-A2 model: ray casting against analytic distances, noise, dropouts, limits, mount."""

import numpy as np
import pytest

from fleetslam.sim.floorplans import floorplan_walls
from fleetslam.sim.lidar import (
    LaserScan,
    LidarParams,
    Rplidar,
    cast_brute_force,
    cast_fan,
    cast_rays,
    cast_rays_numpy,
    mount_poses,
)

# a 6 m x 4 m room, x 0..6, y 0..4
ROOM = np.array([[0, 0, 6, 0], [6, 0, 6, 4], [6, 4, 0, 4], [0, 4, 0, 0]], float)


def room_distance(x, y, angles):
    """Analytic distance from (x, y) inside ROOM to its walls along world angles."""
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (6 - x) / c, np.where(c < 0, -x / c, np.inf))
        ty = np.where(s > 0, (4 - y) / s, np.where(s < 0, -y / s, np.inf))
    return np.minimum(tx, ty)


def exact(**kw):
    return LidarParams(range_noise=0.0, dropout=0.0, **kw)


def test_noise_free_ranges_equal_analytic_distances():
    lidar = Rplidar(exact(), np.random.default_rng(0))
    for x, y, yaw in [(3.0, 2.0, 0.0), (1.0, 0.5, 0.7), (5.5, 3.2, -2.0)]:
        scan = lidar.scan(ROOM, 0.0, np.array([x, y, yaw]))
        assert isinstance(scan, LaserScan) and scan.ranges.dtype == np.float32
        assert len(scan.ranges) == 800
        expected = room_distance(x, y, scan.angles() + yaw)
        np.testing.assert_allclose(scan.ranges, expected, rtol=1e-5, atol=1e-5)
        # the points lie on the walls once put in the world frame
        pts = scan.points()
        c, s = np.cos(yaw), np.sin(yaw)
        world = pts @ np.array([[c, s], [-s, c]]) + (x, y)
        on_wall = np.minimum.reduce([world[:, 0], 6 - world[:, 0], world[:, 1], 4 - world[:, 1]])
        assert np.abs(on_wall).max() < 1e-4


def test_sweep_matches_brute_force_and_numpy_in_office():
    walls = floorplan_walls("office")
    angles = -np.pi + 2 * np.pi / 800 * np.arange(800)
    for origin in [(2.0, 9.25), (15.0, 9.0), (25.0, 16.5), (3.0, 5.5)]:
        o = np.array(origin)
        fan = cast_rays(walls, o, angles + 0.3, 12.0)
        brute = cast_brute_force(walls, o, angles + 0.3, 12.0)
        ref = cast_rays_numpy(walls, o, angles + 0.3, 12.0)
        assert np.array_equal(np.isinf(fan), np.isinf(ref)) and np.array_equal(fan, brute)
        ok = np.isfinite(ref)
        np.testing.assert_allclose(fan[ok], ref[ok], atol=1e-4)
        assert np.array_equal(cast_fan(walls, o, -np.pi + 0.3, 800, 12.0), fan)


def test_sweep_with_moving_turning_sensor_matches_brute_force():
    """Motion distortion: every beam from its own origin and yaw, as a car at 2 m/s turning
    at full lock moves during a turn (and harder: 0.5 m, 0.9 rad)."""
    walls = floorplan_walls("office")
    rng = np.random.default_rng(4)
    k = np.arange(800) / 800
    for move, turn in [(0.2, 0.54), (0.5, 0.9), (0.2, -0.54)]:
        for _ in range(5):
            start = np.array([rng.uniform(2, 28), rng.uniform(1, 19)])
            heading = rng.uniform(-np.pi, np.pi)
            origins = start + move * k[:, None] * [np.cos(heading), np.sin(heading)]
            angles = -np.pi + 2 * np.pi * k + heading + turn * k**2
            fast = cast_rays(walls, origins, angles, 12.0)
            assert np.array_equal(fast, cast_brute_force(walls, origins, angles, 12.0))


def test_proportional_range_noise():
    lidar = Rplidar(LidarParams(range_noise=0.02), np.random.default_rng(1))
    pose = np.array([3.0, 2.0, 0.0])
    errs = []
    for k in range(20):
        scan = lidar.scan(ROOM, 0.1 * k, pose)
        truth = room_distance(3.0, 2.0, scan.angles())
        errs.append(scan.ranges / truth - 1)
    rel = np.concatenate(errs)
    assert abs(rel.mean()) < 0.002
    assert rel.std() == pytest.approx(0.02, rel=0.05)


@pytest.mark.parametrize("p", [0.0, 0.1, 0.5])
def test_dropout_rate(p):
    lidar = Rplidar(LidarParams(dropout=p), np.random.default_rng(2))
    n = sum(np.isnan(lidar.scan(ROOM, 0.0, np.array([3.0, 2.0, 0.0])).ranges).sum()
            for _ in range(25))  # fmt: skip
    total = 25 * 800
    sigma = np.sqrt(total * p * (1 - p))
    assert abs(n - total * p) <= 4 * sigma + 1e-9


def test_no_return_beyond_max_range_and_min_range():
    big = ROOM * 5  # 30 m x 20 m
    lidar = Rplidar(exact(max_range=12.0), np.random.default_rng(0))
    scan = lidar.scan(big, 0.0, np.array([15.0, 10.0, 0.0]))
    truth = room_distance(15.0, 10.0, scan.angles()) * 1.0
    truth = np.minimum(
        np.where(np.cos(scan.angles()) != 0, np.abs(15.0 / np.cos(scan.angles())), np.inf),
        np.where(np.sin(scan.angles()) != 0, np.abs(10.0 / np.sin(scan.angles())), np.inf),
    )
    assert np.isposinf(scan.ranges[truth > 12.0]).all()
    assert np.isfinite(scan.ranges[truth < 11.9]).all()
    assert np.nanmax(scan.ranges[np.isfinite(scan.ranges)]) <= 12.0
    # an object closer than range_min gives -inf (REP 117), not a range
    near = Rplidar(exact(min_range=0.15), np.random.default_rng(0))
    scan = near.scan(ROOM, 0.0, np.array([0.1, 2.0, 0.0]))
    facing_wall = np.abs(scan.angles() - np.pi) < 0.3  # looking at the wall x=0, 0.1 m away
    assert np.isneginf(scan.ranges[facing_wall]).all()
    assert len(scan.points()) == np.isfinite(scan.ranges).sum()


def test_mounting_offset_is_honoured():
    mount = (0.1, -0.05, np.pi / 2)
    car = np.array([3.0, 2.0, 0.4])
    sensor = mount_poses(car, mount)[0]
    c, s = np.cos(0.4), np.sin(0.4)
    assert sensor[:2] == pytest.approx([3.0 + c * 0.1 + s * 0.05, 2.0 + s * 0.1 - c * 0.05])
    assert sensor[2] == pytest.approx(0.4 + np.pi / 2)
    lidar = Rplidar(exact(mount=mount), np.random.default_rng(0))
    scan = lidar.scan(ROOM, 0.0, sensor)
    expected = room_distance(sensor[0], sensor[1], scan.angles() + sensor[2])
    np.testing.assert_allclose(scan.ranges, expected, rtol=1e-5, atol=1e-5)


def test_motion_distortion_while_turning():
    """Turning on the spot at w rad/s: beam i sees the wall at the direction its own time gives,
    so a distorted scan equals the analytic ranges with the yaw advanced per beam."""
    lidar = Rplidar(exact(motion_distortion=True), np.random.default_rng(0))
    w = 2.0
    times = lidar.beam_times(0.0)
    poses = np.stack([np.full(800, 3.0), np.full(800, 2.0), w * times], axis=1)
    distorted = lidar.scan(ROOM, 0.0, poses)
    expected = room_distance(3.0, 2.0, distorted.angles() + w * times)
    np.testing.assert_allclose(distorted.ranges, expected, rtol=1e-5, atol=1e-5)
    still = lidar.scan(ROOM, 0.0, poses[0])
    first = slice(0, 20)
    np.testing.assert_allclose(distorted.ranges[first], still.ranges[first], rtol=0.05)
    diff = np.abs(distorted.ranges - still.ranges)
    assert diff[:10].max() < 0.005 and diff[400:].max() > 0.3  # the error grows over the turn
    assert lidar.beam_times(0.0)[-1] == pytest.approx(0.1 - 0.1 / 800)


def test_scan_record_fields():
    p = LidarParams(rate=8.0, samples_per_second=8000)
    assert p.n_beams == 1000
    scan = Rplidar(p, np.random.default_rng(0)).scan(ROOM, 2.5, np.array([3.0, 2.0, 0.0]))
    assert scan.stamp == 2.5 and scan.scan_time == pytest.approx(0.125)
    assert scan.time_increment == pytest.approx(0.125 / 1000)
    assert scan.angle_min == pytest.approx(-np.pi)
    assert scan.angle_increment * len(scan.ranges) == pytest.approx(2 * np.pi)
    assert (scan.range_min, scan.range_max) == (0.15, 12.0)


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"rate": 20}, "rate"),
        ({"max_range": 0.1}, "max_range"),
        ({"dropout": 1.5}, "dropout"),
        ({"range_noise": -0.1}, "range_noise"),
        ({"beams": 0}, "beams"),
        ({"mount": (0, 0)}, "mount"),
    ],
)
def test_params_validated(kw, words):
    with pytest.raises(ValueError, match=words):
        LidarParams(**kw)


def test_cast_rays_general_inputs():
    # a partial fan, per-beam origins, nothing in range
    angles = np.array([0.0, np.pi / 2, np.pi])
    r = cast_rays(ROOM, np.array([3.0, 2.0]), angles, 12.0)
    np.testing.assert_allclose(r, [3.0, 2.0, 3.0], atol=1e-6)
    r = cast_rays(ROOM, np.array([[1.0, 1.0], [2.0, 3.0], [5.0, 2.0]]), angles, 12.0)
    np.testing.assert_allclose(r, [5.0, 1.0, 5.0], atol=1e-6)
    assert np.isinf(cast_rays(ROOM, np.array([3.0, 2.0]), angles, 1.0)).all()
