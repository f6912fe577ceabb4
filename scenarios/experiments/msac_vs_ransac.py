"""msac-vs-ransac: the two tables of the feature-based merging paper (Sunil et al. 2023).

Two windows of a floor plan at resolutions ra and rb, matched by the feature method with MSAC
and with RANSAC, without and with ICP refinement: time, inliers, errors, acceptance index.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.methods import pair_method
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

RES_PAIRS = [(25, 25), (20, 20), (10, 10), (25, 20), (25, 10), (20, 10)]
# Sunil et al. 2023 (Sensors 23, 3114): of both tables only one or two numbers per row survive.
PAPER_MSAC_FIRST = {
    (25, 25): 33,
    (20, 20): 35,
    (10, 10): 21,
    (25, 20): 28,
    (25, 10): 25,
    (20, 10): 22,
}
PAPER_MSAC_SECOND = {(25, 25): (33, 28), (20, 10): (22, 19)}


def msac_cases(runs: int, quick: bool) -> list[dict]:
    res = [(20, 20), (20, 10)] if quick else RES_PAIRS
    return [
        {
            "floorplan": "office",
            "overlap": 0.8,
            "ra": ra,
            "rb": rb,
            "estimator": e,
            "refine": refine,
            "run": run,
            "seed": run,
        }
        for ra, rb in res
        for refine in (False, True)
        for e in ("msac", "ransac")
        for run in range(runs)
    ]


def msac_run(p: dict) -> dict:
    """Two windows of the floor plan at ra and rb cells/m (the pair drawn from the run's seed, the
    same for both estimators), matched by the feature method with the estimator, with or
    without its ICP refinement (which would polish either estimate into the same one)."""
    (a, b), (_, truth) = window_maps(
        p["floorplan"], [1.0 / p["ra"], 1.0 / p["rb"]], p["overlap"], rng_for(p["seed"], 1)
    )
    pair = pair_method("feature")(
        a, b, estimator=p["estimator"], refine=p["refine"], rng=rng_for(p["seed"], 2)
    )
    err = transform_error(pair.transform, truth, b) if pair.transform is not None else None
    rot = None if err is None else err.rotation_deg
    trans = None if err is None else err.translation_m
    return {
        "seconds": pair.seconds,
        "t_estimation_s": pair.t_estimation,
        "matches": pair.matches,
        "inliers": pair.inliers,
        "acceptance_index": pair.acceptance_index,
        "accepted": pair.accepted,
        "rotation_error_deg": rot,
        "translation_error_m": trans,
        "correct": success(rot, trans),
    }


def msac_report(pairs, out_dir: Path, quick: bool) -> list[Path]:
    groups = defaultdict(list)
    for p, r in pairs:
        groups[p["refine"], p["ra"], p["rb"], p["estimator"]].append(r)
    head = ["ra", "rb"]
    for e in ("MSAC", "RANSAC"):
        head += [
            f"{e} time (s)",
            f"{e} est. (ms)",
            f"{e} inliers",
            f"{e} rot (deg)",
            f"{e} trans (m)",
            f"{e} omega",
            f"{e} correct",
        ]
    head += ["paper table 1 value", "paper table 2 values"]
    tables = {}
    for refine in (False, True):
        table = []
        for ra, rb in RES_PAIRS:
            if (refine, ra, rb, "msac") not in groups:
                continue
            row = [ra, rb]
            for e in ("msac", "ransac"):
                v = groups.get((refine, ra, rb, e), [])
                row += [
                    median([x["seconds"] for x in v]),
                    1e3 * median([x["t_estimation_s"] for x in v]),
                    mean([x["inliers"] for x in v]),
                    mean([x["rotation_error_deg"] for x in v]),
                    mean([x["translation_error_m"] for x in v]),
                    mean([x["acceptance_index"] for x in v]),
                    f"{sum(x['correct'] for x in v)}/{len(v)}",
                ]
            row += [
                PAPER_MSAC_FIRST.get((ra, rb), "-"),
                " / ".join(map(str, PAPER_MSAC_SECOND.get((ra, rb), ()))) or "-",
            ]
            table.append(row)
        tables[refine] = table
    table = tables[False]
    runs = max(len(v) for v in groups.values())
    sections = [
        f"Windows of the `office` floor plan (60 % of its extent, 80 % overlap, the second "
        f"turned by a random angle) at ra and rb cells/m; {runs} run(s) per pair, the same "
        "pair for both estimators in a run. Feature method (KAZE + SIFT, rigid model, "
        "verification), without and with its ICP refinement. Time: median wall clock of the "
        "whole pair method; est.: median time of the estimation step (consensus, then ICP "
        "when on, and verification of each hypothesis); inliers, errors "
        "(translation at the source map's centre) and acceptance index omega: means; correct: "
        "within 2 deg and 0.2 m.",
        "## MSAC vs RANSAC, raw consensus estimate (no ICP refinement)\n\n"
        + md_table(head, tables[False]),
        "## MSAC vs RANSAC, with ICP refinement (the pipeline's default)\n\n"
        + md_table(head, tables[True]),
        "The paper's two tables (wall-clock time, |inliers|, rotation, translation; acceptance "
        "index, |inliers|, rotation, translation for MSAC and RANSAC) lost almost all cells in "
        "the text extraction. Per resolution pair one number survives in the first table (33, "
        "35, 21, 28, 25, 22 for the rows in order) and two in the second for (25, 25): 33, 28 "
        "and (20, 10): 22, 19; which columns they belong to cannot be recovered (their order "
        "suggests MSAC and RANSAC |inliers|), so they are shown as they are, not compared.",
    ]
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    labels = [f"({r[0]},{r[1]})" for r in table]
    x = np.arange(len(table))
    panels = [(0, "wall-clock time (s)"), (2, "|inliers|"), (3, "rotation error (deg)")]
    for k, e in enumerate(("msac", "ransac")):
        for ax, (col, _) in zip(axes, panels, strict=True):
            ax.bar(x + 0.4 * k, [row[2 + 7 * k + col] for row in table], 0.4, label=e.upper())
    for ax, (_, yl) in zip(axes, panels, strict=True):
        ax.set_xticks(x + 0.2, labels)
        ax.set(xlabel="(ra, rb) cells/m", ylabel=yl, title="raw consensus (no ICP)")
        ax.legend()
    png = save_figure(fig, out_dir, "msac_vs_ransac.png")
    return finish_report(out_dir, "msac-vs-ransac", sections, pairs, [png])
