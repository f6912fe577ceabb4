"""The cars' SLAM in worker processes: the same run bit for bit as in-process, a plug-in that
fails there fails as in-process, bad worker counts are refused, and no worker outlives a run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fleetslam.scenarios.car_workers import cores, worker_count
from fleetslam.scenarios.runner import Runner, run_scenario
from fleetslam.scenarios.schema import load_scenario, parse_scenario
from fleetslam.slam.errors import FleetslamError, PluginError

REPO = Path(__file__).resolve().parents[1]
ROOM = [[0, 0, 10, 0], [10, 0, 10, 8], [10, 8, 0, 8], [0, 8, 0, 0], [5, 0, 5, 3]]


def timing(key: str) -> bool:
    """A wall-clock figure (wall_seconds, slam_seconds, merge.json's t_detection, ...)."""
    return (
        key in ("realtime_factor", "seconds")
        or key.startswith("t_")
        or (key.endswith("_seconds") and key != "sim_seconds")
    )


def without_timings(value):
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if not timing(k)}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def files(folder: Path, under: str) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in (folder / under).rglob("*")}


def two_cars(first_slam: dict, duration: float = 6.0) -> dict:
    return {
        "name": "two_cars",
        "seed": 3,
        "duration": duration,
        "world": {"walls": ROOM},
        "robots": [
            {"name": "q1", "start": [2.0, 2.0, 0.0], "route": [[8, 6], [2, 6]], "slam": first_slam},
            {"name": "q2", "start": [8.0, 6.0, 3.14159], "route": [[2, 6], [8, 2]],
             "slam": {"r": 20, "T": 4}},
        ],
    }  # fmt: skip


def test_workers_give_the_in_process_run_bit_for_bit(tmp_path):
    spec, path = load_scenario("office_3qcars", duration=20)
    runs = {}
    for workers in (0, 2):
        out = tmp_path / f"w{workers}"
        runs[workers] = run_scenario(spec, out, path.parent, record=False, slam_workers=workers)
    a, b = tmp_path / "w0", tmp_path / "w2"
    assert files(a, "trajectories") == files(b, "trajectories")
    assert files(a, "maps") == files(b, "maps")
    assert without_timings(runs[0].metrics) == without_timings(runs[2].metrics)
    merge = [without_timings(json.loads((f / "merge" / "merge.json").read_text())) for f in (a, b)]
    assert merge[0] == merge[1]
    robots = runs[2].metrics["robots"]
    assert all(r["scans_used"] > 20 and r["slam_seconds"] > 0 for r in robots.values())
    assert runs[2].metrics["merge"]["merges"] >= 1


def test_a_plugin_failing_in_a_worker_fails_as_in_process(tmp_path):
    raw = two_cars({"method": "tests.failing_plugins:ExplodingSlam", "options": {"after": 12}})
    errors = {}
    for workers in (0, 2):
        with pytest.raises(PluginError) as failed:
            run_scenario(parse_scenario(raw), tmp_path / f"w{workers}", REPO, False,
                         slam_workers=workers)  # fmt: skip
        errors[workers] = str(failed.value)
    assert errors[0] == errors[2]
    assert "ExplodingSlam" in errors[2] and "the plug-in gave up" in errors[2]
    metrics = [json.loads((tmp_path / f"w{w}" / "metrics.json").read_text()) for w in (0, 2)]
    assert metrics[0]["error"] == errors[0] and metrics[0]["interrupted"] is True
    assert without_timings(metrics[0]) == without_timings(metrics[1])
    assert "gave up" in metrics[1]["robots"]["q1"]["slam_failure"]
    assert metrics[1]["robots"]["q2"]["scans_used"] > 0  # the other car's SLAM is written
    assert files(tmp_path / "w0", "trajectories") == files(tmp_path / "w2", "trajectories")
    assert (tmp_path / "w2" / "maps" / "q2.yaml").is_file()


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_no_worker_outlives_a_run_or_an_interrupt(tmp_path):
    spec = parse_scenario(two_cars({"r": 20, "T": 4}))
    done = Runner(spec, tmp_path / "done", REPO, record=False, slam_workers=2)
    pids = [p.pid for p in done.cars.processes]
    assert len(pids) == 2 and all(alive(p) for p in pids)
    assert done.cars.worker_of == {"q1": 0, "q2": 1}  # cars go to the workers in turn
    done.run()
    assert not any(alive(p) for p in pids)

    # Ctrl-C while the workers compute a step: the step's answers are taken, then they end
    cut = Runner(spec, tmp_path / "cut", REPO, record=False, slam_workers=2)
    pids = [p.pid for p in cut.cars.processes]
    turn = cut.rec.turn

    def interrupt_at_3s(*args):
        if cut.sim.t > 3.0 and any(cut.cars.pending):
            raise KeyboardInterrupt
        return turn(*args)

    cut.rec.turn = interrupt_at_3s
    with pytest.raises(KeyboardInterrupt):
        cut.run()
    assert not any(alive(p) for p in pids)
    metrics = json.loads((tmp_path / "cut" / "metrics.json").read_text())
    assert metrics["interrupted"] is True and 3.0 < metrics["sim_seconds"] < 3.2
    for name in ("q1", "q2"):
        robot = metrics["robots"][name]
        assert "slam_failure" not in robot and robot["scans_used"] > 5
        assert (tmp_path / "cut" / "trajectories" / f"{name}.slam.tum").is_file()


def test_a_worker_that_dies_ends_its_cars_slam_with_a_named_failure(tmp_path):
    spec = parse_scenario(two_cars({"r": 20, "T": 4}))
    runner = Runner(spec, tmp_path / "run", REPO, record=False, slam_workers=2)
    runner.cars.processes[1].kill()
    with pytest.raises(PluginError, match="q2.*its SLAM worker stopped"):
        runner.run()
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert "worker stopped" in metrics["robots"]["q2"]["slam_failure"]
    assert "slam_failure" not in metrics["robots"]["q1"]


def test_worker_counts():
    assert worker_count(None, 1) == 0 and worker_count(None, 0) == 0
    assert worker_count(None, 3) == (min(cores(), 3) if cores() > 1 else 0)
    assert worker_count(2, 5) == 2 and worker_count(8, 3) == 3 and worker_count(0, 3) == 0
    for bad in (-1, 10**6, 1.5, "2", True):
        with pytest.raises(FleetslamError, match="slam_workers"):
            worker_count(bad, 3)


@pytest.mark.parametrize("value", ["-1", "100000", "two"])
def test_the_cli_refuses_a_bad_worker_count_in_one_line(tmp_path, value):
    done = subprocess.run(
        [sys.executable, "-m", "fleetslam.scenarios", "run", "office_3qcars", "--slam-workers",
         value, "--out", str(tmp_path / "run")],
        capture_output=True, text=True, env={**os.environ, "COLUMNS": "200"},
    )  # fmt: skip
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--slam-workers" in lines[0], lines
    assert not (tmp_path / "run").exists()
