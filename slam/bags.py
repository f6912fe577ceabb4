"""Reading ROS bags (ROS 1 ``.bag``, ROS 2 bag folders with sqlite3 or MCAP storage, bare
``.mcap`` / ``.db3`` files) into a ``LaserLog``, with the ``rosbags`` library (no ROS install).

Scans are ``sensor_msgs/LaserScan`` messages, stamped by their ``header.stamp``; ``stamp_text``
is ``<sec>.<nanosec:09d>``, the stamp exactly. Odometry (``nav_msgs/Odometry``, or a
``geometry_msgs`` PoseStamped / PoseWithCovarianceStamped) is a separate, faster stream: it is
interpolated at each scan's stamp, and scans outside its time span are dropped and counted. The
laser's mount on the robot comes from ``/tf_static`` when it has a chain of transforms from the
odometry's child frame to the scans' frame.
"""

from __future__ import annotations

import math
import struct
import tempfile
import zlib
from collections import deque
from pathlib import Path

import apsw
import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Bag1Error
from rosbags.rosbag2 import ReaderError as Bag2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore

from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.logs import ROS1_MAGIC, LaserLog, LaserRecord, bag_kind

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
# odometry message type -> its pose (geometry_msgs/Pose) as a function of the message
POSE_OF = {
    "nav_msgs/msg/Odometry": lambda m: m.pose.pose,
    "geometry_msgs/msg/PoseWithCovarianceStamped": lambda m: m.pose.pose,
    "geometry_msgs/msg/PoseStamped": lambda m: m.pose,
}
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
# the robot frame when the odometry messages do not name one (pose types have no child frame)
DEFAULT_BASE_FRAME = "base_link"

# rosbags chooses its reader by the path's suffix (AnyReader: '.bag' is ROS 1, the rest ROS 2)
READER_SUFFIX = {"ros1": ".bag", "mcap": ".mcap", "sqlite3": ".db3", "ros2": ""}

# what a damaged or foreign file makes rosbags (or the storage below it) raise
READ_ERRORS = (
    AnyReaderError,
    Bag1Error,
    Bag2Error,
    SerdeError,
    TypesysError,
    apsw.Error,  # rosbags reads sqlite3 storage through apsw
    OSError,  # bz2: "Invalid data stream"
    EOFError,
    ValueError,  # bz2, and UnicodeDecodeError of a damaged name
    KeyError,  # a damaged type name or message definition
    OverflowError,  # a damaged MCAP record length
    struct.error,
    zlib.error,
)


def read_bag(path, scan_topic: str = "/scan", odom_topic: str = "/odom") -> LaserLog:
    """Read the LaserScan messages on ``scan_topic`` and the odometry on ``odom_topic`` of a ROS
    bag (ROS 1 .bag, ROS 2 folder, .mcap or .db3) into a LaserLog: ranges in m (inf for no
    return: at or above range_max, below range_min, zero or negative, NaN or infinite), angles
    angle_min + i * angle_increment rad in the laser frame, odometry (x, y, yaw) m / rad in the
    odometry frame interpolated at each scan's header stamp (s; linear in x, y, shortest arc in
    yaw). ``LaserLog.mount`` is the laser's pose (x, y, yaw) in the robot frame from /tf_static
    (zeros without one); ``LaserLog.max_range`` is the largest range_max (m).

    Raises FleetslamError (one line) for a missing or unreadable bag, a missing topic or one of
    the wrong type (naming the bag's topics and the option to give), and a bag whose scans all
    fall outside the odometry's time span."""
    path = Path(path)
    if not path.exists():
        raise FleetslamError(f"bag not found: {path}")
    if path.is_dir() and not any(path.iterdir()):
        raise FleetslamError(f"{path}: an empty folder, not a ROS bag: give a bag folder or file")
    kind = bag_kind(path)
    if kind is None:
        raise FleetslamError(
            f"{path}: not a ROS bag (a folder needs metadata.yaml; a file must be a ROS 1 .bag, "
            "a .mcap or a .db3): give the bag folder or file"
        )
    if kind == "ros1" and _head(path) != ROS1_MAGIC:
        raise FleetslamError(
            f"{path}: not a ROS 1 bag (it does not start with {ROS1_MAGIC.decode()}): give a "
            "ROS 1 bag, a ROS 2 bag folder, or its .mcap / .db3 file"
        )
    try:
        with tempfile.TemporaryDirectory() as tmp:
            with AnyReader([_reader_path(path, kind, tmp)], default_typestore=_ros2_types()) as bag:
                return _read(bag, path, scan_topic, odom_topic)
    except FleetslamError:
        raise
    except READ_ERRORS as e:
        raise FleetslamError(
            f"{path}: cannot read the bag ({type(e).__name__}: {_first_line(e)}); "
            "is it truncated or not a ROS bag?"
        ) from None


