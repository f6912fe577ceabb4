"""The run's progress (issue 25): the compile message stays up until the numba kernels are
compiled (not just until the first step), and without a terminal a plain progress line goes to
stderr every 10 % of the run."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from fleetslam.scenarios import progress
from fleetslam.scenarios.progress import COMPILING, PlainLines, progress_bar


@pytest.fixture
def kernels(monkeypatch):
    """The kernels numba's cache lacks, as the test sets them (no cache is read)."""
    missing = ["fleetslam.slam.grid._integrate_rays"]
    monkeypatch.setattr(progress, "uncompiled_kernels", lambda: list(missing))
    monkeypatch.setattr(progress, "CHECK_EVERY", 0.0)
    return missing


def test_the_compile_message_stays_up_until_the_kernels_are_cached(kernels, monkeypatch):
    monkeypatch.setattr(progress, "SETTLE_WALL", 3600.0)  # only the cache ends compiling here
    with progress_bar("demo", 10.0) as update:
        task = update.bar.tasks[0]
        assert COMPILING in task.description and task.total == 10.0
        update(0.01, 10.0, 1.0)  # the first step is not the end of compiling
        assert COMPILING in task.description and task.completed == pytest.approx(0.01)
        update(0.6, 10.0, 0.1)
        assert COMPILING in task.description
        kernels.clear()  # the SLAM worker wrote the last kernel to the cache
        update(1.2, 10.0, 0.1)
        assert task.description == "demo" and task.completed == pytest.approx(1.2)


def test_no_compile_message_when_the_kernels_are_cached(kernels):
    kernels.clear()
    with progress_bar("demo", 10.0) as update:
        assert update.bar.tasks[0].description == "demo"
        update(0.01, 10.0, 1.0)
        assert update.bar.tasks[0].description == "demo"


def test_compiling_ends_when_nothing_gets_cached_for_a_while(kernels, monkeypatch):
    # a run whose cars do not use the grid SLAM never caches its kernels
    monkeypatch.setattr(progress, "SETTLE_WALL", 0.0)
    with progress_bar("demo", 10.0) as update:
        update(0.5, 10.0, 1.0)
        assert COMPILING in update.bar.tasks[0].description  # under SETTLE_SIM simulated s
        update(1.5, 10.0, 1.0)
        assert update.bar.tasks[0].description == "demo"


def test_plain_lines_every_tenth_and_at_the_end(monkeypatch):
    printed = []
    lines = PlainLines(console=None)
    monkeypatch.setattr(lines, "print", printed.append)
    for k in range(1, 1001):  # 10 s in steps of 0.01 s
        t = k * 0.01
        if lines.due(t, 10.0):
            printed.append(round(t, 2))
    assert printed == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]


def test_plain_lines_every_30_s_of_wall_time(monkeypatch):
    clock = iter([0.0, 10.0, 31.0, 40.0, 62.0])
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    lines = PlainLines(console=None)  # started at 0 s
    assert [lines.due(t, 1000.0) for t in (1.0, 2.0, 3.0, 4.0)] == [False, True, False, True]


def test_a_run_without_a_terminal_prints_a_progress_line_every_tenth(tmp_path):
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "fleetslam.scenarios", "run", "loop_qcar", "--duration", "3",
         "--no-record", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = re.findall(r"^loop_qcar: sim ([\d.]+)/3 s \((\d+) %\), [\d.]+x real time, \d+ s "
                       r"elapsed$", done.stderr, re.MULTILINE)  # fmt: skip
    assert [int(p) for _, p in lines] == list(range(10, 101, 10)), done.stderr
    assert float(lines[-1][0]) == pytest.approx(3.0)
    assert done.stdout.splitlines() == [str(out)]
