"""The simulated world: a pymunk space of static walls, QCars with lidars, odometry and drivers.

Frames: walls, true poses and scans' ground truth are in the world frame; each car's odometry
is in its own frame, which is the car's start pose. Units: metres, radians, seconds.

``Simulation.step`` advances one fixed physics step and returns a ``SensorFrame`` for every
lidar turn that ended within it. The same seed gives bit-identical scans and trajectories.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymunk

from fleetslam.sim.lidar import LaserScan, LidarParams, Rplidar, mount_poses
from fleetslam.sim.occupancy import rasterize, walls_bounds
from fleetslam.sim.odometry import Odometry
from fleetslam.sim.qcar import CAR_TYPE, WALL_TYPE, QCar, QCarParams

WALL_RADIUS = 0.01  # metres: pymunk wall thickness / 2 (the lidar sees the centre line)


@dataclass
class SensorFrame:
    """One lidar turn of one robot, with its odometry and true pose at the turn's end.

    Without motion distortion every beam is cast from the pose at the turn's end (these
    poses); with it, beam i from the pose at ``scan.stamp + i * scan.time_increment``.
    """

    robot: str
    scan: LaserScan
    odom_pose: np.ndarray  # (3,) odometry frame
    true_pose: np.ndarray  # (3,) world frame


@dataclass
class _History:
    """A car's poses over the current lidar turn, to interpolate at beam times."""

    t: list = field(default_factory=list)
    true: list = field(default_factory=list)  # world, yaw unwrapped
    odom: list = field(default_factory=list)  # odometry frame, yaw unwrapped

    def add(self, t: float, true_pose, odom_pose) -> None:
        """Record poses (x, y, yaw unwrapped) at time ``t`` (s)."""
        self.t.append(t)
        self.true.append(true_pose)
        self.odom.append(odom_pose)

    def trim(self, t_min: float) -> None:
        """Forget samples older than the one at or just before ``t_min``."""
        k = max(int(np.searchsorted(self.t, t_min, side="right")) - 1, 0)
        del self.t[:k], self.true[:k], self.odom[:k]

    def at(self, times: np.ndarray, which: str) -> np.ndarray:
        """Poses (len(times), 3) linearly interpolated at ``times``, yaw unwrapped."""
        poses = np.asarray(self.true if which == "true" else self.odom)
        t = np.asarray(self.t)
        return np.stack([np.interp(times, t, poses[:, k]) for k in range(3)], axis=1)

    def at_time(self, time: float, which: str) -> np.ndarray:
        """The pose (3,) at one time; the last sample itself when the time falls on it."""
        poses = self.true if which == "true" else self.odom
        if abs(self.t[-1] - time) < 1e-9:
            return np.array(poses[-1], np.float64)
        return self.at(np.array([time]), which)[0]


