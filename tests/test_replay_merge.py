"""Several real logs mapped and merged in one command (issue 14): a split corrected log merged
back to its truth through the CLI, mixed r and T in per-log folders, truth scoring, priors by
stem, a run stopped by SIGTERM keeping the logs mapped so far, and the one-line errors."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fleetslam.merge.pipeline import map_names
from fleetslam.merge.result import MapPlacement, MergeResult, Similarity2D
from fleetslam.scenarios.cli import cli
from fleetslam.scenarios.log_merge import (
    LogReplay,
    log_folders,
    log_priors,
    per_log,
    score_against_truth,
    truth_transforms,
)
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.map_server import write_map
from fleetslam.slam.occupancy_map import OccupancyMap
from tests.conftest import data_file
from tests.test_log_split import flaser_log, one_error

CLI = [sys.executable, "-m", "fleetslam.scenarios"]


def head_of(log: Path, out: Path, first: int, last: int) -> Path:
    """The scan lines first..last-1 of a one-scan-per-line CARMEN log, as a new log ``out``."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("".join(log.read_text().splitlines(keepends=True)[first:last]))
    return out


# --- pure parts ---------------------------------------------------------------------------
def test_one_value_for_all_logs_or_one_per_log():
    assert per_log(10.0, 3, "--r") == [10.0] * 3
    assert per_log([10.0], 2, "--r") == [10.0, 10.0]
    assert per_log([1, 2, 3], 3, "--T") == [1, 2, 3]
    with pytest.raises(FleetslamError, match="--T gives 2 values for 3 logs"):
        per_log([1, 2], 3, "--T")


def test_folders_are_distinct_and_never_the_merge_folder():
    assert log_folders(["a/run.log", "b/run.log.gz", "c/RUN.clf", "merge.log", "x.bag"]) == [
        "run",
        "run_2",
        "RUN_3",
        "merge_2",
        "x",
    ]


def test_truth_is_brought_into_the_first_logs_frame_and_checked(tmp_path):
    truth = tmp_path / "truth.json"
    a, b = {"x": 1.0, "y": 0.0, "theta": np.pi / 2}, {"x": 1.0, "y": 2.0, "theta": np.pi}
    truth.write_text(json.dumps({"maps": {"a": a, "b": b}}))
    t = truth_transforms(truth, ["a", "b"])
    assert t["a"] == Similarity2D()
    assert (t["b"].x, t["b"].y, t["b"].theta) == pytest.approx((2.0, 0.0, np.pi / 2))
    with pytest.raises(FleetslamError, match="no log of this run"):
        truth_transforms(truth, ["a"])
    with pytest.raises(FleetslamError, match="no pose for c"):
        truth_transforms(truth, ["a", "b", "c"])
    for text, says in [
        ("{not json", "not a JSON file"),
        ('{"maps": []}', "a truth file is"),
        ('{"maps": {"a": {"x": 1, "y": 2}}}', "maps.a.theta"),
        ('{"maps": {"a": {"x": NaN, "y": 0, "theta": 0}}}', "maps.a.x"),
        ('{"maps": {"a": 3}}', "must be a mapping"),
    ]:
        truth.write_text(text)
        with pytest.raises(FleetslamError, match=says):
            truth_transforms(truth, ["a"])


def test_priors_may_name_a_log_by_its_stem(tmp_path):
    stems = ["p1", "p2"]
    names = map_names([tmp_path / s / "map.yaml" for s in stems])
    path = tmp_path / "priors.yaml"
    path.write_text("p2: {x: 1, y: 2, theta_deg: 90, sigma_xy: 0.5, sigma_theta_deg: 10}\n")
    priors = log_priors(path, stems, names)
    assert list(priors) == ["p2_map"] and priors["p2_map"].theta == pytest.approx(np.pi / 2)
    path.write_text("p3: {x: 1, y: 2, theta: 0, sigma_xy: 0.5, sigma_theta: 0.1}\n")
    with pytest.raises(FleetslamError, match="'p3', which is no log of this run"):
        log_priors(path, stems, names)


