"""The QCar in the pymunk world: collisions, odometry drift, drivers, determinism."""

import numpy as np
import pytest

from fleetslam.sim.drivers import PurePursuit, Teleop
from fleetslam.sim.floorplans import ROUTES, START_POSES, floorplan_walls, rotate_route
from fleetslam.sim.lidar import LidarParams
from fleetslam.sim.qcar import QCarParams
from fleetslam.sim.world import SensorFrame, Simulation

BOX = np.array([[0, 0, 10, 0], [10, 0, 10, 6], [10, 6, 0, 6], [0, 6, 0, 0]], float)
QUIET = dict(slip_noise=0.0, gyro_noise=0.0, gyro_bias=0.0)


def run(sim, seconds):
    frames = []
    for _ in range(int(round(seconds / sim.dt))):
        frames += sim.step()
    return frames


@pytest.mark.parametrize("dt, speed", [(0.01, 1.5), (0.02, 2.0), (0.05, 2.0)])
def test_car_driven_into_wall_stops_and_counts_once(dt, speed):
    sim = Simulation(BOX, dt=dt, rng=np.random.default_rng(0))
    car = sim.add_car("q", (5.0, 3.0, 0.0), driver=Teleop([(0.0, speed, 0.0)]))
    run(sim, 6.0)  # would drive 9 m; the wall is 4.79 m ahead of the bumper
    x = car.true_pose[0]
    assert 9.7 < x + 0.21 < 10.0 + 0.02  # the front bumper rests at the wall
    assert car.collisions == 1
    assert abs(car.speed) < 0.1
    # back off and hit it again: a second contact
    sim.set_driver("q", Teleop([(sim.t, -1.0, 0.0), (sim.t + 1.0, speed, 0.0)]))
    run(sim, 3.0)
    assert car.collisions == 2
    assert car.true_pose[0] + 0.21 < 10.02


def test_sliding_along_a_wall_is_one_collision():
    sim = Simulation(BOX, rng=np.random.default_rng(0))
    car = sim.add_car("q", (2.0, 5.3, 0.3), driver=Teleop([(0.0, 1.0, 0.2)]))
    deepest = 0.0
    for _ in range(500):
        sim.step()
        deepest = max(deepest, car.footprint_world()[:, [1, 3]].max())
    assert car.collisions == 1
    assert deepest < 6.0 - 0.01 + 0.01  # the corner sinks at most 1 cm into the wall surface


def test_cars_bump_into_each_other_not_through():
    sim = Simulation(BOX, rng=np.random.default_rng(0))
    a = sim.add_car("a", (2.0, 3.0, 0.0), driver=Teleop([(0.0, 1.0, 0.0)]))
    b = sim.add_car("b", (8.0, 3.0, np.pi), driver=Teleop([(0.0, 1.0, 0.0)]))
    run(sim, 4.0)
    assert a.car_collisions == 1 and b.car_collisions == 1 and a.collisions == 0
    assert b.true_pose[0] - a.true_pose[0] > 0.42 - 0.02  # bumpers touch, bodies do not overlap


def test_limits_on_speed_acceleration_and_steering():
    p = QCarParams(max_speed=1.0, max_accel=2.0, max_steer_rate=3.0, **QUIET)
    sim = Simulation(BOX * 3, rng=np.random.default_rng(0))
    car = sim.add_car("q", (5.0, 9.0, 0.0), car=p, driver=Teleop([(0.0, 5.0, 2.0)]))
    run(sim, 0.1)
    assert car.speed == pytest.approx(0.2, abs=0.03)  # 2 m/s^2 for 0.1 s
    assert car.steering == pytest.approx(0.3, abs=0.03)  # 3 rad/s for 0.1 s
    run(sim, 2.0)
    assert car.speed == pytest.approx(1.0, abs=1e-6) and car.steering == pytest.approx(0.6)
    # full lock: a circle of radius L / tan(0.6) around the rear axle, 0.37 m
    run(sim, 5.0)
    poses = []
    for _ in range(300):
        sim.step()
        x, y, yaw = car.true_pose
        poses.append((x - 0.128 * np.cos(yaw), y - 0.128 * np.sin(yaw)))
    rear = np.array(poses)
    radius = np.linalg.norm(rear - rear.mean(axis=0), axis=1)
    assert radius.mean() == pytest.approx(0.256 / np.tan(0.6), rel=0.03)


