"""Speed of the whole pipeline at fleet scale: real-time factor, CPU per simulated second, where
the time goes and how the merger's cost grows with the number of cars, before and after the
fleet-scale work (issue 13), measured side by side in one run.

Run: .venv/bin/python benchmarks/pipeline.py [--scenarios office_3qcars warehouse_6qcars
         campus_12qcars campus_24qcars] [--configs before after no-budget] [--duration S]
         [--repeats N]
         [--no-record]

Configurations:
- ``before``: the pipeline as it was: every merge a fresh topology graph, every car's SLAM in the
  main process, the batch pose-graph solver on every accepted closure.
- ``after``: the defaults: the incremental merger, the cars' SLAM in worker processes, iSAM2.
- ``no-budget``: ``after`` without the merger's partners budget (``merge.partners: null``: a map
  no edge links is matched again with every other map whenever it grew).

CPU seconds count the main process and every child process (the merger, the SLAM workers),
measured with getrusage around each run (children are counted once reaped, at the run's end).
``merge CPU / merge`` is the merger process's own CPU per merge period (``merge_cpu_seconds``
over ``merges`` in metrics.json): the curve over 3, 6, 12 and 24 cars. The machine's load average
is printed: other processes slow every figure.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile

from fleetslam.scenarios.runner import run_scenario
from fleetslam.scenarios.schema import Scenario, load_scenario
from fleetslam.slam.backend import LEGACY_OPTIONS

STAGES = ("simulation", "slam", "merging", "planning", "recording")
DEFAULT_SCENARIOS = ["office_3qcars", "warehouse_6qcars", "campus_12qcars", "campus_24qcars"]


def before(spec: Scenario) -> Scenario:
    """``spec`` as the pipeline ran it before the fleet-scale work: a fresh merge graph every
    period and the back end's old settings (``slam.backend.LEGACY_OPTIONS``: the batch solver,
    the old loop search; the SLAM workers are switched off by the caller)."""
    robots = []
    for robot in spec.robots:
        slam = robot.slam
        if slam is not None and slam.method == "grid":
            options = dict(slam.options)
            backend = options.get("backend", "graph")
            if backend == "graph" or isinstance(backend, dict):
                extra = backend if isinstance(backend, dict) else {}
                options["backend"] = {**LEGACY_OPTIONS, **extra}
            slam = slam.model_copy(update={"options": options})
        robots.append(robot.model_copy(update={"slam": slam}))
    merge = spec.merge.model_copy(update={"incremental": False}) if spec.merge else None
    return spec.model_copy(update={"robots": robots, "merge": merge})


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and its reaped children so far."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def measure(name: str, config: str, duration: float | None, record: bool) -> dict:
    """One run of a built-in scenario in ``config``; its metrics plus ``cpu_seconds``."""
    spec, path = load_scenario(name, duration=duration)
    workers = None
    if config == "before":
        spec, workers = before(spec), 0
    elif config == "no-budget" and spec.merge is not None:
        spec = spec.model_copy(update={"merge": spec.merge.model_copy(update={"partners": None})})
    with tempfile.TemporaryDirectory() as out:
        cpu = cpu_seconds()
        metrics = run_scenario(spec, out, path.parent, record=record, slam_workers=workers).metrics
        metrics["cpu_seconds"] = cpu_seconds() - cpu
    return metrics


def row(name: str, config: str, runs: list[dict]) -> list[str]:
    """A table row from the runs of one scenario and configuration (median run for shares)."""
    m = sorted(runs, key=lambda r: r["realtime_factor"])[len(runs) // 2]
    wall, merge = m["wall_seconds"], m.get("merge", {})
    shares = [100 * m["stage_seconds"].get(s, 0.0) / wall for s in STAGES]
    merges = merge.get("merges", 0)
    per_merge = merge.get("merge_cpu_seconds", 0.0) / merges if merges else float("nan")
    cells = [
        name,
        config,
        str(len(m["robots"])),
        f"{m['sim_seconds']:.0f}",
        f"{wall:.1f}",
        f"{statistics.median(r['realtime_factor'] for r in runs):.2f}",
        f"{statistics.median(r['cpu_seconds'] / r['sim_seconds'] for r in runs):.2f}",
    ]
    cells += [f"{v:.0f}" for v in shares] + [f"{100 - sum(shares):.0f}"]
    cells += [
        f"{per_merge:.2f}",
        str(merge.get("pairs_matched", "-")),
        str(merge.get("pairs_reused", "-")),
        f"{len(merge.get('merged', []))}/{len(m['robots'])}",
    ]
    return cells


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=DEFAULT_SCENARIOS)
    parser.add_argument("--configs", nargs="+", default=["before", "after"],
                        choices=["before", "after", "no-budget"])  # fmt: skip
    parser.add_argument("--duration", type=float, default=None, help="override simulated s")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--no-record", action="store_true", help="measure without recording")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    header = ["scenario", "config", "cars", "sim s", "wall s", "RTF", "CPU s / sim s"]
    header += [f"{s} %" for s in STAGES] + ["other %"]
    header += ["merge CPU s / merge", "pairs matched", "pairs reused", "merged"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for name in args.scenarios:
        for config in args.configs:
            runs = [
                measure(name, config, args.duration, not args.no_record)
                for _ in range(args.repeats)
            ]
            print("| " + " | ".join(row(name, config, runs)) + " |", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print("targets (issue 13): office_3qcars >= 15x, warehouse_6qcars >= 8x, 12 cars >= 3x")


if __name__ == "__main__":
    main()
