"""Log readers, evaluation metrics and the replay of real logs (library function and CLI)."""

import gzip
import json

import numpy as np
import pytest

from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.evaluation import (
    Relations,
    align_se2,
    ate_rmse,
    map_iou,
    read_relations,
    relations_error,
    rpe,
)
from fleetslam.slam.logs import read_carmen, read_exp2, read_intel_json
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.replay import replay_log
from fleetslam.slam.trajectory import read_tum
from tests.conftest import data_file

need = data_file  # a real log or relations file; the test skips without it


def flaser_line(n, ranges, pose, stamp):
    vals = " ".join(f"{r:.3f}" for r in ranges)
    p = " ".join(f"{v:.6f}" for v in pose)
    return f"FLASER {n} {vals} {p} {p} {stamp} host {stamp}\n"


CARMEN_TEXT = (
    "# CARMEN log\nPARAM robot_front_laser_max 50.0 nohost 0\n"
    + flaser_line(180, np.linspace(1, 2, 180), [1.0, 2.0, 0.5], "12.345678")
    + "FLASER 180 1.0 2.0 garbage\n"  # truncated: malformed
    + "ODOM 1.0 2.0 0.5 0 0 0 12.4 host 12.4\n"
    + "ODOM 1.0 x 0.5 0 0 0 12.4 host 12.4\n"  # malformed
    + flaser_line(361, np.r_[np.full(360, 3.0), 60.0], [1.5, 2.0, 0.6], "13.5")
    + "NEFF 42\n"
)


@pytest.mark.parametrize("gz", [False, True])
def test_carmen_reader_plain_and_gz_counts_malformed_lines(tmp_path, gz):
    path = tmp_path / ("a.log.gz" if gz else "a.log")
    if gz:
        with gzip.open(path, "wt") as f:
            f.write(CARMEN_TEXT)
    else:
        path.write_text(CARMEN_TEXT)
    log = read_carmen(path)
    assert len(log.scans) == 2 and log.skipped_lines == 2
    a, b = log.scans
    assert a.stamp_text == "12.345678" and a.stamp == pytest.approx(12.345678)
    assert np.allclose(a.odom, [1.0, 2.0, 0.5])
    assert a.angles[0] == pytest.approx(-np.pi / 2) and a.angles[1] - a.angles[0] == pytest.approx(
        np.deg2rad(1.0)
    )
    assert b.angles[-1] == pytest.approx(np.pi / 2) and len(b.ranges) == 361
    assert np.isinf(b.ranges[-1]) and np.isfinite(b.ranges[:-1]).all()  # 60 m >= 50 m max
    assert log.odometry.shape == (1, 4)


def test_carmen_reader_errors_are_one_line(tmp_path):
    with pytest.raises(FleetslamError, match="not found"):
        read_carmen(tmp_path / "missing.log")
    (tmp_path / "empty.log").write_text("# nothing\nODOM 1 2 3 0 0 0 1 h 1\n")
    with pytest.raises(FleetslamError, match="no FLASER"):
        read_carmen(tmp_path / "empty.log")


