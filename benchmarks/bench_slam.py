"""Grid SLAM benchmark: speed and accuracy in simulation, the Intel relations error, real maps.

    .venv/bin/python benchmarks/bench_slam.py [--out DIR] [--quick] [--skip-maps]

Prints three tables:
1. simulation (office, loop; r = 20, T = 2.5, 800 beams, default noise; two seeds): median
   wall and CPU ms per used scan (front end + back end, amortised), ATE RMSE (m) against
   ground truth in the robot's map frame (and after the best SE2 alignment, which removes the
   heading error frozen in before the first loop closure), loop closures, map IoU (occupied
   cells, +-1 cell);
   the front end alone beside it;
2. the Intel Research Lab log with raw odometry (every scan used) scored by the relations
   metric against GMapping and Cartographer;
3. maps of ACES, Freiburg 079, CSAIL and exp2.dat, written as PGM (map_server) and PNG to
   DIR/maps (default DIR: /tmp/fleetslam-bench/slam, outside the repo).
Timings are medians on a shared machine: compare rows of one run, not across runs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from fleetslam.slam import se2
from fleetslam.slam.backend import make_backend
from fleetslam.slam.evaluation import ate_rmse, map_iou
from fleetslam.slam.grid_slam import make_grid_slam
from fleetslam.slam.replay import replay_log

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
GMAPPING = "0.036 +- 0.027 m / 0.42 +- 0.46 deg (90-relation subset, SOURCES.md)"
CARTOGRAPHER = "0.0229 +- 0.0239 m / 0.453 +- 1.335 deg (full log, Hess et al. 2016)"


def simulate(plan: str, seed: int, duration: float, backend: bool, r: float = 20, T: float = 2.5):
    """Drive one QCar round ``plan`` and run GridSlam on its scans; returns a result row."""
    from fleetslam.sim.drivers import PurePursuit
    from fleetslam.sim.floorplans import ROUTES, START_POSES, floorplan_walls, rotate_route
    from fleetslam.sim.lidar import LidarParams
    from fleetslam.sim.qcar import QCarParams
    from fleetslam.sim.world import Simulation

    sim = Simulation(floorplan_walls(plan), 0.01, np.random.default_rng(seed))
    start = np.array(START_POSES[plan][0])
    route = rotate_route(ROUTES[plan], start)
    sim.add_car("car", start, QCarParams(), LidarParams(), PurePursuit(route, 0.8, loop=True))
    slam = make_grid_slam(r, T, backend=make_backend() if backend else None)
    wall, cpu, truth = [], [], {}
    while sim.t < duration:
        for f in sim.step():
            w0, c0 = time.perf_counter(), time.thread_time()
            used = slam.add_scan(
                f.scan.stamp, f.scan.ranges.astype(float), f.scan.angles(), f.odom_pose
            )
            if used:
                wall.append(time.perf_counter() - w0)
                cpu.append(time.thread_time() - c0)
                truth[f.scan.stamp] = se2.relative(start, f.true_pose)  # map frame = odom frame
    w0, c0 = time.perf_counter(), time.thread_time()
    grid = slam.map()  # a pending re-render after the last closure belongs to the cost
    render_wall, render_cpu = time.perf_counter() - w0, time.thread_time() - c0
    stamps, est = slam.trajectory()
    gt = np.array([truth[t] for t in stamps])
    occ, origin = sim.ground_truth(1.0 / r)
    iou = map_iou(grid, occ, 1.0 / r, (*origin, 0.0), map_to_world=start, tolerance_cells=1)
    n = slam.scans_used
    return {
        "plan": plan,
        "seed": seed,
        "back end": "graph" if backend else "none",
        "Ns": n,
        "map": f"{grid.shape[0]}x{grid.shape[1]}",
        "wall ms": 1e3 * (np.median(wall) + render_wall / n),
        "cpu ms": 1e3 * (np.median(cpu) + render_cpu / n),
        "mean cpu ms": 1e3 * (np.sum(cpu) + render_cpu) / n,
        "ATE m": ate_rmse(est, gt),
        "ATE SE2-aligned m": ate_rmse(est, gt, align=True),
        "max err m": float(np.hypot(*(est - gt)[:, :2].T).max()),
        "loops": len(slam.loop_closures),
        "IoU": iou,
    }


def print_table(rows: list[dict], title: str) -> None:
    print(f"\n{title}")
    keys = list(rows[0])
    cells = [[f"{v:.4f}" if isinstance(v, float) else str(v) for v in r.values()] for r in rows]
    width = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    print("  ".join(k.rjust(w) for k, w in zip(keys, width, strict=True)))
    for c in cells:
        print("  ".join(v.rjust(w) for v, w in zip(c, width, strict=True)))


def write_png(pgm: Path) -> Path:
    png = pgm.with_suffix(".png")
    cv2.imwrite(str(png), cv2.imread(str(pgm), cv2.IMREAD_GRAYSCALE))
    return png


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/fleetslam-bench/slam"))
    ap.add_argument("--quick", action="store_true", help="one seed, 80 s drives")
    ap.add_argument("--skip-maps", action="store_true")
    ap.add_argument("--skip-intel", action="store_true")
    args = ap.parse_args()
    seeds = [0] if args.quick else [0, 1]
    duration = 80.0 if args.quick else 160.0

    rows = [
        simulate(plan, seed, duration, backend)
        for plan in ("office", "loop")
        for seed in seeds
        for backend in (True, False)
    ]
    print_table(rows, f"simulation: r = 20, T = 2.5, 800 beams, {duration:.0f} s at 0.8 m/s")

    intel = DATA / "carmen" / "intel-raw-odometry.log"
    if intel.is_file() and not args.skip_intel:
        rows = []
        for backend in ("graph", "none"):
            res = replay_log(
                intel, r=20, T=1000, relations=DATA / "relations" / "intel.relations",
                out_dir=args.out / f"intel-{backend}", backend=backend,
            )  # fmt: skip
            m, s = res.metrics, res.relations
            rows.append({
                "back end": backend, "Ns": m["scans_used"], "relations": s.used,
                "trans m": f"{s.trans_mean:.4f} +- {s.trans_std:.4f}",
                "rot deg": f"{s.rot_mean_deg:.3f} +- {s.rot_std_deg:.3f}",
                "ms/scan": m["ms_per_used_scan"], "loops": m["loop_closures"],
            })  # fmt: skip
            write_png(Path(res.paths["map"]).with_suffix(".pgm"))
        print_table(rows, "Intel (raw odometry, every scan, r = 20) vs relations/intel.relations")
        print(f"  GMapping:     {GMAPPING}\n  Cartographer: {CARTOGRAPHER}")

    if not args.skip_maps:
        logs = {
            "aces": ("carmen/aces-corrected.log.gz", 2.5),
            "fr079": ("carmen/freiburg-079-corrected.log.gz", 2.5),
            "csail": ("carmen/csail-corrected.log.gz", float("inf")),  # stamps lost precision
            "exp2": ("other/exp2.dat", 1000.0),  # 10 Hz with jitter: use every scan
        }
        rows = []
        for name, (rel, T) in logs.items():
            path = DATA / rel
            if not path.is_file():
                continue
            res = replay_log(path, r=20, T=T, out_dir=args.out / "maps" / name)
            m = res.metrics
            png = write_png(Path(res.paths["map"]).with_suffix(".pgm"))
            rows.append({
                "log": name, "T": T, "Ns": m["scans_used"], "keys": m["key_scans"],
                "map": f"{m['map_shape'][0]}x{m['map_shape'][1]}", "Ct s": m["slam_seconds"],
                "loops": m["loop_closures"], "rejected": m["matches_rejected"], "png": str(png),
            })  # fmt: skip
        if rows:
            print_table(rows, f"maps (r = 20) written to {args.out / 'maps'}")


if __name__ == "__main__":
    main()
