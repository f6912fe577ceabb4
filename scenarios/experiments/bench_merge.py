"""bench-merge: the standard merge benchmark of ``fleetslam bench merge`` (ours, no paper).

Every pair method named, and the built-ins, registers the same map pairs with the same seeds:

* ``sim``: two windows of the ``office`` floor plan (``map_pairs.window_maps``: each 60 % of
  the plan's extent, sharing ``overlap`` of their width before the second is turned about its
  centre by a random angle in [-180, 180) deg), at mixed resolutions (cells/m);
* ``real``: cuts of the map_server maps in the shared data (``../shared/tools/mapcuts.py``: a
  crop of a real map and a rotated, resampled window of it with its origin hidden), when the
  data is present;
* ``apart``, ``other`` and ``real-other``: pairs that share nothing and must be refused: two
  windows at opposite corners of the office, an office window beside a warehouse window, a
  real crop beside a crop of another building.

With ``detectors`` (``fleetslam bench merge --detector superpoint``), the feature method runs
again on the same pairs with each detector (and its descriptor: SIFT for KAZE, as the
default, else the detector's own; "superpoint+sift" names both), ranked as
``feature+<detector>``.

A pair is a success when the method accepts it and its transform (b's map frame into a's) is
within 0.5 deg of the truth and, at b's centre, within one cell of the coarser map; a false
merge is an accepted pair that is not a success (every accepted pair that shares nothing).
A method that fails on a pair (raises, does not return within the plug-in time limit, or
breaks the protocol: a NaN transform, a confidence that is no number) is marked failed on it
(``raised``: the one-line reason), which is neither a refusal nor a false merge; in the
ranking a failure counts as much as a false merge. The report is ``results.csv`` (one row per
method and case) and ``table.md`` (the ranking).
"""

from __future__ import annotations

import functools
import importlib.util
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from fleetslam.merge.evaluation import map_centre, transform_error
from fleetslam.merge.methods import pair_method
from fleetslam.merge.result import Similarity2D
from fleetslam.scenarios.experiments.inputs import rng_for
from fleetslam.scenarios.experiments.loop_closure_robustness import data_dir
from fleetslam.scenarios.experiments.map_pairs import (
    crop_pose,
    route_points,
    window_map,
    window_maps,
)
from fleetslam.scenarios.experiments.report import md_table, median, write_csv
from fleetslam.sim.floorplans import floorplan_walls
from fleetslam.sim.occupancy import walls_bounds
from fleetslam.slam.errors import PluginError
from fleetslam.slam.map_server import read_map
from fleetslam.slam.output import OutputFolder

BUILTIN_METHODS = ("feature", "histogram", "baseline")
MAX_ROTATION_DEG = 0.5  # success: rotation error at most this
RES_PAIRS = [(10, 20), (20, 10), (8, 16), (25, 10)]  # cells/m of a and b
OVERLAPS = [0.9, 0.7, 0.5, 0.4]  # shared fraction of the windows' width before the turn
QUICK_SIM = [(10, 20, 0.9), (20, 10, 0.7), (8, 16, 0.5), (25, 10, 0.4)]  # (r_a, r_b, overlap)
PLAN, OTHER_PLAN = "office", "warehouse"
REAL_CUTS = 8  # mapcuts.cut_all cuts 8 pairs per seed (4 maps x 2 resolution factors)


def mapcuts_tool() -> Path:
    """``../shared/tools/mapcuts.py`` beside the data folder ($FLEETSLAM_DATA/../tools)."""
    return data_dir().parent / "tools" / "mapcuts.py"


def real_data_present() -> bool:
    """The real maps and the mapcuts tool are both here."""
    return (data_dir() / "maps").is_dir() and mapcuts_tool().is_file()


def feature_pair_of(spec: str) -> tuple[str, str]:
    """(detector, descriptor) of a ``--detector`` value: "superpoint+sift" names both; a
    detector alone is described by SIFT for KAZE (the feature method's default pairing), else
    by its own descriptor."""
    if "+" in spec:
        detector, descriptor = spec.split("+", 1)
        return detector, descriptor
    return spec, "sift" if spec == "kaze" else spec