def test_intel_json_and_exp2_readers(tmp_path):
    js = {
        "map": {
            "976052892.4424": {"range": [1.0] * 180, "x": 0.1, "y": 0.2, "theta": 0.3},
            "976052890.5": {"range": [2.0] * 180, "x": 0.0, "y": 0.0, "theta": 0.0},
            "bad": {"range": [1.0]},
        }
    }
    (tmp_path / "i.json").write_text(json.dumps(js))
    log = read_intel_json(tmp_path / "i.json")
    assert [s.stamp_text for s in log.scans] == ["976052890.5", "976052892.4424"]
    assert log.skipped_lines == 1

    # exp2: us stamp, 2 unused, left/right ticks, ... 682 ranges in mm, 1 ignored token
    def row(t, left, right, mm):
        return " ".join([str(t), "0", str(left), str(right)] + ["0"] * 20 + [str(mm)] * 682 + ["0"])

    # 1000 ticks forward = a quarter turn of a 77 mm wheel (mines.py: deg = ticks * 180 / 2000)
    text = row(1000000, 0, 0, 1000) + "\n" + row(1100000, 1000, 1000, 0) + "\nshort line\n"
    (tmp_path / "e.dat").write_text(text)
    log = read_exp2(tmp_path / "e.dat")
    assert len(log.scans) == 2 and log.skipped_lines == 1
    assert log.scans[1].stamp_text == "1.100000"
    assert log.scans[1].odom[0] == pytest.approx(0.5 * np.pi * 0.077) and log.scans[1].odom[2] == 0
    assert np.isinf(log.scans[1].ranges).all() and np.allclose(log.scans[0].ranges, 1.0)
    assert np.rad2deg(log.scans[0].angles[-1] - log.scans[0].angles[0]) == pytest.approx(240)


def test_real_logs_read():
    log = read_carmen(need("carmen/intel-raw-odometry.log"))
    assert len(log.scans) == 910 and log.skipped_lines == 0
    assert log.scans[1].stamp_text == "976052892.4424"
    assert len(read_exp2(need("other/exp2.dat")).scans) == 641


# --- evaluation -------------------------------------------------------------------------------
def test_relations_metric_identity_and_known_error():
    stamps = ["1.000", "2.000", "3.000"]
    poses = np.array([[0, 0, 0], [1, 0, 0.1], [2, 0.5, 0.3]], float)
    pairs = [(0, 1), (1, 2), (0, 2)]
    rel = Relations(
        [(stamps[i], stamps[j]) for i, j in pairs],
        np.array([se2.relative(poses[i], poses[j]) for i, j in pairs]),
    )
    score = relations_error(stamps, poses, rel)
    assert score.used == 3 and score.trans_mean == pytest.approx(0, abs=1e-12)
    assert score.rot_mean_deg == pytest.approx(0, abs=1e-9)
    # shift the last pose 0.1 m along its own x: relations ending there err by 0.1 m
    moved = poses.copy()
    moved[2] = se2.compose(poses[2], [0.1, 0, 0])
    score = relations_error([1.0, 2.0, 3.0], moved, rel)
    assert np.allclose(score.trans_errors, [0, 0.1, 0.1])
    # a relation with a timestamp not in the trajectory is not used; float stamps matched to ms
    rel2 = Relations(rel.stamps + [("1.000", "9.000")], np.vstack([rel.poses, np.zeros(3)]))
    assert relations_error(["1.0004", "2.0", "3.0"], poses, rel2).used == 3


def test_read_relations(tmp_path):
    (tmp_path / "r").write_text("1.5 2.5 0.1 0.2 0 0 0 0.3\n# c\nbad line\n")
    rel = read_relations(tmp_path / "r")
    assert rel.stamps == [("1.5", "2.5")] and np.allclose(rel.poses, [[0.1, 0.2, 0.3]])
    with pytest.raises(FleetslamError):
        read_relations(tmp_path / "nope")


def test_ate_rpe_and_alignment():
    rng = np.random.default_rng(0)
    truth = np.cumsum(rng.normal(0, 0.3, (50, 3)), 0)
    assert ate_rmse(truth, truth) == 0
    shifted = truth + [0.3, -0.4, 0]
    assert ate_rmse(shifted, truth) == pytest.approx(0.5)
    moved = se2.compose([2.0, -1.0, 0.7], truth)
    assert ate_rmse(moved, truth, align=True) == pytest.approx(0, abs=1e-9)
    assert np.allclose(se2.compose(align_se2(moved, truth), moved)[:, :2], truth[:, :2])
    t, r = rpe(moved, truth)
    assert t == pytest.approx(0, abs=1e-9) and r == pytest.approx(0, abs=1e-9)


