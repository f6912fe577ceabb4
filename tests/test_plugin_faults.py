"""A misbehaving plug-in never hangs, crashes or silently passes a run (issue 25, items 1-8):
a call that does not return times out (slam/merge.timeout_s), SIGTERM stops a run whatever the
plug-in does, SystemExit and KeyboardInterrupt from its code are its failure, every value it
returns is checked, its protocol is checked at load, a module that exits at import is an
error, the bench marks its failures, and no worker, merger or temporary folder outlives a
SIGKILL. The plug-ins are in tests/failing_plugins.py."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import fleetslam
from fleetslam.slam.errors import FleetslamError, PluginError
from fleetslam.slam.watchdog import CallFailed, Interrupted, guarded_call, one_line
from tests.processes import alive, children

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "fleetslam.scenarios"]
ROOM = [[0, 0, 10, 0], [10, 0, 10, 8], [10, 8, 0, 8], [0, 8, 0, 0], [5, 0, 5, 3]]
P = "tests.failing_plugins"


def car(name: str, start, route, method: str, **slam) -> dict:
    return {"name": name, "start": start, "route": route,
            "slam": {"method": method, "r": 10, "T": 2, **slam}}  # fmt: skip


def scenario(slam_method: str = "tests.plugin_examples:OdometrySlam", merge: dict | None = None,
             cars: int = 1, duration: float = 5.0, **slam) -> dict:  # fmt: skip
    """A 10 x 8 m room, one car (or two, with ``merge``) running ``slam_method``."""
    robots = [car("q1", [2.0, 2.0, 0.0], [[8, 6], [2, 6]], slam_method, **slam)]
    if cars > 1:
        robots.append(car("q2", [8.0, 6.0, 3.14159], [[2, 6], [8, 2]], slam_method, **slam))
    raw = {"name": "faults", "seed": 1, "duration": duration, "world": {"walls": ROOM},
           "robots": robots}  # fmt: skip
    if merge is not None:
        raw["merge"] = {"every": 2, **merge}
    return raw


def env(**extra) -> dict:
    return {**os.environ, "PYTHONPATH": str(REPO), **{k: str(v) for k, v in extra.items()}}


def cli_run(tmp_path: Path, raw: dict, *args, timeout: float = 120, **extra):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(raw))
    out = tmp_path / "run"
    done = subprocess.run([*CLI, "run", str(path), "--no-record", "--out", str(out), *args],
                          capture_output=True, text=True, cwd=REPO, timeout=timeout,
                          env=env(**extra))  # fmt: skip
    return done, out


def error_line(stderr: str) -> str:
    """The one ``error:`` line of a command's stderr (progress lines aside); no traceback."""
    assert "Traceback" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, stderr
    return errors[0]


def metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


# --- 1. a call that does not return ------------------------------------------------------------
@pytest.mark.parametrize("workers", ["0", "1"])
def test_a_slam_plugin_that_sleeps_times_out_with_exit_4(tmp_path, workers):
    t0 = time.monotonic()
    raw = scenario(f"{P}:SlowSlam", timeout_s=1)
    done, out = cli_run(tmp_path, raw, "--slam-workers", workers)
    assert done.returncode == 4, done.stderr
    assert time.monotonic() - t0 < 60
    why = f"SLAM method '{P}:SlowSlam' of car 'q1': add_scan did not return within 1 s"
    assert why in error_line(done.stderr)
    m = metrics(out)
    assert m["interrupted"] is True and why in m["error"]
    assert done.stdout.strip() == str(out)


def test_a_merge_plugin_that_sleeps_times_out_with_exit_4(tmp_path):
    raw = scenario(merge={"method": f"{P}:slow_pair", "timeout_s": 1}, cars=2)
    done, out = cli_run(tmp_path, raw)
    assert done.returncode == 4, done.stderr
    why = f"merge method '{P}:slow_pair' did not return within 1 s (maps 'q1' and 'q2')"
    assert why in error_line(done.stderr) and why in metrics(out)["error"]