def check_detectors(detectors) -> list[str]:
    """``detectors`` (duplicates dropped), each with its descriptor checked by the feature
    method's own rule (FleetslamError: unknown, or superpoint without torch)."""
    from fleetslam.merge.features import check_combination

    names = list(dict.fromkeys(detectors))
    for d in names:
        check_combination(*feature_pair_of(d))
    return names


def merge_bench_cases(runs: int, quick: bool, methods=BUILTIN_METHODS, detectors=()) -> list[dict]:
    """The cases of every method in ``methods`` and of the feature method with each of
    ``detectors`` (the same pairs, the same seeds for each): ``runs`` seeds per (resolution
    pair, overlap) of the sim pairs and per real-map cut seed."""
    pairs: list[dict] = []
    sim = QUICK_SIM if quick else [(a, b, o) for a, b in RES_PAIRS for o in OVERLAPS]
    seeds = range(1) if quick else range(runs)
    for seed in seeds:
        pairs += [dict(kind="sim", r_a=a, r_b=b, overlap=o, seed=seed) for a, b, o in sim]
        for i, (a, b) in enumerate(RES_PAIRS[:1] if quick else RES_PAIRS):
            pairs.append(dict(kind="apart", r_a=a, r_b=b, seed=seed + 100 * i))
            if not quick or i == 0:
                pairs.append(dict(kind="other", r_a=a, r_b=b, seed=seed + 100 * i))
    if real_data_present():
        for seed in range(1) if quick else range(1, runs + 1):
            # quick: two cuts (the Willow office; the AWS house at twice the cell size)
            for index in (0, 2) if quick else range(REAL_CUTS):
                pairs.append(dict(kind="real", index=index, seed=seed))
                if not quick or index == 0:
                    pairs.append(dict(kind="real-other", index=index, seed=seed))
    variants = [{"method": m} for m in dict.fromkeys(methods)]
    variants += [{"method": "feature", "label": f"feature+{d}", "detector": d} for d in detectors]
    return [{**v, **p, "case": case_name(p), "run": p["seed"]} for v in variants for p in pairs]


def method_label(p: dict) -> str:
    """The row of a case in the ranking: its method, or ``feature+<detector>``."""
    return p.get("label", p["method"])


def case_name(p: dict) -> str:
    """A short, unique name of a pair, e.g. ``sim-10x20-ov0.9-s0`` or ``real-3-s1``."""
    if p["kind"].startswith("real"):
        return f"{p['kind']}-{p['index']}-s{p['seed']}"
    ov = f"-ov{p['overlap']:g}" if "overlap" in p else ""
    return f"{p['kind']}-{p['r_a']}x{p['r_b']}{ov}-s{p['seed']}"


@functools.lru_cache(maxsize=256)
def sim_pair(r_a: int, r_b: int, overlap: float, seed: int):
    """(a, b, truth b -> a, coarse cell m, point of b where the error is measured)."""
    maps, truths = window_maps(PLAN, [1.0 / r_a, 1.0 / r_b], overlap, rng_for(seed, 21))
    return maps[0], maps[1], truths[1], max(1.0 / r_a, 1.0 / r_b), map_centre(maps[1])