def test_start_inside_wall_or_outside_raises():
    sim = Simulation(floorplan_walls("office"), rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="'bad'.*overlaps a wall"):
        sim.add_car("bad", (2.0, 8.0, 0.0))
    with pytest.raises(ValueError, match="outside"):
        sim.add_car("out", (-3.0, 5.0, 0.0))
    sim.add_car("a", (2.0, 9.25, 0.0))
    with pytest.raises(ValueError, match="overlaps car 'a'"):
        sim.add_car("b", (2.1, 9.25, 0.0))
    with pytest.raises(ValueError, match="exists"):
        sim.add_car("a", (20.0, 9.25, 0.0))
    assert list(sim.cars) == ["a"]
    for name, poses in START_POSES.items():
        s = Simulation(floorplan_walls(name), rng=np.random.default_rng(0))
        for i, pose in enumerate(poses):
            s.add_car(f"c{i}", pose)


def test_noise_free_odometry_is_exact_in_the_car_frame():
    sim = Simulation(BOX * 3, rng=np.random.default_rng(0))
    start = (5.0, 9.0, 0.8)
    timeline = [(0.0, 1.0, 0.3), (3.0, 0.8, -0.4), (6.0, 0.0, 0.0)]
    car = sim.add_car("q", start, car=QCarParams(**QUIET), driver=Teleop(timeline))
    assert np.allclose(car.odom_pose, 0.0)
    run(sim, 7.0)
    x, y, yaw = car.true_pose
    c, s = np.cos(start[2]), np.sin(start[2])
    dx, dy = x - start[0], y - start[1]
    expected = np.array([c * dx + s * dy, -s * dx + c * dy])
    np.testing.assert_allclose(car.odom_pose[:2], expected, atol=0.005)  # count quantisation
    assert car.odom_pose[2] == pytest.approx(
        (yaw - start[2] + np.pi) % (2 * np.pi) - np.pi, abs=1e-3
    )
    assert car.distance_m > 5.0


def _straight_drift(seed, seconds, slip=0.02, gyro=0.0, bias=0.0):
    sim = Simulation(np.array([[-1, -1, 60, -1], [60, -1, 60, 1], [60, 1, -1, 1], [-1, 1, -1, -1]],
                              float), dt=0.02, rng=np.random.default_rng(seed))  # fmt: skip
    p = QCarParams(slip_noise=slip, gyro_noise=gyro, gyro_bias=bias)
    car = sim.add_car("q", (0.0, 0.0, 0.0), car=p, driver=Teleop([(0.0, 2.0, 0.0)]))
    run(sim, seconds)
    return car.odom_pose - car.true_pose, car.distance_m


def test_odometry_distance_drift_grows_as_sqrt_of_distance():
    """Along-track error of two wheels with slip variance slip^2 * d each: std = slip*sqrt(d/2)."""
    seeds = range(40)
    short = np.array([_straight_drift(s, 3.0)[0][0] for s in seeds])
    long = np.array([_straight_drift(s, 12.0)[0][0] for s in seeds])
    d_short = _straight_drift(0, 3.0)[1]
    d_long = _straight_drift(0, 12.0)[1]
    assert short.std() == pytest.approx(0.02 * np.sqrt(d_short / 2), rel=0.35)
    assert long.std() == pytest.approx(0.02 * np.sqrt(d_long / 2), rel=0.35)
    assert long.std() / short.std() == pytest.approx(np.sqrt(d_long / d_short), rel=0.4)
    assert abs(long.mean()) < 3 * long.std() / np.sqrt(len(seeds))  # zero mean without bias


def test_gyro_bias_turns_the_odometry():
    (_, _, yaw_err), _ = _straight_drift(0, 10.0, slip=0.0, gyro=0.0, bias=0.01)
    assert yaw_err == pytest.approx(0.1, abs=0.01)  # 0.01 rad/s for 10 s
    # noisy wheels: the fusion leans on the gyro, whose angle random walk then shows
    errs = [_straight_drift(s, 10.0, slip=0.02, gyro=0.01)[0][2] for s in range(30)]
    assert np.std(errs) == pytest.approx(0.01 * np.sqrt(10.0), rel=0.35)
    assert abs(np.mean(errs)) < 3 * 0.01 * np.sqrt(10.0) / np.sqrt(30)


