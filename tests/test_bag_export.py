"""A run written as a ROS 2 bag (``fleetslam run --bag``): the topics, types and counts of the
issue, messages that say what the run's files say, a bag that survives SIGTERM, ground truth in
each car's map frame that reproduces ate_rmse_m the way evo_ape does, and a replay of the bag
that reproduces the run's own SLAM trajectory."""

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader

from fleetslam.scenarios.bag_export import body_twist, check_bag_folder, stamp_ns
from fleetslam.scenarios.schema import builtin_scenarios
from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.trajectory import read_tum

CARS = ("qcar1", "qcar2", "qcar3")
DURATION = 12.0  # simulated s: 120 turns per car
MOUNT = (0.08, 0.01, 0.05)  # qcar1's laser on the car: x, y m, yaw rad
EVO_MAX_DIFF = 0.01  # s: evo's default for associating stamps


def scenario_file(tmp: Path, duration: float) -> Path:
    """office_3qcars without merge and plan; qcar1's laser off centre, qcar2 drops beams,
    qcar3 goes blind for a second every 4 s."""
    spec = yaml.safe_load(builtin_scenarios()["office_3qcars"].read_text())
    spec["duration"] = duration
    spec.pop("merge"), spec.pop("plan")
    robots = {r["name"]: r for r in spec["robots"]}
    robots["qcar1"]["lidar"]["mount"] = list(MOUNT)
    robots["qcar2"]["lidar"]["dropout"] = 0.02
    robots["qcar3"]["faults"] = {"dropout_bursts": {"every": 4, "duration": 1, "first": 2}}
    path = tmp / "office_bag.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def run_command(scenario: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "fleetslam.scenarios", "run", str(scenario), "--out", str(out),
            "--no-record", "--bag", *extra]  # fmt: skip


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("bag")
    out = tmp / "run"
    done = subprocess.run(run_command(scenario_file(tmp, DURATION), out), capture_output=True,
                          text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out


def bag_messages(bag: Path) -> tuple[dict[str, list], list[int]]:
    """(topic -> [(log time ns, message)], every log time), in the order the reader gives."""
    out: dict[str, list] = {}
    times = []
    with AnyReader([bag]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
            times.append(t)
    return out, times


def ns_of(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def yaw_of(q) -> float:
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))


def test_bag_has_the_topics_types_and_counts(run):
    metadata = yaml.safe_load((run / "bag" / "metadata.yaml").read_text())
    info = metadata["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap" and info["relative_file_paths"] == ["bag.mcap"]
    with Reader(run / "bag") as bag:
        topics = {c.topic: (c.msgtype, c.msgcount) for c in bag.connections}
        static_qos = next(c for c in bag.connections if c.topic == "/tf_static")
        qos = static_qos.ext.offered_qos_profiles
    turns = {car: len(read_tum(run / "trajectories" / f"{car}.gt.tum")[0]) for car in CARS}
    assert all(n == round(DURATION * 10) for n in turns.values())
    expected = {"/tf": ("tf2_msgs/msg/TFMessage", sum(turns.values())),
                "/tf_static": ("tf2_msgs/msg/TFMessage", 1)}  # fmt: skip
    for car, n in turns.items():
        expected[f"/{car}/scan"] = ("sensor_msgs/msg/LaserScan", n)
        expected[f"/{car}/odom"] = ("nav_msgs/msg/Odometry", n)
        expected[f"/{car}/ground_truth"] = ("geometry_msgs/msg/PoseStamped", n)
    assert topics == expected
    assert qos and qos[0].durability == QosDurability.TRANSIENT_LOCAL and qos[0].depth == 1


def test_messages_say_what_the_run_says(run):
    msgs, times = bag_messages(run / "bag")
    assert times == sorted(times)  # the bag is in time order (each car's stamps: below)
    [(_, static)] = msgs["/tf_static"]
    mounts = {tf.child_frame_id: tf for tf in static.transforms}
    assert sorted(mounts) == [f"{car}/laser" for car in CARS]
    m = mounts["qcar1/laser"]
    assert m.header.frame_id == "qcar1/base_link"
    assert (m.transform.translation.x, m.transform.translation.y) == MOUNT[:2]
    assert yaw_of(m.transform.rotation) == pytest.approx(MOUNT[2], abs=1e-15)
    for car in CARS:
        stamps, truth = read_tum(run / "trajectories" / f"{car}.gt.tum")
        _, odometry = read_tum(run / "trajectories" / f"{car}.odom.tum")
        want_ns = [stamp_ns(s) for s in stamps]
        scans, odoms, gts = (msgs[f"/{car}/{k}"] for k in ("scan", "odom", "ground_truth"))
        for topic in (scans, odoms, gts):
            assert [ns_of(msg.header) for _, msg in topic] == want_ns
            assert [t for t, _ in topic] == want_ns
        scan = scans[0][1]
        assert scan.header.frame_id == f"{car}/laser" and len(scan.ranges) == 800
        assert scan.ranges.dtype == np.float32
        assert scan.angle_min == pytest.approx(-math.pi) and scan.time_increment == 0.0
        assert scan.angle_max == pytest.approx(math.pi - 2 * math.pi / 800)
        assert scan.angle_increment == pytest.approx(2 * math.pi / 800)
        assert (scan.scan_time, scan.range_min, scan.range_max) == pytest.approx((0.1, 0.15, 12))
        o = np.array([(m.pose.pose.position.x, m.pose.pose.position.y,
                       yaw_of(m.pose.pose.orientation)) for _, m in odoms])  # fmt: skip
        g = np.array([(m.pose.position.x, m.pose.position.y, yaw_of(m.pose.orientation))
                      for _, m in gts])  # fmt: skip
        assert np.abs(se2.wrap_angle(o - odometry)).max() < 1e-12
        assert np.abs(se2.wrap_angle(g - truth)).max() < 1e-12
        assert {m.header.frame_id for _, m in gts} == {"world"}
        assert {(m.header.frame_id, m.child_frame_id) for _, m in odoms} == {
            (f"{car}/odom", f"{car}/base_link")
        }
        # the twist is the odometry's motion: forward at about the route's 0.8 m/s
        speeds = [m.twist.twist.linear.x for _, m in odoms]
        assert 0.6 < np.median(speeds) < 0.9 and odoms[0][1].twist.twist.linear.x == 0.0
    tf = [tf for _, m in msgs["/tf"] for tf in m.transforms]
    assert {(t.header.frame_id, t.child_frame_id) for t in tf} == {
        (f"{car}/odom", f"{car}/base_link") for car in CARS
    }
    # dropped beams and blind turns stay NaN (REP 117), no returns are +inf
    qcar2 = np.concatenate([m.ranges for _, m in msgs["/qcar2/scan"]])
    assert 0.01 < np.isnan(qcar2).mean() < 0.03 and np.isposinf(qcar2).any()
    blind = sum(np.isnan(m.ranges).all() for _, m in msgs["/qcar3/scan"])
    metrics = json.loads((run / "metrics.json").read_text())
    assert blind == metrics["robots"]["qcar3"]["blind_scans"] >= 30  # from 2, 6 and 10 s


def test_gt_local_and_slam_tum_give_ate_rmse_like_evo(run):
    """evo_ape tum <car>.gt_local.tum <car>.slam.tum (no alignment): each estimate stamp is
    associated with the nearest truth stamp within 0.01 s; the RMSE of the position errors is
    metrics.json's ate_rmse_m."""
    metrics = json.loads((run / "metrics.json").read_text())
    for car in CARS:
        gt_stamps, gt = read_tum(run / "trajectories" / f"{car}.gt_local.tum")
        world_stamps, world = read_tum(run / "trajectories" / f"{car}.gt.tum")
        assert np.array_equal(gt_stamps, world_stamps)
        start = np.array(next(r["start"] for r in yaml.safe_load(
            (run / "scenario.yaml").read_text())["robots"] if r["name"] == car))  # fmt: skip
        assert np.abs(se2.wrap_angle(se2.relative(start, world) - gt)).max() < 1e-9
        stamps, est = read_tum(run / "trajectories" / f"{car}.slam.tum")
        nearest = np.abs(stamps[:, None] - gt_stamps[None, :]).argmin(axis=1)
        assert np.abs(gt_stamps[nearest] - stamps).max() < EVO_MAX_DIFF
        errors = est[:, :2] - gt[nearest, :2]
        ate = math.sqrt(np.mean(np.sum(errors**2, axis=1)))
        assert ate == pytest.approx(metrics["robots"][car]["ate_rmse_m"], rel=1e-12)


def test_replaying_the_bag_reproduces_the_run(run, tmp_path):
    """The bag's qcar1 through fleetslam.slam.replay at the car's r and T (the laser mount
    read from /tf_static, no-return beams traced to range_max as the car's SLAM does) gives
    the run's own qcar1.slam.tum and map. Any input that differs in its last bit grows to
    centimetres within seconds, so equality is tested tight."""
    from fleetslam.slam.replay import replay_log

    topics = {"scan_topic": "/qcar1/scan", "odom_topic": "/qcar1/odom"}
    result = replay_log(run / "bag", r=10, T=2.5, no_return_range=12.0, out_dir=tmp_path, **topics)
    assert result.metrics["sensor_offset"] == pytest.approx(MOUNT, abs=1e-15)
    stamps, poses = result.slam.trajectory()
    want_stamps, want = read_tum(run / "trajectories" / "qcar1.slam.tum")
    assert len(stamps) == len(want_stamps) == round(DURATION * 2.5)
    assert np.abs(stamps - want_stamps).max() < 1e-9
    assert np.abs(poses[:, :2] - want[:, :2]).max() < 1e-9
    assert np.abs(se2.wrap_angle(poses[:, 2] - want[:, 2])).max() < 1e-9
    assert (tmp_path / "map.pgm").read_bytes() == (run / "maps" / "qcar1.pgm").read_bytes()


def test_replay_command_on_the_bag(run, tmp_path):
    """The same through ``fleetslam replay``. The car's SLAM traces free space along beams
    without a return up to the lidar's range_max (GridSlam's default); the replay traces none
    unless told (real logs' max readings are often glass), so the command is given the range."""
    out = tmp_path / "replay"
    done = subprocess.run(
        [sys.executable, "-m", "fleetslam.scenarios", "replay", str(run / "bag"),
         "--scan-topic", "/qcar1/scan", "--odom-topic", "/qcar1/odom", "--r", "10", "--T", "2.5",
         "--no-return-range", "12", "--out", str(out)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    stamps, poses = read_tum(out / "trajectory.tum")
    want_stamps, want = read_tum(run / "trajectories" / "qcar1.slam.tum")
    assert np.abs(stamps - want_stamps).max() < 1e-9
    assert np.abs(poses[:, :2] - want[:, :2]).max() < 1e-9
    assert np.abs(se2.wrap_angle(poses[:, 2] - want[:, 2])).max() < 1e-9


def simulated_seconds(metrics: Path) -> float:
    """``sim_seconds`` of a run's latest metrics.json checkpoint (0 before there is one)."""
    try:
        return json.loads(metrics.read_text())["sim_seconds"]
    except (OSError, ValueError, KeyError):  # not written yet, or being replaced
        return 0.0


def test_sigterm_midway_leaves_a_readable_bag(tmp_path):
    out = tmp_path / "run"
    command = run_command(scenario_file(tmp_path, 120.0), out)
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while simulated_seconds(out / "metrics.json") < 10.0:  # the checkpoint at 10 s
            assert process.poll() is None and time.monotonic() < deadline, "no checkpoint"
            time.sleep(0.05)
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 143, stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["interrupted"] is True
    turns = len(read_tum(out / "trajectories" / "qcar1.gt.tum")[0])
    with Reader(out / "bag") as bag:
        counts = {c.topic: c.msgcount for c in bag.connections}
        scans = [c for c in bag.connections if c.topic == "/qcar1/scan"]
        read = sum(1 for _ in bag.messages(connections=scans))
    assert 100 <= turns < 1200 and counts["/qcar1/scan"] == read == turns
    assert counts["/tf_static"] == 1


def test_bag_folder_and_names_are_checked():
    with pytest.raises(FleetslamError, match="not a ROS name"):
        check_bag_folder(Path("/nonexistent/bag"), ["car-1"])
    with pytest.raises(FleetslamError, match="exists already"):
        check_bag_folder(Path(__file__).parent, ["qcar1"])


def test_body_twist_is_the_motion_in_the_body_frame():
    # a quarter turn: 1 m along the heading (pi/2) in 0.5 s, turning 0.1 rad
    vx, vy, wz = body_twist([1.0, 2.0, math.pi / 2], [1.0, 3.0, math.pi / 2 + 0.1], 0.5)
    assert (vx, vy, wz) == pytest.approx((2.0, 0.0, 0.2))
    assert body_twist([0, 0, 0], [1, 0, 0], 0.0) == (0.0, 0.0, 0.0)