@pytest.mark.parametrize(
    "where, workers",
    [("slam", "0"), ("slam", "1"), ("stubborn", "0"), ("merge", None)],
)
def test_sigterm_stops_a_run_inside_a_plugin_within_seconds(tmp_path, where, workers):
    """The run is inside a plug-in call that sleeps for an hour (a merge plug-in: the runner
    waits on the merger); SIGTERM still ends it with its folder written, exit 143."""
    if where == "merge":
        raw = scenario(merge={"method": f"{P}:slow_pair"}, cars=2, duration=20)
    else:
        raw = scenario(f"{P}:{'StubbornSlam' if where == 'stubborn' else 'SlowSlam'}")
    path, out, mark = tmp_path / "s.yaml", tmp_path / "run", tmp_path / "mark"
    path.write_text(yaml.safe_dump(raw))
    args = [*CLI, "run", str(path), "--no-record", "--out", str(out)]
    args += ["--slam-workers", workers] if workers else []
    proc = subprocess.Popen(args, cwd=REPO, env=env(FLEETSLAM_TEST_MARK=mark), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    try:
        wait_for(mark.exists, 90)
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert time.monotonic() - t0 < 10, "the run took too long to stop"
    assert proc.returncode == 143, stderr
    assert "interrupted by SIGTERM" in error_line(stderr)
    assert stdout.strip() == str(out) and metrics(out)["interrupted"] is True


def wait_for(condition, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.05)


@pytest.mark.parametrize("where", ["slam", "merge"])
def test_a_plugin_stuck_beyond_the_timers_reach_is_given_up(tmp_path, where):
    """SIGALRM blocked, as in C code: the runner gives the worker or the merger up after the
    plug-ins' time limits and some slack (exit 4), and kills it."""
    if where == "slam":
        raw, args = scenario(f"{P}:BlockingSlam", timeout_s=1), ["--slam-workers", "1"]
        why = "its SLAM worker did not answer within 13 s (its add_scan is stuck"
    else:
        raw, args = scenario(merge={"method": f"{P}:blocking_pair", "timeout_s": 1}, cars=2), []
        why = f"merge method '{P}:blocking_pair': a merge did not end in time"
    t0 = time.monotonic()
    done, out = cli_run(tmp_path, raw, *args)
    assert done.returncode == 4, done.stderr
    assert why in error_line(done.stderr) and why in metrics(out)["error"]
    assert time.monotonic() - t0 < 60


def test_a_merge_plugin_that_ends_the_merger_process_is_exit_4(tmp_path):
    done, out = cli_run(tmp_path, scenario(merge={"method": f"{P}:dying_pair"}, cars=2))
    assert done.returncode == 4, done.stderr
    why = "the merger's process stopped (exit code 3) during a merge"
    assert why in error_line(done.stderr) and why in metrics(out)["error"]


# --- 1. SystemExit and KeyboardInterrupt are the plug-in's failure ----------------------------
@pytest.mark.parametrize(
    "how, what", [("exit", "SystemExit: 0"), ("interrupt", "KeyboardInterrupt")]
)
@pytest.mark.parametrize("workers", [0, 1])
def test_a_slam_plugin_that_exits_is_a_plugin_error(tmp_path, how, what, workers):
    spec = fleetslam.parse_scenario(scenario(f"{P}:ExitingSlam", options={"how": how}))
    with pytest.raises(PluginError, match=f"of car 'q1': add_scan raised {what}"):
        fleetslam.run_scenario(spec, tmp_path / "run", record=False, slam_workers=workers)
    assert what in metrics(tmp_path / "run")["error"]


@pytest.mark.parametrize(
    "method, what", [("exiting_pair", "SystemExit: 0"), ("interrupting_pair", "KeyboardInterrupt")]
)
def test_a_merge_plugin_that_exits_is_a_plugin_error(tmp_path, method, what):
    spec = fleetslam.parse_scenario(scenario(merge={"method": f"{P}:{method}"}, cars=2))
    with pytest.raises(PluginError, match=f"'{P}:{method}' raised {what}"):
        fleetslam.run_scenario(spec, tmp_path / "run", record=False)
    assert what in metrics(tmp_path / "run")["error"]


def test_sigkill_of_a_run_leaves_no_worker_or_merger_alive(tmp_path):
    """Two SLAM workers and the merger, the plug-ins asleep; SIGKILL of the run: every child
    dies with it, and none prints a BrokenPipeError traceback."""
    raw = scenario(
        f"{P}:SlowSlam", merge={"method": f"{P}:slow_pair"}, cars=2, options={"after": 12}
    )
    path, mark = tmp_path / "s.yaml", tmp_path / "mark"
    path.write_text(yaml.safe_dump(raw))
    args = [*CLI, "run", str(path), "--no-record", "--out", str(tmp_path / "run"),
            "--slam-workers", "2"]  # fmt: skip
    proc = subprocess.Popen(args, cwd=REPO, env=env(FLEETSLAM_TEST_MARK=mark), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    try:
        wait_for(lambda: mark.exists() and len(mark.read_text().split()) >= 2, 90)
        kids = children(proc.pid)
        assert len(kids) >= 3, kids  # two SLAM workers and the merger
        proc.kill()
        _, stderr = proc.communicate(timeout=30)
        wait_for(lambda: not any(alive(pid) for pid in kids), 10)
    finally:
        proc.kill()
    assert "BrokenPipeError" not in stderr and "Traceback" not in stderr, stderr


# --- 2. every value a plug-in returns is checked -------------------------------------------
def small_maps():
    rng = np.random.default_rng(0)
    grids = [np.where(rng.random((30, 40)) < 0.2, 1.0, 0.0).astype(np.float32) for _ in range(2)]
    return [fleetslam.OccupancyMap(g, 0.1) for g in grids]


@pytest.mark.parametrize(
    "bad, message",
    [
        ("nan", "returned a transform with a non-finite value (x=nan)"),
        ("huge", "returned a transform 1e+300 m away"),
        ("scale", "returned a transform of scale 0.0"),
        ("confidence", "returned a confidence of 'high' (str)"),
        ("type", "returned a transform of type tuple"),
        ("newline", "raised ValueError: first line second line"),
    ],
)
def test_a_merge_plugins_values_are_checked(monkeypatch, bad, message):
    monkeypatch.setenv("FLEETSLAM_TEST_BAD", bad)
    with pytest.raises(PluginError) as e:
        fleetslam.merge_maps(small_maps(), ["a", "b"], method=f"{P}:bad_pair")
    assert message in str(e.value) and f"merge method '{P}:bad_pair'" in str(e.value)
    assert "\n" not in str(e.value)


def test_a_nan_transform_in_a_run_is_exit_4_not_a_traceback(tmp_path):
    done, out = cli_run(tmp_path, scenario(merge={"method": f"{P}:nan_pair"}, cars=2))
    assert done.returncode == 4, done.stderr
    assert "non-finite value" in error_line(done.stderr)
    assert "non-finite value" in metrics(out)["error"]


@pytest.mark.parametrize(
    "bad, message, workers",
    [
        ("map", "map() returned str, not an OccupancyMap or None", 0),
        ("map", "map() returned str, not an OccupancyMap or None", 1),
        ("trajectory", "trajectory() gave 3 stamps and poses of shape (3, 2)", 1),
        ("nan", "trajectory() returned a non-finite stamp or pose", 0),
        ("stamps", "trajectory() has 3 stamps that are no scan's", 0),
        ("add_scan", "add_scan returned str 'yes'", 1),
    ],
)
def test_a_slam_plugins_values_are_checked(tmp_path, monkeypatch, bad, message, workers):
    """In a worker too: the one-line message, not the worker's traceback and 'its SLAM worker
    stopped'."""
    monkeypatch.setenv("FLEETSLAM_TEST_BAD", bad)
    spec = fleetslam.parse_scenario(scenario(f"{P}:WrongTypesSlam", duration=4))
    with pytest.raises(PluginError) as e:
        fleetslam.run_scenario(spec, tmp_path / "run", record=False, slam_workers=workers)
    assert message in str(e.value) and "of car 'q1'" in str(e.value)
    assert message in metrics(tmp_path / "run")["error"]


# --- 3. a constructor that raises --------------------------------------------------------------
def test_a_slam_plugin_whose_constructor_raises_is_refused_with_exit_2(tmp_path):
    done, out = cli_run(tmp_path, scenario(f"{P}:FailingInitSlam"))
    assert done.returncode == 2, done.stderr
    line = error_line(done.stderr)
    assert "its constructor raised ValueError: no calibration file looked in /nowhere" in line
    assert not out.exists()  # refused before the folder exists


# --- 4. map() None ----------------------------------------------------------------------------
def test_a_slam_plugin_without_a_map_is_scored_and_merged_around(tmp_path):
    spec = fleetslam.parse_scenario(
        scenario(f"{P}:NoMapSlam", merge={"method": "feature"}, cars=2, duration=5)
    )
    result = fleetslam.run_scenario(spec, tmp_path / "run", record=False)
    q1 = result.metrics["robots"]["q1"]
    assert q1["scans_used"] > 3 and q1["map_shape"] is None and q1["map_iou"] is None
    assert q1["ate_rmse_m"] is not None and result.metrics["merge"]["merges"] == 0


# --- 5. a module that exits at import -----------------------------------------------------------
@pytest.mark.parametrize(
    "bad, what", [("exit", "SystemExit: 0"), ("interrupt", "KeyboardInterrupt")]
)
@pytest.mark.parametrize("command", ["run", "merge", "bench"])
def test_a_plugin_that_exits_at_import_is_a_one_line_error(tmp_path, bad, what, command):
    method = "tests.plugin_exits_at_import:pair"
    out = tmp_path / "out"
    if command == "run":
        path = tmp_path / "s.yaml"
        path.write_text(yaml.safe_dump(scenario(merge={"method": method}, cars=2)))
        args = ["run", str(path), "--out", str(out)]
    elif command == "merge":
        a, b = (tmp_path / "a.yaml", tmp_path / "b.yaml")
        for grid, file in zip(small_maps(), (a, b), strict=True):
            fleetslam.write_map(grid, file)
        args = ["merge", str(a), str(b), "--method", method, "--out", str(out)]
    else:
        args = ["bench", "merge", "--method", method, "--quick", "--out", str(out)]
    done = subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=REPO, timeout=60,
                          env=env(FLEETSLAM_TEST_BAD=bad))  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert f"cannot import tests.plugin_exits_at_import ({what})" in error_line(done.stderr)
    assert not out.exists()


# --- 6. the protocol is checked at load ------------------------------------------------------
@pytest.mark.parametrize(
    "raw, message",
    [
        (scenario(merge={"method": f"{P}:one_map_pair"}, cars=2),
         "one_map_pair(a) cannot be called as fn(a, b, *, rng, **options)"),
        (scenario(merge={"method": f"{P}:no_rng_pair"}, cars=2),
         "unexpected keyword argument 'rng'"),
        (scenario(f"{P}:WrongSignatureSlam"),
         "add_scan(self, stamp, scan) cannot be called as add_scan(stamp, scan, odometry)"),
    ],
)  # fmt: skip
def test_a_plugin_that_breaks_the_protocol_is_exit_2_at_load(tmp_path, raw, message):
    done, out = cli_run(tmp_path, raw)
    assert done.returncode == 2, done.stderr
    assert message in error_line(done.stderr)
    assert not out.exists()


def test_the_maps_may_have_other_names_and_options_still_reach_the_plugin():
    a, b = small_maps()
    result = fleetslam.merge_maps([a, b], ["a", "b"], method=f"{P}:renamed_pair", ratio=0.25)
    assert result.pairs[0].reason == "ratio 0.25"


# --- 7. the bench marks failures ---------------------------------------------------------------
def test_bench_merge_marks_failures_apart_from_refusals_and_warns(tmp_path):
    out = tmp_path / "bench"
    done = subprocess.run(
        [*CLI, "bench", "merge", "--method", f"{P}:nan_pair", "--method",
         "tests.plugin_examples:broken", "--quick", "--workers", "1", "--out", str(out)],
        capture_output=True, text=True, cwd=REPO, timeout=300, env=env(),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    table = [
        [c.strip() for c in line.strip("|").split("|")]
        for line in done.stdout.splitlines()
        if line.startswith("| ") and not line.startswith("| rank")
    ]
    rank = {row[1]: row for row in table}
    for method in (f"{P}:nan_pair", "tests.plugin_examples:broken"):
        row = rank[method]
        cases = row[-1].split("/")[1]
        assert row[-1] == f"{cases}/{cases}"  # failed on every case
        assert row[4].startswith("0/") and row[5].startswith("0/")  # no false merge, no refusal
        assert int(row[0]) > int(rank["histogram"][0])  # ranked below every working method
        assert f"warning: {method} failed on {cases} of {cases} cases" in done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "table.md"]


def test_a_killed_bench_leaves_no_temporary_folder(tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out, mark = tmp_path / "bench", tmp_path / "mark"
    proc = subprocess.Popen(
        [*CLI, "bench", "merge", "--method", f"{P}:slow_pair", "--quick", "--workers", "1",
         "--out", str(out)],
        cwd=REPO, env=env(TMPDIR=tmp, FLEETSLAM_TEST_MARK=mark), stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        wait_for(mark.exists, 120)
        proc.kill()
        proc.wait(30)
    finally:
        proc.kill()
    assert list(tmp.iterdir()) == []  # nothing in the temporary folder
    # the scratch is inside --out; the next bench into it removes it
    again = [*CLI, "bench", "merge", "--quick", "--workers", "1", "--out", str(out)]
    proc = subprocess.run(again, cwd=REPO, env=env(TMPDIR=tmp), capture_output=True, timeout=300)
    assert proc.returncode == 0
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "table.md"]


# --- 8. one line ---------------------------------------------------------------------------
def test_plugin_messages_are_one_line():
    assert one_line("a\nb\r\n  c") == "a b c" and one_line("x" * 600).endswith("...")

    def raising():
        raise ValueError("two\nlines")

    with pytest.raises(CallFailed, match="^raised ValueError: two lines$"):
        guarded_call(raising)


# --- the watchdog itself -------------------------------------------------------------------
def test_the_watchdog_times_out_and_turns_exits_into_failures():
    t0 = time.monotonic()
    with pytest.raises(CallFailed, match="did not return within 0.3 s") as e:
        guarded_call(time.sleep, (30,), timeout_s=0.3)
    assert e.value.timed_out and time.monotonic() - t0 < 5
    with pytest.raises(CallFailed, match="raised SystemExit: 3"):
        guarded_call(sys.exit, (3,))
    assert guarded_call(lambda x, y=0: x + y, (1,), {"y": 2}, timeout_s=5) == 3
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)  # no timer left behind

    def resisting():  # swallows the first interruption: the timer fires again
        try:
            time.sleep(30)
        except BaseException:  # noqa: BLE001
            time.sleep(30)

    t0 = time.monotonic()
    with pytest.raises(CallFailed, match="did not return"):
        guarded_call(resisting, timeout_s=0.3)
    assert time.monotonic() - t0 < 5


def test_a_stop_signal_inside_a_plugin_call_is_an_interrupt_not_its_failure():
    """Outside a run Python's Ctrl-C handler raises at once: Interrupted, passed through."""
    threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
    with pytest.raises(Interrupted):
        guarded_call(time.sleep, (30,), timeout_s=60)


def test_a_plugin_error_is_no_fleetslam_exit_2():
    assert PluginError("x").exit_code == 4 and FleetslamError("x").exit_code == 2
