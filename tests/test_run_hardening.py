"""A run is safe with hostile input: names cannot escape the run folder, impossible scenarios are
refused before the folder exists, metrics.json is strict JSON, and SIGTERM / SIGKILL still leave
the run's results."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rerun.chunk import RrdReader

from fleetslam.scenarios.runner import Runner
from fleetslam.scenarios.schema import parse_scenario
from fleetslam.scenarios.signals import Interrupted, StopRequest
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.output import OutputFolder, prepare_out_dir, strict_json
from tests.processes import alive, children, wait_for

ROOM = [[0, 0, 8, 0], [8, 0, 8, 6], [8, 6, 0, 6], [0, 6, 0, 0]]


def room(**changes) -> dict:
    raw = {
        "name": "room",
        "duration": 2.0,
        "world": {"walls": ROOM},
        "robots": [
            {"name": "q1", "start": [2.0, 3.0, 0.0], "route": [[6, 3]], "slam": {"r": 10, "T": 2}}
        ],  # fmt: skip
    }
    raw.update(changes)
    return raw


def robot(**changes) -> dict:
    return {**room()["robots"][0], **changes}


@pytest.mark.parametrize("name", ["/abs/x", "../../x", "", ".hidden", "a/b", "x" * 65, "é"])
def test_robot_names_that_are_not_plain_file_names_are_refused(name):
    with pytest.raises(FleetslamError, match="robot name .*it becomes a file name"):
        parse_scenario(room(robots=[robot(name=name)]))


@pytest.mark.parametrize("parts", [("..", "x"), ("/tmp/x",), ("",), (".gt.tum",), ("a/../../x",)])
def test_output_folder_refuses_paths_outside_itself(tmp_path, parts):
    with pytest.raises(FleetslamError, match="refusing to write"):
        OutputFolder(tmp_path / "out").path(*parts)


def test_output_folder_writes_inside_and_atomically(tmp_path):
    out = OutputFolder(tmp_path / "out")
    path = out.write_json({"a": float("nan"), "b": [1.0, math.inf], "c": 2}, "sub", "m.json")
    assert path == tmp_path / "out" / "sub" / "m.json"
    data = json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"token {c}"))
    assert data == {"a": None, "b": [1.0, None], "c": 2, "null_because_not_finite": ["a", "b.1"]}
    assert sorted(p.name for p in path.parent.iterdir()) == ["m.json"]  # no temporary left


def test_strict_json_converts_numpy():
    found = []
    assert strict_json({"x": np.float32(np.nan), "y": np.arange(2)}, found) == {
        "x": None,
        "y": [0, 1],
    }
    assert found == ["x"]


def test_out_dir_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(FleetslamError, match="is a file"):
        prepare_out_dir(tmp_path / "f")
    with pytest.raises(FleetslamError, match="cannot be created"):
        prepare_out_dir(tmp_path / "f" / "sub")


@pytest.mark.parametrize(
    "raw, message",
    [
        (room(robots=[robot(route=[[6, 3], [9, 3]])]), r"robots.0.route.1 \(9, 3\) is outside"),
        (room(plan={"robot": "q1", "goal": [3, 60]}), r"plan.goal \(3, 60\) is outside"),
        (room(robots=[robot(faults={"kidnap": {"at": 1, "to": [8.0, 3.0, 0.0]}})]),
         r"footprint at \(8.00"),
        (room(robots=[robot(slam={"r": 100})], world={"walls": [[0, 0, 300, 0], [0, 0, 0, 6]]}),
         "exceeds the limit"),
        (room(merge={"detector": "surf"}), "unknown detector 'surf'"),
    ],
)  # fmt: skip
def test_impossible_scenarios_are_refused_before_the_run_folder_exists(tmp_path, raw, message):
    with pytest.raises(FleetslamError, match=message):
        Runner(parse_scenario(raw), tmp_path / "run", tmp_path, record=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "changes",
    [
        {"duration": math.nan},
        {"duration": math.inf},
        {"duration": 1e9},
        {"dt": 1e-9},
        {"seed": -1},
        {"robots": [robot(speed=math.nan)]},
        {"robots": [robot(lidar={"beams": 10_000_000})]},
        {"robots": [robot(lidar={"max_range": 1e6})]},
        {"robots": [robot(slam={"r": 1e6, "T": 2})]},
        {"robots": [robot(car={"gyro_bias": math.nan})]},
        {"robots": [robot(faults={"link_lost_at": math.inf})]},
        {"merge": {"every": 1e-6}},
        {"merge": {"resolution": math.inf}},
        {"plan": {"robot": "q1", "goal": [3, 3], "time": 1e9}},
        {"plan": {"robot": "q1", "goal": [3, 3], "radius": math.nan}},
    ],
)
def test_numbers_must_be_finite_and_bounded(changes):
    with pytest.raises(FleetslamError):
        parse_scenario(room(**changes))


def test_boundary_r_and_T_run(tmp_path):
    raw = room(robots=[robot(slam={"r": 1, "T": 1}), robot(name="q2", start=[6.0, 3.0, 3.14],
                                                           route=[[2, 3]], slam={"r": 1, "T": 1})],
               merge={"every": 1.0}, duration=3.0)  # fmt: skip
    result = Runner(parse_scenario(raw), tmp_path / "run", tmp_path, record=False).run()
    assert not result.interrupted and result.metrics["robots"]["q1"]["r"] == 1


# --- signals, through the CLI ----------------------------------------------------------------
FLEETSLAM = [sys.executable, "-m", "fleetslam.scenarios"]


def start_run(tmp_path: Path, duration: float, *options: str,
              cars: int = 1) -> tuple[subprocess.Popen, Path]:  # fmt: skip
    scenario = tmp_path / "s.yaml"
    raw = room(duration=duration)
    raw["robots"][0].update(route=[[6, 3], [6, 4.5], [2, 4.5], [2, 3]], loop_route=True)
    if cars == 2:
        raw["robots"].append(robot(name="q2", start=[6.0, 4.5, 3.14159], loop_route=True,
                                   route=[[2, 4.5], [2, 3], [6, 3], [6, 4.5]]))  # fmt: skip
    scenario.write_text(yaml.safe_dump(raw))
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [*FLEETSLAM, "run", str(scenario), "--out", str(out), *options],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # as a background job: the signal goes to the run alone
    )
    return proc, out


def read_strict(path: Path) -> dict:
    return json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"token {c}"))


def wait_for_checkpoint(out: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    """Until metrics.json is a checkpoint after t = 0 (the first one is written at t = 0)."""
    deadline = time.monotonic() + timeout
    while True:
        wait_for(out / "metrics.json", proc, timeout)
        if read_strict(out / "metrics.json")["sim_seconds"] > 0:
            return
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"no checkpoint after t = 0: {proc.communicate()}")
        time.sleep(0.2)


@pytest.mark.slow
def test_sigterm_leaves_a_complete_run_folder(tmp_path):
    proc, out = start_run(tmp_path, duration=600.0)
    wait_for_checkpoint(out, proc)  # the second checkpoint: the run is well under way
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr
    metrics = read_strict(out / "metrics.json")
    assert metrics["interrupted"] is True and 0 < metrics["sim_seconds"] < 600
    assert (out / "trajectories" / "q1.gt.tum").stat().st_size > 0
    assert (out / "maps" / "q1.yaml").is_file()
    rows = sum(ch.num_rows for ch in RrdReader(str(out / "recording.rrd")).stream())
    assert rows > 0


@pytest.mark.slow
def test_sigkill_leaves_the_last_metrics_checkpoint(tmp_path):
    proc, out = start_run(tmp_path, duration=600.0)
    wait_for_checkpoint(out, proc)
    first = read_strict(out / "metrics.json")["sim_seconds"]
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    metrics = read_strict(out / "metrics.json")
    assert metrics["interrupted"] is True and metrics["sim_seconds"] >= first > 0
    assert "q1" in metrics["robots"]


@pytest.mark.slow
@pytest.mark.parametrize(
    "how, code",
    [("SIGTERM", 143), ("SIGKILL", -signal.SIGKILL), ("Ctrl-C to the group", 130)],
)
def test_no_slam_worker_outlives_its_run(tmp_path, how, code):
    proc, out = start_run(tmp_path, 600.0, "--slam-workers", "2", cars=2)
    wait_for_checkpoint(out, proc)
    workers = children(proc.pid)
    assert len(workers) == 2, workers  # the two cars' SLAM workers (no merger here)
    if how.startswith("Ctrl-C"):  # the workers get it too, and leave it to the runner
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(getattr(signal, how))
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    deadline = time.monotonic() + 10.0  # after a SIGKILL a worker sees its parent gone
    while any(alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(pid) for pid in workers)
    metrics = read_strict(out / "metrics.json")
    assert metrics["interrupted"] is True and set(metrics["robots"]) == {"q1", "q2"}
    if how != "SIGKILL":  # the folder was written from the workers' SLAM
        for robot in metrics["robots"].values():
            assert robot["scans_used"] > 0 and "slam_failure" not in robot


def test_a_signal_stops_the_loop_at_the_next_check_and_a_second_at_once():
    with StopRequest() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        assert stop.signum == signal.SIGTERM  # noted, nothing raised mid-step
        with pytest.raises(Interrupted) as first:
            stop.check()
        assert first.value.exit_code == 143
        with pytest.raises(Interrupted):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
    assert signal.getsignal(signal.SIGTERM) is not stop._note  # handlers restored


def test_atomic_writes_never_replace_a_device_or_pipe_and_keep_the_umask(tmp_path):
    from fleetslam.slam.output import write_atomic

    pipe = tmp_path / "pipe"
    os.mkfifo(pipe)
    with pytest.raises(FleetslamError, match="not a regular file"):
        write_atomic(pipe, "x")
    assert pipe.is_fifo()
    old = os.umask(0o022)
    try:
        path = write_atomic(tmp_path / "f.txt", "x")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644
    with pytest.raises(FleetslamError, match="cannot write"):
        write_atomic(Path("/proc/fleetslam-test/x"), "x")
