"""Benchmark of the pair methods (feature, histogram, baseline) and of merging six maps: time and
error against ground truth, medians. Run from the repo root:

    .venv/bin/python benchmarks/bench_merge.py [--trials N] [--seed S] [--quick]
        [--only sim|real|speed|dense|prior] [--methods feature,...]
        [--dense-search full|coarse-to-fine|both] [--detectors kaze,superpoint]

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

(d) the feature method's dense fallback alone (merge.feature.dense_fallback_hypotheses) on the
    pairs of (a) and (b) and on pairs that share nothing (sim crops apart, another building's
    cut): pairs with a right accepted dense hypothesis (rotation <= 0.5 deg, translation <= one
    cell, after ICP, before the winner's self-similarity check), pairs with a wrong one, time.
    Only a few pairs of (a)-(c) reach the fallback, so this measures it on many more.

(e) starting poses as a prior (issue 14, merge.prior), the feature method on the pairs of (a)
    and (b), their disjoint pairs, and point-symmetric rooms (tests/test_merge_prior.py: the
    plain search finds two transforms and rejects the pair as ambiguous): no prior, a right
    prior (the truth perturbed by N(0, 0.5 m) per axis and N(0, 10 deg), sigmas 0.5 m and 10
    deg) and a wrong one (the truth 5 m away in a random direction and 90 deg turned, same
    sigmas). Success, accepted but wrong, false merges of the disjoint pairs, how often an
    accepted transform disagreed with the prior (refused), median time per pair.

--detectors: the feature method again with each detector (KAZE described by SIFT, the others by
their own descriptor; superpoint needs torch), as "feature+<detector>" with the whole pipeline
and as "feature+<detector> [no dense]" without the dense fallback, which measures the features
alone (the fallback registers some pairs whatever the detector found).

--dense-search: the feature method's FeatureOptions.dense_search (issue 13); "both" runs every
pair with "full" (the search before issue 13) and "coarse-to-fine", interleaved, with the
feature cache cleared before every call so that neither reuses the other's features.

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

import fleetslam.merge.feature as feature_module  # noqa: E402
from fleetslam.merge.correlation import SEARCHES  # noqa: E402
from fleetslam.merge.evaluation import transform_error  # noqa: E402
from fleetslam.merge.feature import (  # noqa: E402
    FeatureOptions,
    dense_fallback_hypotheses,
    pair_verifier,
)
from fleetslam.merge.methods import pair_method  # noqa: E402
from fleetslam.merge.pipeline import merge_maps  # noqa: E402
from fleetslam.merge.prior import MapPrior, check_against  # noqa: E402
from fleetslam.merge.refinement import WallICP  # noqa: E402
from fleetslam.merge.result import Similarity2D  # noqa: E402
from fleetslam.scenarios.experiments.bench_merge import feature_pair_of  # noqa: E402
from fleetslam.slam import se2  # noqa: E402
from fleetslam.slam.map_server import read_map  # noqa: E402
from fleetslam.slam.occupancy_map import OccupancyMap  # noqa: E402
from tests.merge_testmaps import crop_pose, floorplan, render, truth  # noqa: E402

RESOLUTIONS = (8, 10, 16, 20, 25)
SIZE = (13.0, 10.0)
DATA = ROOT.parent / "shared" / "data"
METHODS = ("feature", "histogram", "baseline")


def variants(methods, dense_search: str | None, detectors=()) -> list[tuple[str, str, dict]]:
    """(row label, pair method, its options) for each method; the feature method once per
    ``dense_search`` mode ("both": both, None: its default), then with each of ``detectors``
    with and without the dense fallback."""
    out = []
    for d in detectors:
        det, desc = feature_pair_of(d)
        given = {"detector": det, "descriptor": desc}
        out.append((f"feature+{d}", "feature", given))
        out.append((f"feature+{d} [no dense]", "feature", {**given, "dense_fallback": False}))
    plain = []
    for m in methods:
        if m == "feature" and dense_search is not None:
            modes = SEARCHES if dense_search == "both" else (dense_search,)
            plain += [(f"feature [{d}]", m, {"dense_search": d}) for d in modes]
        else:
            plain.append((m, m, {}))
    return plain + out


def alternate(items: list, k: int) -> list:
    """``items`` in order for even ``k``, reversed for odd: variants timed side by side take
    turns at going first (the first after a cold cache may pay for warming the machine's)."""
    return items if k % 2 == 0 else items[::-1]


def cold(enabled: bool) -> None:
    """Forget the feature method's cached images and features (merge.feature.FEATURE_CACHE,
    when there is one), so that a variant run second on a pair does not reuse the first's."""
    cache = getattr(feature_module, "FEATURE_CACHE", None)
    if enabled and cache is not None:
        cache.clear()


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


def bench_sim(trials: int, seed: int, methods, dense_search=None, detectors=()) -> None:
    walls, seeds = office()
    pairs = list(itertools.combinations_with_replacement(RESOLUTIONS, 2))
    runs = variants(methods, dense_search, detectors)
    labels = [label for label, _, _ in runs]
    stats = {
        m: dict(ok=0, n=0, wrong=0, rot=[], tr=[], cells=[], t=[], fm=0, neg=0) for m in labels
    }
    per_pair = {m: {} for m in labels}
    rng = np.random.default_rng(seed)
    for r_a, r_b in pairs:
        for k in range(trials):
            a, b, t = sim_pair(rng, walls, seeds, r_a, r_b)
            cell = max(1.0 / r_a, 1.0 / r_b)
            for label, m, kw in alternate(runs, k):
                cold(dense_search == "both")
                res = pair_method(m)(a, b, rng=np.random.default_rng(seed * 1000 + k), **kw)
                ok, rot, tr = score(res, t, b, cell)
                s = stats[label]
                s["n"] += 1
                s["ok"] += ok
                s["wrong"] += bool(res.accepted and not ok)
                s["t"].append(res.seconds)
                if np.isfinite(rot):
                    s["rot"].append(rot)
                    s["tr"].append(tr)
                    s["cells"].append(tr / cell)
                per_pair[label].setdefault((r_a, r_b), []).append(ok)
        for k in range(max(1, trials // 2)):
            a, b, _ = sim_pair(rng, walls, seeds, r_a, r_b, overlapping=False)
            for label, m, kw in alternate(runs, k):
                cold(dense_search == "both")
                res = pair_method(m)(a, b, rng=np.random.default_rng(seed * 1000 + k), **kw)
                stats[label]["neg"] += 1
                stats[label]["fm"] += bool(res.accepted)
                stats[label]["t"].append(res.seconds)
    rows = []
    for m in labels:
        s = stats[m]
        rows.append(
            [
                m,
                f"{s['ok']}/{s['n']} ({100 * s['ok'] / s['n']:.1f}%)",
                fmt(np.median(s["rot"]) if s["rot"] else None),
                fmt(np.median(s["tr"]) if s["tr"] else None),
                fmt(np.median(s["cells"]) if s["cells"] else None, 2),
                fmt(float(np.median(s["t"]))),
                fmt(float(np.mean(s["t"]))),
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
            "median time per pair, with the disjoint ones (s)",
            "mean time per pair (s)",
            "accepted but wrong",
            "false merges (no overlap)",
        ],
        rows,
    )
    header = ["r_a \\ r_b"] + [str(r) for r in RESOLUTIONS]
    for m in labels:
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


def bench_real(seeds, methods, dense_search=None, detectors=()) -> None:
    if not (DATA / "maps").is_dir():
        print("\n(b) skipped: ../shared/data/maps not found")
        return
    mapcuts = load_mapcuts()
    runs = variants(methods, dense_search, detectors)
    labels = [label for label, _, _ in runs]
    stats = {m: dict(ok=0, n=0, wrong=0, rot=[], cells=[], t=[], fm=0, neg=0) for m in labels}
    with tempfile.TemporaryDirectory() as tmp:
        for s in seeds:
            out = Path(tmp) / str(s)
            out.mkdir()
            mapcuts.cut_all(str(DATA), str(out), s)
            cases = json.loads((out / "cases.json").read_text())
            loaded = [(read_map(out / c["a"]), read_map(out / c["b"]), c) for c in cases]
            for i, (a, b, c) in enumerate(loaded):
                for label, m, kw in alternate(runs, i):
                    cold(dense_search == "both")
                    res = pair_method(m)(a, b, rng=np.random.default_rng(s), **kw)
                    st = stats[label]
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
                for label, m, kw in alternate(runs, i + 1):
                    cold(dense_search == "both")
                    res = pair_method(m)(a, other[1], rng=np.random.default_rng(s), **kw)
                    stats[label]["neg"] += 1
                    stats[label]["fm"] += bool(res.accepted)
                    stats[label]["t"].append(res.seconds)
    rows = []
    for m in labels:
        s = stats[m]
        rows.append(
            [
                m,
                f"{s['ok']}/{s['n']}",
                fmt(np.median(s["rot"]) if s["rot"] else None),
                fmt(np.median(s["cells"]) if s["cells"] else None, 2),
                fmt(float(np.median(s["t"]))),
                fmt(float(np.mean(s["t"]))),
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
            "median time per pair, with the disjoint ones (s)",
            "mean time per pair (s)",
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


def timed_pairs(a, b, runs: int, seed: int, methods, dense_search, both: bool) -> list:
    """[(label, median total s, median (t_detection, t_description, t_matching, t_estimation),
    last result)] of every variant on the pair (b -> a), the ``runs`` runs interleaved: run k
    of every variant, then run k + 1, so that the machine's load falls on all alike."""
    found = {label: ([], []) for label, _, _ in variants(methods, dense_search)}
    last = {}
    for k in range(runs):
        for label, m, kw in alternate(variants(methods, dense_search), k):
            cold(both)
            res = pair_method(m)(a, b, rng=np.random.default_rng(seed + k), **kw)
            found[label][0].append(res.seconds)
            found[label][1].append(
                (res.t_detection, res.t_description, res.t_matching, res.t_estimation)
            )
            last[label] = res
    return [
        (label, float(np.median(t)), np.median(np.array(p), 0), last[label])
        for label, (t, p) in found.items()
    ]


def bench_speed(runs: int, seed: int, methods=METHODS, dense_search=None) -> None:
    rows = []
    both = dense_search == "both"
    path = DATA / "maps" / "aws_small_house" / "map.yaml"
    if path.is_file():
        a = read_map(path)
        b = rotated_copy(a, 23.0)
        for label, total, p, res in timed_pairs(a, b, runs, seed, methods, dense_search, both):
            rows.append(
                [
                    f"{label} (AWS house 500 x 500: known box 258 x 409)",
                    fmt(total),
                    *(fmt(x) for x in p),
                    "accepted" if res.accepted else f"rejected: {res.reason}",
                ]
            )
    walls, seeds = office()
    # two fully known 500 x 500 maps (20 x 20 m office crops at 25 cells/m, b turned 0.4 rad)
    pa, pb = crop_pose((11, 10.5), (20, 20), 0.0), crop_pose((17, 9.5), (20, 20), 0.4)
    a = render(walls, pa, (20, 20), 0.04, seeds)
    b = render(walls, pb, (20, 20), 0.04, seeds)
    for label, total, p, res in timed_pairs(a, b, runs, seed, methods, dense_search, both):
        ok, rot, tr = score(res, truth(pa, pb), b, 0.04)
        rows.append(
            [
                f"{label} (office 500 x 500, all known)",
                fmt(total),
                *(fmt(x) for x in p),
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
    searches = [None] if dense_search is None else SEARCHES if both else [dense_search]
    for topology in ("graph", "star"):
        times = {search: [] for search in searches}
        results = {}
        for k in range(runs):  # interleaved, as in timed_pairs
            for search in alternate(searches, k):
                kw = {} if search is None else {"dense_search": search}
                cold(both)
                t0 = time.perf_counter()
                results[search] = merge_maps(
                    maps, names, topology=topology, rng=np.random.default_rng(k), **kw
                )
                times[search].append(time.perf_counter() - t0)
        for search in searches:
            result, good = results[search], 0
            for name, grid, pose in zip(names[1:5], maps[1:5], poses[1:5], strict=True):
                place = result.placement(name)
                if place.merged:
                    e = transform_error(place.transform, truth(poses[0], pose), grid)
                    good += e.rotation_deg <= 0.5 and e.translation_m <= grid.resolution
            rows.append(
                [
                    f"6 maps, {topology}" + ("" if search is None else f" [{search}]"),
                    fmt(float(np.median(times[search]))),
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


def dense_only(a, b, modes) -> dict[str, tuple[list, float]]:
    """The dense fallback alone on the pair (b -> a), as the feature method runs it when no
    feature hypothesis passes (no feature matches here), once per dense_search mode: the
    accepted hypotheses' transforms and the seconds it took."""
    o = FeatureOptions()
    coarse = max(a.resolution, b.resolution)
    none = np.zeros((0, 2))
    out = {}
    for mode in modes:
        t0 = time.perf_counter()
        verifier = pair_verifier(a, b, coarse, o)
        hyps = dense_fallback_hypotheses(
            a, b, coarse, WallICP(a, b), verifier, none, none, 0.0, o.dense_candidates, mode
        )
        accepted = [h.transform for h in hyps if h.verdict.accepted]
        out[mode] = (accepted, time.perf_counter() - t0)
    return out


def bench_dense(trials: int, seed: int, seeds, dense_search: str) -> None:
    """(d): the dense fallback alone, per dense_search mode, on the pairs of (a) and (b) and on
    as many pairs that share nothing."""
    modes = SEARCHES if dense_search == "both" else (dense_search,)
    stats = {m: dict(ok=0, n=0, wrong=0, fm=0, neg=0, t=[], rot=[], cells=[]) for m in modes}

    turn = itertools.count()  # pairs so far: the modes take turns at going first

    def positive(a, b, right):
        for mode, (accepted, seconds) in dense_only(a, b, alternate(modes, next(turn))).items():
            s = stats[mode]
            s["n"] += 1
            s["t"].append(seconds)
            good = [g for g in (right(t) for t in accepted) if g[0]]
            s["ok"] += bool(good)
            s["wrong"] += bool(accepted) and not good
            if good:
                s["rot"].append(min(g[1] for g in good))
                s["cells"].append(min(g[2] for g in good))

    def negative(a, b):
        for mode, (accepted, seconds) in dense_only(a, b, alternate(modes, next(turn))).items():
            stats[mode]["neg"] += 1
            stats[mode]["fm"] += bool(accepted)
            stats[mode]["t"].append(seconds)

    walls, plan_seeds = office()
    rng = np.random.default_rng(seed)
    for r_a, r_b in itertools.combinations_with_replacement(RESOLUTIONS, 2):
        cell = max(1.0 / r_a, 1.0 / r_b)
        for _ in range(trials):
            a, b, t = sim_pair(rng, walls, plan_seeds, r_a, r_b)

            def right(est, t=t, b=b, cell=cell):
                e = transform_error(est, t, b)
                ok = e.rotation_deg <= 0.5 and e.translation_m <= cell
                return ok, e.rotation_deg, e.translation_m / cell

            positive(a, b, right)
        for _ in range(max(1, trials // 2)):
            negative(*sim_pair(rng, walls, plan_seeds, r_a, r_b, overlapping=False)[:2])
    if (DATA / "maps").is_dir():
        mapcuts = load_mapcuts()
        with tempfile.TemporaryDirectory() as tmp:
            for s in seeds:
                out = Path(tmp) / str(s)
                out.mkdir()
                mapcuts.cut_all(str(DATA), str(out), s)
                cases = json.loads((out / "cases.json").read_text())
                loaded = [(read_map(out / c["a"]), read_map(out / c["b"]), c) for c in cases]
                for i, (a, b, c) in enumerate(loaded):

                    def right(est, c=c):
                        rot, err = mapcuts.error(c, est.as_dict())
                        return rot <= 0.5 and err <= c["cell"], rot, err / c["cell"]

                    positive(a, b, right)
                    negative(a, loaded[(i + 2) % len(loaded)][1])
    rows = []
    for mode in modes:
        s = stats[mode]
        rows.append(
            [
                mode,
                f"{s['ok']}/{s['n']}",
                f"{s['wrong']}/{s['n']}",
                f"{s['fm']}/{s['neg']}",
                fmt(np.median(s["rot"]) if s["rot"] else None),
                fmt(np.median(s["cells"]) if s["cells"] else None, 2),
                fmt(float(np.median(s["t"]))),
                fmt(float(np.mean(s["t"]))),
            ]
        )
    real = "and (b) " if (DATA / "maps").is_dir() else ""
    table(
        f"(d) the dense fallback alone on the pairs of (a) {real}(seed {seed}) and on pairs "
        "sharing nothing",
        [
            "dense_search",
            "right hypothesis accepted",
            "only wrong ones accepted",
            "disjoint pairs with one accepted",
            "median rot err of the right (deg)",
            "median trans err of the right (cells)",
            "median time per pair (s)",
            "mean time per pair (s)",
        ],
        rows,
    )


PRIOR_SIGMA_XY, PRIOR_SIGMA_THETA = 0.5, np.radians(10.0)
PRIOR_VARIANTS = ("no prior", "right prior", "wrong prior")


def priors_of(t, rng) -> dict:
    """The priors of (e) for the true transform ``t`` (b -> a): none, right, wrong."""
    right = MapPrior(
        t.x + rng.normal(0, PRIOR_SIGMA_XY),
        t.y + rng.normal(0, PRIOR_SIGMA_XY),
        t.theta + rng.normal(0, PRIOR_SIGMA_THETA),
        PRIOR_SIGMA_XY,
        PRIOR_SIGMA_THETA,
    )
    away = rng.uniform(-np.pi, np.pi)
    wrong = MapPrior(
        t.x + 5.0 * np.cos(away),
        t.y + 5.0 * np.sin(away),
        t.theta + rng.choice([-1, 1]) * np.pi / 2,
        PRIOR_SIGMA_XY,
        PRIOR_SIGMA_THETA,
    )
    return dict(zip(PRIOR_VARIANTS, (None, right, wrong), strict=True))


def symmetric_room(seed: int, theta: float):
    """A 10 x 7 m room whose furniture is point-symmetric about its centre, cropped twice (the
    second turned by ``theta``) at 5 cm: two transforms fit equally well (as in
    tests/test_merge_prior.py)."""
    rng = np.random.default_rng(seed)
    centre = np.array([5.0, 3.5, 5.0, 3.5])
    half = []
    for _ in range(6):
        x, y = rng.uniform(1.0, 4.0), rng.uniform(0.8, 6.2)
        a, length = rng.uniform(0, np.pi), rng.uniform(0.5, 1.2)
        half.append((x, y, x + length * np.cos(a), y + length * np.sin(a)))
        half.append((x, y, x + 0.4 * np.cos(a + 1.6), y + 0.4 * np.sin(a + 1.6)))
    half = np.asarray(half)
    walls = np.concatenate(
        [[(0, 0, 10, 0), (10, 0, 10, 7), (10, 7, 0, 7), (0, 7, 0, 0)], half, 2 * centre - half]
    )
    inside = np.stack(np.meshgrid(np.arange(0.3, 10, 0.7), np.arange(0.3, 7, 0.7)), -1)
    size = (11.0, 8.0)
    pa, pb = crop_pose((5.0, 3.5), size, 0.0), crop_pose((5.0, 3.5), size, theta)
    a = render(walls, pa, size, 0.05, inside.reshape(-1, 2))
    b = render(walls, pb, size, 0.05, inside.reshape(-1, 2))
    return a, b, truth(pa, pb)


def prior_cases(trials: int, seed: int, seeds) -> dict[str, list]:
    """The cases of (e) by set: (a, b, true transform or None for a disjoint pair, prior
    transform, right(result) or None, cell)."""
    walls, inside = office()
    rng = np.random.default_rng(seed)
    sim = []
    for r_a, r_b in itertools.combinations_with_replacement(RESOLUTIONS, 2):
        cell = max(1.0 / r_a, 1.0 / r_b)
        for _ in range(trials):
            a, b, t = sim_pair(rng, walls, inside, r_a, r_b)
            sim.append((a, b, t, t, cell))
        for _ in range(max(1, trials // 2)):
            a, b, t = sim_pair(rng, walls, inside, r_a, r_b, overlapping=False)
            sim.append((a, b, None, t, cell))  # the prior: where b truly is, apart from a
    sets = {"sim office crops": sim}
    rooms = [symmetric_room(k, theta) for k in range(4) for theta in (0.7, -2.0)]
    sets["symmetric rooms"] = [(a, b, t, t, 0.05) for a, b, t in rooms]
    if (DATA / "maps").is_dir():
        mapcuts = load_mapcuts()
        real = []
        with tempfile.TemporaryDirectory() as tmp:
            for s in seeds:
                out = Path(tmp) / str(s)
                out.mkdir()
                mapcuts.cut_all(str(DATA), str(out), s)
                cases = json.loads((out / "cases.json").read_text())
                loaded = [(read_map(out / c["a"]), read_map(out / c["b"]), c) for c in cases]
                for i, (a, b, c) in enumerate(loaded):
                    t = Similarity2D(c["x"], c["y"], c["theta"])
                    real.append((a, b, c, t, c["cell"]))
                    # a crop of another building, with the prior of this case's b
                    real.append((a, loaded[(i + 2) % len(loaded)][1], None, t, c["cell"]))
        sets["real map cuts"] = (mapcuts, real)
    return sets


def bench_prior(trials: int, seed: int, seeds) -> None:
    """(e): every case with no prior, a right and a wrong one, interleaved, cache cold."""
    sets = prior_cases(trials, seed, seeds)
    match = pair_method("feature")
    rows = []
    for title, cases in sets.items():
        mapcuts = None
        if isinstance(cases, tuple):
            mapcuts, cases = cases
        stats = {
            v: dict(ok=0, n=0, wrong=0, fm=0, neg=0, refused=0, t=[], t_neg=[])
            for v in PRIOR_VARIANTS
        }
        rng = np.random.default_rng(seed)
        for k, (a, b, t, prior_t, cell) in enumerate(cases):
            priors = priors_of(prior_t, rng)
            for variant in alternate(list(PRIOR_VARIANTS), k):
                cold(True)
                prior = priors[variant]
                res = match(a, b, rng=np.random.default_rng(seed + k), prior=prior)
                st = stats[variant]
                st["t" if t is not None else "t_neg"].append(res.seconds)
                accepted = res.accepted and res.transform is not None
                if prior is not None and accepted:
                    st["refused"] += check_against(res.transform, prior).agrees is False
                if t is None:
                    st["neg"] += 1
                    st["fm"] += accepted
                    continue
                st["n"] += 1
                if not accepted:
                    continue
                if mapcuts is not None:
                    rot, err = mapcuts.error(t, res.transform.as_dict())
                    good = rot <= 0.5 and err <= cell
                else:
                    good = score(res, t, b, cell)[0]
                st["ok"] += good
                st["wrong"] += not good
        for v in PRIOR_VARIANTS:
            st = stats[v]
            rows.append(
                [
                    title,
                    v,
                    f"{st['ok']}/{st['n']}",
                    f"{st['wrong']}/{st['n']}",
                    f"{st['fm']}/{st['neg']}" if st["neg"] else "-",
                    "-" if v == "no prior" else str(st["refused"]),
                    fmt(float(np.median(st["t"]))),
                    fmt(float(np.median(st["t_neg"])) if st["t_neg"] else None),
                    fmt(float(np.mean(st["t"] + st["t_neg"]))),
                ]
            )
    table(
        f"(e) starting poses as a prior, seed {seed}, sim trials {trials}, mapcuts seeds "
        f"{list(seeds)}; prior sigmas {PRIOR_SIGMA_XY} m, {np.degrees(PRIOR_SIGMA_THETA):g} deg",
        [
            "cases",
            "prior",
            "success",
            "accepted but wrong",
            "false merges (disjoint)",
            "accepted against the prior (refused)",
            "median time per overlapping pair (s)",
            "median time per disjoint pair (s)",
            "mean time per pair, all (s)",
        ],
        rows,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4, help="sim trials per resolution pair")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="1 trial, one mapcuts seed, 2 runs")
    ap.add_argument("--only", choices=["sim", "real", "speed", "dense", "prior"], default=None)
    ap.add_argument(
        "--methods",
        default=",".join(METHODS),
        help=f"comma-separated pair methods of (a)-(c), default {','.join(METHODS)}",
    )
    ap.add_argument(
        "--dense-search",
        choices=[*SEARCHES, "both"],
        default=None,
        help="the feature method's dense_search (default: its default); both: side by side",
    )
    ap.add_argument(
        "--detectors",
        default="",
        help="comma-separated detectors for the feature method in (a) and (b), e.g. "
        "kaze,superpoint (rows feature+<detector>, with and without the dense fallback)",
    )
    args = ap.parse_args()
    methods = [m for m in args.methods.split(",") if m]
    detectors = [d for d in args.detectors.split(",") if d]
    trials = 1 if args.quick else args.trials
    runs = 2 if args.quick else 5
    seeds = [args.seed] if args.quick else [args.seed, args.seed + 1, args.seed + 2]
    if args.only in (None, "sim"):
        bench_sim(trials, args.seed, methods, args.dense_search, detectors)
    if args.only in (None, "real"):
        bench_real(seeds, methods, args.dense_search, detectors)
    if args.only in (None, "speed"):
        bench_speed(runs, args.seed, methods, args.dense_search)
    if args.only in (None, "dense"):
        bench_dense(trials, args.seed, seeds, args.dense_search or "both")
    if args.only in (None, "prior"):
        bench_prior(trials, args.seed, seeds)


if __name__ == "__main__":
    main()
