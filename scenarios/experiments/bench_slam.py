"""bench-slam: the standard SLAM set of ``fleetslam bench slam`` (ours, no paper).

Every SLAM method named, and the built-in grid SLAM, runs

* the built-in scenarios ``office_3qcars`` (three cars) and ``loop_qcar`` (one car, a ring
  corridor driven round), shortened, every car at the same (r, T) for each of two pairs, with
  neither merging nor planning (the merge benchmark scores merging); scored by the runner as
  any run is: ATE and RPE against the true trajectory, map IoU against the true walls;
* the Intel Research Lab log with raw odometry (``carmen/intel-raw-odometry.log`` of the shared
  data) when present, every scan fed through the SLAM-method protocol (``LaserScan`` objects,
  the log's odometry) and scored on the Kuemmerle et al. relations (``relations/intel.relations``).

Time: wall time inside the method per scan it used (ms). A method that fails on a case (its
constructor or a call raised, did not return within ``slam.timeout_s``, or returned what the
protocol does not allow) ends that case with the one-line reason in ``raised`` (the ``failed``
column). The report is ``results.csv`` (one row per method and case) and ``table.md``.
"""

from __future__ import annotations

import functools
import tempfile

import numpy as np
import yaml

from fleetslam.scenarios.car_slam import PluginStartError, build_slam
from fleetslam.scenarios.experiments.loop_closure_robustness import data_dir
from fleetslam.scenarios.experiments.report import md_table, mean, median, write_csv
from fleetslam.scenarios.runner import run_scenario
from fleetslam.scenarios.schema import parse_scenario, resolve_scenario_path
from fleetslam.sim.lidar import LaserScan
from fleetslam.slam.errors import FleetslamError, PluginError
from fleetslam.slam.evaluation import read_relations, relations_error
from fleetslam.slam.logs import read_log
from fleetslam.slam.output import OutputFolder

SCENARIOS = ("office_3qcars", "loop_qcar")
RT_PAIRS = [(20.0, 2.5), (10.0, 1.25)]  # (r cells/m, T Hz) given to every car
DURATION_S, QUICK_DURATION_S = 60.0, 20.0  # simulated seconds of each scenario
INTEL_LOG, INTEL_RELATIONS = "carmen/intel-raw-odometry.log", "relations/intel.relations"
INTEL_R, INTEL_T = 20.0, 10.0  # the log has a scan about every 3 s: T = 10 uses every one
INTEL_MAX_RANGE_M = 40.0  # as `fleetslam replay`: longer readings are treated as no return


def intel_present() -> bool:
    return (data_dir() / INTEL_LOG).is_file() and (data_dir() / INTEL_RELATIONS).is_file()


def slam_bench_cases(runs: int, quick: bool, methods=("grid",)) -> list[dict]:
    """The cases of every method (grid first): each scenario at each (r, T), and the Intel log
    (not in the quick form). ``runs`` is unused: the scenarios' own seeds are the set's."""
    duration = QUICK_DURATION_S if quick else DURATION_S
    cases = []
    for m in dict.fromkeys(["grid", *methods]):
        for name in SCENARIOS:
            for r, T in RT_PAIRS:
                case = f"{name}-{duration:g}s-r{r:g}-T{T:g}"
                cases.append(dict(method=m, source=name, case=case, r=r, T=T,
                                  duration=duration, run=0, seed=0))  # fmt: skip
        if not quick and intel_present():
            case = f"intel-r{INTEL_R:g}-T{INTEL_T:g}"
            cases.append(dict(method=m, source="intel", case=case, r=INTEL_R, T=INTEL_T,
                              duration=None, run=0, seed=0))  # fmt: skip
    return cases


def slam_bench_run(p: dict) -> dict:
    """Run case ``p`` with ``p["method"]``; a method that fails (PluginError, or
    PluginStartError: its constructor failed) ends its case with the reason in ``raised``
    (scored as nothing), not the benchmark."""
    try:
        if p["source"] == "intel":
            return intel_case(p["method"], p["r"], p["T"])
        return scenario_case(p["method"], p["source"], p["r"], p["T"], p["duration"])
    except (PluginError, PluginStartError) as e:
        return {"raised": str(e)}


def scenario_case(method: str, name: str, r: float, T: float, duration: float) -> dict:
    """The built-in scenario ``name`` for ``duration`` s, every car running ``method`` at (r,
    T), no merge or plan; metrics averaged over the cars (time: summed over them)."""
    path = resolve_scenario_path(name)
    raw = yaml.safe_load(path.read_text())
    raw.update(duration=duration, merge=None, plan=None)
    for robot in raw["robots"]:
        robot["slam"] = {"method": method, "r": r, "T": T}
    spec = parse_scenario(raw, source=f"{name} (bench)")
    from fleetslam.scenarios.bench import scratch_dir  # the running benchmark's, if any

    with tempfile.TemporaryDirectory(prefix="fleetslam-bench-run-", dir=scratch_dir()) as tmp:
        robots = run_scenario(spec, tmp, path.parent, record=False).metrics["robots"].values()
    seconds = sum(x["slam_seconds"] for x in robots)
    used = sum(x["scans_used"] for x in robots)
    return {
        "cars": len(robots),
        "ate_rmse_m": mean(x["ate_rmse_m"] for x in robots),
        "rpe_m": mean(x["rpe_m"] for x in robots),
        "map_iou": mean(x.get("map_iou") for x in robots),
        "scans_used": used,
        "ms_per_scan": 1e3 * seconds / used if used else None,
    }


