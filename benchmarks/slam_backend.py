"""The pose-graph back end inside the full SLAM, side by side with the front end alone.

    .venv/bin/python benchmarks/slam_backend.py [--intel] [--scenarios loop_qcar office_3qcars]

* Intel (``carmen/intel-raw-odometry.log``, raw odometry, all 910 scans, r = 20) scored with the
  relations metric against ``relations/intel.relations`` (the relations whose both stamps are in
  the log), with the back end off, as before issue 13 (``LEGACY_OPTIONS``: batch solver, old
  detection) and as now; CPU ms per scan (process time) beside wall ms.
* Simulated scenarios (800-beam RPLIDAR, r and T from the scenario): ATE, loop closures and the
  median / mean wall time per used scan (front end + back end, closures amortised).

Times are measured on a shared machine: compare rows of one run, not runs.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

DATA = Path(os.environ.get("FLEETSLAM_DATA", Path(__file__).resolve().parents[2] / "shared/data"))


def intel_rows() -> None:
    from fleetslam.slam.backend import LEGACY_OPTIONS
    from fleetslam.slam.replay import replay_log

    log = DATA / "carmen/intel-raw-odometry.log"
    rel = DATA / "relations/intel.relations"
    if not log.exists():
        print(f"intel: {log} absent, skipped")
        return
    print("\nIntel, raw odometry, r = 20, every scan (relations metric, Kuemmerle et al. 2009)")
    print(
        f"{'back end':>9} | {'rel':>4} {'trans m':>16} {'rot deg':>14} | {'loops':>5} "
        f"{'cpu ms':>6} {'ms/scan':>7} {'match s':>7} {'opt s':>6}"
    )
    configs = {"none": "none", "before": dict(LEGACY_OPTIONS), "graph": "graph"}
    for name, backend in configs.items():
        c0 = time.process_time()
        r = replay_log(log, r=20, T=100.0, relations=rel, backend=backend)
        cpu = 1e3 * (time.process_time() - c0) / max(r.slam.scans_used, 1)
        m, b = r.metrics, r.slam.backend
        ms = f"{b.stats.match_seconds:7.1f} {b.stats.optimise_seconds:6.1f}" if b else " " * 14
        print(
            f"{name:>9} | {m['relations_used']:4d} "
            f"{m['trans_error_mean_m']:.4f} +- {m['trans_error_std_m']:.4f} "
            f"{m['rot_error_mean_deg']:5.2f} +- {m['rot_error_std_deg']:5.2f} | "
            f"{m['loop_closures']:5d} {cpu:6.1f} {m['ms_per_used_scan']:7.1f} {ms}"
        )
    print(
        "published: GMapping's own poses on the 90 exact matches 0.036 +- 0.027 m / "
        "0.42 +- 0.46 deg; Cartographer (full log) 0.0229 +- 0.0239 m / 0.453 +- 1.335 deg"
    )


def scenario_rows(names: list[str]) -> None:
    import fleetslam.scenarios.robot as robot
    import fleetslam.slam.grid_slam as gs
    from fleetslam.scenarios.runner import Runner
    from fleetslam.scenarios.schema import load_scenario

    print("\nSimulated scenarios (per car): ATE, closures, wall time per used scan")
    print(
        f"{'scenario':>14} {'car':>6} {'back end':>9} | {'ATE m':>6} {'loops':>5} "
        f"{'median ms':>9} {'mean ms':>7}"
    )
    original_add, original_backend = gs.GridSlam.add_scan, robot.make_backend
    for name in names:
        for backend in ("none", "graph"):
            times: dict[int, list[float]] = {}

            def timed(self, *a, _times=times, **k):
                t0 = time.perf_counter()
                used = original_add(self, *a, **k)
                if used:
                    _times.setdefault(id(self), []).append(time.perf_counter() - t0)
                return used

            gs.GridSlam.add_scan = timed
            robot.make_backend = (lambda: None) if backend == "none" else original_backend
            try:
                scenario, base = load_scenario(name)
                folder = Path("/tmp") / f"fleetslam_bench_backend_{name}_{backend}"
                run = Runner(scenario, folder, base.parent if base.is_file() else base, False)
                result = run.run()
            finally:
                gs.GridSlam.add_scan, robot.make_backend = original_add, original_backend
            for car, rb in run.robots.items():
                m = result.metrics["robots"][car]
                t = 1e3 * np.array(times.get(id(rb.slam), [np.nan]))
                print(
                    f"{name:>14} {car:>6} {backend:>9} | {m['ate_rmse_m']:6.3f} "
                    f"{m['loop_closures']:5d} {np.median(t):9.1f} {t.mean():7.1f}"
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--intel", action="store_true", help="only the Intel log")
    ap.add_argument("--scenarios", nargs="*", default=["loop_qcar", "office_3qcars"])
    args = ap.parse_args()
    intel_rows()
    if not args.intel:
        scenario_rows(args.scenarios)


if __name__ == "__main__":
    main()