@dataclass
class _Contacts:
    """Counts contact episodes: touching several shapes at once (a corner) is one episode."""

    episodes: int = 0
    touching: int = 0  # shapes in contact now

    def begin(self) -> None:
        if self.touching == 0:
            self.episodes += 1
        self.touching += 1

    def end(self) -> None:
        self.touching = max(self.touching - 1, 0)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _wrap_float(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class Car:
    """A QCar with its lidar, odometry and driver, as the simulation runs it."""

    def __init__(self, name: str, start_pose, qcar: QCar, lidar: Rplidar, odometry: Odometry,
                 driver, t0: float):  # fmt: skip
        self.name = name
        self.start_pose = np.asarray(start_pose, np.float64).copy()
        self.params = qcar.params
        self.qcar = qcar
        self.lidar = lidar
        self.odometry = odometry
        self.driver = driver
        self.wall_contacts = _Contacts()
        self.car_contacts = _Contacts()
        self.distance_m = 0.0  # true path length of the centre
        self._t0 = t0  # the first turn starts when the car is added
        self._turns = 0  # turns completed
        self.forget_motion(t0)

    @property
    def collisions(self) -> int:
        """Contacts with walls begun (a continuous contact, even at a corner, counts once)."""
        return self.wall_contacts.episodes

    @property
    def car_collisions(self) -> int:
        """Contacts with other cars begun."""
        return self.car_contacts.episodes

    @property
    def true_pose(self) -> np.ndarray:
        """World pose (x, y, yaw) of the car centre, yaw wrapped to [-pi, pi)."""
        p = self.qcar.pose
        p[2] = _wrap(p[2])
        return p

    @property
    def odom_pose(self) -> np.ndarray:
        """Dead-reckoning pose (x, y, yaw) in the car's odometry frame (its start pose)."""
        return self.odometry.pose

    @property
    def speed(self) -> float:
        """Achieved speed of the car centre, m/s (negative when reversing)."""
        return self.qcar.speed

    @property
    def steering(self) -> float:
        """Current steering angle, rad."""
        return self.qcar.steer

    def turn_end(self) -> float:
        """When (s) the lidar's current turn ends."""
        return self._t0 + (self._turns + 1) * self.lidar.params.scan_time

    def sense(self, before: tuple, t: float, dt: float) -> None:
        """After a physics step ending at ``t`` that moved the car from ``before`` (world pose,
        yaw unwrapped): settle the speed, add up the path, run the odometry, remember poses."""
        self.qcar.settle()
        after = self.qcar.pose_tuple()
        self.distance_m += math.hypot(after[0] - before[0], after[1] - before[1])
        self.odometry.step(before, after, dt)
        self._history.add(t, after, self.odometry.pose_unwrapped())

    def forget_motion(self, t: float) -> None:
        """Restart the pose history at ``t`` (after a teleport the old poses mean nothing)."""
        self._history = _History()
        self._history.add(t, self.qcar.pose_tuple(), self.odometry.pose_unwrapped())

    def scan_turn(self, segments: np.ndarray) -> SensorFrame:
        """Cast the turn that ends at ``turn_end()`` against ``segments`` and move on to the
        next turn. Each beam uses the pose at its own time with motion distortion, else all
        beams use the pose at the turn's end."""
        lidar = self.lidar
        end = self.turn_end()
        start = end - lidar.params.scan_time
        true_end = self._history.at_time(end, "true")
        odom_end = self._history.at_time(end, "odom")
        if lidar.params.motion_distortion:
            poses = self._history.at(lidar.beam_times(start), "true")
            poses = mount_poses(poses, lidar.params.mount)
        else:
            poses = mount_poses(true_end, lidar.params.mount)[0]
        scan = lidar.scan(segments, start, poses)
        true_end[2], odom_end[2] = _wrap(true_end[2]), _wrap(odom_end[2])
        self._turns += 1
        self._history.trim(end)
        return SensorFrame(self.name, scan, odom_end, true_end)

    def footprint_world(self) -> np.ndarray:
        """The body outline as 4 wall segments (4, 4) in world metres (what other lidars see)."""
        x, y, yaw = self.qcar.pose_tuple()
        c, s = math.cos(yaw), math.sin(yaw)
        hl, hw = self.params.length / 2, self.params.width / 2
        fp = [
            (x + c * u - s * v, y + s * u + c * v)
            for u, v in ((-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw))
        ]
        return np.array([(*fp[i], *fp[(i + 1) % 4]) for i in range(4)])


def _placement_error(name: str, pose, problem: str) -> ValueError:
    x, y, yaw = (float(v) for v in pose)
    return ValueError(
        f"car {name!r}: its footprint at ({x:.2f}, {y:.2f}, {yaw:.2f}) {problem}; "
        "choose a pose in free space"
    )


class Simulation:
    """Walls, cars and a fixed physics step ``dt`` (s); ``rng`` seeds every car's noise."""

    def __init__(self, walls: np.ndarray, dt: float = 0.01, rng: np.random.Generator | None = None,
                 cars_visible: bool = True):  # fmt: skip
        walls = np.asarray(walls, np.float64).reshape(-1, 4)
        if len(walls) == 0:
            raise ValueError("a simulation needs at least one wall segment")
        if not np.isfinite(walls).all():
            raise ValueError("wall coordinates must be finite numbers")
        if rng is None:
            raise ValueError(
                "Simulation needs rng=np.random.default_rng(seed), for repeatable runs"
            )
        if not 0 < dt <= 0.05:
            raise ValueError(f"physics step dt must be in (0, 0.05] s, got {dt}")
        self.walls = walls
        self.bounds = walls_bounds(walls)
        self.dt = float(dt)
        self.rng = rng
        self.cars_visible = cars_visible  # lidars see the other cars' bodies
        self.cars: dict[str, Car] = {}
        self._steps = 0
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        # pymunk's default slop (0.1) is a pixel-scale tolerance; ours is metres
        self.space.collision_slop = 0.002
        # push overlaps apart fast (90% per 1/60 s instead of 10%): a car steering into a wall
        # then sinks in by millimetres, not centimetres
        self.space.collision_bias = 0.1**60
        for x1, y1, x2, y2 in walls:
            seg = pymunk.Segment(self.space.static_body, (x1, y1), (x2, y2), WALL_RADIUS)
            seg.collision_type = WALL_TYPE
            seg.friction = 0.0
            seg.elasticity = 0.0
            self.space.add(seg)
        self._by_shape: dict[pymunk.Shape, Car] = {}
        self.space.on_collision(CAR_TYPE, WALL_TYPE, begin=self._wall_begin,
                                separate=self._wall_separate)  # fmt: skip
        self.space.on_collision(CAR_TYPE, CAR_TYPE, begin=self._car_begin,
                                separate=self._car_separate)  # fmt: skip

    # --- contacts (pymunk 7 callbacks: (arbiter, space, data), shapes in handler order) ---

    def _wall_begin(self, arbiter, space, data) -> None:
        self._by_shape[arbiter.shapes[0]].wall_contacts.begin()

    def _wall_separate(self, arbiter, space, data) -> None:
        car = self._by_shape.get(arbiter.shapes[0])  # None while a failed add_car is undone
        if car is not None:
            car.wall_contacts.end()

    def _car_begin(self, arbiter, space, data) -> None:
        for shape in arbiter.shapes:
            self._by_shape[shape].car_contacts.begin()

    def _car_separate(self, arbiter, space, data) -> None:
        for shape in arbiter.shapes:
            car = self._by_shape.get(shape)
            if car is not None:
                car.car_contacts.end()

    # --- set-up ---------------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Simulated time, seconds."""
        return self._steps * self.dt

    def add_car(self, name: str, start_pose, car: QCarParams | None = None,
                lidar: LidarParams | None = None, driver=None) -> Car:  # fmt: skip
        """Put a QCar named ``name`` at world ``start_pose`` (x, y, yaw); its odometry frame is
        that pose. Raises ValueError if the name is taken or the footprint there overlaps a
        wall or another car or leaves the walls' bounding box."""
        if name in self.cars:
            raise ValueError(f"car {name!r} exists already")
        car = car or QCarParams()
        lidar = lidar or LidarParams()
        start = np.asarray(start_pose, np.float64).reshape(-1)
        if start.shape != (3,) or not np.isfinite(start).all():
            raise ValueError(f"car {name!r}: start pose must be three numbers (x, y, yaw)")
        qcar = QCar(self.space, car, start)
        self._check_placement(name, qcar)
        # one child generator per car, spawned in order: adding a car leaves the others' noise
        car_rng = self.rng.spawn(1)[0]
        lidar_rng, odom_rng = car_rng.spawn(2)
        odometry = Odometry(car.wheelbase, car.track, car.wheel_radius, car.encoder_counts,
                            car.slip_noise, car.gyro_noise, car.gyro_bias, odom_rng)  # fmt: skip
        entry = Car(name, start, qcar, Rplidar(lidar, lidar_rng), odometry, driver, self.t)
        self.cars[name] = entry
        self._by_shape[qcar.shape] = entry
        return entry

    def _check_placement(self, name: str, qcar: QCar, ignore: Car | None = None) -> None:
        problem = self._placement_problem(qcar, ignore)
        if problem:
            if ignore is None:
                self.space.remove(qcar.body, qcar.shape)
            raise _placement_error(name, qcar.pose, problem)

    def _placement_problem(self, qcar: QCar, ignore: Car | None, cars: bool = True) -> str | None:
        """Why ``qcar`` cannot stand where it is (outside the walls' box, on a wall, on another
        car unless ``cars`` is False), or None."""
        xmin, xmax, ymin, ymax = self.bounds
        x, y, yaw = qcar.pose
        c, s = math.cos(yaw), math.sin(yaw)
        corners = qcar.params.footprint() @ np.array([[c, s], [-s, c]]) + (x, y)
        inside = (
            (corners[:, 0] >= xmin) & (corners[:, 0] <= xmax)
            & (corners[:, 1] >= ymin) & (corners[:, 1] <= ymax)
        )  # fmt: skip
        if not inside.all():
            return "lies outside the walls' bounding box"
        for hit in self.space.shape_query(qcar.shape):
            if hit.shape.collision_type == WALL_TYPE:
                return "overlaps a wall"
            other = self._by_shape.get(hit.shape)
            if cars and other is not None and other is not ignore:
                return f"overlaps car {other.name!r}"
        return None

    def check_pose_free(self, name: str, pose) -> None:
        """Raise ValueError if car ``name`` could not stand at world ``pose`` (x, y, yaw) for
        the walls alone (other cars move, so they are not checked): a kidnap target is
        checked before the run starts. The car stays where it is."""
        car = self._car(name)
        old = car.qcar.pose
        car.qcar.place(pose)
        try:
            problem = self._placement_problem(car.qcar, car, cars=False)
        finally:
            car.qcar.place(old)
        if problem:
            raise _placement_error(name, pose, problem)

    def set_driver(self, name: str, driver) -> None:
        """Replace car ``name``'s driver (anything with ``command(t, pose)`` and ``finished``)."""
        self._car(name).driver = driver

    def teleport(self, name: str, pose) -> None:
        """Kidnap car ``name``: its true pose jumps to world ``pose``, at rest; its odometry is
        not told. Raises ValueError if the car would overlap a wall or another car there."""
        car = self._car(name)
        old = car.qcar.pose
        car.qcar.place(pose)
        try:
            self._check_placement(name, car.qcar, ignore=car)
        except ValueError:
            car.qcar.place(old)
            raise
        car.forget_motion(self.t)  # the turn's beams before the jump use the new pose too

    def _car(self, name: str) -> Car:
        if name not in self.cars:
            raise ValueError(f"no car {name!r} (cars: {', '.join(self.cars) or 'none'})")
        return self.cars[name]

    def ground_truth(self, resolution: float, margin: float = 1.0):
        """The walls' occupancy grid at ``resolution`` m/cell: (bool (H, W), origin (x, y))."""
        return rasterize(self.walls, resolution, margin=margin)

    # --- running --------------------------------------------------------------------------

    def step(self) -> list[SensorFrame]:
        """Advance one physics step; return the frames of every lidar turn that ended in it."""
        t0, dt = self.t, self.dt
        cars = list(self.cars.values())
        before = [car.qcar.pose_tuple() for car in cars]
        for car, (x, y, yaw) in zip(cars, before, strict=True):
            if car.driver is None:
                speed, steer = 0.0, 0.0
            else:
                speed, steer = car.driver.command(t0, np.array([x, y, _wrap_float(yaw)]))
            car.qcar.drive(speed, steer, dt)
        self.space.step(dt)
        self._steps += 1
        t1 = self.t
        frames = []
        for car, pose in zip(cars, before, strict=True):
            car.sense(pose, t1, dt)
        for car in cars:
            while car.turn_end() <= t1 + 1e-9:
                frames.append(car.scan_turn(self._visible_to(car)))
        return frames

    def _visible_to(self, car: Car) -> np.ndarray:
        """What ``car``'s lidar can hit: the walls and, if visible, the other cars' bodies."""
        if not self.cars_visible or len(self.cars) == 1:
            return self.walls
        others = [c.footprint_world() for c in self.cars.values() if c is not car]
        return np.vstack([self.walls, *others])
