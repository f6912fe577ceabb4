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
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from fleetslam.scenarios.experiments.bench_merge import BUILTIN_METHODS, check_detectors
from fleetslam.scenarios.sweep import run_sweep
from fleetslam.slam.output import prepare_out_dir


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
    # leaves only its two files in the folder
    with tempfile.TemporaryDirectory(prefix="fleetslam-bench-") as store:
        res = run_sweep(benchmark, store, None, workers, scheduler, quick, progress,
                        settings={"methods": names, **(extra or {})},
                        report_dir=out)  # fmt: skip
    cases = [(c, r) for c, r in zip(res.cases, res.results, strict=True) if "error" not in r]
    table = (out / "table.md").read_text() if (out / "table.md").is_file() else ""
    return BenchResult(benchmark, names, out, cases, res.files, table, res.errors)
