"""One accuracy table (issue 23): every row a fixed case with a stable key, scored the same way
every time, so that a change of a default can be judged on all of them at once.

    nice -n 19 .venv/bin/python benchmarks/accuracy.py [--quick] [--rows KEY ...] [--list]
        [--out DIR]

Rows (``ROWS``; ``--list`` prints them):

1. ``real-*``: every shared real log with relations, every scan (T = 1000), r = 20, default
   settings, replayed with ``fleetslam.slam.replay.replay_log`` (what
   ``fleetslam replay LOG --T 1000 --relations R`` does) and scored by the relations metric of
   Kuemmerle et al. 2009: translation error mean and std (m), rotation error mean (deg).
   Cartographer's published figure (Hess et al. 2016, SOURCES.md 5a) and release b904309's
   (issue 23) beside them. ``real-fr079-carmen-wd2`` (and ``sim-warehouse-qcar3-r10-wd2`` in
   3.) are diagnostic variants, not defaults: ``window_drifts = 2.0``, the value before commit
   58c2fcb.
2. ``truth-*``: the GMapping-corrected logs (ACES, CSAIL, Freiburg 079) as logs with known truth:
   their poses are the truth, the odometry is made from them with seeded drift
   (``odometry_with_drift``, kinds in ``DRIFT_KINDS``), the SLAM (r = 20, every scan) runs on the
   scans with that odometry; ATE RMSE (m) in the SLAM's map frame (first pose aligned by
   construction, no fit), and after the best SE2 alignment; ``truth-*-none`` feeds the truth
   itself as odometry (the floor: GMapping's poses are an estimate too). CSAIL's 406 scans
   share 2 stamps (printed as 1.13486e+09): its stamps are synthesized at 406 scans in 424 s
   (the duration of Hess et al. 2016 Table V), in file order.
3. ``sim-*``: the simulator's drives, 6 seeds (0..5): a QCar round the office and loop plans
   (as ``benchmarks/slam.py`` ``simulate``), the warehouse_6qcars and campus_12qcars cars in
   their scenarios (every car drives, one car's SLAM is run), the hospital stand-in (issue 14);
   ATE RMSE (m) in the car's map frame, mean and std over the seeds.

Columns: the error (m; relations mean, or ATE RMSE mean over seeds), its std (relations std, or
std over seeds), rotation error (deg, relations) or SE2-aligned ATE (m), loop closures accepted
/ rejected by the back end's residual test / wide-window matches tried (``BackendStats``),
CPU ms per used scan (``time.process_time``, front end + back end, from the second scan on),
references, the previous figure kept in accuracy.json and the ratio new / previous (``WORSE``
when more than ``TOLERANCE`` worse; compared only when the seeds are the same).

Each row prints as it finishes; ``accuracy.json`` (every figure by row key, with a ``previous``
section) and ``accuracy.md`` are rewritten atomically after every row, so an interrupted run
keeps what it measured. Rows not run keep their last figures (with their own date and commit).
Timings are on a shared machine: compare rows of one run, not runs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from fleetslam.slam import se2

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
DATA = REPO.parent / "shared" / "data"
TOLERANCE = 0.05  # a row more than 5 % worse than its previous figure is flagged
SIM_SEEDS = list(range(6))
TRUTH_SEEDS = [0, 1, 2, 3]  # both signs of the scale and heading errors among them
CSAIL_SECONDS = 424.0  # Hess et al. 2016 Table V: the CSAIL data's duration (s)

# ------------------------------------------------------------------------------------------
# The drift model: odometry from true poses


@dataclass(frozen=True)
class Drift:
    """An odometry error model, per step between consecutive poses, in the robot frame of the
    step's start. ``scale``: wheel scale error, the step's translation times (1 + scale)
    (unitless); ``heading_per_m``: heading bias, rad added per metre driven; ``walk_xy``
    (m / sqrt(m)) and ``walk_theta`` (rad / sqrt(m)): random walk, zero-mean Gaussian noise
    on x, y and theta with variance proportional to the step's length; ``slip_every``: mean
    distance (m) between slips (0: none), a slip adding ``slip_xy`` m (one sigma, along the
    step's direction) and ``slip_theta`` rad (one sigma) to one step. ``random_sign``: the
    signs of ``scale`` and ``heading_per_m`` drawn from the generator (a wheel too large or too
    small, a bias to either side)."""

    scale: float = 0.0
    heading_per_m: float = 0.0
    walk_xy: float = 0.0
    walk_theta: float = 0.0
    slip_every: float = 0.0
    slip_xy: float = 0.0
    slip_theta: float = 0.0
    random_sign: bool = True


# realistic magnitudes for a small wheeled robot without a gyro
DRIFT_KINDS: dict[str, Drift] = {
    "none": Drift(),
    "scale": Drift(scale=0.03),  # 3 % wheel scale error
    "heading": Drift(heading_per_m=np.deg2rad(1.0)),  # 1 deg per metre
    "walk": Drift(walk_xy=0.02, walk_theta=np.deg2rad(1.0)),  # 2 cm, 1 deg per sqrt(m)
    "slip": Drift(slip_every=20.0, slip_xy=0.2, slip_theta=np.deg2rad(5.0)),  # every 20 m
    "mixed": Drift(
        scale=0.02,
        heading_per_m=np.deg2rad(0.5),
        walk_xy=0.01,
        walk_theta=np.deg2rad(0.5),
        slip_every=40.0,
        slip_xy=0.2,
        slip_theta=np.deg2rad(5.0),
    ),
}


def odometry_with_drift(poses, rng: np.random.Generator, kind: str | Drift) -> np.ndarray:
    """Odometry poses (N, 3: x m, y m, theta rad) made from true poses (N, 3, one frame, e.g. a
    log's map frame) with the seeded drift ``kind`` (a ``DRIFT_KINDS`` name or a ``Drift``):
    each step, the true relative motion between consecutive poses in the robot frame, is
    corrupted as the model says and the corrupted steps are composed from the first true pose
    (the odometry's frame is the truth's, aligned at the first pose). A model of zeros gives
    the truth back (to rounding). Pure: the same generator state gives the same odometry."""
    drift = DRIFT_KINDS[kind] if isinstance(kind, str) else kind
    truth = np.asarray(poses, float).reshape(-1, 3)
    steps = se2.relative(truth[:-1], truth[1:])  # (N-1, 3) in the frame of each step's start
    length = np.hypot(steps[:, 0], steps[:, 1])  # m
    signs = rng.choice([-1.0, 1.0], size=2) if drift.random_sign else np.ones(2)
    out = steps.copy()
    out[:, :2] *= 1.0 + signs[0] * drift.scale
    out[:, 2] += signs[1] * drift.heading_per_m * length
    root = np.sqrt(length)
    out[:, :2] += rng.normal(size=(len(steps), 2)) * (drift.walk_xy * root)[:, None]
    out[:, 2] += rng.normal(size=len(steps)) * drift.walk_theta * root
    if drift.slip_every > 0:
        slips = rng.random(len(steps)) < -np.expm1(-length / drift.slip_every)
        along = np.arctan2(steps[:, 1], steps[:, 0])
        jolt = rng.normal(size=len(steps)) * drift.slip_xy
        out[:, 0] += np.where(slips, jolt * np.cos(along), 0.0)
        out[:, 1] += np.where(slips, jolt * np.sin(along), 0.0)
        out[:, 2] += np.where(slips, rng.normal(size=len(steps)) * drift.slip_theta, 0.0)
    odom = np.empty_like(truth)
    if len(truth):
        odom[0] = truth[0]
    for i, step in enumerate(out):
        odom[i + 1] = se2.compose(odom[i], step)
    return odom


def path_length(poses) -> float:
    """Length (m) of the polyline through the poses' positions."""
    p = np.asarray(poses, float).reshape(-1, 3)
    return float(np.hypot(*np.diff(p[:, :2], axis=0).T).sum())


# ------------------------------------------------------------------------------------------
# Comparing with the previous figures


def compare(new: float | None, previous: float | None, tolerance: float = TOLERANCE):
    """(ratio new / previous, worse) of two errors (lower is better); ratio None when either is
    missing, not finite, or the previous is 0; worse when the ratio exceeds 1 + tolerance."""
    ok = [v is not None and math.isfinite(v) for v in (new, previous)]
    if not all(ok) or previous == 0:
        return None, False
    ratio = new / previous
    return ratio, ratio > 1.0 + tolerance


def row_comparison(entry: dict, previous: dict | None) -> dict:
    """The comparison of a row's figures with its previous ones: ``ratio`` of the errors,
    ``worse`` (more than TOLERANCE), ``cpu_ratio``; no ratio when the previous used other
    seeds (``why``)."""
    if not previous:
        return {"ratio": None, "worse": False, "cpu_ratio": None, "why": "no previous figure"}
    if entry.get("seeds") != previous.get("seeds"):
        return {"ratio": None, "worse": False, "cpu_ratio": None, "why": "other seeds"}
    ratio, worse = compare(entry.get("error_m"), previous.get("error_m"))
    cpu, _ = compare(entry.get("cpu_ms_per_scan"), previous.get("cpu_ms_per_scan"))
    return {"ratio": ratio, "worse": worse, "cpu_ratio": cpu, "why": None}


# ------------------------------------------------------------------------------------------
# The rows


@dataclass(frozen=True)
class Row:
    """A row of the table: ``key`` (stable), ``label``, the ``kind`` of case ('real', 'truth',
    'sim') and its parameters, the reference figures (m) and whether ``--quick`` runs it (with
    ``quick_seeds``, if given)."""

    key: str
    label: str
    kind: str
    params: dict = field(default_factory=dict)
    cartographer_m: float | None = None
    b904309_m: float | None = None
    quick: bool = False
    quick_seeds: tuple | None = None


INTEL, FR079 = "relations/intel.relations", "relations/fr079.relations"
HOSPITAL_LIDAR = dict(beams=360, max_range=80.0, range_noise=0.005)


def _rows() -> list[Row]:
    rows = [
        Row("real-intel-910", "Intel 910 (CARMEN, raw odometry)", "real",
            dict(log="carmen/intel-raw-odometry.log", relations=INTEL), 0.0229, None, True),
        Row("real-intel-bag", "Intel full bag (13,631 scans)", "real",
            dict(log="bags/intel.sort.bag", relations=INTEL), 0.0229, 0.0388),
        Row("real-fr079-bag", "fr079 bag", "real",
            dict(log="bags/fr079.sort.bag", relations=FR079), 0.0452, None),
        Row("real-fr079-carmen", "fr079 bag as CARMEN", "real",
            dict(log="carmen/fr079-from-bag.log.gz", relations=FR079), 0.0452, 0.0411, True),
        Row("real-fr079-carmen-wd2", "fr079 as CARMEN, window_drifts 2.0 (diagnostic)", "real",
            dict(log="carmen/fr079-from-bag.log.gz", relations=FR079,
                 backend={"window_drifts": 2.0}), 0.0452, 0.0411),
    ]  # fmt: skip
    truth_logs = {
        "aces": "carmen/aces-corrected.log.gz",
        "csail": "carmen/csail-corrected.log.gz",
        "fr079": "carmen/freiburg-079-corrected.log.gz",
    }
    for name, log in truth_logs.items():
        # no drift: the odometry is the truth; the floor of the SLAM against GMapping's poses
        rows.append(Row(f"truth-{name}-none", f"{name} corrected, no drift (floor)", "truth",
                        dict(log=log, drift="none", seeds=[0])))  # fmt: skip
        for kind in ("scale", "heading", "walk", "slip", "mixed"):
            rows.append(
                Row(f"truth-{name}-{kind}", f"{name} corrected, drift {kind}", "truth",
                    dict(log=log, drift=kind, seeds=TRUTH_SEEDS),
                    quick=(name, kind) == ("aces", "mixed"), quick_seeds=(0,))
            )  # fmt: skip
    for plan, duration in (("loop", 120.0), ("office", 160.0)):
        for r in (10, 20, 25):
            rows.append(
                Row(f"sim-{plan}-r{r}", f"{plan} plan, one QCar, {duration:.0f} s", "sim",
                    dict(plan=plan, r=r, duration=duration, seeds=SIM_SEEDS),
                    quick=r == 20, quick_seeds=(0, 1))
            )  # fmt: skip
    for scenario, car, rs in (
        ("warehouse_6qcars", "qcar3", (10, 20)),  # qcar3 at r = 10: the known aliasing case
        ("campus_12qcars", "qcar2", (10,)),
        ("campus_12qcars", "qcar1", (20,)),
        ("campus_12qcars", "qcar3", (25,)),
    ):
        for r in rs:
            rows.append(
                Row(f"sim-{scenario.split('_')[0]}-{car}-r{r}", f"{scenario} {car}", "sim",
                    dict(scenario=scenario, car=car, r=r, seeds=SIM_SEEDS))
            )  # fmt: skip
    # diagnostic, not a default: window_drifts 2.0 (before 58c2fcb) on the known aliasing case
    rows.append(
        Row("sim-warehouse-qcar3-r10-wd2", "warehouse_6qcars qcar3, window_drifts 2.0 (diagnostic)",
            "sim", dict(scenario="warehouse_6qcars", car="qcar3", r=10, seeds=SIM_SEEDS,
                        backend={"window_drifts": 2.0}))
    )  # fmt: skip
    for r in (10, 20):
        rows.append(
            Row(f"sim-hospital-r{r}", "hospital stand-in, 360 beams to 80 m, 260 s", "sim",
                dict(plan="hospital", r=r, duration=260.0, seeds=SIM_SEEDS, speed=1.5, dt=0.02,
                     lidar=HOSPITAL_LIDAR))
        )  # fmt: skip
    return rows


ROWS: list[Row] = _rows()


def backend_counts(slam) -> dict:
    """Loop closures accepted, rejected by the residual test, wide-window matches tried."""
    b = slam.backend
    stats = getattr(b, "stats", None)
    return {
        "closures": len(slam.loop_closures),
        "rejected": stats.rejected_by_residual if stats else 0,
        "tried": stats.attempts if stats else 0,
    }


def run_real(p: dict) -> dict:
    """A real log with relations, every scan, r = 20, default settings (plus ``backend``
    overrides): relations error and CPU ms per used scan from the second scan on."""
    from fleetslam.slam.replay import replay_log

    marks = {}

    def progress(done: int, total: int) -> None:
        if done in (1, total):  # from the second scan on: reading the log is not SLAM
            marks[done == total] = time.process_time()

    res = replay_log(
        DATA / p["log"], r=20, T=1000, relations=DATA / p["relations"], progress=progress,
        backend=p.get("backend", "graph"),
    )  # fmt: skip
    s = res.relations
    return {
        "metric": "relations",
        "error_m": s.trans_mean,
        "std_m": s.trans_std,
        "rot_deg": s.rot_mean_deg,
        "rot_std_deg": s.rot_std_deg,
        "relations": s.used,
        "scans_used": res.slam.scans_used,
        "cpu_ms_per_scan": 1e3 * (marks[True] - marks[False]) / max(res.slam.scans_used - 1, 1),
        "frontend_rejected": res.metrics["matches_rejected"],
        **backend_counts(res.slam),
    }


def truth_log(path: Path):
    """(stamps s (N,), true poses (N, 3), scans, max_range m, mount) of a corrected log; a log
    whose stamps do not increase (CSAIL) gets stamps at CSAIL_SECONDS / N s apart."""
    from fleetslam.slam.logs import read_log

    log = read_log(path)
    stamps = np.array([rec.stamp for rec in log.scans])
    if np.any(np.diff(stamps) <= 0):
        stamps = stamps[0] + np.arange(len(stamps)) * CSAIL_SECONDS / len(stamps)
    truth = np.array([rec.odom for rec in log.scans], float)
    return stamps, truth, log.scans, min(40.0, log.max_range), log.mount


def run_truth(p: dict, seeds) -> dict:
    """A corrected log with drifted odometry (``p['drift']``), r = 20, every scan, per seed:
    ATE RMSE (m) against the log's poses in the SLAM's map frame, and SE2-aligned."""
    from fleetslam.slam.evaluation import ate_rmse
    from fleetslam.slam.grid_slam import make_grid_slam

    stamps, truth, scans, max_range, mount = truth_log(DATA / p["log"])
    runs = []
    for seed in seeds:
        odom = odometry_with_drift(truth, np.random.default_rng(seed), p["drift"])
        slam = make_grid_slam(20, 1000, max_range=max_range, sensor_offset=mount)
        cpu, used = 0.0, []
        for i, rec in enumerate(scans):
            c0 = time.process_time()
            if slam.add_scan(stamps[i], rec.ranges, rec.angles, odom[i]):
                if used:  # from the second scan on, as for the real logs
                    cpu += time.process_time() - c0
                used.append(i)
        est = slam.trajectory()[1]
        runs.append({
            "ate": ate_rmse(est, truth[used]),
            "aligned": ate_rmse(est, truth[used], align=True),
            "odom_ate": ate_rmse(odom[used], truth[used]),
            "cpu": 1e3 * cpu / max(len(used) - 1, 1),
            "scans": len(used),
            **backend_counts(slam),
        })  # fmt: skip
    return seed_summary(runs) | {"odometry_ate_m": float(np.mean([r["odom_ate"] for r in runs]))}


def seed_summary(runs: list[dict]) -> dict:
    """The figures of an ATE row from its runs (one per seed): means, std over the seeds."""

    def mean(k):
        return float(np.mean([r[k] for r in runs]))

    ate = [r["ate"] for r in runs]
    return {
        "metric": "ATE",
        "error_m": float(np.mean(ate)),
        "std_m": float(np.std(ate)),
        "max_m": float(np.max(ate)),
        "aligned_m": mean("aligned"),
        "per_seed_m": ate,
        "scans_used": int(sum(r["scans"] for r in runs)),
        "cpu_ms_per_scan": mean("cpu"),
        "closures": mean("closures"),
        "rejected": mean("rejected"),
        "tried": mean("tried"),
    }


def drive(sim, car: str, start, slam, duration: float) -> dict:
    """Step ``sim`` for ``duration`` s feeding car ``car``'s scans to ``slam``; truth in the
    car's map frame (its odometry frame, the world pose ``start``). Returns one run's figures:
    ATE RMSE (m), SE2-aligned, CPU ms per used scan (with the final map render)."""
    from fleetslam.slam.evaluation import ate_rmse

    cpu, truth = 0.0, {}
    while sim.t < duration:
        for f in sim.step():
            if f.robot != car:
                continue
            c0 = time.process_time()
            if slam.add_scan(f.scan.stamp, f.scan.ranges.astype(float), f.scan.angles(),
                             f.odom_pose):  # fmt: skip
                cpu += time.process_time() - c0
                truth[f.scan.stamp] = se2.relative(start, f.true_pose)
    c0 = time.process_time()
    slam.map()  # a pending re-render after the last closure belongs to the cost
    cpu += time.process_time() - c0
    stamps, est = slam.trajectory()
    gt = np.array([truth[t] for t in stamps])
    return {
        "ate": ate_rmse(est, gt),
        "aligned": ate_rmse(est, gt, align=True),
        "cpu": 1e3 * cpu / max(slam.scans_used, 1),
        "scans": slam.scans_used,
        **backend_counts(slam),
    }


def run_sim(p: dict, seeds) -> dict:
    """A simulated drive per seed: a plan's route (one QCar, as benchmarks/slam.py simulate) or
    one car of a built-in scenario (every car drives), its SLAM at r = ``p['r']``."""
    from fleetslam.slam.grid_slam import make_grid_slam

    runs = []
    for seed in seeds:
        if "plan" in p:
            from fleetslam.sim.drivers import PurePursuit
            from fleetslam.sim.floorplans import (
                ROUTES,
                START_POSES,
                floorplan_walls,
                rotate_route,
            )
            from fleetslam.sim.lidar import LidarParams
            from fleetslam.sim.qcar import QCarParams
            from fleetslam.sim.world import Simulation

            plan = p["plan"]
            sim = Simulation(floorplan_walls(plan), p.get("dt", 0.01), np.random.default_rng(seed))
            start = np.array(START_POSES[plan][0])
            lidar = LidarParams(**p.get("lidar", {}))
            driver = PurePursuit(rotate_route(ROUTES[plan], start), p.get("speed", 0.8), loop=True)
            sim.add_car("car", start, QCarParams(), lidar, driver)
            slam = make_grid_slam(p["r"], 2.5, p.get("backend", "graph"), max_range=lidar.max_range)
            runs.append(drive(sim, "car", start, slam, p["duration"]))
        else:
            from fleetslam.scenarios.schema import load_scenario
            from fleetslam.scenarios.world import build_world

            scenario, path = load_scenario(p["scenario"], seed=seed)
            _, sim = build_world(scenario, path.parent)
            spec = next(s for s in scenario.robots if s.name == p["car"])
            options = dict(spec.slam.options) | (
                {"backend": p["backend"]} if "backend" in p else {}
            )
            slam = make_grid_slam(
                p["r"], spec.slam.T, sensor_offset=spec.lidar.mount,
                max_range=spec.lidar.max_range, **options,
            )  # fmt: skip
            start = np.array(spec.start, float)
            runs.append(drive(sim, spec.name, start, slam, scenario.duration))
    return seed_summary(runs)


def run_row(row: Row, quick: bool) -> dict:
    """Measure one row; its figures with the seeds used and the row's wall time (s)."""
    seeds = list(row.quick_seeds if quick and row.quick_seeds else row.params.get("seeds", []))
    t0 = time.perf_counter()
    if row.kind == "real":
        figures = run_real(row.params)
    elif row.kind == "truth":
        figures = run_truth(row.params, seeds)
    else:
        figures = run_sim(row.params, seeds)
    return {
        "label": row.label,
        **figures,
        "seeds": seeds,
        "cartographer_m": row.cartographer_m,
        "b904309_m": row.b904309_m,
        "row_seconds": time.perf_counter() - t0,
    }


def warm_up() -> None:
    """Load every compiled kernel (numba's cache) before anything is timed: a short Intel
    replay, long enough for loop closures."""
    from fleetslam.slam.replay import replay_log

    path = DATA / "carmen" / "intel-raw-odometry.log"
    if path.is_file():
        replay_log(path, r=20, T=1000, max_scans=250)


# ------------------------------------------------------------------------------------------
# Output: the printed table, accuracy.json, accuracy.md

COLUMNS = [
    ("key", 28), ("metric", 9), ("error m", 8), ("std m", 7), ("rot deg/aligned m", 17),
    ("acc/rej/tried", 15), ("odom m", 6), ("CPU ms", 7), ("Carto m", 7), ("b904309", 7),
    ("previous", 8), ("ratio", 11), ("row s", 6),
]  # fmt: skip


def _num(v, fmt: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def cells(key: str, e: dict, previous: dict | None, cmp: dict) -> list[str]:
    """The table cells of a row."""
    third = (
        _num(e.get("rot_deg"), ".3f") if e.get("metric") == "relations" else
        _num(e.get("aligned_m"), ".4f")
    )  # fmt: skip
    counts = "/".join(_num(e.get(k), ".0f" if e.get("metric") == "relations" else ".1f")
                      for k in ("closures", "rejected", "tried"))  # fmt: skip
    if cmp["ratio"] is None:
        ratio = "-" if cmp["why"] == "no previous figure" else cmp["why"]
    else:
        ratio = f"{cmp['ratio']:.3f}" + (" WORSE" if cmp["worse"] else "")
    return [
        key, e.get("metric", "-"), _num(e.get("error_m"), ".4f"), _num(e.get("std_m"), ".4f"),
        third, counts, _num(e.get("odometry_ate_m"), ".3f"), _num(e.get("cpu_ms_per_scan"), ".2f"),
        _num(e.get("cartographer_m"), ".4f"),
        _num(e.get("b904309_m"), ".4f"), _num((previous or {}).get("error_m"), ".4f"), ratio,
        _num(e.get("row_seconds"), ".0f"),
    ]  # fmt: skip


def text_line(values: list[str]) -> str:
    """A line of the printed table: the key left, the figures right-aligned."""
    pairs = zip(values, COLUMNS, strict=True)
    return "  ".join(v.ljust(w) if i == 0 else v.rjust(w) for i, (v, (_, w)) in enumerate(pairs))


def load_json(path: Path) -> dict:
    """The figures of an accuracy.json ({} when there is none)."""
    if not path.is_file():
        return {}
    with open(path) as f:
        return json.load(f)


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (never half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def merged(current: dict, measured: dict, previous: dict, run: dict) -> dict:
    """accuracy.json's content: ``current``'s rows with this run's ``measured`` rows replacing
    theirs (their previous figures in ``previous``), and the comparisons."""
    rows = dict(current.get("rows", {}))
    prev = dict(current.get("previous", {}))
    rows.update(measured)
    for key in measured:
        if previous.get(key):
            prev[key] = previous[key]
        else:
            prev.pop(key, None)
    order = {r.key: i for i, r in enumerate(ROWS)}
    rows = dict(sorted(rows.items(), key=lambda kv: order.get(kv[0], len(order))))
    runs = [r for r in current.get("runs", []) if r["id"] != run["id"]] + [run]
    used = {e.get("run") for e in rows.values()} | {e.get("run") for e in prev.values()}
    return {
        "tolerance": TOLERANCE,
        "runs": [r for r in runs if r["id"] in used],
        "rows": rows,
        "previous": prev,
        "comparison": {k: row_comparison(e, prev.get(k)) for k, e in rows.items()},
    }


def markdown(data: dict) -> str:
    """accuracy.md: the table with the runs' commands, dates, commits and machine."""
    lines = ["# Accuracy table (`benchmarks/accuracy.py`, issue 23)", ""]
    lines += [
        "Rule: a default may change only if no row of this table gets more than 5 % worse",
        "(or the commit/note says why). Run it with",
        "`nice -n 19 .venv/bin/python benchmarks/accuracy.py` (`--quick` for a subset,",
        "`--rows KEY ...` for chosen rows).",
        "",
        "Runs whose figures are in the table:",
        "",
    ]
    for r in data["runs"]:
        quick = " **(--quick: fewer rows and seeds)**" if r["quick"] else ""
        lines.append(f"- run {r['id']}: `{r['command']}`{quick}, {r['date']}, commit "
                     f"{r['commit']}; {r['machine']}")  # fmt: skip
    lines += ["", "| " + " | ".join(n for n, _ in COLUMNS) + " | run | seeds |",
              "|" + "---|" * (len(COLUMNS) + 2)]  # fmt: skip
    for key, e in data["rows"].items():
        c = cells(key, e, data["previous"].get(key), data["comparison"][key])
        c[0] = f"`{key}`"
        lines.append("| " + " | ".join(c) + f" | {e.get('run', '-')} | {len(e['seeds']) or '-'} |")
    missing = [r.key for r in ROWS if r.key not in data["rows"]]
    lines += ["", "Not measured yet: " + (", ".join(f"`{k}`" for k in missing) or "none") + "."]
    lines += ["", NOTES]
    return "\n".join(lines) + "\n"


NOTES = """Columns: `error m` is the relations translation error mean (Kuemmerle et al. 2009)
for `relations` rows and the ATE RMSE (m, map frame, no fit) averaged over the seeds for `ATE`
rows; `std m` the relations std or the std over seeds; the third column the relations rotation
error mean (deg) or the SE2-aligned ATE (m); `acc/rej/tried` loop closures accepted, rejected by
the back end's residual test and wide-window matches tried (`BackendStats`; mean per seed for
ATE rows); `odom m` the ATE of the drifted odometry itself (`truth-*` rows); `CPU ms` process
CPU time per used scan; `Carto m` Cartographer's published figure
(Hess et al. 2016 Table II, SOURCES.md 5a); `b904309` release b904309's (issue 23; Intel bag
through a CARMEN copy); `previous` the figure accuracy.json held before the run that measured
the row, `ratio` new / previous (`WORSE` above 1.05; not compared when the seeds differ); `row s`
the row's wall time (s).

Rows: `real-*` every scan (T = 1000), r = 20, default settings, `replay_log`;
`real-fr079-carmen-wd2` and `sim-warehouse-qcar3-r10-wd2` are diagnostics (`window_drifts` 2.0, its
value before 58c2fcb), not defaults. `truth-*`: the GMapping-corrected poses are the truth, the
odometry made from them by `odometry_with_drift` (scale 3 %; heading 1 deg/m; walk 2 cm and 1 deg
per sqrt(m); slip every 20 m of 0.2 m / 5 deg; mixed: 2 %, 0.5 deg/m, 1 cm / 0.5 deg per sqrt(m),
slip every 40 m), r = 20, every scan, seeds 0..3 (the signs of the scale and heading errors are
drawn per seed: these two kinds differ between seeds only in sign); `truth-*-none` feeds the truth
itself as odometry, the floor set by the SLAM's disagreement with GMapping's poses (which are an
estimate, not a survey); CSAIL's stamps (406 scans on 2 stamps) synthesized at 424 s / 406. Std over
seeds is the population std. `sim-*`: seeds 0..5, T = 2.5 for the plans (the scenario's own T for
scenario cars); the warehouse and campus rows drive every car of the scenario and run one car's
SLAM.

Reading the `truth-*` rows: the "truth" is GMapping's estimate. With the truth itself as
odometry (`truth-*-none`) the SLAM lands 0.09-0.13 m (0.08-0.10 m aligned) from it, and some drift
rows land below that: differences of a few cm between these rows are the two solutions'
disagreement, not accuracy. They show whether a kind of drift lifts the error well above that
floor (heading bias and scale on ACES do)."""


def git_commit() -> str:
    """HEAD's short hash, the last commit of the code under measurement (slam/, sim/,
    scenarios/) and a note when that code has local changes."""

    def git(*a):
        return subprocess.run(["git", *a], cwd=REPO, capture_output=True, text=True).stdout

    head = git("rev-parse", "--short", "HEAD").strip()
    code = git("log", "-1", "--format=%h", "--", "slam", "sim", "scenarios").strip()
    dirty = git("status", "--porcelain", "--", "slam", "sim", "scenarios").strip()
    return (f"{head} (slam/sim/scenarios as of {code}"
            + (", + uncommitted changes)" if dirty else ")"))  # fmt: skip


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{model}, {os.cpu_count()} cores shared with other work, Python "
            f"{platform.python_version()}")  # fmt: skip


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a subset in a few minutes")
    ap.add_argument("--rows", nargs="+", metavar="KEY", help="run these rows (see --list)")
    ap.add_argument("--list", action="store_true", help="print the row keys and stop")
    ap.add_argument("--out", type=Path, default=HERE, help="folder of accuracy.json/md")
    args = ap.parse_args(argv)
    if args.list:
        for r in ROWS:
            print(f"{r.key:28s} {r.label}{'  (quick)' if r.quick else ''}")
        return
    known = {r.key for r in ROWS}
    unknown = [k for k in args.rows or () if k not in known]
    if unknown:
        sys.exit(f"unknown row {unknown[0]!r}: see --list")
    chosen = [r for r in ROWS if (r.key in args.rows if args.rows else not args.quick or r.quick)]
    json_path, md_path = args.out / "accuracy.json", args.out / "accuracy.md"
    start = load_json(json_path)
    previous = start.get("rows", {})
    stamp = datetime.now(timezone.utc)
    run = {
        "id": stamp.strftime("%Y%m%dT%H%M%SZ"),
        "command": " ".join(["benchmarks/accuracy.py", *(argv or sys.argv[1:])]),
        "quick": args.quick,
        "date": stamp.strftime("%Y-%m-%d %H:%M UTC"),
        "commit": git_commit(),
        "machine": machine(),
    }
    warm_up()
    print(text_line([n for n, _ in COLUMNS]), flush=True)
    measured = {}
    for row in chosen:
        try:
            entry = run_row(row, args.quick) | {"run": run["id"], "commit": git_commit()}
        except Exception as e:  # a row that fails is reported, the others still run
            print(f"{row.key}: FAILED {type(e).__name__}: {e}", flush=True)
            continue
        measured[row.key] = entry
        cmp = row_comparison(entry, previous.get(row.key))
        print(text_line(cells(row.key, entry, previous.get(row.key), cmp)), flush=True)
        data = merged(load_json(json_path), measured, previous, run)
        write_atomic(json_path, json.dumps(data, indent=1) + "\n")
        write_atomic(md_path, markdown(data))
    worse = [k for k in measured if row_comparison(measured[k], previous.get(k))["worse"]]
    print(f"\n{len(measured)} of {len(chosen)} rows measured; more than 5 % worse: "
          f"{', '.join(worse) or 'none'}; written {json_path} and {md_path}")  # fmt: skip


if __name__ == "__main__":
    main()
