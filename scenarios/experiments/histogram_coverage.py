"""histogram-coverage: the histogram paper's Tables I-II (pixel coverage of each source).

The floor plan's ground-truth raster as the base map and the car's SLAM map M{r, 2.5}, turned
by a small known angle, as the source: the histogram method registers them, and the occupied
pixels unique to each and overlapping are counted with its and with the true transform.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from fleetslam.merge.evaluation import pixel_coverage, transform_error
from fleetslam.merge.methods import pair_method
from fleetslam.merge.result import Similarity2D
from fleetslam.scenarios.experiments.inputs import (
    DRIVE_S,
    SCENARIO,
    map_to_truth,
    rng_for,
    slam_map,
)
from fleetslam.scenarios.experiments.map_pairs import grid_from_raster, turned_copy
from fleetslam.scenarios.experiments.report import (
    finish_report,
    md_table,
    mean,
    median,
    pyplot,
    save_figure,
)
from fleetslam.sim.occupancy import free_space_mask, rasterize

PAPER_COVERAGE = {
    "exp1": {
        "visual only": (4250, 2.3),
        "lidar only": (10166, 5.5),
        "overlap": (169804, 92.2),
        "total": 184220,
    },
    "exp2": {
        "visual only": (40640, 9.0),
        "lidar only": (94241, 21.0),
        "overlap": (314396, 70.0),
        "total": 449277,
    },
}


def coverage_cases(runs: int, quick: bool) -> list[dict]:
    rs, duration = ([10], 15.0) if quick else ([10, 20], DRIVE_S)
    return [
        {
            "scenario": SCENARIO,
            "duration": duration,
            "drive_seed": 0,
            "r": r,
            "T": 2.5,
            "run": run,
            "seed": run,
        }
        for r in rs
        for run in range(runs)
    ]


def coverage_run(p: dict) -> dict:
    """Base map: the floor plan's ground-truth raster at 1/r with the free space reachable from
    the car's start; source map: the car's SLAM map M{r, 2.5}, turned by an angle in
    [-20, 20] deg. Histogram method, then pixel coverage with its and with the true
    transform."""
    slam, _, start, walls, frame = slam_map(
        p["scenario"], p["drive_seed"], p["duration"], p["r"], p["T"]
    )
    res = 1.0 / p["r"]
    occ, origin = rasterize(walls, res)
    base = grid_from_raster(occ, free_space_mask(occ, res, origin, tuple(start[:2])), res, origin)
    rng = rng_for(p["seed"], 3)
    copy, to_slam = turned_copy(slam, float(np.deg2rad(rng.uniform(-20.0, 20.0))))
    truth = Similarity2D(*start, 1.0).compose(map_to_truth(frame)).compose(to_slam)
    pair = pair_method("histogram")(base, copy, rng=rng)
    out = {"accepted": pair.accepted, "seconds": pair.seconds}
    err = transform_error(pair.transform, truth, copy) if pair.transform is not None else None
    out["rotation_error_deg"] = None if err is None else err.rotation_deg
    out["translation_error_m"] = None if err is None else err.translation_m
    for label, t, tol in (
        ("true_t0", truth, 0),
        ("true_t1", truth, 1),
        ("est_t1", pair.transform, 1),
    ):
        c = pixel_coverage(base, copy, t, tolerance=tol) if t is not None else None
        for k in ("only_a", "only_b", "overlap", "total"):
            out[f"{label}_{k}"] = None if c is None else getattr(c, k)
    return out


def coverage_report(pairs, out_dir: Path, quick: bool) -> list[Path]:
    groups = defaultdict(list)
    for p, r in pairs:
        groups[p["r"]].append(r)
    rows_md = []
    for exp, v in PAPER_COVERAGE.items():
        rows_md.append(
            [
                f"paper {exp} (visual / LiDAR SLAM)",
                v["visual only"][0],
                f"{v['visual only'][1]} %",
                v["lidar only"][0],
                f"{v['lidar only'][1]} %",
                v["overlap"][0],
                f"{v['overlap'][1]} %",
                v["total"],
            ]
        )
    for r, v in sorted(groups.items()):
        for label, what in (
            ("true_t0", "true transform, exact pixels"),
            ("true_t1", "true transform, 1 px tolerance"),
            ("est_t1", "histogram method's transform, 1 px tolerance"),
        ):
            tot = mean([x[f"{label}_total"] for x in v])
            vals = [mean([x[f"{label}_{k}"] for x in v]) for k in ("only_a", "only_b", "overlap")]
            pct = [f"{100 * q / tot:.1f} %" if tot else "-" for q in vals]
            rows_md.append(
                [f"ours r={r:g}: {what}", vals[0], pct[0], vals[1], pct[1], vals[2], pct[2], tot]
            )
    acc = {r: f"{sum(x['accepted'] for x in v)}/{len(v)}" for r, v in groups.items()}
    err = {
        r: (
            median([x["rotation_error_deg"] for x in v]),
            median([x["translation_error_m"] for x in v]),
        )
        for r, v in groups.items()
    }
    sections = [
        "The paper fuses a visual SLAM map (M_b) and a LiDAR SLAM map (M_s) of the same rooms and "
        "counts occupied pixels unique to each and overlapping. Ours: base = the floor plan's "
        "ground-truth raster (walls + free space), source = the QCar's SLAM map M{r, 2.5} "
        "turned by up to 20 deg; 'only base' plays the paper's visual-only column and 'only "
        "SLAM' the LiDAR-only one. Means over runs.",
        "## Pixel coverage (Tables I-II)\n\n"
        + md_table(
            ["source", "only base/visual", "%", "only SLAM/LiDAR", "%", "overlap", "%", "total"],
            rows_md,
        ),
        "## Histogram method registration\n\n"
        + md_table(
            ["r", "accepted", "median rot err (deg)", "median trans err (m)"],
            [[r, acc[r], *err[r]] for r in sorted(groups)],
        ),
    ]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    labels, fr = [], []
    for exp, v in PAPER_COVERAGE.items():
        labels.append(f"paper {exp}")
        fr.append([v["visual only"][1], v["lidar only"][1], v["overlap"][1]])
    for r, v in sorted(groups.items()):
        for label in ("true_t1", "est_t1"):
            tot = mean([x[f"{label}_total"] for x in v])
            vals = [mean([x[f"{label}_{k}"] for x in v]) for k in ("only_a", "only_b", "overlap")]
            labels.append(f"r={r:g} {label}")
            fr.append([100 * q / tot if tot else 0.0 for q in vals])
    fr = np.nan_to_num(np.array(fr, float))
    left = np.zeros(len(labels))
    for k, name in enumerate(("only base / visual", "only SLAM / LiDAR", "overlap")):
        ax.barh(labels, fr[:, k], left=left, label=name)
        left += fr[:, k]
    ax.set(xlabel="% of occupied pixels")
    ax.legend(fontsize=8)
    png = save_figure(fig, out_dir, "pixel_coverage.png")
    return finish_report(out_dir, "histogram-coverage", sections, pairs, [png])
