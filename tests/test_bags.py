"""ROS bags in: bags written here with the rosbags writers (ROS 1, ROS 2 sqlite3 and MCAP) from a
known trajectory in a known room, read back by slam.bags / slam.logs and replayed; every bad bag
is a one-line FleetslamError; the shared Intel and Freiburg 079 bags match their relations."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from fleetslam.slam import se2
from fleetslam.slam.bags import chain_transform, interpolate_poses, read_bag
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.evaluation import read_relations, relations_error
from fleetslam.slam.logs import read_log
from fleetslam.slam.replay import replay_log
from tests.conftest import data_file

T0 = 1_700_000_000  # s: the recording's start, unix time
HALF_ROOM = 4.0  # m: the room is the square |x|, |y| <= 4 around the odometry origin
BEAMS, ANGLE_MIN, ANGLE_INC = 240, -2.0, 4.0 / 239
RANGE_MIN, RANGE_MAX = 0.1, 6.0
SCAN_DT, ODOM_DT = 0.1, 0.02  # s: 10 Hz scans, 50 Hz odometry, separate streams
N_SCANS = 40
# the laser on the robot through two static transforms: base_link -> plate -> laser
PLATE, LASER_ON_PLATE = (0.10, 0.0, 0.0), (0.05, 0.02, 0.1)
MOUNT = tuple(se2.compose(PLATE, LASER_ON_PLATE))


def truth(t: np.ndarray) -> np.ndarray:
    """Robot poses (x, y, yaw) at t s after T0: a straight drive, yaw crossing +-pi at t = 2 s
    (linear in t, so interpolated odometry is exact)."""
    t = np.asarray(t, float)
    return np.column_stack([-1.0 + 0.4 * t, -0.5 + 0.2 * t, se2.wrap_angle(np.pi - 0.1 + 0.05 * t)])


def room_ranges(laser: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Distances (m) from the laser pose to the square room's walls along each beam."""
    a = laser[2] + angles
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = (np.sign(c) * HALF_ROOM - laser[0]) / c
        ty = (np.sign(s) * HALF_ROOM - laser[1]) / s
    return np.fmin(np.abs(tx), np.abs(ty))


def scan_times() -> np.ndarray:
    """Scan stamps (s after T0): 10 Hz, not on the odometry's 50 Hz ticks; the first and the
    last fall outside the odometry (which runs 0.0 .. 3.9 s)."""
    return np.concatenate([[-0.05], 0.013 + SCAN_DT * np.arange(N_SCANS - 2), [4.5]])


def odom_times() -> np.ndarray:
    return ODOM_DT * np.arange(196)


def split(t: float) -> tuple[int, int]:
    """(sec, nanosec) of the stamp t s after T0 (integers: a float of T0 + t is 0.2 us coarse)."""
    ns = T0 * 1_000_000_000 + round(t * 1e9)
    return ns // 1_000_000_000, ns % 1_000_000_000


def nanoseconds(t: float) -> int:
    sec, nsec = split(t)
    return sec * 1_000_000_000 + nsec


def stamp_text(t: float) -> str:
    sec, nsec = split(t)
    return f"{sec}.{nsec:09d}"