def _head(path: Path) -> bytes:
    with path.open("rb") as f:
        return f.read(len(ROS1_MAGIC))


def _ros2_types():
    """The message definitions for ROS 2 bags that carry none (ROS 1 bags always do)."""
    return get_typestore(Stores.ROS2_HUMBLE)


def _reader_path(path: Path, kind: str, tmp: str) -> Path:
    """``path``, or a link to it in ``tmp`` named with the suffix rosbags expects of its kind
    (a ROS 1 bag without .bag, an MCAP file without .mcap, a ROS 2 folder named *.bag)."""
    want = READER_SUFFIX[kind]
    if path.suffix == want or (kind == "ros2" and path.suffix != ".bag"):
        return path
    link = Path(tmp) / f"bag{want}"
    link.symlink_to(path.resolve(), target_is_directory=path.is_dir())
    return link


def _first_line(e: Exception) -> str:
    text = str(e).strip() or "no details"
    return text.splitlines()[0]


def _read(bag: AnyReader, path: Path, scan_topic: str, odom_topic: str) -> LaserLog:
    """The LaserLog of an open bag (see read_bag)."""
    topics = {c.topic: c.msgtype for c in bag.connections}
    scan_conns = _connections(bag, path, scan_topic, (SCAN_TYPE,), "--scan-topic", topics)
    odom_conns = _connections(bag, path, odom_topic, tuple(POSE_OF), "--odom-topic", topics)
    tf_conns = [c for c in bag.connections if c.topic == "/tf_static" and c.msgtype in TF_TYPES]
    scans, odom, static = _Scans(), _Odometry(), _StaticTransforms()
    collect = {scan_topic: scans.add, odom_topic: odom.add, "/tf_static": static.add}
    # one pass: every pass decompresses all of a ROS 1 bag's chunks again
    for conn, _, raw in bag.messages(scan_conns + odom_conns + tf_conns):
        collect[conn.topic](bag.deserialize(raw, conn.msgtype), conn.msgtype)
    if not scans.stamp_ns:
        raise FleetslamError(
            f"{path}: no valid LaserScan on {scan_topic} ({scans.skipped} malformed): "
            "give another topic with --scan-topic"
        )
    odom_ns, poses = odom.poses()
    if len(odom_ns) == 0:
        raise FleetslamError(
            f"{path}: no odometry message on {odom_topic}: give the odometry topic with "
            f"--odom-topic ({_describe(topics)})"
        )
    stamp_ns = np.array(scans.stamp_ns, np.int64)
    inside = (stamp_ns >= odom_ns[0]) & (stamp_ns <= odom_ns[-1])
    if not inside.any():
        raise FleetslamError(
            f"{path}: none of the {len(stamp_ns)} scans on {scan_topic} (stamps "
            f"{_span(stamp_ns)} s) falls within the odometry on {odom_topic} (stamps "
            f"{_span(odom_ns)} s): give the odometry of the same recording with --odom-topic"
        )
    at_scans = interpolate_poses(odom_ns, poses, stamp_ns[inside])
    laser_frames = {f for f, keep in zip(scans.frames, inside, strict=True) if keep}
    laser_frame = scans.frames[int(np.argmax(inside))]
    mount = chain_transform(static.edges, odom.base_frame, laser_frame)
    params = {
        "scan_topic": scan_topic,
        "odom_topic": odom_topic,
        "base_frame": odom.base_frame,
        "laser_frame": laser_frame,
        "mount_from": "/tf_static" if mount is not None else "none",
    }
    if len(laser_frames) > 1:
        params["laser_frames"] = " ".join(sorted(laser_frames))
    return LaserLog(
        _records(scans, inside, at_scans),
        np.column_stack([odom_ns / 1e9, poses]),
        skipped_lines=scans.skipped,
        params=params,
        max_range=scans.max_range if scans.max_range > 0 else float("inf"),
        mount=tuple(float(v) for v in mount) if mount is not None else (0.0, 0.0, 0.0),
        scans_without_odometry=int((~inside).sum()),
    )