def test_pure_pursuit_reaches_its_waypoints_and_stops():
    sim = Simulation(floorplan_walls("office"), rng=np.random.default_rng(0))
    route = [(5.0, 9.25), (5.0, 6.0), (6.5, 4.5), (6.0, 1.5)]
    car = sim.add_car("q", (2.0, 9.25, 0.0), driver=PurePursuit(route, speed=1.0))
    closest = np.full(len(route), np.inf)
    for _ in range(3000):
        sim.step()
        closest = np.minimum(closest, np.linalg.norm(np.array(route) - car.true_pose[:2], axis=1))
        if car.driver.finished:
            break
    assert car.driver.finished and car.driver.waypoints_passed == len(route)
    assert closest[-1] < 0.15 and closest.max() < 0.5
    assert np.linalg.norm(car.true_pose[:2] - route[-1]) < 0.15
    run(sim, 1.0)
    assert abs(car.speed) < 1e-9 and car.collisions == 0


@pytest.mark.parametrize("name", ["office", "loop"])
def test_pure_pursuit_drives_a_suggested_closed_route(name):
    sim = Simulation(floorplan_walls(name), dt=0.02, rng=np.random.default_rng(0))
    route = ROUTES[name]
    drv = PurePursuit(route, speed=2.0, loop=True)
    car = sim.add_car("q", START_POSES[name][0], driver=drv)
    length = np.linalg.norm(np.diff(np.array(route + route[:1]), axis=0), axis=1).sum()
    run(sim, (length + 8) / 1.8)
    assert drv.waypoints_passed >= len(route) and not drv.finished
    assert car.collisions == 0


@pytest.mark.parametrize("name", sorted(ROUTES))
def test_four_cars_share_the_suggested_route_without_collisions(name):
    sim = Simulation(floorplan_walls(name), dt=0.02, rng=np.random.default_rng(1))
    for i, start in enumerate(START_POSES[name]):
        route = rotate_route(ROUTES[name], start)
        sim.add_car(f"c{i}", start, driver=PurePursuit(route, speed=1.5, loop=True))
    run(sim, 40.0)
    for car, start in zip(sim.cars.values(), START_POSES[name], strict=True):
        assert car.collisions == 0 and car.car_collisions == 0, car.name
        assert car.distance_m > 40 * 1.5 * 0.9
        # every waypoint within 80 % of the distance driven is passed (hospital legs are long)
        route = np.vstack([start[:2], car.driver.route])
        along = np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))
        reached = np.count_nonzero(along < 0.8 * car.distance_m)
        assert car.driver.waypoints_passed >= max(1, reached), car.name


def test_rotate_route_starts_ahead_of_the_pose():
    route = [(0.0, 0.0), (10.0, 0.0), (10.0, 5.0), (0.0, 5.0)]
    assert rotate_route(route, (4.0, 0.2, 0.0))[0] == (10.0, 0.0)
    assert rotate_route(route, (4.0, 4.8, np.pi))[0] == (0.0, 5.0)
    # heading against leg 0: the nearest leg running its way is the top one
    assert rotate_route(route, (4.0, 0.2, np.pi))[0] == (0.0, 5.0)


def _trajectory(seed, extra_car=False, distortion=False):
    sim = Simulation(floorplan_walls("office"), rng=np.random.default_rng(seed))
    lidar = LidarParams(dropout=0.05, motion_distortion=distortion)
    sim.add_car("a", (2.0, 9.25, 0.0), lidar=lidar,
                driver=PurePursuit(ROUTES["office"], 1.2, loop=True))  # fmt: skip
    if extra_car:
        sim.add_car("b", (28.0, 9.25, np.pi), driver=Teleop([(0.0, 0.5, 0.1)]))
    frames = [f for f in run(sim, 3.0) if f.robot == "a"]
    return frames, sim.cars["a"]


