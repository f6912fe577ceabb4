"""Faults and signals (issue 25, items 9-12): a full disk or a failing write ends the command
with one line and exit 5, metrics.json saying what is incomplete; SIGTERM during start-up or in
the middle of a replay still writes the folder and prints its path; a signal as a command ends
never makes it die by the signal; a SIGKILLed sweep leaves no worker; a run folder is claimed,
so a second command into it is refused (exit 2); ``--out`` must be a non-empty single line."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from fleetslam.scenarios import runner as runner_module
from fleetslam.scenarios.cli import cli
from fleetslam.scenarios.runner import Runner
from fleetslam.scenarios.schema import parse_scenario
from fleetslam.slam.output import OutputError, claim_out_dir, release_out_dir
from fleetslam.slam.replay import replay_log
from tests.conftest import data_file
from tests.processes import alive, children, wait_for

CLI = [sys.executable, "-m", "fleetslam.scenarios.cli"]
ROOM = [[0, 0, 8, 0], [8, 0, 8, 6], [8, 6, 0, 6], [0, 6, 0, 0]]


def room(duration: float = 2.0) -> dict:
    car = {"name": "q1", "start": [2.0, 3.0, 0.0], "route": [[6, 3], [6, 4.5], [2, 4.5], [2, 3]],
           "loop_route": True, "slam": {"r": 10, "T": 2}}  # fmt: skip
    return {"name": "room", "duration": duration, "world": {"walls": ROOM}, "robots": [car]}


def scenario_file(tmp_path: Path, duration: float = 2.0) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(room(duration)))
    return path


def read_strict(path: Path) -> dict:
    return json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"token {c}"))


def start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen([*CLI, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # fmt: skip


def finish(proc: subprocess.Popen, timeout: float = 120.0) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def error_lines(stderr: str) -> list[str]:
    assert "Traceback" not in stderr, stderr
    return [line for line in stderr.splitlines() if line.startswith("error:")]


# --- --out: non-empty, one line ---------------------------------------------------------------
@pytest.mark.parametrize("out, says", [("", "is empty"), ("a\nb", "control character"),
                                       ("x\ty", "control character")])  # fmt: skip
@pytest.mark.parametrize("command", ["run", "replay", "merge", "sweep"])
def test_out_empty_or_with_a_control_character_is_refused(capsys, tmp_path, monkeypatch,
                                                          command, out, says):  # fmt: skip
    monkeypatch.chdir(tmp_path)
    argv = {
        "run": ["run", "loop_qcar", "--no-record"],
        "replay": ["replay", "x.log"],
        "merge": ["merge", "a.yaml", "b.yaml"],
        "sweep": ["sweep", "detectors"],
    }[command]
    assert cli([*argv, "--out", out]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and says in err, err
    assert list(tmp_path.iterdir()) == []  # nothing written, not even into the current folder


# --- item 12: one command per folder ----------------------------------------------------------
def test_a_second_run_into_a_folder_in_use_is_refused_before_writing(tmp_path):
    out = tmp_path / "run"
    first = start(["run", str(scenario_file(tmp_path, 3000.0)), "--no-record", "--out", str(out)])
    try:
        wait_for(out / ".lock", first)
        wait_for(out / "metrics.json", first)
        before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
        for argv in (["run", "loop_qcar", "--duration", "1", "--bag"], ["replay", "x.log"],
                     ["merge", "a.yaml", "b.yaml"]):  # fmt: skip
            second = subprocess.run([*CLI, *argv, "--out", str(out)], capture_output=True,
                                    text=True, timeout=60)  # fmt: skip
            assert second.returncode == 2, second.stderr
            assert error_lines(second.stderr) == [
                f"error: --out {out} is in use by another fleetslam command: wait for it to end "
                "or give another folder"
            ]
            assert second.stdout == ""
        assert not (out / "bag").exists()
        assert set(before) <= {p.name for p in out.iterdir()}
    finally:
        first.send_signal(signal.SIGTERM)
        stdout, stderr = finish(first)
    assert first.returncode == 143 and stdout.splitlines() == [str(out)], stderr
    assert not (out / ".lock").exists()  # released at the end of the run


def test_a_killed_holder_leaves_no_stale_claim(tmp_path, capsys):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from fleetslam.slam.output import "
         "claim_out_dir; claim_out_dir(sys.argv[1]); print('held', flush=True); time.sleep(60)",
         str(tmp_path)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        assert cli(["merge", "a.yaml", "--out", str(tmp_path)]) == 2
        assert "is in use by another fleetslam command" in capsys.readouterr().err
    finally:
        holder.kill()
        holder.wait()
    assert (tmp_path / ".lock").exists()  # left by the killed process, but no longer locked
    assert claim_out_dir(tmp_path) is True
    release_out_dir(tmp_path)
    assert not (tmp_path / ".lock").exists()


# --- item 10: signals at the wrong moment -----------------------------------------------------
def check_interrupted_folder(out: Path, stdout: str, stderr: str, code: int, proc_code: int):
    assert proc_code == code, stderr
    assert stdout.splitlines() == [str(out)], (stdout, stderr)
    assert len(error_lines(stderr)) == 1, stderr
    assert (out / "scenario.yaml").is_file()
    metrics = read_strict(out / "metrics.json")
    assert metrics["interrupted"] is True
    return metrics


@pytest.mark.parametrize("options, first", [([], ".lock"), (["--bag"], "metrics.json")])
def test_sigterm_during_start_up_writes_the_folder_and_prints_its_path(tmp_path, options, first):
    """The signal as soon as the folder is claimed (``.lock``), or once its t = 0 metrics.json
    is written: while the Runner is built (imports of compiled modules, the SLAM, the bag), or
    at the latest in its first steps."""
    out = tmp_path / "run"
    proc = start(["run", str(scenario_file(tmp_path, 600.0)), "--out", str(out), *options])
    wait_for(out / first, proc)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = finish(proc)
    metrics = check_interrupted_folder(out, stdout, stderr, 143, proc.returncode)
    assert metrics["sim_seconds"] < 600
    if metrics.get("started", True):  # the Runner was built: its bag is closed
        assert metrics.get("bag", {"complete": True, "error": None}) == {
            "complete": True,
            "error": None,
        }
        assert not options or (out / "bag" / "metadata.yaml").is_file()
    else:
        assert not (out / "bag").exists()


def test_a_signal_while_the_runner_is_built_is_acted_on_once_it_is_built(tmp_path, capsys,
                                                                          monkeypatch):  # fmt: skip
    build = runner_module.build_world

    def signalled(*args):
        os.kill(os.getpid(), signal.SIGTERM)  # lands in the build (an import, the SLAM...)
        return build(*args)

    monkeypatch.setattr(runner_module, "build_world", signalled)
    out = tmp_path / "run"
    code = cli(["run", str(scenario_file(tmp_path, 600.0)), "--no-record", "--out", str(out)])
    captured = capsys.readouterr()
    metrics = check_interrupted_folder(out, captured.out, captured.err, 143, code)
    assert metrics["sim_seconds"] == 0 and "q1" in metrics["robots"]


def test_a_second_signal_during_start_up_still_leaves_the_folder(tmp_path, capsys, monkeypatch):
    def signalled(*args):
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGTERM)  # the second stops at once, inside the build
        time.sleep(1)
        pytest.fail("the second signal did not stop the build")

    monkeypatch.setattr(runner_module, "build_world", signalled)
    out = tmp_path / "run"
    code = cli(["run", str(scenario_file(tmp_path)), "--no-record", "--out", str(out)])
    captured = capsys.readouterr()
    metrics = check_interrupted_folder(out, captured.out, captured.err, 143, code)
    assert metrics["started"] is False and metrics["scenario"] == "room"


def test_sigterm_in_the_middle_of_a_replay_writes_the_scans_so_far(tmp_path):
    log = data_file("carmen/intel-raw-odometry.log")
    out = tmp_path / "replay"
    proc = start(["replay", str(log), "--T", "1000", "--out", str(out)])
    wait_for(out / ".lock", proc)
    time.sleep(2.0)  # the log is read and the SLAM under way (910 scans take about 10 s)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = finish(proc)
    assert proc.returncode == 143, stderr
    assert stdout.splitlines() == [str(out)]
    assert len(error_lines(stderr)) == 1 and "interrupted by SIGTERM" in stderr
    metrics = read_strict(out / "metrics.json")
    assert metrics["interrupted"] is True and metrics["scans_in_log"] == 910
    assert 0 < metrics["scans_fed"] < 910
    rows = (out / "trajectory.tum").read_text().splitlines()
    assert len(rows) == metrics["scans_used"] > 0 and (out / "map.yaml").is_file()


def test_an_interrupted_replay_keeps_its_scans_in_process(tmp_path):
    log = data_file("carmen/intel-raw-odometry.log")

    def stop_at_40(done, total):
        if done == 40:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        replay_log(log, T=1000, out_dir=tmp_path, progress=stop_at_40)
    metrics = read_strict(tmp_path / "metrics.json")
    assert metrics["interrupted"] is True and metrics["scans_fed"] == 40
    assert len((tmp_path / "trajectory.tum").read_text().splitlines()) == metrics["scans_used"]


def test_a_sigterm_as_the_command_ends_never_kills_it_by_the_signal(tmp_path):
    codes = []
    for i in range(4):
        out = tmp_path / f"run{i}"
        proc = start(["run", "loop_qcar", "--duration", "1", "--no-record", "--out", str(out)])
        assert proc.stdout.readline().strip() == str(out)  # the work is done: now it exits
        time.sleep(0.02 * i)
        proc.send_signal(signal.SIGTERM)
        finish(proc)
        codes.append(proc.returncode)
    assert set(codes) <= {0, 143}, codes


def test_the_first_checkpoint_is_written_before_the_first_step(tmp_path):
    seen = []

    def progress(t, duration, rtf):
        if not seen:
            seen.append(read_strict(tmp_path / "run" / "metrics.json"))

    Runner(parse_scenario(room()), tmp_path / "run", tmp_path, record=False).run(progress)
    assert seen[0]["sim_seconds"] == 0 and seen[0]["interrupted"] is True
    assert "q1" in seen[0]["robots"] and (tmp_path / "run" / "scenario.yaml").is_file()


@pytest.mark.parametrize("until", ["claimed", "started"])
def test_a_sigkill_right_after_the_claim_still_leaves_metrics_json(tmp_path, until):
    """Killed once the folder has its first metrics.json (written as soon as it is claimed),
    or once the Runner's own t = 0 checkpoint is there (it has the bag's status)."""
    out = tmp_path / "run"
    proc = start(["run", str(scenario_file(tmp_path, 600.0)), "--bag", "--out", str(out)])
    wait_for(out / "metrics.json", proc)
    while until == "started" and "bag" not in read_strict(out / "metrics.json"):
        assert proc.poll() is None
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    finish(proc)
    metrics = read_strict(out / "metrics.json")
    assert metrics["interrupted"] is True and (out / "scenario.yaml").is_file()
    if until == "started":  # a killed run's bag and recording say they are incomplete
        assert metrics["bag"]["complete"] is False
        assert metrics["recording"]["complete"] is False


# --- item 11: a SIGKILLed sweep leaves no worker ----------------------------------------------


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_sigkill_of_a_sweep_leaves_no_live_worker(tmp_path):
    proc = start(["sweep", "histogram-coverage", "--quick", "--runs", "4", "--workers", "2",
                  "--out", str(tmp_path)])  # fmt: skip
    deadline = time.monotonic() + 120
    workers: list[int] = []
    while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
        workers = [p for p in children(proc.pid) if alive(p)]
        time.sleep(0.05)
    assert len(workers) >= 2, workers
    os.kill(proc.pid, signal.SIGKILL)
    finish(proc)
    deadline = time.monotonic() + 10
    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = [p for p in workers if alive(p)]
    for pid in left:  # do not leave them to the next test
        os.kill(pid, signal.SIGKILL)
    assert not left


# --- item 9: writes that fail -----------------------------------------------------------------
def test_a_recording_write_that_fails_ends_the_run_and_says_so(tmp_path, monkeypatch):
    from fleetslam.scenarios import recording

    real_write = os.write

    def failing(fd, data):
        if fd == getattr(failing, "fd", None):
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        return real_write(fd, data)

    opened = recording.RecordingFile.__init__

    def remember(self, path):
        opened(self, path)
        failing.fd = self.fd

    monkeypatch.setattr(recording.RecordingFile, "__init__", remember)
    monkeypatch.setattr(recording.os, "write", failing)
    out = tmp_path / "run"
    runner = Runner(parse_scenario(room(30.0)), out, tmp_path)
    with pytest.raises(OutputError, match=r"cannot write .*recording.rrd \(Input/output error\)"):
        runner.run()
    metrics = read_strict(out / "metrics.json")
    assert metrics["interrupted"] is True and "recording.rrd" in metrics["error"]
    assert metrics["recording"]["complete"] is False
    assert "Input/output error" in metrics["recording"]["error"]
    assert metrics["sim_seconds"] < 30  # it stopped at the failure
    assert (out / "trajectories" / "q1.gt.tum").is_file()  # the rest is written


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs (root only; skipped elsewhere), unmounted afterwards."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)],
                             capture_output=True, text=True)  # fmt: skip
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {mounted.stderr.strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


@pytest.mark.parametrize("options, part", [([], "recording"), (["--no-record", "--bag"], "bag")])
def test_a_full_disk_ends_the_run_with_one_line_and_exit_5(small_disk, options, part):
    out = small_disk / "run"
    done = subprocess.run([*CLI, "run", "loop_qcar", "--duration", "300", "--out", str(out),
                           *options], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 5, done.stderr
    lines = error_lines(done.stderr)
    assert len(lines) == 1 and "No space left on device" in lines[0], done.stderr
    assert done.stdout.splitlines() == [str(out)]
    metrics = read_strict(out / "metrics.json")  # the last checkpoint that fitted
    assert metrics["interrupted"] is True and metrics[part]["complete"] is False
    assert metrics["sim_seconds"] < 300


def test_view_warns_when_metrics_json_says_the_recording_is_incomplete(tmp_path, capsys):
    from fleetslam.scenarios.viewer import recording_in

    (tmp_path / "recording.rrd").write_bytes(b"")
    (tmp_path / "metrics.json").write_text(json.dumps({"recording": {"complete": True}}))
    recording_in(tmp_path)
    assert capsys.readouterr().err == ""
    status = {"complete": False, "error": "cannot write x (No space left on device)"}
    (tmp_path / "metrics.json").write_text(json.dumps({"recording": status}))
    assert recording_in(tmp_path) == tmp_path / "recording.rrd"
    err = capsys.readouterr().err
    assert err.startswith("warning: ") and "No space left on device" in err
    assert len(err.splitlines()) == 1


def test_a_bag_whose_index_cannot_be_written_is_reported_not_raised(tmp_path, monkeypatch):
    """A nearly full disk: the turns fit, the summary and metadata.yaml written at close do
    not (the traceback of issue 25 at ``self.bag.close()``)."""
    from fleetslam.scenarios.bag_export import RunBag
    from fleetslam.sim.lidar import LidarParams

    bag = RunBag(tmp_path / "bag", {"q1": LidarParams()})

    def full(*args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(bag.writer, "close", full)
    bag.close()  # no exception
    assert bag.status() == {
        "complete": False,
        "error": f"cannot write the bag {tmp_path / 'bag'} (No space left on device)",
    }
    bag.close()  # a second call does nothing


def test_a_shutdown_that_hangs_ends_with_the_commands_exit_code():
    """Signals are ignored once a command is done; a shutdown that hangs (a thread that never
    ends) is cut short after SHUTDOWN_SECONDS instead of living on."""
    code = (
        "import sys, threading, time; import fleetslam.scenarios.cli as c; "
        "c.SHUTDOWN_SECONDS = 1.0; threading.Thread(target=time.sleep, args=(600,)).start(); "
        "sys.argv = ['fleetslam', 'scenarios']; c.main()"
    )
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert time.monotonic() - started < 30 and "loop_qcar" in done.stdout
