"""Cutting one log into the logs of N robots (issue 14): windows, exact CARMEN round trip,
re-based odometry, truth.json, relations per part, and the one-line errors of ``dataset split``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fleetslam.scenarios.cli import cli
from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.log_split import (
    carmen_text,
    laser_line,
    laser_poses,
    log_stem,
    part_windows,
    read_truth,
    split_log,
)
from fleetslam.slam.logs import LaserRecord, flaser_angles, read_carmen, read_log
from tests.conftest import data_file


def flaser_log(path, n=12, stamps=None, beams=180):
    """A small CARMEN log: ``n`` FLASER scans along a curve, stamps 10 + k s (or ``stamps``)."""
    stamps = [10.0 + k for k in range(n)] if stamps is None else stamps
    lines = []
    for k, t in enumerate(stamps):
        ranges = " ".join(f"{2.0 + 0.01 * ((k + b) % 50):.2f}" for b in range(beams))
        pose = f"{0.3 * k:.3f} {0.1 * k * k / n:.3f} {0.05 * k:.4f}"
        lines.append(f"FLASER {beams} {ranges} {pose} {pose} {t:.3f} host {t:.3f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def one_error(capsys, argv, code=2) -> str:
    got = cli(argv)
    err = capsys.readouterr().err
    assert got == code, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_log_stem_drops_log_extensions_and_sanitises(tmp_path):
    assert log_stem("a/aces-corrected.log.gz") == "aces-corrected"
    assert log_stem("intel.sort.bag") == "intel.sort"
    assert log_stem("x.CLF") == "x"
    assert log_stem("intel_gfs.json") == "intel_gfs"
    assert log_stem("exp2.dat") == "exp2"
    assert log_stem("a.json.gz") == "a"
    assert log_stem("my log;rm -rf.log") == "my_log_rm_-rf"
    assert log_stem("..hidden.log") == "hidden"
    assert log_stem(".log") == "log" and log_stem("ü.log") == "_"
    assert len(log_stem("x" * 500 + ".log")) == 100
    bag = tmp_path / "run.2024.db3"  # a ROS 2 bag folder keeps its whole name
    bag.mkdir()
    assert log_stem(bag) == "run.2024.db3"


def test_windows_have_equal_scan_counts_and_reach_back_by_the_overlap():
    stamps = np.arange(10.0)
    assert part_windows(stamps, 3, 0.0) == [(0, 2), (3, 6), (7, 9)]  # 3, 4, 3 scans
    assert part_windows(stamps, 3, 2.0) == [(0, 2), (1, 6), (5, 9)]
    assert part_windows(stamps, 10, 0.0) == [(k, k) for k in range(10)]
    assert part_windows(stamps, 2, 100.0) == [(0, 4), (0, 9)]


def test_laser_lines_read_back_exactly_robotlaser1_for_other_angles(tmp_path):
    angles = np.linspace(-2.0, 2.0, 50)  # 229 deg: not the FLASER convention
    ranges = np.linspace(0.5, 6.0, 50)
    ranges[[3, 7]] = np.inf
    recs = [
        LaserRecord(5.0, "5.000", ranges, angles, np.zeros(3)),
        LaserRecord(5.1, "5.100", ranges[::-1].copy(), angles, np.zeros(3)),
    ]
    poses = np.array([[0.0, 0.0, 0.0], [0.123456789012345, -1e-7, 3.0]])
    path = tmp_path / "x.log"
    path.write_text(carmen_text(recs, poses, {"robot_use_laser": "on"}, 80.0, "a\nFLASER x"))
    back = read_carmen(path)
    assert back.skipped_lines == 0 and len(back.scans) == 2
    for a, b, pose in zip(recs, back.scans, poses, strict=True):
        assert b.stamp_text == a.stamp_text
        assert np.array_equal(b.ranges, a.ranges)  # inf (no return) read back as inf
        np.testing.assert_allclose(b.angles, a.angles, rtol=0, atol=1e-12)
        assert np.array_equal(b.odom, pose)  # every digit of the pose
    flaser = LaserRecord(1.0, "1.0", np.ones(180), flaser_angles(180), np.zeros(3))
    assert laser_line(flaser, np.zeros(3), 80.0).startswith("FLASER 180 ")


def test_beams_that_are_not_evenly_spaced_are_refused():
    rec = LaserRecord(1.0, "1.0", np.ones(3), np.array([0.0, 0.1, 0.5]), np.zeros(3))
    with pytest.raises(FleetslamError, match="not evenly spaced"):
        laser_line(rec, np.zeros(3), 80.0)


def test_a_laser_mount_is_folded_into_the_odometry():
    odom = np.array([[1.0, 2.0, np.pi / 2]])
    np.testing.assert_allclose(laser_poses(odom, (0.1, 0.0, 0.0)), [[1.0, 2.1, np.pi / 2]])
    assert laser_poses(odom, (0.0, 0.0, 0.0)) is odom


def test_split_round_trips_a_corrected_log(tmp_path):
    src_path = data_file("carmen/aces-corrected.log.gz")
    res = split_log(src_path, 3, tmp_path, overlap=60.0, max_scans=120)
    src = read_log(src_path).scans[:120]
    assert res.scans_kept == 120 and res.reference == "auto"
    assert [p.name for p in res.parts] == [f"aces-corrected_part{k}" for k in (1, 2, 3)]
    assert res.parts[0].first == 0 and res.parts[-1].last == 119
    for before, part in zip(res.parts, res.parts[1:], strict=False):
        assert part.first < before.last + 1  # the overlap: shared scans
        assert src[before.last + 1].stamp - src[part.first].stamp <= 60.0
    truth = read_truth(res.truth)
    raw = json.loads(res.truth.read_text())["maps"]
    for part in res.parts:
        back = read_log(part.path)
        mine = src[part.first : part.last + 1]
        assert back.skipped_lines == 0 and len(back.scans) == part.scans
        assert [r.stamp_text for r in back.scans] == [r.stamp_text for r in mine]
        assert all(
            np.array_equal(a.ranges, b.ranges) for a, b in zip(mine, back.scans, strict=True)
        )
        assert all(
            np.array_equal(a.angles, b.angles) for a, b in zip(mine, back.scans, strict=True)
        )
        odom = np.array([r.odom for r in back.scans])
        assert np.array_equal(odom[0], np.zeros(3))  # each part starts at the origin
        # re-based: the part's odometry seen from its frame is the log's odometry
        original = np.array([r.odom for r in mine])
        diff = se2.compose(se2.inverse(original), se2.compose(part.frame, odom))
        np.testing.assert_allclose(diff, 0.0, atol=1e-9)
        expected = se2.relative(res.parts[0].frame, part.frame)
        np.testing.assert_allclose(truth[part.name], expected, atol=1e-12)
        assert raw[part.name]["theta_deg"] == pytest.approx(np.degrees(expected[2]))
    assert np.array_equal(truth["aces-corrected_part1"], np.zeros(3))


def test_each_part_gets_the_relations_joining_its_scans(tmp_path):
    log = data_file("carmen/intel-raw-odometry.log")
    rel = data_file("relations/intel.relations")
    res = split_log(log, 2, tmp_path, max_scans=200, relations=rel)
    assert res.truth is None  # raw odometry: no reference poses
    counts = [p.relations_count for p in res.parts]
    assert sum(counts) > 0
    for part in res.parts:
        if part.relations is None:
            continue
        stamps = {r.stamp_text for r in read_log(part.path).scans}
        lines = part.relations.read_text().splitlines()
        assert len(lines) == part.relations_count
        assert all(
            round(float(t1) * 1000) in {round(float(s) * 1000) for s in stamps}
            and round(float(t2) * 1000) in {round(float(s) * 1000) for s in stamps}
            for t1, t2, *_ in (ln.split() for ln in lines)
        )


def test_the_reference_rule(tmp_path):
    raw = flaser_log(tmp_path / "raw.log")
    corrected = flaser_log(tmp_path / "site-corrected.log")
    assert split_log(raw, 2, tmp_path / "a").truth is None
    assert split_log(raw, 2, tmp_path / "b", reference="odometry").truth.is_file()
    assert split_log(corrected, 2, tmp_path / "c").truth.is_file()
    assert split_log(corrected, 2, tmp_path / "d", reference="none").truth is None
    with pytest.raises(FleetslamError, match="--reference"):
        split_log(raw, 2, tmp_path / "e", reference="maybe")


def test_frozen_stamps_need_a_rate_and_until_and_max_scans_cut(tmp_path):
    frozen = flaser_log(tmp_path / "frozen.log", n=6, stamps=[1.13486e9] * 6)
    with pytest.raises(FleetslamError, match="--rate"):
        split_log(frozen, 2, tmp_path / "a")
    res = split_log(frozen, 2, tmp_path / "b", rate=2.0, overlap=0.5)
    texts = [r.stamp_text for r in read_log(res.parts[1].path).scans]
    assert texts == ["1.000000", "1.500000", "2.000000", "2.500000"]
    log = flaser_log(tmp_path / "x.log", n=12)
    assert split_log(log, 2, tmp_path / "c", until=3.0).scans_kept == 4
    assert split_log(log, 2, tmp_path / "d", max_scans=5, until=30.0).scans_kept == 5


def test_dataset_split_cli_and_its_errors(capsys, tmp_path):
    log = flaser_log(tmp_path / "small-corrected.log", n=5)
    out = tmp_path / "out"
    assert cli(["dataset", "split", str(log), "--parts", "2", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "small-corrected_part1.log: scans 0..1" in said and "truth.json" in said
    assert sorted(p.name for p in out.iterdir()) == [
        "small-corrected_part1.log",
        "small-corrected_part2.log",
        "truth.json",
    ]
    bad = tmp_path / "bad"
    assert "--parts" in one_error(
        capsys, ["dataset", "split", str(log), "--parts", "0", "--out", str(bad)]
    )
    line = one_error(capsys, ["dataset", "split", str(log), "--parts", "6", "--out", str(bad)])
    assert "more than the 5 scans" in line
    line = one_error(
        capsys,
        ["dataset", "split", str(log), "--parts", "2", "--rate", "1", "--relations", str(log),
         "--out", str(bad)],
    )  # fmt: skip
    assert "--rate" in line
    assert "--overlap" in one_error(
        capsys,
        ["dataset", "split", str(log), "--parts", "2", "--overlap", "nan", "--out", str(bad)],
    )
    assert not bad.exists()  # nothing was written