def test_same_seed_gives_identical_scans_and_trajectories():
    f1, c1 = _trajectory(5, distortion=True)
    f2, c2 = _trajectory(5, distortion=True)
    assert len(f1) == 30 and all(isinstance(f, SensorFrame) for f in f1)
    for a, b in zip(f1, f2, strict=True):
        assert np.array_equal(a.scan.ranges, b.scan.ranges, equal_nan=True)
        assert np.array_equal(a.odom_pose, b.odom_pose) and np.array_equal(a.true_pose, b.true_pose)
    f3, _ = _trajectory(6, distortion=True)
    assert not np.array_equal(f1[-1].scan.ranges, f3[-1].scan.ranges, equal_nan=True)
    # a second car far away changes neither the first car's noise nor its path
    f4, _ = _trajectory(5, extra_car=True, distortion=True)
    assert np.array_equal(f1[-1].odom_pose, f4[-1].odom_pose)
    assert np.array_equal(np.isnan(f1[-1].scan.ranges), np.isnan(f4[-1].scan.ranges))


def test_frames_timing_and_poses():
    sim = Simulation(floorplan_walls("office"), rng=np.random.default_rng(1))
    lidar = LidarParams(rate=7.0, range_noise=0.0)  # turns end between physics steps
    car = sim.add_car("a", (2.0, 9.25, 0.0), lidar=lidar, driver=Teleop([(0.0, 1.0, 0.0)]))
    frames = run(sim, 2.0)
    assert len(frames) == 14
    stamps = np.array([f.scan.stamp for f in frames])
    np.testing.assert_allclose(np.diff(stamps), 1 / 7.0, atol=1e-9)
    assert stamps[0] == 0.0
    last = frames[-1]
    end = last.scan.stamp + last.scan.scan_time
    assert end == pytest.approx(2.0)
    np.testing.assert_allclose(last.true_pose, car.true_pose, atol=1e-9)
    # the scan is consistent with its true pose: the wall ahead (x = 30) at the range measured
    ahead = np.argmin(np.abs(last.scan.angles()))
    assert last.scan.ranges[ahead] == pytest.approx(
        min(12.0, 30.0 - last.true_pose[0]), abs=0.01
    ) or np.isinf(last.scan.ranges[ahead])


def test_teleport_moves_truth_not_odometry():
    sim = Simulation(floorplan_walls("office"), rng=np.random.default_rng(0))
    car = sim.add_car("a", (2.0, 9.25, 0.0), driver=Teleop([(0.0, 0.5, 0.0)]))
    run(sim, 1.0)
    odom = car.odom_pose.copy()
    sim.teleport("a", (25.0, 16.5, 1.0))
    assert np.allclose(car.true_pose, (25.0, 16.5, 1.0)) and np.array_equal(car.odom_pose, odom)
    frames = run(sim, 0.1)
    assert np.linalg.norm(frames[0].true_pose[:2] - (25.0, 16.5)) < 0.1
    with pytest.raises(ValueError, match="overlaps a wall"):
        sim.teleport("a", (2.0, 8.0, 0.0))
    with pytest.raises(ValueError, match="no car"):
        sim.teleport("zz", (2.0, 9.0, 0.0))


def test_other_cars_are_seen_by_the_lidar():
    sim = Simulation(floorplan_walls("office"), rng=np.random.default_rng(0))
    sim.add_car("a", (2.0, 9.25, 0.0), lidar=LidarParams(range_noise=0.0))
    sim.add_car("b", (4.0, 9.25, 0.0))
    frame = [f for f in run(sim, 0.1) if f.robot == "a"][0]
    ahead = np.argmin(np.abs(frame.scan.angles()))
    assert frame.scan.ranges[ahead] == pytest.approx(2.0 - 0.21, abs=0.01)


def test_teleop_timeline_and_validation():
    drv = Teleop([(1.0, 0.5, 0.1), (2.0, -0.3, 0.0)])
    pose = np.zeros(3)
    assert drv.command(0.5, pose) == (0.0, 0.0) and not drv.finished
    assert drv.command(1.5, pose) == (0.5, 0.1)
    assert drv.command(2.0, pose) == (-0.3, 0.0) and drv.finished
    with pytest.raises(ValueError, match="non-decreasing"):
        Teleop([(2.0, 1.0, 0.0), (1.0, 0.0, 0.0)])
    with pytest.raises(ValueError, match="at least one"):
        Teleop([])
    with pytest.raises(ValueError, match="max_steer"):
        QCarParams(max_steer=2.0)
    with pytest.raises(ValueError, match="wheelbase"):
        QCarParams(wheelbase=0.0)
    with pytest.raises(ValueError, match="rng"):
        Simulation(BOX)