@functools.lru_cache(maxsize=64)
def disjoint_pair(kind: str, r_a: int, r_b: int, seed: int):
    """Two windows that share nothing: ``apart`` at opposite corners of the office (the
    windows are 0.4 of the extent, their centres half the diagonal apart: more than the sum of
    their circumradii whatever b's turn), ``other`` b from the warehouse. Truth None."""
    rng = rng_for(seed, 22)
    walls = floorplan_walls(PLAN)
    xmin, xmax, ymin, ymax = walls_bounds(walls)
    extent = np.array([xmax - xmin, ymax - ymin])
    size = 0.4 * extent
    low = np.array([xmin, ymin])
    corner = np.array([0.25, 0.25]) if rng.random() < 0.5 else np.array([0.25, 0.75])
    pose_a = crop_pose(low + corner * extent, size, 0.0)
    a = window_map(walls, pose_a, size, 1.0 / r_a, route_points(PLAN))
    turn = float(rng.uniform(-np.pi, np.pi))
    if kind == "apart":
        pose_b = crop_pose(low + (1.0 - corner) * extent, size, turn)
        b = window_map(walls, pose_b, size, 1.0 / r_b, route_points(PLAN))
    else:
        other = floorplan_walls(OTHER_PLAN)
        oxmin, oxmax, oymin, oymax = walls_bounds(other)
        centre = np.array([(oxmin + oxmax) / 2, (oymin + oymax) / 2])
        pose_b = crop_pose(centre, size, turn)
        b = window_map(other, pose_b, size, 1.0 / r_b, route_points(OTHER_PLAN))
    return a, b, None, max(1.0 / r_a, 1.0 / r_b), map_centre(b)


@functools.lru_cache(maxsize=8)
def real_cuts(seed: int) -> list[tuple]:
    """The mapcuts pairs of ``seed``: [(a, b, truth b -> a, coarse cell m, b's centre m)]. The
    tool writes map_server files, read back here (as ``fleetslam merge`` would read them)."""
    spec = importlib.util.spec_from_file_location("mapcuts", mapcuts_tool())
    mapcuts = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mapcuts)
    from fleetslam.scenarios.bench import scratch_dir  # the running benchmark's, if any

    with tempfile.TemporaryDirectory(prefix="fleetslam-mapcuts-", dir=scratch_dir()) as tmp:
        mapcuts.cut_all(str(data_dir()), tmp, int(seed))
        cases = json.loads((Path(tmp) / "cases.json").read_text())
        return [
            (
                read_map(Path(tmp) / c["a"]),
                read_map(Path(tmp) / c["b"]),
                Similarity2D(float(c["x"]), float(c["y"]), float(c["theta"])),
                float(c["cell"]),
                np.asarray(c["b_center"], float),
            )
            for c in cases
        ]


def bench_pair(p: dict) -> tuple:
    """The pair of case ``p``: (a, b, truth or None, coarse cell m, where to measure)."""
    if p["kind"] == "sim":
        return sim_pair(p["r_a"], p["r_b"], p["overlap"], p["seed"])
    if p["kind"] in ("apart", "other"):
        return disjoint_pair(p["kind"], p["r_a"], p["r_b"], p["seed"])
    cuts = real_cuts(p["seed"])
    a, b, truth, cell, at = cuts[p["index"]]
    if p["kind"] == "real-other":  # b of the cut two places on: another building's map
        _, b, _, other_cell, at = cuts[(p["index"] + 2) % len(cuts)]
        return a, b, None, max(cell, other_cell), at
    return a, b, truth, cell, at


def merge_bench_run(p: dict) -> dict:
    """Register case ``p``'s pair with ``p["method"]`` and score it on the truth. A method
    that fails on it (PluginError: it raised, did not return or broke the protocol) is marked
    failed, with the reason in ``raised``: neither accepted nor refused."""
    a, b, truth, cell, at = bench_pair(p)
    rng = rng_for(p["seed"], 23, p.get("index", 0))
    raised = None
    t0 = time.perf_counter()
    given = {}
    if p.get("detector"):
        detector, descriptor = feature_pair_of(p["detector"])
        given = {"detector": detector, "descriptor": descriptor}
    try:
        res = pair_method(p["method"])(a, b, rng=rng, **given)
    except PluginError as e:  # the method under test failed on this pair: scored, not fatal
        res, raised = None, str(e)
    seconds = time.perf_counter() - t0
    accepted = res is not None and res.accepted and res.transform is not None
    rot = trans = None
    if accepted and truth is not None:
        e = transform_error(res.transform, truth, at=at)
        rot, trans = e.rotation_deg, e.translation_m
    success = rot is not None and rot <= MAX_ROTATION_DEG and trans <= cell
    return {
        "overlapping": truth is not None,
        "accepted": accepted,
        "success": success,
        "false_merge": accepted and not success,
        "rotation_error_deg": rot,
        "translation_error_m": trans,
        "coarse_cell_m": cell,
        "seconds": seconds,
        "reason": None if res is None or accepted else res.reason,
        "raised": raised,
        "failed": raised is not None,
    }