def test_scores_against_truth_in_the_global_frame(tmp_path):
    grid = OccupancyMap(np.zeros((20, 40), np.float32), 0.1, (0.0, 0.0, 0.0))
    runs = []
    for stem in ("a", "b", "c"):
        write_map(grid, tmp_path / stem / "map.yaml")
        runs.append(LogReplay(stem, Path(stem), 10, 1, None, tmp_path / stem, f"{stem}_map"))
    truth = {"a": Similarity2D(), "b": Similarity2D(5.0, 0.0, 0.0), "c": Similarity2D(0, 3, 1)}
    off = Similarity2D(-5.0, 0.0, np.radians(0.5))  # a in b's frame, rotated by 0.5 deg
    result = MergeResult(  # the matching graph kept b's component: b is the global frame
        "b_map",
        [
            MapPlacement("a_map", None, True, off),
            MapPlacement("b_map", None, True, Similarity2D()),
            MapPlacement("c_map", None, False, None, "no match"),
        ],
        [],
        None,
    )
    s = score_against_truth(result, truth, runs)
    assert s["reference"] == "b" and (s["total"], s["merged"], s["successes"]) == (3, 2, 2)
    a = s["maps"]["a"]
    assert a["rotation_error_deg"] == pytest.approx(0.5)
    # at a's centre (2.0, 1.0): a 0.5 deg turn about a's origin moves it by 2 |c| sin(0.25 deg)
    at_centre = 2 * np.hypot(2.0, 1.0) * np.sin(np.radians(0.25))
    assert a["translation_error_m"] == pytest.approx(at_centre) and a["success"]
    c = s["maps"]["c"]
    assert not c["merged"] and not c["success"] and c["reason"] == "no match"
    strict = score_against_truth(result, truth, runs, max_rotation_deg=0.4)
    assert strict["successes"] == 1