def test_map_iou_with_a_map_to_world_transform():
    truth = np.zeros((40, 60), bool)
    truth[10, 5:55] = True  # a wall, row 10 from the top, world frame, 0.1 m cells
    gt_map = OccupancyMap(truth.astype(np.float32), 0.1, (-2.0, -1.0, 0.0))
    # the robot's map frame is the world shifted by (1, 0.5): same raster, shifted origin
    est = OccupancyMap(truth.astype(np.float32), 0.1, (-3.0, -1.5, 0.0))
    assert map_iou(est, truth, 0.1, gt_map.origin, map_to_world=(1.0, 0.5, 0.0)) == 1.0
    assert map_iou(est, truth, 0.1, gt_map.origin) < 0.2
    off = np.roll(truth, 1, axis=0).astype(np.float32)
    est2 = OccupancyMap(off, 0.1, (-3.0, -1.5, 0.0))
    t = (1.0, 0.5, 0.0)
    assert map_iou(est2, truth, 0.1, gt_map.origin, t) == 0.0
    assert map_iou(est2, truth, 0.1, gt_map.origin, t, tolerance_cells=1) == pytest.approx(1.0)


# --- replay -------------------------------------------------------------------------------------
def test_replay_of_a_short_real_log_writes_exact_timestamps(tmp_path):
    log = need("carmen/intel-raw-odometry.log")
    res = replay_log(
        log,
        r=10,
        T=1000,
        out_dir=tmp_path,
        backend="none",
        max_scans=110,
        relations=need("relations/intel.relations"),
    )
    assert res.metrics["scans_used"] == 110 and res.slam.key_scans > 100
    lines = (tmp_path / "trajectory.tum").read_text().split("\n")
    log_stamps = [ln.split()[-1] for ln in log.read_text().splitlines()[:110]]
    assert [ln.split()[0] for ln in lines if ln] == log_stamps  # text exactly as in the log
    stamps, poses = read_tum(tmp_path / "trajectory.tum")
    assert len(stamps) == 110 and np.isfinite(poses).all()
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["skipped_lines"] == 0 and m["map_shape"][0] > 50
    assert (tmp_path / "map.yaml").is_file() and (tmp_path / "map.pgm").is_file()
    # the relations between neighbouring scans 97..110: local accuracy of the front end
    assert m["relations_used"] >= 10 and m["trans_error_mean_m"] < 0.05


def test_replay_cli_smoke(tmp_path):
    from typer.testing import CliRunner

    from fleetslam.scenarios.cli import app

    log = need("carmen/intel-raw-odometry.log")
    short = tmp_path / "short.log"
    short.write_text("".join(log.read_text().splitlines(keepends=True)[:15]) + "FLASER 3 x\n")
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["replay", str(short), "--T", "1000", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "1 malformed lines skipped" in result.output
    assert json.loads((out / "metrics.json").read_text())["scans_used"] == 15
    bad = CliRunner().invoke(app, ["replay", str(tmp_path / "none.log"), "--out", str(out)])
    assert bad.exit_code == 2


def test_log_pose_error_compares_the_used_scans_with_the_logs_own_poses():
    from types import SimpleNamespace

    from fleetslam.slam.replay import ReplayResult

    truth = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1], [2.0, 0.5, 0.2]])
    scans = [SimpleNamespace(stamp_text=f"{k}.0", odom=p) for k, p in enumerate(truth)]
    estimate = truth[[0, 2]] + [0.0, 0.3, 0.0]  # the used scans 0 and 2, 0.3 m off in y
    slam = SimpleNamespace(trajectory=lambda: (np.array([0.0, 2.0]), estimate))
    res = ReplayResult(slam, ["0.0", "2.0"], {}, None)
    assert res.log_pose_error(scans) == pytest.approx(0.3)
    assert res.log_pose_error(scans, align=True) == pytest.approx(0.0, abs=1e-9)
