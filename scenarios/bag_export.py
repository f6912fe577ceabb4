"""A run as a ROS 2 bag (MCAP storage): every car's lidar turns, odometry and ground truth.

``fleetslam run --bag`` writes ``bag/`` in the run folder, with, for each car ``<car>``:

- ``/<car>/scan`` sensor_msgs/msg/LaserScan, frame ``<car>/laser``: ranges float32 as the car's
  SLAM got them, in the ROS REP 117 convention the simulated lidar already follows (+inf no
  return within range_max, -inf closer than range_min, NaN a dropped beam or a blind turn of a
  dropout burst);
- ``/<car>/odom`` nav_msgs/msg/Odometry, ``<car>/odom`` -> ``<car>/base_link``: the car's
  dead-reckoning pose in its own odometry frame (its start pose), and its twist in base_link
  (the odometry's motion since the previous turn over the time between them; zero at the
  first turn);
- ``/<car>/ground_truth`` geometry_msgs/msg/PoseStamped, frame ``world``: the true pose;
- ``/tf`` (``<car>/odom`` -> ``<car>/base_link`` at every odometry message) and ``/tf_static``
  (``<car>/base_link`` -> ``<car>/laser``, the lidar mount; one message for all cars at t = 0,
  offered transient-local, as ROS 2 publishes tf_static).

Stamps are simulated time in integer nanoseconds (the bag starts near 0, not at an epoch).

The stamp convention makes a replay reproduce the run. A car's SLAM gets each turn together with
the odometry pose at the turn's END (``RobotRun.observe``), so the scan, the odometry, the tf and
the ground truth of a turn all carry that one stamp: odometry interpolated at a scan's stamp is
exactly the pose the run's SLAM got. The simulated lidar casts every beam of a turn from the pose
at its end (``sim.world.Car.scan_turn``), so such a scan really is instantaneous at its stamp,
and its ``time_increment`` is 0 (``scan_time`` is the lidar's period, 1 / rate).

With ``motion_distortion`` the beams were cast over the turn, beam i at ``stamp - scan_time + i *
scan_time / n``. The bag keeps the same stamps and ``time_increment`` 0, which is what the run's
SLAM assumed (it does not de-skew): a replay still reproduces the run, but the scans are
distorted, and a consumer that de-skews must use those beam times rather than the header (ROS has
no way to say "the header is the last beam's time" with increasing beam times).

Written only while a car is on (a late joiner is silent until it joins, as in the run). Car
names must be ROS names (a letter or '_' first, then letters, digits, '_'). The bag is closed by
the runner's ``finally``, so Ctrl-C or SIGTERM leaves a readable bag. A SIGKILL does not: the
MCAP writer (rosbags) writes the file's summary and footer, and the bag's ``metadata.yaml``, only
at close, and no reader of rosbags opens an MCAP file without its footer; the run's last
``metrics.json`` checkpoint then says ``"bag": {"complete": false}``, and ``mcap recover``
(the MCAP command line tool) can save the complete chunks. A write that fails (disk full) ends
the bag there: ``error`` says why and the run reports it.
"""

from __future__ import annotations

import math
import re
from functools import cache
from pathlib import Path

import numpy as np

from fleetslam.sim.lidar import LaserScan, LidarParams
from fleetslam.slam.errors import FleetslamError

ROS_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
WORLD_FRAME = "world"


@cache
def typestore():
    """The ROS 2 Jazzy message types (loaded once, on the first bag)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def check_bag_folder(folder: Path, cars) -> None:
    """Refuse (FleetslamError) a bag folder that exists already or car names that are not ROS
    names, before the run starts."""
    for car in cars:
        if not ROS_NAME.fullmatch(car):
            raise FleetslamError(
                f"--bag: robot name {car!r} is not a ROS name (a letter or '_' first, then "
                "letters, digits or '_'): rename it in the scenario"
            )
    if folder.exists():
        raise FleetslamError(f"--bag: {folder} exists already: remove it or give another --out")


# --- messages: pure functions of plain values ------------------------------------------------
def stamp_ns(t: float) -> int:
    """Simulated time ``t`` (s) as integer nanoseconds."""
    return int(round(t * 1e9))


def ros_time(ns: int):
    """builtin_interfaces/msg/Time of ``ns`` nanoseconds."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return typestore().types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def header(ns: int, frame_id: str):
    """std_msgs/msg/Header at ``ns`` nanoseconds in ``frame_id``."""
    return typestore().types["std_msgs/msg/Header"](stamp=ros_time(ns), frame_id=frame_id)


