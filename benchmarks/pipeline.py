"""Speed of the whole pipeline: real-time factor with recording on, and where the time goes.

Run: .venv/bin/python benchmarks/pipeline.py [--scenarios office_3qcars warehouse_6qcars]
                                             [--duration S] [--repeats N]

For each scenario, runs it end to end (simulation, every car's SLAM, the online merger, the
plan and the rerun recording) and prints the median real-time factor and each stage's share of
the wall time. The machine's load average is printed: other processes slow every figure.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile

from fleetslam.scenarios.runner import run_scenario
from fleetslam.scenarios.schema import load_scenario

STAGES = ("simulation", "slam", "merging", "planning", "recording")


def measure(name: str, duration: float | None, record: bool) -> dict:
    """One run of a built-in scenario; returns its metrics."""
    spec, path = load_scenario(name, duration=duration)
    with tempfile.TemporaryDirectory() as out:
        return run_scenario(spec, out, path.parent, record=record).metrics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["office_3qcars", "warehouse_6qcars"])
    parser.add_argument("--duration", type=float, default=None, help="override simulated s")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--no-record", action="store_true", help="measure without recording")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores)")
    header = (
        ["scenario", "cars", "sim s", "wall s", "RTF"] + [f"{s} %" for s in STAGES] + ["other %"]
    )
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for name in args.scenarios:
        runs = [measure(name, args.duration, not args.no_record) for _ in range(args.repeats)]
        m = sorted(runs, key=lambda r: r["realtime_factor"])[len(runs) // 2]  # the median run
        wall = m["wall_seconds"]
        shares = [100 * m["stage_seconds"].get(s, 0.0) / wall for s in STAGES]
        row = [
            name,
            str(len(m["robots"])),
            f"{m['sim_seconds']:.0f}",
            f"{wall:.1f}",
            f"{statistics.median(r['realtime_factor'] for r in runs):.2f}",
        ]
        row += [f"{v:.0f}" for v in shares] + [f"{100 - sum(shares):.0f}"]
        print("| " + " | ".join(row) + " |")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print("target: office_3qcars >= 5x real time with recording on (issue 7)")


if __name__ == "__main__":
    main()
