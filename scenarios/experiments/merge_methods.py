"""merge-methods: feature, histogram, graph and baseline merging compared (ours; no paper
reports this comparison).

Three windows of a floor plan in a row, over overlap, resolution ratio and turn: how often each
method places both maps within 2 deg and 0.2 m, and how often it places one wrongly.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.pipeline import merge_maps
from fleetslam.scenarios.experiments.inputs import rng_for
from fleetslam.scenarios.experiments.map_pairs import window_maps
from fleetslam.scenarios.experiments.report import (
    finish_report,
    md_table,
    mean,
    median,
    pyplot,
    save_figure,
    success,
)

METHODS = {  # name -> (pair method, topology, fusion)
    "feature": ("feature", "star", "bayes"),
    "histogram": ("histogram", "star", "bayes"),
    "graph": ("feature", "graph", "bayes"),
    "baseline": ("baseline", "star", "max"),
}
OVERLAPS = [0.9, 0.7, 0.5, 0.3]
RATIOS = [1, 2]
BASE_RESOLUTION = 0.05  # m/cell of the first (reference) window


TURNS_DEG = [10, 180]  # windows turned by up to this much: small (histogram's case) or any


def merge_cases(runs: int, quick: bool) -> list[dict]:
    overlaps, ratios, turns = ([0.7], [1], [180]) if quick else (OVERLAPS, RATIOS, TURNS_DEG)
    return [
        {
            "floorplan": "office",
            "method": m,
            "overlap": ov,
            "ratio": q,
            "max_turn_deg": turn,
            "run": run,
            "seed": run,
        }
        for m in METHODS
        for turn in turns
        for ov in overlaps
        for q in ratios
        for run in range(runs)
    ]


def merge_run(p: dict) -> dict:
    """Three windows in a row (neighbours share ``overlap``), the middle one at ``ratio`` times
    the cell size, the 2nd and 3rd turned by up to ``max_turn_deg``; merged into the first
    one's frame; each placement scored on the truth."""
    res = [BASE_RESOLUTION, BASE_RESOLUTION * p["ratio"], BASE_RESOLUTION]
    maps, truths = window_maps(
        p["floorplan"],
        res,
        p["overlap"],
        rng_for(p["seed"], 5),
        max_turn=float(np.deg2rad(p["max_turn_deg"])),
    )
    method, topology, fusion = METHODS[p["method"]]
    t0 = time.perf_counter()
    result = merge_maps(
        maps,
        ["a", "b", "c"],
        method=method,
        topology=topology,
        fusion=fusion,
        rng=rng_for(p["seed"], 6),
    )
    seconds = time.perf_counter() - t0
    placed = correct = false = 0
    rot, trans = [], []
    for k, name in ((1, "b"), (2, "c")):
        place = result.placement(name)
        if not place.merged or place.transform is None:
            continue
        placed += 1
        e = transform_error(place.transform, truths[k], maps[k])
        rot.append(e.rotation_deg)
        trans.append(e.translation_m)
        ok = success(e.rotation_deg, e.translation_m)
        correct += ok
        false += not ok
    return {
        "placed": placed,
        "correct": correct,
        "false_merges": false,
        "success": correct == 2,
        "max_rotation_error_deg": max(rot) if rot else None,
        "max_translation_error_m": max(trans) if trans else None,
        "seconds": seconds,
    }


def merge_report(pairs, out_dir: Path, quick: bool) -> list[Path]:
    groups = defaultdict(list)
    for p, r in pairs:
        groups[p["method"], p["max_turn_deg"], p["overlap"], p["ratio"]].append(r)
    rows = []
    order = sorted(groups, key=lambda k: (list(METHODS).index(k[0]), k[1], -k[2], k[3]))
    for m, turn, ov, q in order:
        v = groups[m, turn, ov, q]
        rows.append(
            [
                m,
                turn,
                ov,
                q,
                len(v),
                100.0 * mean([x["success"] for x in v]),
                f"{sum(x['correct'] for x in v)}/{2 * len(v)}",
                f"{sum(x['false_merges'] for x in v)}/{2 * len(v)}",
                median([x["max_rotation_error_deg"] for x in v]),
                median([x["max_translation_error_m"] for x in v]),
                median([x["seconds"] for x in v]),
            ]
        )
    sections = [
        "Three windows of the `office` floor plan in a row (each 60 % of the plan's extent, "
        "neighbours sharing the overlap fraction, the 2nd and 3rd turned by a random angle of "
        "up to `turn` degrees), the middle one at `ratio` times the reference cell size of "
        "0.05 m; free space is the flood fill from the route inside each window. feature = "
        "KAZE + SIFT + MSAC with verification, star placement; histogram = the histogram "
        "paper's Algorithm 1 (it assumes equal scale and complete maps, so ratio 2 and partial "
        "windows are off its assumptions); graph = matching topology graph + maximum spanning "
        "tree over feature pairs (image-stitching paper); baseline = AKAZE + RANSAC + max "
        "compositing (m-explore map_merge). Success = both maps placed within 2 deg and 0.2 m; "
        "a false merge = a map placed outside those limits. Errors: medians over runs of the "
        "larger of the two maps' errors, over the runs that placed a map.",
        "## Merge methods\n\n"
        + md_table(
            [
                "method",
                "turn (deg)",
                "overlap",
                "ratio",
                "runs",
                "success %",
                "correct maps",
                "false merges",
                "median max rot err (deg)",
                "median max trans err (m)",
                "median time (s)",
            ],
            rows,
        ),
        "No paper reports this comparison; it is ours.",
    ]
    plt = pyplot()
    panels = sorted({(k[1], k[3]) for k in groups})
    fig, axes = plt.subplots(2, len(panels), figsize=(4.5 * len(panels), 7), squeeze=False)
    for c, (turn, q) in enumerate(panels):
        for m in METHODS:
            ovs = sorted({k[2] for k in groups if k[0] == m and k[1] == turn and k[3] == q})
            if not ovs:
                continue
            v = [groups[m, turn, ov, q] for ov in ovs]
            axes[0, c].plot(
                ovs, [100.0 * mean([x["success"] for x in g]) for g in v], "o-", label=m
            )
            axes[1, c].plot(
                ovs, [mean([x["false_merges"] for x in g]) / 2 for g in v], "o-", label=m
            )
        axes[0, c].set(
            title=f"turn <= {turn} deg, resolution ratio {q}",
            xlabel="overlap fraction",
            ylabel="success rate (%)",
            ylim=(-5, 105),
        )
        axes[1, c].set(xlabel="overlap fraction", ylabel="false merges per map", ylim=(-0.05, 1.05))
        for ax in axes[:, c]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    png = save_figure(fig, out_dir, "merge_methods.png")
    return finish_report(out_dir, "merge-methods", sections, pairs, [png])
