"""The command line as a user meets it (issue 10): every bad option is one line ``error: ...``
and exit 2 before anything runs, ``--version``, the run folder's path on stdout, SIGTERM like
Ctrl-C, and ``fleetslam view`` without a display (native viewer refused with a hint, ``--web``
served on 127.0.0.1)."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from importlib.metadata import version
from pathlib import Path

import pytest

from fleetslam.scenarios import viewer as viewer_module
from fleetslam.scenarios.cli import cli
from fleetslam.scenarios.viewer import has_display, rerun_command, web_viewer_url

CLI = [sys.executable, "-m", "fleetslam.scenarios.cli"]
NO_DISPLAY = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}


def one_error(capsys, argv, code=2) -> str:
    """Run ``argv`` in-process; assert exit ``code`` and exactly one stderr line ``error: ...``."""
    got = cli(argv)
    err = capsys.readouterr().err
    assert got == code, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and "╭" not in err
    return lines[0]


BAD_OPTIONS = [
    (["run", "--seed", "x"], "--seed"),
    (["run", "--seed", "-1"], "0 to 4294967295"),
    (["run", "--seed", str(2**32)], "--seed"),
    (["run", "--duration", "inf"], "--duration"),
    (["run", "--duration", "nan"], "--duration"),
    (["run", "--duration", "0"], "> 0"),
    (["run", "--duration", "-1"], "--duration"),
    (["run", "--duration", "1e9"], "<= 36000"),
    (["run", "--duration"], "requires an argument"),
    (["run", "--bogus"], "No such option"),
    (["bogus"], "No such command"),
    (["replay", "x.log"], "Missing option '--out'"),
    (["replay", "x.log", "--out", "o", "--r", "inf"], "--r"),
    (["replay", "x.log", "--out", "o", "--r", "0"], "--r"),
    (["replay", "x.log", "--out", "o", "--T", "nan"], "--T"),
    (["replay", "x.log", "--out", "o", "--max-range", "0"], "--max-range"),
    (["replay", "x.log", "--out", "o", "--max-range", "nan"], "--max-range"),
    (["dataset", "heterogeneous", "loop_qcar", "--out", "o", "--workers", "0"], "--workers"),
    (["dataset", "heterogeneous", "loop_qcar", "--out", "o", "--r", "8,inf"], "--r"),
    (["dataset", "heterogeneous", "loop_qcar", "--out", "o", "--T", "0"], "--T"),
    (["dataset", "heterogeneous", "loop_qcar", "--out", "o", "--r", "a,b"], "--r"),
    (["dataset", "heterogeneous", "loop_qcar", "--out", "o", "--duration", "inf"], "--duration"),
    (["merge", "a.yaml", "--out", "o", "--resolution", "inf"], "--resolution"),
    (["merge", "a.yaml", "--out", "o", "--resolution", "-1"], "--resolution"),
    (["merge", "a.yaml", "--out", "o", "--seed", "-1"], "--seed"),
    (
        ["plan", "m.yaml", "--start", "1,1", "--goal", "2,2", "--out", "p.json", "--time", "inf"],
        "--time",
    ),  # noqa: E501
    (
        ["plan", "m.yaml", "--start", "1,1", "--goal", "2,2", "--out", "p.json", "--radius", "0"],
        "--radius",
    ),  # noqa: E501
    (
        ["plan", "m.yaml", "--start", "1,1", "--goal", "2,2", "--out", "p.json", "--margin", "nan"],
        "--margin",
    ),  # noqa: E501
    (["sweep", "detectors", "--out", "o", "--runs", "0"], "--runs"),
    (["sweep", "detectors", "--out", "o", "--workers", "0"], "--workers"),
    (["view", "r", "--port", "70000"], "--port"),
    (["view", "r", "--bind", "everywhere"], "--bind"),
]


@pytest.mark.parametrize(("argv", "says"), BAD_OPTIONS, ids=[" ".join(a) for a, _ in BAD_OPTIONS])
def test_bad_option_is_one_line_and_exit_2(capsys, tmp_path, monkeypatch, argv, says):
    monkeypatch.chdir(tmp_path)
    line = one_error(capsys, argv)
    assert says in line
    assert list(tmp_path.iterdir()) == []  # nothing was written


def test_help_and_no_arguments_exit_0(capsys):
    assert cli(["--help"]) == 0 and "run" in capsys.readouterr().out
    assert cli(["run", "--help"]) == 0 and "--duration" in capsys.readouterr().out
    assert cli([]) == 0 and "Usage" in capsys.readouterr().out


def test_out_that_is_a_file_fails_before_running(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for cmd in (
        ["run", "loop_qcar", "--duration", "2", "--no-record", "--out", str(afile)],
        ["run", "loop_qcar", "--out", str(afile / "below")],
        ["dataset", "heterogeneous", "loop_qcar", "--out", str(afile)],
        ["replay", str(tmp_path / "none.log"), "--out", str(afile)],
        ["sweep", "detectors", "--out", str(afile)],
        ["merge", "a.yaml", "b.yaml", "--out", str(afile)],
        ["plan", "m.yaml", "--start", "1,1", "--goal", "2,2", "--out", str(afile / "p.json")],
    ):
        line = one_error(capsys, cmd)
        assert str(afile) in line, cmd
    assert afile.read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_a_failing_scenario_leaves_no_empty_run_folder(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: bad\nduration: 5\nworld: {floorplan: office}\n"
        "robots: [{name: qcar1, start: [2.0, 3.0, 0.0]}]\n"  # on the table in room S1
    )
    line = one_error(capsys, ["run", str(bad), "--out", str(tmp_path / "run")])
    assert "qcar1" in line
    assert not (tmp_path / "run").exists()


def test_version_in_a_subprocess():
    done = subprocess.run([*CLI, "--version"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"fleetslam {version('fleetslam')}"


def test_bad_option_in_a_subprocess():
    done = subprocess.run([*CLI, "run", "--seed", "x"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stdout == ""
    assert len(done.stderr.splitlines()) == 1 and done.stderr.startswith("error: ")


def test_run_prints_its_folder_on_stdout(tmp_path):
    out = tmp_path / "run"
    done = subprocess.run(
        [*CLI, "run", "loop_qcar", "--duration", "2", "--no-record", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [str(out)]
    assert Path(done.stdout.strip()).resolve() == out.resolve()
    assert (out / "metrics.json").is_file() and "ATE" in done.stderr


def test_sigterm_stops_a_run_like_ctrl_c(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [*CLI, "run", "loop_qcar", "--duration", "3000", "--no-record", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not out.exists() and time.monotonic() < deadline:  # checked, then built
            time.sleep(0.05)
        time.sleep(2.5)  # into the stepping loop (it runs at about 15x real time)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 143, stderr
    assert stdout.splitlines() == [str(out)]
    assert "Traceback" not in stderr and "interrupted by SIGTERM" in stderr
    assert json.loads((out / "metrics.json").read_text())["interrupted"] is True


# --- fleetslam view -------------------------------------------------------------------------
def test_has_display():
    assert not has_display({}, "linux")
    assert has_display({"DISPLAY": ":0"}, "linux")
    assert has_display({"WAYLAND_DISPLAY": "wayland-0"}, "linux")
    assert has_display({}, "darwin") and has_display({}, "win32")


def test_rerun_command_binds_to_localhost_by_default():
    rrd = Path("run/recording.rrd")
    native = rerun_command(rrd)
    assert native[:3] == [sys.executable, "-m", "rerun"] and native[-1] == str(rrd)
    assert native[native.index("--bind") + 1] == "127.0.0.1"
    assert "--serve-web" not in native and "--port" not in native
    assert rerun_command(rrd, bind="0.0.0.0", port=9877)[3:7] == [
        "--bind",
        "0.0.0.0",
        "--port",
        "9877",
    ]
    web = rerun_command(rrd, web=True, port=8080, grpc_port=9999)
    assert "--serve-web" in web and "--web-viewer" not in web  # no browser is opened
    assert web[web.index("--web-viewer-port") + 1] == "8080"
    assert web[web.index("--port") + 1] == "9999"
    assert web[web.index("--bind") + 1] == "127.0.0.1"


def test_web_viewer_url():
    url = web_viewer_url("127.0.0.1", 9090, 9876)
    assert url == "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"
    assert web_viewer_url("0.0.0.0", 1, 2).startswith("http://127.0.0.1:1/")


def test_view_without_a_display_says_what_to_do(capsys, tmp_path, monkeypatch):
    (tmp_path / "recording.rrd").write_bytes(b"")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viewer_module.sys, "platform", "linux")
    started = []
    monkeypatch.setattr(viewer_module, "_start", lambda *a, **k: started.append(a))
    line = one_error(capsys, ["view", str(tmp_path)])
    assert "--web" in line and "rerun recording.rrd" in line
    assert not started  # rerun was not started
    line = one_error(capsys, ["view", str(tmp_path / "nothing")])
    assert "no recording" in line


def test_view_web_serves_on_localhost_and_stops_on_sigterm(tmp_path):
    rrd = tmp_path / "recording.rrd"
    import rerun as rr

    rec = rr.RecordingStream("fleetslam_test")
    rec.save(rrd)
    rec.log("world/point", rr.Points2D([[0.0, 0.0]]))
    rec.flush()
    del rec
    proc = subprocess.Popen(
        [*CLI, "view", str(tmp_path), "--web", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=NO_DISPLAY,
    )
    try:
        line = proc.stdout.readline()  # printed once the web viewer answers
        match = re.match(r"http://127\.0\.0\.1:(\d+)/\?url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1", line)
        assert match, line + proc.stderr.read() if proc.poll() is not None else line
        port = int(match.group(1))
        with socket.create_connection(("127.0.0.1", port), timeout=2):
            pass
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 143 and "Traceback" not in stderr
    time.sleep(0.5)
    with pytest.raises(OSError):  # rerun was stopped with it
        socket.create_connection(("127.0.0.1", port), timeout=1).close()


# --- progress of long silent work -----------------------------------------------------------
def test_dataset_reports_its_progress(tmp_path):
    from fleetslam.scenarios.dataset import build_heterogeneous_dataset

    calls = []
    res = build_heterogeneous_dataset(
        "loop_qcar",
        tmp_path / "ds",
        rs=[10],
        Ts=[2.0],
        duration=2.0,
        progress=lambda stage, done, total: calls.append((stage, done, total)),
    )
    drive = [c for c in calls if c[0] == "drive"]
    maps = [c for c in calls if c[0] == "maps"]
    assert drive[0] == ("drive", 0.0, 2.0) and drive[-1][1] == pytest.approx(2.0)
    assert maps == [("maps", 0, 1), ("maps", 1, 1)]
    assert calls.index(drive[-1]) < calls.index(maps[0])
    assert (res.out_dir / "maps" / "qcar1_r10_T2.yaml").is_file()


def test_progress_bar_says_it_is_compiling_until_the_kernels_are_cached(monkeypatch):
    # (issue 25: until the kernels are in numba's cache, not until the first step; more in
    # tests/test_progress_lines.py)
    from fleetslam.scenarios import progress

    missing = ["fleetslam.slam.grid._integrate_rays"]
    monkeypatch.setattr(progress, "uncompiled_kernels", lambda: list(missing))
    monkeypatch.setattr(progress, "CHECK_EVERY", 0.0)
    with progress.progress_bar("demo", 10.0) as update:
        task = update.bar.tasks[0]
        assert "compiling numba kernels" in task.description and task.total == 10.0
        update(0.01, 10.0, 1.0)
        assert "compiling numba kernels" in task.description
        missing.clear()
        update(0.6, 10.0, 1.0)
        assert task.description == "demo" and task.completed == pytest.approx(0.6)


def test_a_failing_replay_leaves_only_the_error_on_stderr(capsys, tmp_path):
    bad = tmp_path / "bad.log"
    bad.write_text("FLASER 3 x\n")
    line = one_error(capsys, ["replay", str(bad), "--out", str(tmp_path / "out")])
    assert "bad.log" in line  # the progress bar vanished: the error is the only line
