"""The built-in experiments of ``fleetslam sweep``: the papers' tables and figures as sweeps.

An experiment is a list of cases (plain dicts of parameters, each with its seed and run index),
a pure case function (params -> plain dict of results; randomness only from the case's seed)
and a report function that turns every (params, result) into CSV, Markdown tables, PNG figures
shaped like the papers' and ``report.md`` with our numbers beside the published ones. Only
numbers found in the stored paper texts (../shared/papers) are quoted; where a table or figure
did not survive the text extraction, the report says so.

The package: this module is the registry (``Experiment``, ``register``, ``experiment_named``
and the list of built-in experiments below); ``report`` the shared report helpers (CSV,
Markdown tables, figures, the report files); ``inputs`` the inputs shared by many cases (a
drive, a SLAM map), memoised per process so a worker computes each once; one module per
experiment (its cases, case function and report); ``map_pairs`` and ``loop_protocol`` the map
pairs and loop-closure trials with a known truth that the experiments score against;
``bench_merge`` and ``bench_slam`` the benchmarks of ``fleetslam bench`` (``BENCHMARKS``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fleetslam.scenarios.experiments import (
    bench_merge,
    bench_slam,
    detectors,
    heterogeneous_maps,
    histogram_coverage,
    loop_closure_robustness,
    merge_methods,
    msac_vs_ransac,
    target_search,
)
from fleetslam.scenarios.experiments.heterogeneous_maps import PAPER_NS, PAPER_SIZE
from fleetslam.scenarios.experiments.histogram_coverage import PAPER_COVERAGE
from fleetslam.slam.registry import Registry

__all__ = [
    "BENCHMARKS",
    "EXPERIMENTS",
    "PAPER_COVERAGE",
    "PAPER_NS",
    "PAPER_SIZE",
    "Experiment",
    "experiment_named",
    "register",
    "register_benchmark",
]


@dataclass(frozen=True)
class Experiment:
    """``cases(runs, quick) -> [params]``, ``run(params) -> result``, ``report(pairs, out_dir,
    quick) -> [files]`` with pairs = [(params, result)]; ``default_runs`` when --runs is not
    given."""

    name: str
    summary: str
    cases: Callable[[int, bool], list[dict]]
    run: Callable[[dict], dict]
    report: Callable[[list[tuple[dict, dict]], Path, bool], list[Path]]
    default_runs: int = 1


EXPERIMENTS: Registry[Experiment] = Registry("experiment")
BENCHMARKS: Registry[Experiment] = Registry("benchmark")  # `fleetslam bench`'s, see below


def register(exp: Experiment) -> Experiment:
    """Add an experiment; a duplicate name is a programming error."""
    return EXPERIMENTS.add(exp.name, exp)


def register_benchmark(exp: Experiment) -> Experiment:
    """Add a benchmark of ``fleetslam bench``: an experiment whose ``cases(runs, quick,
    methods=...)`` takes the methods to rank; a duplicate name is a programming error."""
    return BENCHMARKS.add(exp.name, exp)


def experiment_named(name: str) -> Experiment:
    """The registered experiment (or benchmark) ``name``; FleetslamError with a did-you-mean
    among the experiments otherwise."""
    if isinstance(name, str) and name in BENCHMARKS:
        return BENCHMARKS[name]
    return EXPERIMENTS.lookup(name)


# --- the built-in experiments, in the order `fleetslam sweep` lists them ----------------------

register(
    Experiment(
        "heterogeneous-maps",
        "cooperative SLAM paper Table I / Fig. 1: Ns, m x n, Ct, ATE over r and T",
        heterogeneous_maps.hetero_cases,
        heterogeneous_maps.hetero_run,
        heterogeneous_maps.hetero_report,
        default_runs=1,
    )
)
register(
    Experiment(
        "detectors",
        "cooperative SLAM paper Figs. 3-7: detectability, inlier precision/cardinality, "
        "rotation RMSE, average time",
        detectors.detector_cases,
        detectors.detector_run,
        detectors.detector_report,
        default_runs=100,
    )
)
register(
    Experiment(
        "msac-vs-ransac",
        "feature-based merging paper tables: time, inliers, errors, acceptance index",
        msac_vs_ransac.msac_cases,
        msac_vs_ransac.msac_run,
        msac_vs_ransac.msac_report,
        default_runs=20,
    )
)
register(
    Experiment(
        "histogram-coverage",
        "histogram paper Tables I-II: pixel coverage of each source and overlap",
        histogram_coverage.coverage_cases,
        histogram_coverage.coverage_run,
        histogram_coverage.coverage_report,
        default_runs=10,
    )
)
register(
    Experiment(
        "loop-closure-robustness",
        "loop-closure paper tables: success rate against sigma_T, sigma_theta and both",
        loop_closure_robustness.loop_cases,
        loop_closure_robustness.loop_run,
        loop_closure_robustness.loop_report,
        default_runs=10,
    )
)
register(
    Experiment(
        "merge-methods",
        "feature, histogram, graph and baseline merging over overlap and resolution ratio",
        merge_methods.merge_cases,
        merge_methods.merge_run,
        merge_methods.merge_report,
        default_runs=10,
    )
)
register(
    Experiment(
        "target-search",
        "image-stitching paper 4.2: searchers localized on the global map find a target, "
        "improved PSO against random goals (success rate, time to find, distance)",
        target_search.search_cases,
        target_search.search_run,
        target_search.search_report,
        default_runs=5,
    )
)
# --- the benchmarks of `fleetslam bench`: experiments too (run by run_sweep, so in a process
# pool or on Dask alike), but taking the methods to rank as settings and writing only
# results.csv and table.md; kept apart so that `fleetslam sweep` lists the papers' experiments
register_benchmark(
    Experiment(
        "bench-merge",
        "fleetslam bench merge: pair methods ranked on sim pairs, real-map cuts and pairs that "
        "share nothing",
        bench_merge.merge_bench_cases,
        bench_merge.merge_bench_run,
        bench_merge.merge_bench_report,
        default_runs=3,
    )
)
register_benchmark(
    Experiment(
        "bench-slam",
        "fleetslam bench slam: SLAM methods on the office and loop scenarios and the Intel log",
        bench_slam.slam_bench_cases,
        bench_slam.slam_bench_run,
        bench_slam.slam_bench_report,
        default_runs=1,
    )
)