def _connections(bag, path, topic, types, option, topics) -> list:
    """The bag's connections on ``topic``; FleetslamError when there is none, or when the topic
    is not of one of ``types``."""
    conns = [c for c in bag.connections if c.topic == topic]
    if not conns:
        raise FleetslamError(
            f"{path}: no topic {topic} in this bag ({_describe(topics)}): give the "
            f"{_what(option)} with {option}"
        )
    wrong = sorted({c.msgtype for c in conns if c.msgtype not in types})
    if wrong:
        raise FleetslamError(
            f"{path}: topic {topic} is {', '.join(wrong)}, not {' or '.join(types)}: give the "
            f"{_what(option)} with {option} ({_describe(topics)})"
        )
    return conns


def _what(option: str) -> str:
    return "scan topic" if option == "--scan-topic" else "odometry topic"


def _describe(topics: dict) -> str:
    if not topics:
        return "it has no topics"
    return "its topics: " + ", ".join(f"{t} ({m})" for t, m in sorted(topics.items()))


def _span(ns: np.ndarray) -> str:
    return f"{ns.min() / 1e9:.3f} .. {ns.max() / 1e9:.3f}"


class _Scans:
    """LaserScans as read: stamps (ns), stamp texts, frames, raw ranges with their limits
    (range_min, range_max) and beam angles; a message whose angle fields are not finite (or
    whose increment is zero) is skipped and counted."""

    def __init__(self):
        self.stamp_ns: list[int] = []
        self.texts: list[str] = []
        self.frames: list[str] = []
        self.raw: list[np.ndarray] = []
        self.limits: list[tuple[float, float]] = []
        self.angles: list[np.ndarray] = []
        self.skipped = 0
        self.max_range = 0.0
        self._geometry: dict[tuple, np.ndarray] = {}  # (angle_min, increment, n) -> angles

    def add(self, m, msgtype: str) -> None:
        n = len(m.ranges)
        key = (float(m.angle_min), float(m.angle_increment), n)
        if n == 0 or not (math.isfinite(key[0]) and math.isfinite(key[1]) and key[1] != 0):
            self.skipped += 1
            return
        if key not in self._geometry:
            angles = key[0] + key[1] * np.arange(n)
            angles.flags.writeable = False  # shared by every scan of this geometry
            self._geometry[key] = angles
        self.angles.append(self._geometry[key])
        self.raw.append(m.ranges)
        self.limits.append((float(m.range_min), float(m.range_max)))
        sec, nsec = int(m.header.stamp.sec), int(m.header.stamp.nanosec)
        self.stamp_ns.append(sec * 1_000_000_000 + nsec)
        self.texts.append(f"{sec}.{nsec:09d}")
        self.frames.append(m.header.frame_id.lstrip("/"))
        if math.isfinite(m.range_max):
            self.max_range = max(self.max_range, float(m.range_max))

    def ranges(self) -> list[np.ndarray]:
        """Every scan's ranges (m, float64) with no returns set to inf (see ``no_returns``),
        computed at once for all scans of a beam count."""
        out: list[np.ndarray] = [np.empty(0)] * len(self.raw)
        lengths = np.array([len(r) for r in self.raw])
        limits = np.array(self.limits, float).reshape(-1, 2)
        for n in np.unique(lengths):
            index = np.flatnonzero(lengths == n)
            block = np.stack([self.raw[i] for i in index])
            low, high = limits[index, :1], limits[index, 1:]
            for i, row in zip(index, no_returns(block, low, high), strict=True):
                out[i] = row
        return out


def no_returns(ranges, range_min, range_max) -> np.ndarray:
    """Ranges (m) as float64 with every beam that is not a return set to inf: NaN, +-inf, zero
    or negative, below ``range_min`` or at or above ``range_max`` (m; REP 117; a non-finite or
    non-positive limit is ignored). The limits broadcast against ``ranges`` (one per scan of a
    (scans, beams) block as (scans, 1) columns)."""
    r = np.asarray(ranges, np.float64)
    low, high = np.asarray(range_min, float), np.asarray(range_max, float)
    low = np.where(np.isfinite(low) & (low > 0), low, 0.0)
    high = np.where(np.isfinite(high) & (high > 0), high, np.inf)
    bad = ~np.isfinite(r) | (r <= 0) | (r < low) | (r >= high)
    return np.where(bad, np.inf, r)