# --- the command line ---------------------------------------------------------------------
def test_a_split_corrected_log_merges_back_to_its_truth(tmp_path):
    """Freiburg 079's first 300 corrected scans cut into two robots sharing 30 s, replayed at
    20 and 10 cells/m, 2.5 and 1.25 Hz, merged: the transform between the two odometry frames
    is found within 0.1 m and 0.5 deg of the corrected trajectory's."""
    log = data_file("carmen/freiburg-079-corrected.log.gz")
    split, out = tmp_path / "split", tmp_path / "out"
    args = ["dataset", "split", str(log), "--parts", "2", "--overlap", "30", "--max-scans", "300"]
    done = subprocess.run([*CLI, *args, "--out", str(split)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    parts = [split / f"freiburg-079-corrected_part{k}.log" for k in (1, 2)]
    assert all(p.is_file() for p in parts) and (split / "truth.json").is_file()
    args = ["replay", *map(str, parts), "--r", "20,10", "--T", "2.5,1.25", "--merge"]
    args += ["--truth", str(split / "truth.json"), "--out", str(out)]
    done = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "maps within the success rule" in done.stdout
    merge = json.loads((out / "merge" / "merge.json").read_text())
    assert merge["reference"] == "freiburg-079-corrected_part1_map"
    scores = json.loads((out / "merge" / "metrics.json").read_text())
    assert (scores["total"], scores["merged"], scores["successes"]) == (2, 2, 2)
    second = scores["maps"]["freiburg-079-corrected_part2"]
    assert second["translation_error_m"] < 0.1 and second["rotation_error_deg"] < 0.5
    for part, r, T in zip(parts, (20, 10), (2.5, 1.25), strict=True):
        metrics = json.loads((out / part.name[:-4] / "metrics.json").read_text())
        assert (metrics["r"], metrics["T"]) == (r, T)


def test_several_logs_at_mixed_r_and_T_write_their_folders_and_merge_json(capsys, tmp_path):
    log = data_file("carmen/intel-raw-odometry.log")
    rel = data_file("relations/intel.relations")
    a = head_of(log, tmp_path / "a" / "intel.log", 0, 110)  # two logs of the same stem
    b = head_of(log, tmp_path / "b" / "intel.log", 60, 160)
    out = tmp_path / "out"
    prior = tmp_path / "priors.yaml"  # both heads keep the log's odometry frame: identity
    prior.write_text("intel_2: {x: 0, y: 0, theta: 0, sigma_xy: 0.5, sigma_theta_deg: 10}\n")
    argv = ["replay", str(a), str(b), "--r", "10,15", "--T", "1000,2", "--backend", "none"]
    argv += ["--relations", f"{rel},", "--merge", "--prior", str(prior), "--out", str(out)]
    assert cli(argv) == 0, capsys.readouterr().err
    said = capsys.readouterr().out
    assert "intel: relations used" in said and "merged " in said
    assert sorted(p.name for p in out.iterdir()) == ["intel", "intel_2", "merge", "replay.json"]
    for folder, r, T in (("intel", 10, 1000), ("intel_2", 15, 2)):
        files = sorted(p.name for p in (out / folder).iterdir())
        assert files == ["map.pgm", "map.yaml", "metrics.json", "trajectory.tum"]
        m = json.loads((out / folder / "metrics.json").read_text())
        assert (m["r"], m["T"]) == (r, T)
    assert json.loads((out / "intel" / "metrics.json").read_text())["relations_used"] > 0
    assert "relations_used" not in json.loads((out / "intel_2" / "metrics.json").read_text())
    merge = json.loads((out / "merge" / "merge.json").read_text())
    assert merge["reference"] == "intel_map"
    assert [m["name"] for m in merge["maps"]] == ["intel_map", "intel_2_map"]
    assert list(merge["priors"]) == ["intel_2_map"]  # the prior named by stem reached the merge
    assert (out / "merge" / "global.yaml").is_file()
    listed = json.loads((out / "replay.json").read_text())
    assert not listed["interrupted"] and [x["mapped"] for x in listed["logs"]] == [True, True]


def test_one_log_without_merge_writes_into_out_as_before(capsys, tmp_path):
    log = head_of(data_file("carmen/intel-raw-odometry.log"), tmp_path / "i.log", 0, 20)
    out = tmp_path / "out"
    assert cli(["replay", str(log), "--r", "10", "--T", "1000", "--out", str(out)]) == 0
    assert capsys.readouterr().out.startswith("scans used 20,")
    names = sorted(p.name for p in out.iterdir())
    assert names == ["map.pgm", "map.yaml", "metrics.json", "trajectory.tum"]


def test_bad_inputs_are_one_line_errors_before_anything_is_written(capsys, tmp_path):
    a = flaser_log(tmp_path / "a.log")
    b = flaser_log(tmp_path / "b.log")
    truth = tmp_path / "truth.json"
    out = tmp_path / "out"
    logs = [str(a), str(b)]
    cases = [
        (["--r", "10,20,30"], "--r gives 3 values for 2 logs"),
        (["--T", "1,2,3"], "--T gives 3 values for 2 logs"),
        (["--relations", "x,y,z"], "--relations gives 3 values"),
        (["--r", "10,nan"], "--r"),
        (["--r", "10,"], "--r"),
        (["--truth", str(truth)], "--truth needs --merge"),
        (["--prior", str(truth)], "--prior needs --merge"),
        (["--merge", "--truth", str(truth)], "truth.json"),  # written below, per case
    ]
    for extra, says in cases[:-1]:
        assert says in one_error(capsys, ["replay", *logs, *extra, "--out", str(out)])
    assert "--merge needs two logs" in one_error(
        capsys, ["replay", str(a), "--merge", "--out", str(out)]
    )
    for text, says in [
        ('{"maps": {"a": {"x": 0, "y": 0, "theta": 0}, "c": {"x": 1, "y": 0, "theta": 0}}}',
         "map 'c' is no log of this run"),
        ('{"maps": {"a": {"x": 0, "y": 0, "theta": 0}}}', "no pose for b"),
        ("[1, 2", "not a JSON file"),
        ('{"maps": {"a": {"x": 0, "y": "inf", "theta": 0}}}', "maps.a.y"),
    ]:  # fmt: skip
        truth.write_text(text)
        line = one_error(
            capsys, ["replay", *logs, "--merge", "--truth", str(truth), "--out", str(out)]
        )
        assert says in line, line
    assert "log file not found" in one_error(
        capsys, ["replay", str(a), str(tmp_path / "none.log"), "--out", str(out)]
    )
    assert not out.exists()


def test_a_stopped_run_keeps_the_logs_mapped_so_far(tmp_path):
    first = head_of(data_file("carmen/intel-raw-odometry.log"), tmp_path / "first.log", 0, 30)
    long = data_file("carmen/freiburg-079-corrected.log.gz")
    out = tmp_path / "out"
    argv = [*CLI, "replay", str(first), str(long), "--T", "1000", "--out", str(out)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    listed = out / "replay.json"
    deadline = time.monotonic() + 300
    while not listed.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)  # well into the second log's 4791 scans
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1].startswith("error: interrupted by SIGTERM: the logs")
    state = json.loads(listed.read_text())
    assert state["interrupted"] and [x["mapped"] for x in state["logs"]] == [True, False]
    assert (out / "first" / "map.yaml").is_file()
    assert not (out / "freiburg-079-corrected").exists()  # the unfinished log left nothing
