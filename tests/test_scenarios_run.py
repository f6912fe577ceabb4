"""End to end through the CLI: a short run writes a complete, readable run folder."""

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
import yaml
from rerun.chunk import RrdReader

FLEETSLAM = [sys.executable, "-m", "fleetslam.scenarios"]

SHORT = {
    "name": "short_loop",
    "seed": 5,
    "duration": 4.0,
    "world": {"floorplan": "loop"},
    "robots": [
        {"name": "a", "start": [10.0, 1.0, 0.0], "route": [[19, 1], [19, 14]], "slam": None},
        {"name": "b", "start": [1.0, 8.0, -1.5708], "route": [[1, 1], [10, 1]], "slam": None},
    ],
}


def write_scenario(tmp_path: Path, **changes) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump({**SHORT, **changes}))
    return path


def fleetslam(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([*FLEETSLAM, *map(str, args)], capture_output=True, text=True, **kw)


def entity_rows(rrd: Path) -> Counter:
    rows = Counter()
    for chunk in RrdReader(str(rrd)).stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
    return rows


def test_short_run_writes_the_run_folder(tmp_path):
    out = tmp_path / "run"
    done = fleetslam("run", write_scenario(tmp_path), "--out", out)
    assert done.returncode == 0, done.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["interrupted"] is False and metrics["sim_seconds"] == pytest.approx(4.0)
    for key in ("scenario", "seed", "wall_seconds", "realtime_factor"):
        assert key in metrics
    for name in ("a", "b"):
        robot = metrics["robots"][name]
        assert robot["collisions"] == 0 and robot["distance_m"] > 2.0 and robot["odom_drift_m"] >= 0
        gt = (out / "trajectories" / f"{name}.gt.tum").read_text().splitlines()
        assert len(gt) == 40 and len(gt[0].split()) == 8  # 10 Hz for 4 s
        assert (out / "trajectories" / f"{name}.odom.tum").is_file()
    assert yaml.safe_load((out / "scenario.yaml").read_text())["robots"][0]["lidar"]["rate"] == 10
    rows = entity_rows(out / "recording.rrd")
    assert rows["/world/walls"] == 1
    for name in ("a", "b"):
        for kind in ("pose", "scan"):  # every lidar turn
            assert rows[f"/world/{name}/{kind}"] == 40
        assert rows[f"/world/{name}/trajectory"] >= 3
        for entity in (f"/world/{name}/odometry", f"/metrics/speed/{name}"):  # every 0.5 s
            assert 8 <= rows[entity] <= 10, entity  # (+ the static style row)


def test_same_seed_same_numbers(tmp_path):
    runs = []
    for i in range(2):
        out = tmp_path / f"run{i}"
        assert (
            fleetslam("run", write_scenario(tmp_path), "--out", out, "--no-record").returncode == 0
        )
        runs.append(out)
        assert not (out / "recording.rrd").exists()
    for name in ("a.gt.tum", "a.odom.tum", "b.odom.tum"):
        a, b = ((r / "trajectories" / name).read_text() for r in runs)
        assert a == b
    m = [json.loads((r / "metrics.json").read_text()) for r in runs]
    assert m[0]["robots"] == m[1]["robots"]


def test_seed_option_changes_the_noise(tmp_path):
    outs = [tmp_path / "s1", tmp_path / "s2"]
    for seed, out in zip((1, 2), outs, strict=True):
        assert (
            fleetslam(
                "run", write_scenario(tmp_path), "--out", out, "--no-record", "--seed", seed
            ).returncode
            == 0
        )
    a, b = ((o / "trajectories" / "a.odom.tum").read_text() for o in outs)
    assert a != b


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"duration": 0}, "duration: Input should be greater than 0"),
        ({"robots": [{"name": "a", "start": [0.0, 0.0, 0.0]}]}, "car 'a'"),
        ({"robots": [{"name": "a", "start": [2.0, 5.0, 0.0]}]}, "car 'a'"),
        ({"world": {"map": "missing.yaml"}}, "map file not found"),
        ({"world": {"floorplan": "ofice"}}, "did you mean 'office'"),
        ({"robts": []}, "did you mean 'robots'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, changes, message):
    done = fleetslam("run", write_scenario(tmp_path, **changes), "--out", tmp_path / "run")
    assert done.returncode == 2
    assert message in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_malformed_yaml_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    done = fleetslam("run", bad)
    assert done.returncode == 2 and "malformed YAML" in done.stderr


def test_sigint_leaves_a_readable_run(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [*FLEETSLAM, "run", str(write_scenario(tmp_path, duration=600)), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    deadline = time.time() + 60
    while not (out / "recording.rrd").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["interrupted"] is True and 0 < metrics["sim_seconds"] < 600
    rows = entity_rows(out / "recording.rrd")
    assert rows["/world/a/pose"] > 0


def test_scenarios_command_lists_builtins():
    done = fleetslam("scenarios")
    assert done.returncode == 0 and "office_3qcars" in done.stdout
