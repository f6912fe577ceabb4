"""Grid SLAM benchmark: speed beside accuracy, on simulated drives and on every shared real log.

    .venv/bin/python benchmarks/slam.py [--out DIR] [--quick] [--skip-sim] [--skip-maps]
        [--skip-intel] [--skip-real] [--skip-hospital] [--logs NAME ...] [--seeds N]
        [--repeats N] [--hospital-seconds S]

Every table has one row per configuration (``SETTINGS``), run interleaved in this one process:
``before`` (the batch Levenberg-Marquardt solver and the loop detection before issue 13,
``slam.backend.LEGACY_OPTIONS``), ``after`` (the defaults: iSAM2 and the budgeted, ranked
candidate search with cached submaps), ``none`` (the front end alone), and the defaults with
issue 14's opt-in front-end options: ``join`` (``join_surfaces``: match against the recent key
scans' surfaces), ``odom`` (``odom_sigma``: matches fused with the odometry's prediction) and
both. CPU ms per scan is process CPU time (``time.process_time``) per used scan, front end +
back end, closures amortised, measured from the second scan fed to the last; with
``--repeats`` > 1 the configurations alternate and the median is printed.

1. Simulation (office, loop; r = 20, T = 2.5, 800 beams, default noise; seeds 0 and 1, or
   ``--seeds``: single drives differ by more than the configurations do): CPU ms per scan
   (including the final re-render of the map), ATE RMSE (m) against ground truth in the robot's
   map frame and after the best SE2 alignment, loop closures, map IoU (occupied cells, +-1 cell).
2. The Intel Research Lab log with raw odometry (910 scans, every scan used, r = 20): CPU ms
   per scan beside the relations error (Kuemmerle et al. 2009, mean +- std over the relations
   whose two stamps are in the log), loop closures, wide-window matches tried; GMapping and
   Cartographer for reference.
3. ACES, Freiburg 079 (GMapping-corrected logs, no usable relations; SOURCES.md) and exp2.dat:
   CPU ms per scan, closures, and for the corrected logs the deviation (m, RMSE after SE2
   alignment) of the trajectory from the log's own poses, which a wrong closure inflates; maps
   written as PGM (map_server) and PNG to DIR/maps (default DIR /tmp/fleetslam-bench/slam).
   CSAIL is left out: its 406 scans share 2 stamps, and replay_log needs a finite T.
4. Every shared real log with relations (the Intel 910-scan CARMEN log, the full Intel bag of
   13,631 scans, the Freiburg 079 bag of 4,934; every scan, r = 20) in the default and the
   three opt-in configurations: relations error, CPU ms per scan, closures, rejected matches,
   map size; Cartographer's published figures beside them. The bags take minutes.
5. The hospital stand-in (issue 14): ``sim.floorplans.hospital``, 140 x 50 m of 2.5 m
   corridors with blank stretches of 16-25 m, an 80 m lidar of 360 beams, 1.5 m/s round the
   385 m figure of eight; ATE as in 1, per configuration.
Timings are on a shared machine: compare rows of one run, not runs.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

from fleetslam.slam import se2
from fleetslam.slam.backend import LEGACY_OPTIONS
from fleetslam.slam.evaluation import ate_rmse, map_iou
from fleetslam.slam.grid_slam import ODOM_SIGMA, make_grid_slam
from fleetslam.slam.logs import read_log
from fleetslam.slam.replay import replay_log

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
INTEL = DATA / "carmen" / "intel-raw-odometry.log"
INTEL_RELATIONS = DATA / "relations" / "intel.relations"
GMAPPING = "0.036 +- 0.027 m / 0.42 +- 0.46 deg (90-relation subset, SOURCES.md)"
CARTOGRAPHER = "0.0229 +- 0.0239 m / 0.453 +- 1.335 deg (full log, Hess et al. 2016)"
FR079_CARTOGRAPHER = "0.0452 +- 0.0354 m / 0.538 +- 0.718 deg (Hess et al. 2016)"
# configuration -> keyword arguments of make_grid_slam / replay_log: the back end before and
# after issue 13, the front end alone, and the defaults with issue 14's opt-in front-end options
SETTINGS = {
    "before": dict(backend=dict(LEGACY_OPTIONS)),
    "after": dict(backend="graph"),
    "none": dict(backend="none"),
    "join": dict(backend="graph", join_surfaces=True),
    "odom": dict(backend="graph", odom_sigma=ODOM_SIGMA),
    "join+odom": dict(backend="graph", join_surfaces=True, odom_sigma=ODOM_SIGMA),
}
VARIANTS = ["after", "join", "odom", "join+odom"]  # issue 14's comparison, "after" the default


def simulate(
    plan: str, seed: int, duration: float, config: str, r: float = 20, T: float = 2.5,
    lidar: dict | None = None, speed: float = 0.8, dt: float = 0.01,
):  # fmt: skip
    """Drive one QCar round ``plan`` at ``speed`` m/s (physics step ``dt`` s) with a lidar of
    ``lidar`` (LidarParams fields; default the RPLIDAR-A2) and run GridSlam on its scans (its
    max_range the lidar's); returns a result row."""
    from fleetslam.sim.drivers import PurePursuit
    from fleetslam.sim.floorplans import ROUTES, START_POSES, floorplan_walls, rotate_route
    from fleetslam.sim.lidar import LidarParams
    from fleetslam.sim.qcar import QCarParams
    from fleetslam.sim.world import Simulation

    sim = Simulation(floorplan_walls(plan), dt, np.random.default_rng(seed))
    start = np.array(START_POSES[plan][0])
    route = rotate_route(ROUTES[plan], start)
    params = LidarParams(**(lidar or {}))
    sim.add_car("car", start, QCarParams(), params, PurePursuit(route, speed, loop=True))
    slam = make_grid_slam(r, T, max_range=params.max_range, **SETTINGS[config])
    cpu, truth = 0.0, {}
    while sim.t < duration:
        for f in sim.step():
            c0 = time.process_time()
            used = slam.add_scan(
                f.scan.stamp, f.scan.ranges.astype(float), f.scan.angles(), f.odom_pose
            )
            if used:
                cpu += time.process_time() - c0
                truth[f.scan.stamp] = se2.relative(start, f.true_pose)  # map frame = odom frame
    c0 = time.process_time()
    grid = slam.map()  # a pending re-render after the last closure belongs to the cost
    cpu += time.process_time() - c0
    stamps, est = slam.trajectory()
    gt = np.array([truth[t] for t in stamps])
    occ, origin = sim.ground_truth(1.0 / r)
    iou = map_iou(grid, occ, 1.0 / r, (*origin, 0.0), map_to_world=start, tolerance_cells=1)
    n = slam.scans_used
    return {
        "plan": plan,
        "seed": seed,
        "config": config,
        "Ns": n,
        "cpu ms/scan": 1e3 * cpu / n,
        "ATE m": ate_rmse(est, gt),
        "ATE SE2-aligned m": ate_rmse(est, gt, align=True),
        "max err m": float(np.hypot(*(est - gt)[:, :2].T).max()),
        "loops": len(slam.loop_closures),
        "IoU": iou,
    }


def replay(path: Path, config: str, T: float, relations=None, out_dir=None, **options):
    """Replay a log in ``config`` (``options``: more replay_log arguments); returns
    (ReplayResult, CPU ms per used scan)."""
    marks = {}

    def progress(done: int, total: int) -> None:
        if done in (1, total):  # from the second scan on: reading the log is not SLAM
            marks[done == total] = time.process_time()

    res = replay_log(
        path, r=20, T=T, relations=relations, out_dir=out_dir, progress=progress,
        **SETTINGS[config], **options,
    )  # fmt: skip
    cpu = marks[True] - marks[False]
    return res, 1e3 * cpu / max(res.slam.scans_used - 1, 1)


_LOGS: dict[Path, list] = {}


def read_scans(path: Path) -> list:
    """The log's scans (read once per run)."""
    if path not in _LOGS:
        _LOGS[path] = read_log(path).scans
    return _LOGS[path]


def warm_up() -> None:
    """Load every compiled kernel (numba's cache) before anything is timed: a short Intel
    replay in each configuration, long enough for loop closures."""
    if INTEL.is_file():
        for config in ("before", "after"):
            replay_log(INTEL, r=20, T=1000, max_scans=250, **SETTINGS[config])


def interleaved(run, configs: list[str], repeats: int) -> dict[str, list]:
    """``run(config)`` for every configuration, alternating, ``repeats`` times."""
    out: dict[str, list] = {c: [] for c in configs}
    for _ in range(repeats):
        for c in configs:
            out[c].append(run(c))
    return out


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


def median_rows(run, configs: list[str], repeats: int) -> list[dict]:
    """One row per configuration of ``run(config)`` run ``interleaved``, its CPU ms per scan
    the median over the repeats."""
    return [median_row(r, "cpu ms/scan") for r in interleaved(run, configs, repeats).values()]


def median_row(rows: list[dict], key: str) -> dict:
    """The first run's row with ``key`` replaced by its median over the runs."""
    row = dict(rows[0])
    row[key] = statistics.median(r[key] for r in rows)
    return row


def relations_cells(s) -> dict:
    """The relations columns of a table row: relations used, translation (m) and rotation
    (deg) errors as mean +- std."""
    return {
        "relations": s.used,
        "trans m": f"{s.trans_mean:.4f} +- {s.trans_std:.4f}",
        "rot deg": f"{s.rot_mean_deg:.3f} +- {s.rot_std_deg:.3f}",
    }


def intel_table(args) -> None:
    def run(config):
        res, ms = replay(INTEL, config, 1000, INTEL_RELATIONS, args.out / f"intel-{config}")
        write_png(Path(res.paths["map"]).with_suffix(".pgm"))
        s, b = res.relations, res.slam.backend
        return {
            "config": config,
            "solver": b.settings["graph"].solver if b else "-",
            "Ns": res.metrics["scans_used"],
            **relations_cells(s),
            "cpu ms/scan": ms,
            "loops": res.metrics["loop_closures"],
            "matches tried": b.stats.attempts if b else 0,
            "optimisations": b.stats.optimisations if b else 0,
        }

    rows = median_rows(run, ["before", "after", "none"], args.repeats)
    print_table(rows, "Intel (raw odometry, every scan, r = 20) vs relations/intel.relations")
    print(f"  GMapping:     {GMAPPING}\n  Cartographer: {CARTOGRAPHER}")


def relations_row(name: str, config: str, res, ms: float) -> dict:
    """A table row of a replay scored against relations."""
    s, m = res.relations, res.metrics
    return {
        "log": name,
        "config": config,
        "Ns": m["scans_used"],
        **relations_cells(s),
        "cpu ms/scan": ms,
        "loops": m["loop_closures"],
        "rejected": m["matches_rejected"],
        "map cells": "x".join(map(str, m["map_shape"])),
    }


# every shared real log with reference relations: (name, log, relations, Cartographer's figure)
REAL_LOGS = [
    ("intel-910", "carmen/intel-raw-odometry.log", "intel", CARTOGRAPHER),
    ("intel-bag", "bags/intel.sort.bag", "intel", CARTOGRAPHER),
    ("fr079-bag", "bags/fr079.sort.bag", "fr079", FR079_CARTOGRAPHER),
]


def real_logs_table(args) -> None:
    """Issue 14: every shared real log with relations, every scan (T = 1000), r = 20, in the
    default configuration and with each opt-in front-end option."""
    rows, refs = [], {}
    for name, rel, relations, reference in REAL_LOGS:
        path = DATA / rel
        if not path.is_file() or (args.logs and name not in args.logs):
            continue
        refs[name] = reference

        def run(config, path=path, name=name, relations=relations):
            out = args.out / "real" / f"{name}-{config}"
            res, ms = replay(path, config, 1000, DATA / "relations" / f"{relations}.relations", out)
            return relations_row(name, config, res, ms)

        rows += median_rows(run, VARIANTS, args.repeats)
    if rows:
        print_table(rows, "real logs with relations (every scan, r = 20; Kuemmerle et al. 2009)")
        for name, reference in refs.items():
            print(f"  {name} Cartographer: {reference}")


def hospital_table(args, seeds: list[int]) -> None:
    """Issue 14's stand-in for the hospital log: the long-corridor floor plan, an 80 m lidar
    of 360 beams, 1.5 m/s round the 385 m figure of eight, every variant."""
    lidar = dict(beams=360, max_range=80.0, range_noise=0.005)
    rows = []
    for seed in seeds:
        rows += median_rows(
            lambda c, s=seed: simulate(
                "hospital", s, args.hospital_seconds, c, lidar=lidar, speed=1.5, dt=0.02
            ),
            VARIANTS,
            args.repeats,
        )
    print_table(
        rows,
        f"hospital stand-in: r = 20, T = 2.5, 360 beams to 80 m, {args.hospital_seconds:.0f} s"
        " at 1.5 m/s",
    )


def maps_table(args) -> None:
    logs = {
        "aces": ("carmen/aces-corrected.log.gz", 2.5, True),
        "fr079": ("carmen/freiburg-079-corrected.log.gz", 2.5, True),
        "exp2": ("other/exp2.dat", 1000.0, False),  # 10 Hz with jitter: use every scan
    }
    rows = []
    for name, (rel, T, corrected) in logs.items():
        path = DATA / rel
        if not path.is_file():
            continue

        def run(config, path=path, T=T, name=name, corrected=corrected):
            res, ms = replay(path, config, T, out_dir=args.out / "maps" / f"{name}-{config}")
            m = res.metrics
            png = write_png(Path(res.paths["map"]).with_suffix(".pgm"))
            dev = res.log_pose_error(read_scans(path), align=True) if corrected else float("nan")
            return {
                "log": name, "config": config, "T": T, "Ns": m["scans_used"],
                "keys": m["key_scans"], "cpu ms/scan": ms, "loops": m["loop_closures"],
                "dev m": dev, "png": str(png),
            }  # fmt: skip

        rows += median_rows(run, ["before", "after", "join"], args.repeats)
    if rows:
        print_table(rows, f"maps (r = 20) written to {args.out / 'maps'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/fleetslam-bench/slam"))
    ap.add_argument("--quick", action="store_true", help="one seed, 80 s drives")
    ap.add_argument("--skip-sim", action="store_true")
    ap.add_argument("--skip-maps", action="store_true")
    ap.add_argument("--skip-intel", action="store_true")
    ap.add_argument("--skip-real", action="store_true", help="no real-log variants (issue 14)")
    ap.add_argument("--skip-hospital", action="store_true")
    ap.add_argument("--logs", nargs="*", help="real logs to run (default all): intel-910 ...")
    ap.add_argument("--hospital-seconds", type=float, default=260.0)
    ap.add_argument("--repeats", type=int, default=1, help="interleaved runs per configuration")
    ap.add_argument("--seeds", type=int, default=None, help="simulated drives per plan")
    args = ap.parse_args()
    seeds = list(range(args.seeds or (1 if args.quick else 2)))
    duration = 80.0 if args.quick else 160.0
    warm_up()

    rows = []
    for plan in () if args.skip_sim else ("office", "loop"):
        for seed in seeds:
            rows += median_rows(
                lambda c, p=plan, s=seed: simulate(p, s, duration, c),
                ["before", "after", "none"],
                args.repeats,
            )
    if rows:
        print_table(rows, f"simulation: r = 20, T = 2.5, 800 beams, {duration:.0f} s at 0.8 m/s")

    if INTEL.is_file() and not args.skip_intel:
        intel_table(args)
    if not args.skip_maps:
        maps_table(args)
    if not args.skip_real:
        real_logs_table(args)
    if not args.skip_hospital:
        hospital_table(args, seeds)


if __name__ == "__main__":
    main()
