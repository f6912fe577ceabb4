"""Execution of an experiment's cases: locally in a process pool or on a Dask cluster, each
case's result stored on disk under a key of its parameters so that a sweep resumes.

A case is a plain dict of parameters, its seed and run index included; its result is the plain
dict returned by the experiment's pure case function. A result is written to
``DIR/cases/<experiment>/<sha1 of the sorted JSON params>.json`` through a temporary file and a
rename, so a killed sweep leaves only whole files, and a rerun (or one with more ``--runs``)
computes only the cases without one. Local and Dask runs call the same function on the same
parameters, so they give the same results (wall-clock times aside).
"""

from __future__ import annotations

import hashlib
import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from fleetslam.scenarios.experiments import Experiment, experiment_named
from fleetslam.scenarios.processes import die_with_parent
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.output import OutputError, strict_json, write_atomic


def case_key(params: dict) -> str:
    """sha1 hex digest of the parameters as sorted, compact JSON."""
    text = json.dumps(params, sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()


class CaseStore:
    """The results on disk of one experiment's cases, keyed by their parameters."""

    def __init__(self, out_dir: Path, experiment: str):
        self.dir = Path(out_dir) / "cases" / experiment

    def path(self, params: dict) -> Path:
        return self.dir / f"{case_key(params)}.json"

    def load(self, params: dict) -> dict | None:
        """The stored result of ``params``, or None (absent or unreadable)."""
        try:
            stored = json.loads(self.path(params).read_text())
        except (OSError, ValueError):
            return None
        return stored["result"] if stored.get("params") == params else None

    def save(self, params: dict, result: dict) -> None:
        """Write atomically: a killed sweep leaves only whole files."""
        text = json.dumps({"params": params, "result": result}, sort_keys=True)
        write_atomic(self.path(params), text)


def run_case(exp_name: str, params: dict) -> dict:
    """The experiment's case function on ``params``, result made plain (a top-level function,
    so that process pools and Dask workers can import it). An exception raised by the code
    under test becomes ``{"error": "Type: message"}``: one bad case must not end a sweep of
    thousands, and the report lists it; a FleetslamError (a user mistake) still propagates."""
    try:
        return strict_json(experiment_named(exp_name).run(dict(params)))
    except FleetslamError:
        raise
    except Exception as e:  # noqa: BLE001 - reported per case, never stored
        return {"error": f"{type(e).__name__}: {e}"}


@dataclass
class SweepResult:
    """A finished sweep: its folder, every case's params and result (in case order; a case
    that raised has ``{"error": ...}``), how many were computed now and how many were read
    back, the report files written, and the (params, error) of the cases that raised."""

    experiment: str
    out_dir: Path
    cases: list[dict]
    results: list[dict]
    computed: int
    reused: int
    files: list[Path] = field(default_factory=list)
    errors: list[tuple[dict, str]] = field(default_factory=list)


def run_sweep(
    experiment: str,
    out_dir: str | Path,
    runs: int | None = None,
    workers: int = 2,
    scheduler: str | None = None,
    quick: bool = False,
    progress: bool = True,
    settings: dict | None = None,
    report_dir: str | Path | None = None,
) -> SweepResult:
    """Run the cases of ``experiment`` (``runs`` Monte Carlo runs, default the experiment's;
    ``quick`` the reduced form used by tests) that have no stored result: in-process for
    ``workers`` = 1, in a process pool of ``workers`` otherwise, or on the Dask cluster at
    ``scheduler`` (tcp://host:port). Then write the experiment's report into ``report_dir``
    (default ``out_dir/<experiment>/``). ``settings`` are keyword arguments of the experiment's
    ``cases`` (e.g. the methods a benchmark ranks). FleetslamError for an unknown experiment or
    bad numbers."""
    exp = experiment_named(experiment)
    if runs is not None and runs < 1:
        raise FleetslamError(f"--runs must be >= 1, got {runs}")
    if workers < 1:
        raise FleetslamError(f"--workers must be >= 1, got {workers}")
    out = Path(out_dir)
    cases = [strict_json(c) for c in exp.cases(runs or exp.default_runs, quick, **(settings or {}))]
    store = CaseStore(out, exp.name)
    results: list[dict | None] = [store.load(c) for c in cases]
    pending = [i for i, r in enumerate(results) if r is None]
    reused = len(cases) - len(pending)
    with _progress(progress, f"{exp.name}", len(cases), reused) as advance:
        for i, result in _execute(exp, [cases[i] for i in pending], pending, workers, scheduler):
            if "error" not in result:  # errors are not stored: a rerun retries them
                store.save(cases[i], result)
            results[i] = result
            advance()
    errors = [(c, r["error"]) for c, r in zip(cases, results, strict=True) if "error" in r]
    done = [(c, r) for c, r in zip(cases, results, strict=True) if "error" not in r]
    folder = out / exp.name if report_dir is None else Path(report_dir)
    try:  # the cases are stored: a report that cannot be written is one line (exit 5)
        files = exp.report(done, folder, quick) if done else []
        if errors:
            files.append(write_errors(folder, errors, len(cases)))
    except OSError as e:
        raise OutputError.of(e.filename or folder, e) from None
    return SweepResult(exp.name, out, cases, results, len(pending), reused, files, errors)


def write_errors(folder: Path, errors: list[tuple[dict, str]], total: int) -> Path:
    """``errors.md`` listing the cases that raised, and a pointer to it at the end of
    ``report.md``; returns the errors file."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"# {len(errors)} of {total} cases raised", "", "| params | error |", "|---|---|"]
    lines += [f"| `{json.dumps(p, sort_keys=True)}` | {e} |" for p, e in errors]
    path = folder / "errors.md"
    path.write_text("\n".join(lines) + "\n")
    report = folder / "report.md"
    note = (
        f"\n**{len(errors)} of {total} cases raised an exception in the code under test and "
        "are left out of the tables above** (listed in [errors.md](errors.md); they are not "
        "stored, so a rerun retries them).\n"
    )
    with open(report, "a") as f:
        f.write(note)
    return path


def _execute(exp: Experiment, params: list[dict], index: list[int], workers, scheduler):
    """Yield (case index, result) as cases finish."""
    if not params:
        return
    if scheduler is not None:
        yield from _execute_dask(exp, params, index, scheduler)
    elif workers == 1:
        for i, p in zip(index, params, strict=True):
            yield i, run_case(exp.name, p)
    else:
        # the workers die with this process, SIGKILL included (no orphan holds the output)
        with ProcessPoolExecutor(
            workers, initializer=die_with_parent, initargs=(os.getpid(),)
        ) as pool:
            futures = {
                pool.submit(run_case, exp.name, p): i for i, p in zip(index, params, strict=True)
            }
            try:
                for f in as_completed(futures):
                    yield futures[f], f.result()
            except BaseException:
                for f in futures:
                    f.cancel()
                raise


def _execute_dask(exp: Experiment, params, index, scheduler: str):
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:  # pragma: no cover - dask.distributed is a dependency
        raise FleetslamError(
            "--scheduler needs dask.distributed: pip install distributed"
        ) from None
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as e:
        raise FleetslamError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
    try:
        # pure=False: the key must not depend on Dask's hashing of the arguments
        futures = client.map(run_case, [exp.name] * len(params), params, pure=False)
        where = {f.key: i for f, i in zip(futures, index, strict=True)}
        for f in dask_completed(futures):
            yield where[f.key], f.result()
    finally:
        client.close()


class _progress:
    """A rich progress bar over cases (stderr), or nothing."""

    def __init__(self, show: bool, name: str, total: int, done: int):
        self.show, self.name, self.total, self.done = show, name, total, done

    def __enter__(self):
        if not self.show:
            return lambda: None
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        from fleetslam.scenarios.progress import console

        self.bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
        )
        self.bar.__enter__()
        task = self.bar.add_task(self.name, total=self.total, completed=self.done)
        return lambda: self.bar.advance(task)

    def __exit__(self, *exc):
        if self.show:
            self.bar.__exit__(*exc)
        return False
