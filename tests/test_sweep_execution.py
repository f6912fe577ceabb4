"""Sweep execution: results stored by parameter key, resumption, process pool and a real Dask
cluster agreeing with the in-process run."""

import json

from dask import distributed
from typer.testing import CliRunner

from fleetslam.scenarios.cli import app
from fleetslam.scenarios.sweep import CaseStore, case_key, run_sweep
from fleetslam.slam.output import strict_json

EXP = "histogram-coverage"  # reduced form: one 15 s drive, one SLAM map, a histogram merge


def without_times(results):
    return [
        {k: v for k, v in r.items() if "seconds" not in k and not k.endswith("_s")} for r in results
    ]


def test_case_key_is_order_independent_and_plain_is_json():
    assert case_key({"a": 1, "b": [1, 2]}) == case_key({"b": [1, 2], "a": 1})
    assert case_key({"a": 1}) != case_key({"a": 2})
    import numpy as np

    assert json.dumps(
        strict_json(
            {
                "x": np.float32(1.5),
                "n": np.int64(2),
                "nan": float("nan"),
                "v": np.arange(2),
                "t": (1, 2),
            }
        )
    )


def test_resume_recomputes_only_missing_cases_and_more_runs(tmp_path):
    first = run_sweep(EXP, tmp_path, runs=2, workers=1, quick=True, progress=False)
    assert (first.computed, first.reused) == (2, 0)
    store = CaseStore(tmp_path, EXP)
    files = sorted(store.dir.glob("*.json"))
    assert len(files) == 2 and not list(store.dir.glob("*.tmp"))
    kept = files[0].stat().st_mtime_ns
    files[1].unlink()  # as if the sweep had been killed before this case finished
    (store.dir / "stray.tmp").write_text("{half a")  # a write cut short is never read
    again = run_sweep(EXP, tmp_path, runs=2, workers=1, quick=True, progress=False)
    assert (again.computed, again.reused) == (1, 1)
    assert files[0].stat().st_mtime_ns == kept
    assert without_times(again.results) == without_times(first.results)
    grown = run_sweep(EXP, tmp_path, runs=3, workers=1, quick=True, progress=False)
    assert (grown.computed, grown.reused) == (1, 2)
    assert grown.cases[:2] == first.cases


def test_process_pool_and_dask_cluster_agree_with_in_process(tmp_path):
    local = run_sweep(EXP, tmp_path / "local", runs=2, workers=1, quick=True, progress=False)
    pool = run_sweep(EXP, tmp_path / "pool", runs=2, workers=2, quick=True, progress=False)
    assert without_times(pool.results) == without_times(local.results)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        remote = run_sweep(
            EXP,
            tmp_path / "dask",
            runs=2,
            scheduler=cluster.scheduler_address,
            quick=True,
            progress=False,
        )
    assert remote.computed == 2
    assert without_times(remote.results) == without_times(local.results)


def test_cli_sweep_and_unknown_experiment(tmp_path):
    bad = CliRunner().invoke(app, ["sweep", "merge-method", "--out", str(tmp_path)])
    assert bad.exit_code == 2
    assert "did you mean 'merge-methods'" in bad.output and "Traceback" not in bad.output
    ok = CliRunner().invoke(
        app, ["sweep", EXP, "--quick", "--runs", "1", "--workers", "1", "--out", str(tmp_path)]
    )
    assert ok.exit_code == 0, ok.output
    assert (tmp_path / EXP / "report.md").exists()
    bad_runs = CliRunner().invoke(app, ["sweep", EXP, "--runs", "0", "--out", str(tmp_path)])
    assert bad_runs.exit_code == 2


def test_sweep_killed_midway_resumes_without_redoing_finished_cases(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    cmd = [
        sys.executable,
        "-m",
        "scenarios",
        "sweep",
        EXP,
        "--quick",
        "--runs",
        "4",
        "--workers",
        "1",
        "--out",
        str(tmp_path),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    store = CaseStore(tmp_path, EXP)
    deadline = time.time() + 60
    while time.time() < deadline and len(list(store.dir.glob("*.json"))) < 1:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = {p.name: p.stat().st_mtime_ns for p in store.dir.glob("*.json")}
    assert 1 <= len(done) < 4, "the sweep should have been killed between cases"
    res = run_sweep(EXP, tmp_path, runs=4, workers=1, quick=True, progress=False)
    assert res.reused == len(done) and res.computed == 4 - len(done)
    assert all((store.dir / n).stat().st_mtime_ns == t for n, t in done.items())


def test_a_case_that_raises_is_reported_and_not_stored(tmp_path, monkeypatch):
    from dataclasses import replace

    from fleetslam.scenarios import experiments

    exp = experiments.EXPERIMENTS[EXP]

    def run(p):
        if p["run"] == 1:
            raise ZeroDivisionError("float division by zero")
        return exp.run(p)

    monkeypatch.setitem(experiments.EXPERIMENTS, EXP, replace(exp, run=run))
    res = run_sweep(EXP, tmp_path, runs=2, workers=1, quick=True, progress=False)
    assert len(res.errors) == 1 and "ZeroDivisionError" in res.errors[0][1]
    assert len(list(CaseStore(tmp_path, EXP).dir.glob("*.json"))) == 1  # a rerun retries it
    assert "1 of 2 cases raised" in (tmp_path / EXP / "errors.md").read_text()
    assert "errors.md" in (tmp_path / EXP / "report.md").read_text()
