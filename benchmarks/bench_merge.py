"""Benchmark of the pair methods (feature, histogram, baseline) and of merging six maps: time and
error against ground truth, medians. Run from the repo root:

    .venv/bin/python benchmarks/bench_merge.py [--trials N] [--seed S] [--quick]

(a) simulated maps: crops (13 x 10 m) of sim's office floor plan, rendered straight from its
    walls at every resolution pair from {8, 10, 16, 20, 25} cells/m, b rotated by a random
    angle, free space by a flood fill from the plan's route points (tests/merge_testmaps.py);
    >= 40 % of b's window inside a's. Success: accepted, rotation error <= 0.5 deg, translation
    error (at b's centre) <= one cell of the coarser map. Pairs that do not overlap at all must
    be rejected (false merges).
(b) real maps: ../shared/tools/mapcuts.py cuts of the map_server maps in ../shared/data/maps
    (one crop rotated and resampled), scored by mapcuts' own error function.
(c) speed: two 500 x 500 maps (the AWS small house map and a rotated copy; two fully known
    office crops at 25 cells/m), KAZE + SIFT + MSAC;
    six maps (five office crops and one of the warehouse) through the topology graph.

Baseline: the ROS multirobot_map_merge way (merge.baseline: AKAZE at native resolution, RANSAC
partial affine, confidence only), composited by max.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleetslam.merge.evaluation import transform_error  # noqa: E402
from fleetslam.merge.methods import pair_method  # noqa: E402
from fleetslam.merge.pipeline import merge_maps  # noqa: E402
from fleetslam.slam import se2  # noqa: E402
from fleetslam.slam.map_server import read_map  # noqa: E402
from fleetslam.slam.occupancy_map import OccupancyMap  # noqa: E402
from tests.merge_testmaps import crop_pose, floorplan, render, truth  # noqa: E402

RESOLUTIONS = (8, 10, 16, 20, 25)
SIZE = (13.0, 10.0)
DATA = ROOT.parent / "shared" / "data"
METHODS = ("feature", "histogram", "baseline")


def office():
    from fleetslam.sim.floorplans import ROUTES

    return floorplan("office"), np.asarray(ROUTES["office"], float)


def window_overlap(pose_a, pose_b, size=SIZE) -> float:
    """Fraction of b's window (sampled on a 40 x 40 grid) inside a's window."""
    u, v = np.meshgrid(np.linspace(0, size[0], 40), np.linspace(0, size[1], 40))
    pts = se2.transform_points(pose_b, np.stack([u.ravel(), v.ravel()], -1))
    la = se2.transform_points(se2.inverse(pose_a), pts)
    inside = (la[:, 0] >= 0) & (la[:, 0] <= size[0]) & (la[:, 1] >= 0) & (la[:, 1] <= size[1])
    return float(inside.mean())


def sim_pair(rng, walls, seeds, r_a, r_b, overlapping=True):
    """Crops a (axis-aligned) and b (rotated) of the 30 x 20 m office with >= 40 % overlap, or
    none at all; returns the maps and the true transform b -> a."""
    lo, hi = np.array(SIZE) / 2 - 1.0, np.array([30.0, 20.0]) - np.array(SIZE) / 2 + 1.0
    while True:
        pa = crop_pose(rng.uniform(lo, hi), SIZE, 0.0)
        pb = crop_pose(rng.uniform(lo, hi), SIZE, rng.uniform(-np.pi, np.pi))
        ov = window_overlap(pa, pb)
        if (overlapping and ov >= 0.4) or (not overlapping and ov == 0.0):
            break
    a = render(walls, pa, SIZE, 1.0 / r_a, seeds)
    b = render(walls, pb, SIZE, 1.0 / r_b, seeds)
    return a, b, truth(pa, pb)


def score(result, t, b, cell) -> tuple[bool, float, float]:
    if not result.accepted or result.transform is None:
        return False, np.nan, np.nan
    e = transform_error(result.transform, t, b)
    return e.rotation_deg <= 0.5 and e.translation_m <= cell, e.rotation_deg, e.translation_m


def table(title: str, header: list[str], rows: list[list]) -> None:
    print(f"\n## {title}\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(str(x) for x in r) + " |")


def fmt(x, digits=3) -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{digits}f}"


def bench_sim(trials: int, seed: int, methods) -> None:
    walls, seeds = office()
    pairs = list(itertools.combinations_with_replacement(RESOLUTIONS, 2))
    stats = {
        m: dict(ok=0, n=0, wrong=0, rot=[], tr=[], cells=[], t=[], fm=0, neg=0) for m in methods
    }
    per_pair = {m: {} for m in methods}
    rng = np.random.default_rng(seed)
    for r_a, r_b in pairs:
        for k in range(trials):
            a, b, t = sim_pair(rng, walls, seeds, r_a, r_b)
            cell = max(1.0 / r_a, 1.0 / r_b)
            for m in methods:
                res = pair_method(m)(a, b, rng=np.random.default_rng(seed * 1000 + k))
                ok, rot, tr = score(res, t, b, cell)
                s = stats[m]
                s["n"] += 1
                s["ok"] += ok
                s["wrong"] += bool(res.accepted and not ok)
                s["t"].append(res.seconds)
                if np.isfinite(rot):
                    s["rot"].append(rot)
                    s["tr"].append(tr)
                    s["cells"].append(tr / cell)
                per_pair[m].setdefault((r_a, r_b), []).append(ok)
        for k in range(max(1, trials // 2)):
            a, b, _ = sim_pair(rng, walls, seeds, r_a, r_b, overlapping=False)
            for m in methods:
                res = pair_method(m)(a, b, rng=np.random.default_rng(seed * 1000 + k))
                stats[m]["neg"] += 1
                stats[m]["fm"] += bool(res.accepted)
    rows = []
    for m in methods:
        s = stats[m]
        rows.append(
            [
                m,
                f"{s['ok']}/{s['n']} ({100 * s['ok'] / s['n']:.1f}%)",
                fmt(np.median(s["rot"]) if s["rot"] else None),
                fmt(np.median(s["tr"]) if s["tr"] else None),
                fmt(np.median(s["cells"]) if s["cells"] else None, 2),
                fmt(float(np.median(s["t"]))),
                f"{s['wrong']}/{s['n']}",
                f"{s['fm']}/{s['neg']}",
            ]
        )
    table(
        f"(a) sim office crops, {len(pairs)} resolution pairs x {trials} trials, seed {seed}",
        [
            "method",
            "success",
            "median rot err (deg)",
            "median trans err (m)",
            "median trans err (cells)",
            "median time (s)",
            "accepted but wrong",
            "false merges (no overlap)",
        ],
        rows,
    )
    header = ["r_a \\ r_b"] + [str(r) for r in RESOLUTIONS]
    for m in methods:
        grid = []
        for r_a in RESOLUTIONS:
            row = [str(r_a)]
            for r_b in RESOLUTIONS:
                v = per_pair[m].get((min(r_a, r_b), max(r_a, r_b)))
                row.append(f"{sum(v)}/{len(v)}" if v else "")
            grid.append(row)
        table(f"(a) {m}: successes per resolution pair (cells/m)", header, grid)


def load_mapcuts():
    tool = DATA.parent / "tools" / "mapcuts.py"
    spec = importlib.util.spec_from_file_location("mapcuts", tool)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def bench_real(seeds, methods) -> None:
    if not (DATA / "maps").is_dir():
        print("\n(b) skipped: ../shared/data/maps not found")
        return
    mapcuts = load_mapcuts()
    stats = {m: dict(ok=0, n=0, wrong=0, rot=[], cells=[], t=[], fm=0, neg=0) for m in methods}
    with tempfile.TemporaryDirectory() as tmp:
        for s in seeds:
            out = Path(tmp) / str(s)
            out.mkdir()
            mapcuts.cut_all(str(DATA), str(out), s)
            cases = json.loads((out / "cases.json").read_text())
            loaded = [(read_map(out / c["a"]), read_map(out / c["b"]), c) for c in cases]
            for i, (a, b, c) in enumerate(loaded):
                for m in methods:
                    res = pair_method(m)(a, b, rng=np.random.default_rng(s))
                    st = stats[m]
                    st["n"] += 1
                    st["t"].append(res.seconds)
                    if res.accepted and res.transform is not None:
                        rot, err = mapcuts.error(c, res.transform.as_dict())
                        st["rot"].append(rot)
                        st["cells"].append(err / c["cell"])
                        good = rot <= 0.5 and err <= c["cell"]
                        st["ok"] += good
                        st["wrong"] += not good
                # a crop of another building: must be rejected
                other = loaded[(i + 2) % len(loaded)]
                for m in methods:
                    res = pair_method(m)(a, other[1], rng=np.random.default_rng(s))
                    stats[m]["neg"] += 1
                    stats[m]["fm"] += bool(res.accepted)
    rows = []
    for m in methods:
        s = stats[m]
        rows.append(
            [
                m,
                f"{s['ok']}/{s['n']}",
                fmt(np.median(s["rot"]) if s["rot"] else None),
                fmt(np.median(s["cells"]) if s["cells"] else None, 2),
                fmt(float(np.median(s["t"]))),
                f"{s['wrong']}/{s['n']}",
                f"{s['fm']}/{s['neg']}",
            ]
        )
    table(
        f"(b) real map_server maps cut by mapcuts.py, seeds {list(seeds)} (8 cases each)",
        [
            "method",
            "within 0.5 deg and 1 cell",
            "median rot err (deg)",
            "median err at b's centre (cells)",
            "median time (s)",
            "accepted but wrong",
            "false merges (other building)",
        ],
        rows,
    )


def rotated_copy(grid: OccupancyMap, degrees: float) -> OccupancyMap:
    """The grid turned about its centre (nearest neighbour), unknown outside."""
    m = grid.occupancy_matrix().astype(np.float32)
    h, w = m.shape
    rot = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), degrees, 1.0)
    out = cv2.warpAffine(m, rot, (w, h), flags=cv2.INTER_NEAREST, borderValue=-1)
    return OccupancyMap.from_occupancy_matrix(np.round(out).astype(np.int8), grid.resolution)


def bench_speed(runs: int, seed: int) -> None:
    rows = []
    path = DATA / "maps" / "aws_small_house" / "map.yaml"
    if path.is_file():
        a = read_map(path)
        b = rotated_copy(a, 23.0)
        for m in METHODS:
            times, parts = [], []
            for k in range(runs):
                res = pair_method(m)(a, b, rng=np.random.default_rng(seed + k))
                times.append(res.seconds)
                parts.append((res.t_detection, res.t_description, res.t_matching, res.t_estimation))
            p = np.median(np.array(parts), 0)
            rows.append(
                [
                    f"{m} (AWS house 500 x 500: known box 258 x 409)",
                    fmt(float(np.median(times))),
                    fmt(p[0]),
                    fmt(p[1]),
                    fmt(p[2]),
                    fmt(p[3]),
                    "accepted" if res.accepted else f"rejected: {res.reason}",
                ]
            )
    walls, seeds = office()
    # two fully known 500 x 500 maps (20 x 20 m office crops at 25 cells/m, b turned 0.4 rad)
    pa, pb = crop_pose((11, 10.5), (20, 20), 0.0), crop_pose((17, 9.5), (20, 20), 0.4)
    a = render(walls, pa, (20, 20), 0.04, seeds)
    b = render(walls, pb, (20, 20), 0.04, seeds)
    for m in METHODS:
        times, parts = [], []
        for k in range(runs):
            res = pair_method(m)(a, b, rng=np.random.default_rng(seed + k))
            times.append(res.seconds)
            parts.append((res.t_detection, res.t_description, res.t_matching, res.t_estimation))
        p = np.median(np.array(parts), 0)
        ok, rot, tr = score(res, truth(pa, pb), b, 0.04)
        rows.append(
            [
                f"{m} (office 500 x 500, all known)",
                fmt(float(np.median(times))),
                fmt(p[0]),
                fmt(p[1]),
                fmt(p[2]),
                fmt(p[3]),
                f"right (rot {rot:.3f} deg, {tr:.3f} m)" if ok else f"not right: {res.reason}",
            ]
        )
    warehouse = floorplan("warehouse")
    rng = np.random.default_rng(seed)
    centres = [(8, 6), (12, 9), (16, 6), (11, 13), (15, 12)]
    res_list = [1 / 25, 1 / 20, 1 / 16, 1 / 10, 1 / 8]
    poses = [
        crop_pose(c, SIZE, rng.uniform(-np.pi, np.pi) if i else 0.0) for i, c in enumerate(centres)
    ]
    maps = [render(walls, p, SIZE, r, seeds) for p, r in zip(poses, res_list, strict=True)]
    maps.append(render(warehouse, crop_pose((15, 10), SIZE, 0.4), SIZE, 0.05, [(15.0, 10.4)]))
    names = [f"car{i}" for i in range(5)] + ["warehouse"]
    for topology in ("graph", "star"):
        times = []
        for k in range(runs):
            t0 = time.perf_counter()
            result = merge_maps(maps, names, topology=topology, rng=np.random.default_rng(k))
            times.append(time.perf_counter() - t0)
        good = 0
        for name, grid, pose in zip(names[1:5], maps[1:5], poses[1:5], strict=True):
            place = result.placement(name)
            if place.merged:
                e = transform_error(place.transform, truth(poses[0], pose), grid)
                good += e.rotation_deg <= 0.5 and e.translation_m <= grid.resolution
        rows.append(
            [
                f"6 maps, {topology}",
                fmt(float(np.median(times))),
                "",
                "",
                "",
                "",
                f"{good}/4 placed right, merged {result.merged}",
            ]
        )
    table(
        f"(c) speed, median of {runs} runs",
        [
            "case",
            "total (s)",
            "t_detection",
            "t_description",
            "t_matching",
            "t_estimation",
            "outcome",
        ],
        rows,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4, help="sim trials per resolution pair")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="1 trial, one mapcuts seed, 2 runs")
    ap.add_argument("--only", choices=["sim", "real", "speed"], default=None)
    args = ap.parse_args()
    trials = 1 if args.quick else args.trials
    runs = 2 if args.quick else 5
    seeds = [args.seed] if args.quick else [args.seed, args.seed + 1, args.seed + 2]
    if args.only in (None, "sim"):
        bench_sim(trials, args.seed, METHODS)
    if args.only in (None, "real"):
        bench_real(seeds, METHODS)
    if args.only in (None, "speed"):
        bench_speed(runs, args.seed)


if __name__ == "__main__":
    main()
