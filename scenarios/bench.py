"""The benchmarks behind ``fleetslam bench``: a user's merge or SLAM methods ranked beside the
built-ins on one fixed set of cases, scored by the testbed exactly as the built-ins are.

``bench_merge`` runs the pair methods (the built-ins feature, histogram and baseline and the
ones named) on the ``bench-merge`` cases, ``bench_slam`` the SLAM methods (the built-in grid and
the ones named) on the ``bench-slam`` cases (scenarios.experiments.bench_merge, bench_slam).
Both run on the sweep machinery (scenarios.sweep.run_sweep): in-process, in a local process
pool, or on a Dask cluster (a method must then be importable on the workers: a
``module:attribute`` name or an entry point, not an in-process registration). Their results
are computed afresh on every call (a method under development changes between calls) and
written as ``results.csv`` (one row per method and case) and ``table.md`` in the output folder.

A method that fails on a case (raises, does not return within the plug-in time limit, or
returns what the protocol does not allow) is marked failed on that case (``raised`` in
results.csv, the ``failed`` column of table.md), never scored as refusing it;
``BenchResult.failures`` counts them per method (the CLI warns on stderr).

The benchmark's scratch files (the case store, the cases' run folders) live in a hidden
folder inside the output folder (``SCRATCH``), removed at the end and by the next benchmark
into the same folder: a benchmark killed with SIGKILL leaves nothing in /tmp.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from fleetslam.scenarios.experiments.bench_merge import BUILTIN_METHODS, check_detectors
from fleetslam.scenarios.sweep import run_sweep
from fleetslam.slam.output import prepare_out_dir

SCRATCH = ".fleetslam-bench-scratch"  # inside the output folder, removed at the end
SCRATCH_ENV = "FLEETSLAM_BENCH_SCRATCH"  # tells the cases (local worker processes too) where


def scratch_dir() -> str | None:
    """The folder for a case's temporary files (tempfile's ``dir``): the running benchmark's
    scratch folder, or None (the system's, e.g. on a Dask worker of another machine)."""
    folder = os.environ.get(SCRATCH_ENV)
    return folder if folder and os.path.isdir(folder) else None


@dataclass
class BenchResult:
    """A finished benchmark: the methods ranked (in the order they ran), its folder, every
    (params, result) of the cases, the files written (results.csv, table.md), table.md's text
    and the (params, error) of cases whose scoring (not the method) raised."""

    benchmark: str
    methods: list[str]
    out_dir: Path
    cases: list[tuple[dict, dict]]
    files: list[Path]
    table: str
    errors: list[tuple[dict, str]] = field(default_factory=list)
    failures: dict[str, tuple[int, int]] = field(default_factory=dict)  # method: (failed, cases)

    def warnings(self) -> list[str]:
        """One line per method that failed on some cases, for stderr."""
        return [
            f"warning: {method} failed on {failed} of {total} cases (raised, did not return "
            "or broke the protocol): marked failed, not scored as refusals; see 'raised' in "
            "results.csv"
            for method, (failed, total) in self.failures.items()
        ]


def merge_methods_to_rank(methods=()) -> list[str]:
    """The built-in pair methods, then ``methods`` (duplicates dropped), each looked up so that
    an unknown or broken one is a FleetslamError (with "did you mean") before any work."""
    from fleetslam.merge.methods import pair_method_kind

    names = list(dict.fromkeys([*BUILTIN_METHODS, *methods]))
    for name in names:
        pair_method_kind(name)
    return names


def slam_methods_to_rank(methods=()) -> list[str]:
    """The built-in grid SLAM, then ``methods`` (duplicates dropped), each looked up and its
    options checked (a plug-in must run with its defaults) before any work."""
    from fleetslam.slam.methods import SLAM_METHODS, check_options

    names = list(dict.fromkeys(["grid", *methods]))
    for name in names:
        check_options(SLAM_METHODS.lookup(name), name, {})
    return names


def bench_merge(
    methods=(),
    out_dir: str | Path = "bench-merge",
    quick: bool = False,
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = False,
    detectors=(),
) -> BenchResult:
    """Rank the pair ``methods`` beside the built-ins on the standard merge cases (``quick``:
    the CI-sized few), and the feature method with each of ``detectors`` (e.g. superpoint;
    ranked as feature+<detector>); ``workers`` local processes (1: in-process, which also sees
    methods registered in this process with ``register_merge``) or the Dask ``scheduler``
    (tcp://host:port). FleetslamError for an unknown method or detector or an unusable
    ``out_dir``."""
    names = merge_methods_to_rank(methods)
    extra = {"detectors": check_detectors(detectors)} if detectors else {}
    return _bench("bench-merge", names, out_dir, quick, workers, scheduler, progress, extra)


def bench_slam(
    methods=(),
    out_dir: str | Path = "bench-slam",
    quick: bool = False,
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = False,
) -> BenchResult:
    """Rank the SLAM ``methods`` beside the built-in grid SLAM on the standard SLAM set
    (``quick``: shorter drives, no Intel log); ``workers`` and ``scheduler`` as in
    ``bench_merge``. FleetslamError for an unknown method or an unusable ``out_dir``."""
    names = slam_methods_to_rank(methods)
    return _bench("bench-slam", names, out_dir, quick, workers, scheduler, progress)


def _bench(
    benchmark, names, out_dir, quick, workers, scheduler, progress, extra=None
) -> BenchResult:
    out = prepare_out_dir(out_dir)
    # the case store is temporary: a benchmark measures the methods as they are now, and
    # leaves only its two files in the folder (a killed one's scratch goes with the next)
    scratch = out / SCRATCH
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir()
    before = os.environ.get(SCRATCH_ENV)
    os.environ[SCRATCH_ENV] = str(scratch)
    try:
        res = run_sweep(benchmark, scratch, None, workers, scheduler, quick, progress,
                        settings={"methods": names, **(extra or {})},
                        report_dir=out)  # fmt: skip
    finally:
        if before is None:
            os.environ.pop(SCRATCH_ENV, None)
        else:
            os.environ[SCRATCH_ENV] = before
        shutil.rmtree(scratch, ignore_errors=True)
    cases = [(c, r) for c, r in zip(res.cases, res.results, strict=True) if "error" not in r]
    table = (out / "table.md").read_text() if (out / "table.md").is_file() else ""
    failures: dict[str, list[int]] = {}
    for params, result in cases:
        count = failures.setdefault(params.get("label", params["method"]), [0, 0])
        count[0] += bool(result.get("raised"))
        count[1] += 1
    failed = {m: (f, n) for m, (f, n) in failures.items() if f}
    return BenchResult(benchmark, names, out, cases, res.files, table, res.errors, failed)