@functools.lru_cache(maxsize=1)
def intel_scans():
    """The Intel log as [(LaserScan, odometry (x, y, theta))] and the range limit (m)."""
    log = read_log(data_dir() / INTEL_LOG)
    max_range = min(INTEL_MAX_RANGE_M, log.max_range)
    return [(log_scan(rec, max_range), rec.odom) for rec in log.scans], max_range


def log_scan(rec, range_max: float) -> LaserScan:
    """A log record as the ``LaserScan`` a plug-in gets in a scenario (its beams are evenly
    spaced: CARMEN FLASER scans are); readings beyond ``range_max`` m become no return (+inf),
    as the scenario's lidar gives them."""
    step = float(rec.angles[1] - rec.angles[0]) if len(rec.angles) > 1 else 0.0
    ranges = np.asarray(rec.ranges, np.float32).copy()
    ranges[ranges > range_max] = np.inf
    return LaserScan(float(rec.stamp), float(rec.angles[0]), step, 0.0, 0.0, 0.0,
                     float(range_max), ranges)  # fmt: skip


def intel_case(method: str, r: float, T: float) -> dict:
    """Every scan of the Intel log through ``method`` at (r, T), asked as a run asks it
    (scenarios.car_slam: a plug-in under the watchdog, its values checked); its trajectory
    scored on the relations (translation m, rotation deg: mean over the relations joining two
    used scans)."""
    scans, max_range = intel_scans()
    slam = build_slam(method, r, T, {}, "intel", max_range=max_range)
    for scan, odometry in scans:
        slam.add_scan(scan.stamp, scan, odometry)
    stamps, poses = slam.trajectory()
    result = {"scans_used": len(stamps), "ms_per_scan": 1e3 * slam.seconds / max(len(stamps), 1)}
    try:
        score = relations_error(stamps, poses, read_relations(data_dir() / INTEL_RELATIONS))
    except FleetslamError as e:  # no relation joins two used scans: nothing to score
        return {**result, "relations_used": 0, "relations_note": str(e)}
    return {
        **result,
        "relations_used": score.used,
        "relations_trans_m": score.trans_mean,
        "relations_rot_deg": score.rot_mean_deg,
    }


def slam_bench_report(pairs, out_dir, quick: bool):
    """``results.csv`` (one row per method and case) and ``table.md``: per method the mean over
    the scenario cases and the Intel relations error, then every case."""
    by_method: dict[str, list] = {}
    for p, r in pairs:
        by_method.setdefault(p["method"], []).append((p, r))
    summary = []
    for m, v in by_method.items():
        sim = [r for p, r in v if p["source"] != "intel"]
        intel = [r for p, r in v if p["source"] == "intel"]
        summary.append(
            [
                m,
                len(v),
                mean(r.get("ate_rmse_m") for r in sim),
                mean(r.get("rpe_m") for r in sim),
                mean(r.get("map_iou") for r in sim),
                intel[0].get("relations_trans_m") if intel else None,
                intel[0].get("relations_rot_deg") if intel else None,
                median(r.get("ms_per_scan") for _, r in v),
                sum(bool(r.get("raised")) for _, r in v),
            ]
        )
    detail = [
        [p["method"], p["case"], r.get("ate_rmse_m"), r.get("rpe_m"), r.get("map_iou"),
         r.get("relations_trans_m"), r.get("ms_per_scan"), r.get("raised", "")]
        for p, r in pairs
    ]  # fmt: skip
    intel = (
        ""
        if any(p["source"] == "intel" for p, _ in pairs)
        else (" Intel log: not run (" + ("--quick" if quick else f"no data at {data_dir()}") + ").")
    )
    text = "\n\n".join(
        [
            "# SLAM benchmark" + (" (quick)" if quick else ""),
            f"Scenarios {', '.join(SCENARIOS)}, {QUICK_DURATION_S if quick else DURATION_S:g} s "
            f"each, every car at (r, T) in {RT_PAIRS} (cells/m, Hz), no merge or plan; ATE and "
            "RPE (m) and map IoU are means over the cars and cases; relations error: the Intel "
            "log's Kuemmerle et al. relations (translation m, rotation deg, means); time: median "
            f"over the cases of the method's wall time per scan it used.{intel}",
            md_table(
                [
                    "method",
                    "cases",
                    "ATE (m)",
                    "RPE (m)",
                    "map IoU",
                    "relations (m)",
                    "relations (deg)",
                    "ms per scan",
                    "failed",
                ],
                summary,
            ),  # fmt: skip
            "## Every case",
            md_table(
                [
                    "method",
                    "case",
                    "ATE (m)",
                    "RPE (m)",
                    "map IoU",
                    "relations (m)",
                    "ms per scan",
                    "failed",
                ],
                detail,
            ),  # fmt: skip
        ]
    )
    csv = write_csv([{**p, **r} for p, r in pairs], out_dir, "results.csv")
    return [csv, OutputFolder(out_dir).write_text(text + "\n", "table.md")]