class _Odometry:
    """Odometry messages as read: stamps (ns), positions and orientations, the robot frame."""

    def __init__(self):
        self.stamps: list[int] = []
        self.values: list[tuple] = []
        self.base_frame = ""

    def add(self, m, msgtype: str) -> None:
        p = POSE_OF[msgtype](m)
        q = p.orientation
        self.stamps.append(int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec))
        self.values.append((p.position.x, p.position.y, q.x, q.y, q.z, q.w))
        if not self.base_frame:
            self.base_frame = getattr(m, "child_frame_id", "").lstrip("/") or DEFAULT_BASE_FRAME

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(stamps ns (M,), poses (M, 3) x y yaw in m / rad) in stamp order, one per stamp;
        messages with a non-finite pose are left out."""
        v = np.array(self.values, float).reshape(-1, 6)
        poses = np.column_stack([v[:, 0], v[:, 1], quaternion_yaw(v[:, 2:])])
        ns = np.array(self.stamps, np.int64)
        ok = np.all(np.isfinite(poses), axis=1)
        ns, poses = ns[ok], poses[ok]
        ns, first = np.unique(ns, return_index=True)  # sorted; a repeated stamp keeps its first
        return ns, poses[first]


def quaternion_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw (rad, about z) of quaternions (..., 4) given as x, y, z, w."""
    x, y, z, w = np.moveaxis(np.asarray(q, float), -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def interpolate_poses(stamps_ns: np.ndarray, poses: np.ndarray, at_ns: np.ndarray) -> np.ndarray:
    """Poses (K, 3) x y (m) linear and yaw (rad) along the shortest arc between the two poses
    (M, 3) around each of the stamps ``at_ns`` (ns, within the stamps ``stamps_ns``, increasing);
    yaw wrapped to [-pi, pi)."""
    t = (np.asarray(stamps_ns, np.int64) - stamps_ns[0]) / 1e9  # seconds, exact enough
    at = (np.asarray(at_ns, np.int64) - stamps_ns[0]) / 1e9
    x = np.interp(at, t, poses[:, 0])
    y = np.interp(at, t, poses[:, 1])
    yaw = np.interp(at, t, np.unwrap(poses[:, 2]))  # unwrapped steps are the shortest arcs
    return np.column_stack([x, y, se2.wrap_angle(yaw)])


class _StaticTransforms:
    """{(parent, child): (x, y, yaw) m / rad} of the transforms on /tf_static."""

    def __init__(self):
        self.edges: dict[tuple[str, str], tuple[float, float, float]] = {}

    def add(self, m, msgtype: str) -> None:
        for tf in m.transforms:
            t, q = tf.transform.translation, tf.transform.rotation
            yaw = float(quaternion_yaw(np.array([q.x, q.y, q.z, q.w])))
            parent, child = tf.header.frame_id.lstrip("/"), tf.child_frame_id.lstrip("/")
            self.edges[(parent, child)] = (float(t.x), float(t.y), yaw)


def chain_transform(edges: dict, source: str, target: str) -> np.ndarray | None:
    """The pose (x, y, yaw) of frame ``target`` in frame ``source`` through the transforms
    ``edges`` {(parent, child): pose of child in parent} (walked either way); identity when the
    frames are the same, None when no chain joins them."""
    if source == target:
        return np.zeros(3)
    links: dict[str, list] = {}
    for (parent, child), pose in edges.items():
        links.setdefault(parent, []).append((child, np.asarray(pose, float)))
        links.setdefault(child, []).append((parent, se2.inverse(pose)))
    found = {source: np.zeros(3)}
    queue = deque([source])
    while queue:
        frame = queue.popleft()
        for nxt, pose in links.get(frame, []):
            if nxt not in found:
                found[nxt] = se2.compose(found[frame], pose)
                if nxt == target:
                    return found[nxt]
                queue.append(nxt)
    return None


def _records(scans: _Scans, inside: np.ndarray, poses: np.ndarray) -> list[LaserRecord]:
    """LaserRecords of the scans inside the odometry span, in stamp order."""
    index = np.flatnonzero(inside)
    order = np.argsort(np.array(scans.stamp_ns, np.int64)[index], kind="stable")
    ranges = scans.ranges()
    records = []
    for k in order:
        i = index[k]
        text = scans.texts[i]
        records.append(LaserRecord(float(text), text, ranges[i], scans.angles[i], poses[k]))
    return records