def quaternion(theta: float):
    """geometry_msgs/msg/Quaternion of a rotation by ``theta`` rad about z."""
    q = typestore().types["geometry_msgs/msg/Quaternion"]
    return q(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def pose_msg(pose):
    """geometry_msgs/msg/Pose of a 2D pose (x, y, theta) in m, rad (z = 0)."""
    types = typestore().types
    point = types["geometry_msgs/msg/Point"](x=float(pose[0]), y=float(pose[1]), z=0.0)
    return types["geometry_msgs/msg/Pose"](position=point, orientation=quaternion(pose[2]))


def transform_msg(ns: int, parent: str, child: str, pose):
    """geometry_msgs/msg/TransformStamped: ``child``'s pose (x, y, theta; m, rad) in
    ``parent`` at ``ns`` nanoseconds."""
    types = typestore().types
    v = types["geometry_msgs/msg/Vector3"](x=float(pose[0]), y=float(pose[1]), z=0.0)
    t = types["geometry_msgs/msg/Transform"](translation=v, rotation=quaternion(pose[2]))
    return types["geometry_msgs/msg/TransformStamped"](
        header=header(ns, parent), child_frame_id=child, transform=t
    )


def tf_msg(transforms: list):
    """tf2_msgs/msg/TFMessage of TransformStamped messages."""
    return typestore().types["tf2_msgs/msg/TFMessage"](transforms=transforms)


def scan_msg(ns: int, frame_id: str, scan: LaserScan):
    """sensor_msgs/msg/LaserScan of a simulated turn stamped ``ns`` (its end): the beam angles
    (rad, sensor frame), ``time_increment`` 0 (the turn is taken as instantaneous at its
    stamp), ``scan_time`` s and the range limits (m) of the lidar; ranges float32 as given."""
    ranges = np.asarray(scan.ranges, np.float32)
    angle_max = scan.angle_min + (len(ranges) - 1) * scan.angle_increment
    return typestore().types["sensor_msgs/msg/LaserScan"](
        header=header(ns, frame_id),
        angle_min=float(scan.angle_min),
        angle_max=float(angle_max),
        angle_increment=float(scan.angle_increment),
        time_increment=0.0,
        scan_time=float(scan.scan_time),
        range_min=float(scan.range_min),
        range_max=float(scan.range_max),
        ranges=ranges,
        intensities=np.zeros(0, np.float32),
    )


def body_twist(previous, pose, dt: float) -> tuple[float, float, float]:
    """(vx, vy m/s, wz rad/s) in the body frame: the motion from ``previous`` to ``pose`` (x, y,
    theta; one frame) over ``dt`` s; zeros when ``dt`` is not positive."""
    if not dt > 0:
        return 0.0, 0.0, 0.0
    x0, y0, th0 = (float(v) for v in previous)
    x1, y1, th1 = (float(v) for v in pose)
    c, s = math.cos(th0), math.sin(th0)  # scalar math: numpy on 3-vectors costs 10x more
    dx, dy = c * (x1 - x0) + s * (y1 - y0), -s * (x1 - x0) + c * (y1 - y0)
    dth = (th1 - th0 + math.pi) % (2 * math.pi) - math.pi
    return dx / dt, dy / dt, dth / dt


def odometry_msg(ns: int, car: str, pose, twist: tuple[float, float, float]):
    """nav_msgs/msg/Odometry: ``pose`` (x, y, theta) in ``<car>/odom``, ``twist`` (vx, vy m/s,
    wz rad/s) in ``<car>/base_link``; covariances unknown (zeros)."""
    types = typestore().types
    vx, vy, wz = twist
    twist_msg = types["geometry_msgs/msg/Twist"](
        linear=types["geometry_msgs/msg/Vector3"](x=vx, y=vy, z=0.0),
        angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=wz),
    )
    return types["nav_msgs/msg/Odometry"](
        header=header(ns, f"{car}/odom"),
        child_frame_id=f"{car}/base_link",
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose_msg(pose), covariance=np.zeros(36)
        ),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](
            twist=twist_msg, covariance=np.zeros(36)
        ),
    )


def pose_stamped_msg(ns: int, frame_id: str, pose):
    """geometry_msgs/msg/PoseStamped of a 2D pose (x, y, theta) in ``frame_id``."""
    types = typestore().types
    return types["geometry_msgs/msg/PoseStamped"](header=header(ns, frame_id), pose=pose_msg(pose))