def _on_box_walls(points):
    """Distance of world points to the nearest wall of BOX."""
    x, y = points[:, 0], points[:, 1]
    return np.minimum.reduce([np.abs(x), np.abs(10 - x), np.abs(y), np.abs(6 - y)])


def _to_world(pose, pts):
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return pts @ np.array([[c, s], [-s, c]]) + pose[:2]


def test_motion_distortion_in_the_simulation_while_turning():
    """Spinning at full lock: a distorted scan read from the end pose misses the walls; each
    beam put in the world with the car's pose at its own time lands on them."""
    lidar = LidarParams(range_noise=0.0, motion_distortion=True)
    sim = Simulation(BOX, rng=np.random.default_rng(0))
    car = sim.add_car("q", (5.0, 3.0, 0.0), car=QCarParams(**QUIET), lidar=lidar,
                      driver=Teleop([(0.0, 1.5, 0.6)]))  # fmt: skip
    poses = {}
    frames = []
    for _ in range(200):
        frames += sim.step()
        poses[round(sim.t, 6)] = car.true_pose
    frame = frames[-1]
    scan = frame.scan
    assert _on_box_walls(_to_world(frame.true_pose, scan.points())).max() > 0.2
    times = np.array(sorted(poses))
    track = np.array([poses[t] for t in times])
    track[:, 2] = np.unwrap(track[:, 2])
    beam_t = scan.stamp + scan.time_increment * np.arange(len(scan.ranges))
    ok = scan.valid()
    beam_pose = np.stack([np.interp(beam_t, times, track[:, k]) for k in range(3)], axis=1)[ok]
    a = scan.angles()[ok] + beam_pose[:, 2]
    r = scan.ranges[ok]
    world = beam_pose[:, :2] + np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    assert _on_box_walls(world).max() < 1e-3


def test_mount_offset_in_the_simulation():
    mount = (0.12, 0.03, np.pi / 2)  # sensor ahead, a little left, facing the car's left
    sim = Simulation(BOX, rng=np.random.default_rng(0))
    sim.add_car("q", (5.0, 3.0, 0.0), lidar=LidarParams(range_noise=0.0, mount=mount))
    frame = run(sim, 0.1)[0]
    world = _to_world(np.array([5.12, 3.03, np.pi / 2]), frame.scan.points())
    assert _on_box_walls(world).max() < 1e-4
    np.testing.assert_allclose(frame.true_pose, (5.0, 3.0, 0.0), atol=1e-9)
    ahead = np.argmin(np.abs(frame.scan.angles()))  # the sensor's x axis = the car's left
    assert frame.scan.ranges[ahead] == pytest.approx(6.0 - 3.03, abs=1e-4)


@pytest.mark.parametrize(
    "route, start",
    [
        ([(8.0, 9.25), (2.0, 9.25)], (2.0, 9.25, 0.0)),  # out and straight back on itself
        ([(1.0, 9.25), (8.0, 9.25)], (2.0, 9.25, 0.0)),  # the first waypoint is behind
        ([(3.0, 9.75), (3.0, 12.5)], (3.0, 9.25, 0.0)),  # inside the turning circle: back up
    ],
)
def test_pure_pursuit_turns_back_and_k_turns_in_the_corridor(route, start):
    sim = Simulation(floorplan_walls("office"), rng=np.random.default_rng(0))
    car = sim.add_car("q", start, driver=PurePursuit(route, speed=1.0))
    reversed_ = False
    for _ in range(3000):
        sim.step()
        reversed_ |= car.speed < -0.05
        if car.driver.finished:
            break
    assert car.driver.finished and car.collisions == 0
    assert np.linalg.norm(car.true_pose[:2] - route[-1]) < 0.15
    assert reversed_ == (route[0] == (3.0, 9.75))