class Messages:
    """Builds the messages of one typestore (ROS 1 headers carry seq, ROS 2 ones do not)."""

    def __init__(self, store):
        self.ts = store
        self.ros1 = any(name == "seq" for name, _ in store.fielddefs["std_msgs/msg/Header"][1])

    def header(self, t: float, frame: str):
        sec, nsec = split(t)
        stamp = self.ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        kw = {"seq": 0} if self.ros1 else {}
        return self.ts.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **kw)

    def scan(self, t: float, ranges: np.ndarray):
        return self.ts.types["sensor_msgs/msg/LaserScan"](
            header=self.header(t, "laser"),
            angle_min=ANGLE_MIN,
            angle_max=ANGLE_MIN + ANGLE_INC * (BEAMS - 1),
            angle_increment=ANGLE_INC,
            time_increment=0.0,
            scan_time=SCAN_DT,
            range_min=RANGE_MIN,
            range_max=RANGE_MAX,
            ranges=np.asarray(ranges, np.float32),
            intensities=np.zeros(0, np.float32),
        )

    def pose(self, p):
        g = self.ts.types
        q = g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(p[2] / 2), w=np.cos(p[2] / 2))
        point = g["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=0.0)
        return g["geometry_msgs/msg/Pose"](position=point, orientation=q)

    def odometry(self, t: float, p):
        g = self.ts.types
        zero3 = g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        twist = g["geometry_msgs/msg/Twist"](linear=zero3, angular=zero3)
        return g["nav_msgs/msg/Odometry"](
            header=self.header(t, "odom"),
            child_frame_id="base_link",
            pose=g["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(p), covariance=np.zeros(36)
            ),
            twist=g["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )

    def pose_stamped(self, t: float, p):
        return self.ts.types["geometry_msgs/msg/PoseStamped"](
            header=self.header(t, "odom"), pose=self.pose(p)
        )

    def tf_static(self):
        g = self.ts.types

        def link(parent, child, p):
            q = g["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=np.sin(p[2] / 2), w=np.cos(p[2] / 2)
            )
            v = g["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=0.0)
            return g["geometry_msgs/msg/TransformStamped"](
                header=self.header(0.0, parent),
                child_frame_id=child,
                transform=g["geometry_msgs/msg/Transform"](translation=v, rotation=q),
            )

        # listed child first, so the reader has to walk the chain, not just read it in order
        links = [link("plate", "laser", LASER_ON_PLATE), link("base_link", "plate", PLATE)]
        return g["tf2_msgs/msg/TFMessage"](transforms=links)


def synthetic_ranges() -> list[np.ndarray]:
    """The scans' ranges in the room; scan 1 has the no-return cases in beams 0..5."""
    angles = ANGLE_MIN + ANGLE_INC * np.arange(BEAMS)
    lasers = se2.compose(truth(scan_times()), np.array(MOUNT))
    out = [room_ranges(laser, angles) for laser in lasers]
    out[1][:6] = [RANGE_MAX, 0.0, np.nan, np.inf, RANGE_MIN / 2, -1.0]
    return out


def messages(
    store, scan_topic="/scan", odom_topic="/odom", odom="odometry", tf=True, shift=0.0, odoms=None
):
    """(topic, type, [(stamp ns, message)]) of a synthetic recording; ``shift`` s moves the
    odometry's stamps (an unrelated recording), ``odoms`` keeps only the first odometry
    messages."""
    m = Messages(store)
    scans = [
        (nanoseconds(t), m.scan(t, r))
        for t, r in zip(scan_times(), synthetic_ranges(), strict=True)
    ]
    make = getattr(m, odom)
    odo_type = "nav_msgs/msg/Odometry" if odom == "odometry" else "geometry_msgs/msg/PoseStamped"
    odos = [
        (nanoseconds(t + shift), make(t + shift, p))
        for t, p in zip(odom_times(), truth(odom_times()), strict=True)
    ]
    out = [("/scan" if scan_topic is None else scan_topic, "sensor_msgs/msg/LaserScan", scans)]
    if odom_topic is not None:
        out.append((odom_topic, odo_type, odos[:odoms]))
    if tf:
        out.append(("/tf_static", "tf2_msgs/msg/TFMessage", [(T0 * 10**9, m.tf_static())]))
    return out


def ros1_types():
    """The ROS 1 Noetic types plus tf2_msgs/TFMessage, which rosbags' Noetic store lacks."""
    store = get_typestore(Stores.ROS1_NOETIC)
    tf = "geometry_msgs/TransformStamped[] transforms"
    store.register(get_types_from_msg(tf, "tf2_msgs/msg/TFMessage"))
    return store


def write_ros1(path: Path, **kw) -> Path:
    """A ROS 1 bag with BZ2 chunks (like the shared bags)."""
    store = ros1_types()
    writer = Writer1(path)
    writer.set_compression(Writer1.CompressionFormat.BZ2)
    with writer:
        for topic, msgtype, msgs in messages(store, **kw):
            conn = writer.add_connection(topic, msgtype, typestore=store)
            for ns, msg in msgs:
                writer.write(conn, ns, store.serialize_ros1(msg, msgtype))
    return path


def write_ros2(path: Path, storage: StoragePlugin, **kw) -> Path:
    """A ROS 2 bag folder (version 9) with sqlite3 or MCAP storage."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(path, version=9, storage_plugin=storage) as writer:
        for topic, msgtype, msgs in messages(store, **kw):
            conn = writer.add_connection(topic, msgtype, typestore=store)
            for ns, msg in msgs:
                writer.write(conn, ns, store.serialize_cdr(msg, msgtype))
    return path


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bags")
    return {
        "ros1": write_ros1(root / "synthetic.bag"),
        "sqlite3": write_ros2(root / "sqlite_bag", StoragePlugin.SQLITE3),
        "mcap": write_ros2(root / "mcap_bag", StoragePlugin.MCAP),
    }


def one_line_error(fn, *args, match: str, **kw) -> str:
    with pytest.raises(FleetslamError) as e:
        fn(*args, **kw)
    message = str(e.value)
    assert match in message and "\n" not in message and e.value.exit_code == 2, message
    return message


# --- reading ----------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_bag_scans_stamps_angles_odometry_mount(bags, kind):
    log = read_log(bags[kind])
    times = scan_times()[1:-1]
    assert len(log.scans) == N_SCANS - 2 and log.scans_without_odometry == 2
    assert [s.stamp_text for s in log.scans] == [stamp_text(t) for t in times]
    assert log.scans[0].stamp_text == "1700000000.013000000"
    assert all(abs(s.stamp - T0 - t) < 1e-6 for s, t in zip(log.scans, times, strict=True))
    f32 = np.float32
    angles = float(f32(ANGLE_MIN)) + float(f32(ANGLE_INC)) * np.arange(BEAMS)
    np.testing.assert_allclose(log.scans[5].angles, angles, atol=1e-12)
    # odometry at 50 Hz interpolated at the 10 Hz scan stamps: exact for this linear motion,
    # also across the yaw's jump from +pi to -pi
    odom = np.array([s.odom for s in log.scans])
    np.testing.assert_allclose(odom[:, :2], truth(times)[:, :2], atol=1e-9)
    assert np.abs(se2.wrap_angle(odom[:, 2] - truth(times)[:, 2])).max() < 1e-9
    assert odom[:, 2].max() > 3.1 and odom[:, 2].min() < -3.1
    assert log.odometry.shape == (len(odom_times()), 4)
    np.testing.assert_allclose(log.mount, MOUNT, atol=1e-6)
    assert log.max_range == RANGE_MAX and log.params["mount_from"] == "/tf_static"
    # ranges equal the room's walls up to float32; no-return beams are inf
    expected = synthetic_ranges()[2]
    np.testing.assert_allclose(
        log.scans[1].ranges, np.where(expected >= RANGE_MAX, np.inf, expected), rtol=1e-6
    )
    assert np.isinf(log.scans[0].ranges[:6]).all() and np.isfinite(log.scans[0].ranges[6:]).any()


def test_bare_storage_files_and_unnamed_ros1_bag(bags, tmp_path):
    mcap = next(bags["mcap"].glob("*.mcap"))
    db3 = next(bags["sqlite3"].glob("*.db3"))
    noname = tmp_path / "recording"  # a ROS 1 bag without .bag, known by its first bytes
    noname.write_bytes(bags["ros1"].read_bytes())
    for path in (mcap, db3, noname):
        assert len(read_log(path).scans) == N_SCANS - 2


def test_ros2_bag_without_definitions_uses_the_humble_types(bags, tmp_path):
    """ros2 bag (humble) writes no message definitions: the reader falls back to a typestore."""
    path = tmp_path / "humble"
    path.mkdir()
    for f in bags["sqlite3"].iterdir():
        (path / f.name).write_bytes(f.read_bytes())
    with sqlite3.connect(next(path.glob("*.db3"))) as db:
        db.execute("DELETE FROM message_definitions")
    assert len(read_bag(path).scans) == N_SCANS - 2


def test_pose_stamped_odometry(tmp_path):
    log = read_bag(
        write_ros1(tmp_path / "p.bag", odom="pose_stamped", odom_topic="/pose"), odom_topic="/pose"
    )
    times = scan_times()[1:-1]
    np.testing.assert_allclose(
        np.array([s.odom for s in log.scans])[:, :2], truth(times)[:, :2], atol=1e-9
    )
    np.testing.assert_allclose(log.mount, MOUNT, atol=1e-6)  # base_link by convention


def test_no_tf_static_means_no_mount(tmp_path):
    log = read_bag(write_ros1(tmp_path / "n.bag", tf=False))
    assert log.mount == (0.0, 0.0, 0.0) and log.params["mount_from"] == "none"


def test_interpolation_and_chain_helpers():
    stamps = np.array([0, 10**9], np.int64)
    poses = np.array([[0.0, 0.0, np.pi - 0.1], [1.0, 2.0, -np.pi + 0.1]])
    p = interpolate_poses(stamps, poses, np.array([250_000_000, 500_000_000]))
    np.testing.assert_allclose(p[:, :2], [[0.25, 0.5], [0.5, 1.0]])
    np.testing.assert_allclose(np.abs(p[1, 2]), np.pi)  # the short way round, not through 0
    edges = {("a", "b"): (1.0, 0.0, np.pi / 2), ("c", "b"): (0.0, 1.0, 0.0)}
    ac = chain_transform(edges, "a", "c")  # a -> b, then b -> c against an edge's direction
    np.testing.assert_allclose(se2.compose(ac, (0.0, 1.0, 0.0)), (1.0, 0.0, np.pi / 2), atol=1e-12)
    assert chain_transform(edges, "a", "x") is None
    np.testing.assert_allclose(chain_transform(edges, "a", "a"), 0.0)


# --- replay -----------------------------------------------------------------------------------
def test_replay_bag_gives_the_trajectory_and_uses_the_mount(bags, tmp_path):
    times = scan_times()[1:-1]
    rel = tmp_path / "synthetic.relations"
    pairs = [(i, i + 10) for i in range(0, 25, 3)]
    lines = []
    for i, j in pairs:
        d = se2.relative(truth(times[i : i + 1])[0], truth(times[j : j + 1])[0])
        lines.append(f"{T0 + times[i]:.6f} {T0 + times[j]:.6f} {d[0]} {d[1]} 0 0 0 {d[2]}")
    rel.write_text("\n".join(lines) + "\n")
    res = replay_log(
        bags["ros1"], r=20, T=1000, relations=rel, out_dir=tmp_path / "out", backend="none"
    )
    assert res.metrics["scans_used"] == N_SCANS - 2 and res.metrics["scans_without_odometry"] == 2
    np.testing.assert_allclose(res.metrics["sensor_offset"], MOUNT, atol=1e-6)
    assert res.relations.used == len(pairs) and res.relations.trans_mean < 0.05
    assert res.relations.rot_mean_deg < 1.0
    _, poses = res.slam.trajectory()
    assert np.hypot(*(poses[:, :2] - truth(times)[:, :2]).T).max() < 0.05  # odometry frame
    tum = (tmp_path / "out" / "trajectory.tum").read_text().split()
    assert tum[0] == stamp_text(times[0])
    other = replay_log(
        bags["ros1"], r=20, T=1000, backend="none", max_scans=2, sensor_offset=(0, 0, 0)
    )
    assert other.metrics["sensor_offset"] == [0.0, 0.0, 0.0]  # the caller's offset wins


# --- bad bags ---------------------------------------------------------------------------------
def test_missing_topics_name_what_the_bag_has(tmp_path):
    path = write_ros1(tmp_path / "b.bag", scan_topic="/base_scan")
    msg = one_line_error(read_bag, path, match="no topic /scan")
    assert "/base_scan (sensor_msgs/msg/LaserScan)" in msg and "--scan-topic" in msg
    path = write_ros1(tmp_path / "c.bag", odom_topic=None)
    msg = one_line_error(read_log, path, match="no topic /odom")
    assert "--odom-topic" in msg and "/tf_static (tf2_msgs/msg/TFMessage)" in msg
    msg = one_line_error(
        read_log, path, odom_topic="/scan", match="/scan is sensor_msgs/msg/LaserScan"
    )
    assert "nav_msgs/msg/Odometry" in msg and "--odom-topic" in msg
    one_line_error(read_log, path, scan_topic="/tf_static", match="--scan-topic")


def test_odometry_topic_without_messages(tmp_path):
    path = write_ros2(tmp_path / "silent", StoragePlugin.SQLITE3, odoms=0)
    one_line_error(read_log, path, match="no odometry message on /odom")


def test_scans_outside_the_odometry(tmp_path):
    path = write_ros2(tmp_path / "far", StoragePlugin.MCAP, shift=100.0)
    one_line_error(read_log, path, match="none of the 40 scans on /scan")


def test_damaged_files_and_folders(bags, tmp_path):
    data = bags["ros1"].read_bytes()
    (tmp_path / "half.bag").write_bytes(data[: len(data) // 2])
    (tmp_path / "noise.bag").write_bytes(np.random.default_rng(1).bytes(5000))
    (tmp_path / "noise.mcap").write_bytes(np.random.default_rng(2).bytes(5000))
    mcap = next(bags["mcap"].glob("*.mcap")).read_bytes()
    (tmp_path / "half.mcap").write_bytes(mcap[: len(mcap) // 2])
    db3 = next(bags["sqlite3"].glob("*.db3")).read_bytes()
    (tmp_path / "half.db3").write_bytes(db3[: len(db3) // 3])
    (tmp_path / "empty").mkdir()
    (tmp_path / "notabag").mkdir()
    (tmp_path / "notabag" / "notes.txt").write_text("hello")
    (tmp_path / "badmeta").mkdir()
    (tmp_path / "badmeta" / "metadata.yaml").write_text("rosbag2_bagfile_information: [")
    for name in ("half.bag", "half.mcap", "noise.mcap", "half.db3", "badmeta"):
        one_line_error(read_log, tmp_path / name, match="cannot read the bag")
    one_line_error(read_log, tmp_path / "noise.bag", match="not a ROS 1 bag")
    one_line_error(read_bag, tmp_path / "empty", match="an empty folder")
    one_line_error(read_bag, tmp_path / "notabag", match="not a ROS bag")
    one_line_error(read_bag, tmp_path / "nothere.bag", match="bag not found")
    one_line_error(read_log, tmp_path / "notabag", match="is a folder")  # as before bags


def test_cli_replay_of_a_bad_bag_is_one_line_and_exit_2(tmp_path):
    path = write_ros1(tmp_path / "b.bag", scan_topic="/base_scan")
    cmd = [
        sys.executable,
        "-m",
        "fleetslam.scenarios",
        "replay",
        str(path),
        "--out",
        str(tmp_path / "o"),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "no topic /scan" in lines[0] and "Traceback" not in done.stderr


# --- the shared bags (SOURCES.md sec. 7) ------------------------------------------------------
@pytest.mark.parametrize(
    ("bag", "relations", "scans", "mount_x"),
    [
        ("intel.sort.bag", "intel.relations", 13631, 0.0),
        ("fr079.sort.bag", "fr079.relations", 4934, 0.04),
    ],
)
def test_shared_bags_match_all_their_relations(bag, relations, scans, mount_x):
    log = read_log(data_file(f"bags/{bag}"))
    rel = read_relations(data_file(f"relations/{relations}"))
    assert len(log.scans) + log.scans_without_odometry == scans and log.skipped_lines == 0
    assert log.mount == pytest.approx((mount_x, 0.0, 0.0), abs=1e-9)
    assert log.max_range == 80.0 and log.scans[0].angles[0] == pytest.approx(-np.pi / 2)
    odom = np.array([s.odom for s in log.scans])
    score = relations_error([s.stamp_text for s in log.scans], odom, rel)
    assert score.used == len(rel.stamps)