def tf_static_qos():
    """The QoS a ROS 2 tf_static publisher offers: reliable, transient local, keep last 1."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    default = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
               default, default, QosLiveliness.AUTOMATIC, default, False)  # fmt: skip


# --- the bag ---------------------------------------------------------------------------------
class RunBag:
    """A run's ROS 2 bag (see the module docstring): opened with its folder (which must not
    exist) and the cars' lidar settings, one ``write_turn`` per lidar turn, ``close()`` once."""

    def __init__(self, folder: Path, lidars: dict[str, LidarParams]):
        from rosbags.rosbag2 import StoragePlugin, Writer

        check_bag_folder(Path(folder), lidars)
        self.folder = Path(folder)
        self.store = typestore()
        self.writer = Writer(self.folder, version=9, storage_plugin=StoragePlugin.MCAP)
        self.error: str | None = None  # the first failed write: the bag stops there
        try:
            self.writer.open()
        except OSError as e:
            raise self._failed(e) from None
        self.closed = False
        self.topics: dict[str, object] = {}
        self.last_odometry: dict[str, tuple[float, np.ndarray]] = {}  # stamp s, pose
        self.tf = self._connection("/tf", "tf2_msgs/msg/TFMessage")
        tf_static = self._connection("/tf_static", "tf2_msgs/msg/TFMessage", [tf_static_qos()])
        for car in lidars:
            for kind, msgtype in (("scan", "sensor_msgs/msg/LaserScan"),
                                  ("odom", "nav_msgs/msg/Odometry"),
                                  ("ground_truth", "geometry_msgs/msg/PoseStamped")):  # fmt: skip
                self.topics[f"{car}/{kind}"] = self._connection(f"/{car}/{kind}", msgtype)
        mounts = [
            transform_msg(0, f"{car}/base_link", f"{car}/laser", lidar.mount)
            for car, lidar in lidars.items()
        ]
        self._write(tf_static, 0, tf_msg(mounts))

    def _connection(self, topic: str, msgtype: str, qos=()):
        return self.writer.add_connection(
            topic, msgtype, typestore=self.store, offered_qos_profiles=qos
        )

    def _write(self, connection, ns: int, message) -> None:
        if self.error is not None:
            return
        data = self.store.serialize_cdr(message, message.__msgtype__)
        try:
            self.writer.write(connection, ns, data)
        except OSError as e:
            self._failed(e)

    def _failed(self, e: OSError):
        """Note the first failed write (and drop the rest); returns it as an OutputError."""
        from fleetslam.slam.output import OutputError

        if self.error is None:
            self.error = f"cannot write the bag {self.folder} ({e.strerror or e})"
        return OutputError(self.error)

    def status(self) -> dict:
        """``{"complete", "error"}`` for metrics.json: complete once closed without an error
        (a checkpoint written during the run says incomplete: so does a killed run's bag)."""
        return {"complete": self.closed and self.error is None, "error": self.error}

    def write_turn(self, car: str, stamp: float, scan: LaserScan, odom_pose, true_pose) -> None:
        """One lidar turn of ``car``, all stamped ``stamp`` s (the turn's end): the scan (sensor
        frame, ranges as the car's SLAM got them), the odometry pose (x, y, theta; its odometry
        frame) and its tf, and the true pose (world frame)."""
        ns = stamp_ns(stamp)
        odom_pose = np.asarray(odom_pose, float)
        previous = self.last_odometry.get(car)
        twist = (0.0, 0.0, 0.0) if previous is None else body_twist(
            previous[1], odom_pose, stamp - previous[0]
        )  # fmt: skip
        self.last_odometry[car] = (stamp, odom_pose)
        self._write(self.topics[f"{car}/scan"], ns, scan_msg(ns, f"{car}/laser", scan))
        self._write(self.topics[f"{car}/odom"], ns, odometry_msg(ns, car, odom_pose, twist))
        transform = transform_msg(ns, f"{car}/odom", f"{car}/base_link", odom_pose)
        self._write(self.tf, ns, tf_msg([transform]))
        truth = pose_stamped_msg(ns, WORLD_FRAME, true_pose)
        self._write(self.topics[f"{car}/ground_truth"], ns, truth)

    def close(self) -> None:
        """Write the bag's index and metadata.yaml (a second call does nothing); after a failed
        write, or when these cannot be written, the bag is left as it is and ``error`` says
        why."""
        if self.closed:
            return
        self.closed = True
        if self.error is None:
            try:
                self.writer.close()
                return
            except OSError as e:
                self._failed(e)
        try:
            self.writer.abort()  # close the file, without its index or metadata.yaml
        except (AttributeError, OSError):
            pass


class NullBag:
    """No bag: the runner calls it all the same."""

    error = None

    def status(self) -> None:
        return None  # no bag: nothing to report

    def write_turn(self, car: str, stamp: float, scan: LaserScan, odom_pose, true_pose) -> None:
        pass

    def close(self) -> None:
        pass