def method_summary(method: str, results: list[dict]) -> dict:
    """One method's scores over its cases (see the module docstring)."""
    pos = [r for r in results if r["overlapping"]]
    neg = [r for r in results if not r["overlapping"]]
    ok = sum(r["success"] for r in pos)
    failed = [r for r in results if r.get("raised")]
    return {
        "method": method,
        "pairs": len(pos),
        "successes": ok,
        "success_rate_pct": 100.0 * ok / len(pos) if pos else float("nan"),
        "false_merges": sum(r["false_merge"] for r in results),
        "refused_disjoint": sum(not r["accepted"] and not r.get("raised") for r in neg),
        "disjoint_pairs": len(neg),
        "median_rotation_error_deg": median(r["rotation_error_deg"] for r in pos),
        "median_translation_error_m": median(r["translation_error_m"] for r in pos),
        "median_seconds": median(r["seconds"] for r in results if not r.get("raised")),
        "failed": len(failed),
        "cases": len(results),
    }


def ranked(summaries: list[dict]) -> list[dict]:
    """Best first: most successes, then fewest false merges and failures (a failed case counts
    as a false merge: a method is not ranked up for failing instead of refusing), then fewest
    failures, then fastest."""
    return sorted(
        summaries,
        key=lambda s: (
            -s["successes"],
            s["false_merges"] + s["failed"],
            s["failed"],
            np.nan_to_num(s["median_seconds"]),
        ),
    )


def merge_bench_report(pairs, out_dir: Path, quick: bool) -> list[Path]:
    """``results.csv`` (one row per method and case) and ``table.md`` (methods ranked)."""
    by_method: dict[str, list[dict]] = {}
    for p, r in pairs:
        by_method.setdefault(method_label(p), []).append(r)
    summaries = ranked([method_summary(m, v) for m, v in by_method.items()])
    rows = [
        [
            i + 1,
            s["method"],
            f"{s['successes']}/{s['pairs']}",
            s["success_rate_pct"],
            f"{s['false_merges']}/{s['pairs'] + s['disjoint_pairs']}",
            f"{s['refused_disjoint']}/{s['disjoint_pairs']}",
            s["median_rotation_error_deg"],
            s["median_translation_error_m"],
            s["median_seconds"],
            f"{s['failed']}/{s['cases']}" if s["failed"] else "0",
        ]
        for i, s in enumerate(summaries)
    ]
    kinds = sorted({p["kind"] for p, _ in pairs})
    counts = ", ".join(f"{k} {len({p['case'] for p, _ in pairs if p['kind'] == k})}" for k in kinds)
    real = "" if "real" in kinds else f" Real-map cuts skipped: no maps or mapcuts at {data_dir()}."
    text = "\n\n".join(
        [
            "# Merge benchmark" + (" (quick)" if quick else ""),
            f"Pairs per method: {counts}.{real} Success: accepted, rotation error <= "
            f"{MAX_ROTATION_DEG} deg and translation error at b's centre <= one cell of the "
            "coarser map. False merges: accepted pairs that are no success, including every "
            "accepted pair that shares nothing (apart, other, real-other). Failed: pairs on "
            "which the method raised, did not return or broke the protocol (results.csv "
            "'raised' says why); they are neither refusals nor false merges, and rank as "
            "false merges. Errors: medians over the accepted overlapping pairs; time: median "
            "wall time per pair.",
            md_table(
                [
                    "rank",
                    "method",
                    "success",
                    "success %",
                    "false merges",
                    "refused disjoint",
                    "median rot err (deg)",
                    "median trans err (m)",
                    "median time (s)",
                    "failed",
                ],
                rows,
            ),
        ]
    )
    csv = write_csv([{**p, **r} for p, r in pairs], out_dir, "results.csv")
    return [csv, OutputFolder(out_dir).write_text(text + "\n", "table.md")]
