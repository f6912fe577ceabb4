"""detectors: the cooperative SLAM paper's Figs. 3-7 (Sunil et al. 2022).

KAZE, AKAZE, SIFT, ORB and, when torch is installed, SuperPoint (merge.superpoint, trained on
the simulator's floor plans; the image-stitching paper's detector), each with its own
descriptor, and KAZE + SIFT (the merger's default), matching a moving map M{r,T} (turned and
shifted by a known transform) against the fixed map M{20, 2.5}: detectability, inlier
precision and cardinality, rotation RMSE and average time, over the change in resolution and
in scan rate.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from fleetslam.merge.evaluation import (
    inlier_precision,
    pipeline_seconds,
    rotation_rmse_deg,
    transform_error,
)
from fleetslam.merge.methods import pair_method
from fleetslam.scenarios.dataset import RS, TS
from fleetslam.scenarios.experiments.inputs import (
    DRIVE_S,
    SCENARIO,
    map_to_truth,
    rng_for,
    slam_map,
)
from fleetslam.scenarios.experiments.map_pairs import turned_copy
from fleetslam.scenarios.experiments.report import (
    finish_report,
    md_table,
    mean,
    pyplot,
    save_figure,
    write_csv,
)

# (detector, descriptor): each detector with its own descriptor as in the paper's figures, and
# KAZE + SIFT, the feature merger's default (the feature-based merging paper's pairing)
# and SuperPoint keypoints described by SIFT (its own descriptor is the weaker half, measured)
FEATURES = [
    ("kaze", "kaze"),
    ("kaze", "sift"),
    ("akaze", "akaze"),
    ("sift", "sift"),
    ("orb", "orb"),
    ("superpoint", "superpoint"),
    ("superpoint", "sift"),
]
MODELS = ["rigid", "similarity"]
REF = (20.0, 2.5)  # the fixed map: the paper matches the maps against those of T ~ 2.5 Hz
SURF_NOTE = (
    "SURF is patented/non-free: it lives in opencv-contrib's `xfeatures2d` built with "
    "OPENCV_ENABLE_NONFREE, and no OpenCV build on PyPI (opencv-python, -headless, -contrib) "
    "ships it, so it is absent here; the paper's SURF curves have no counterpart."
)

SUPERPOINT_NOTE = (
    "SuperPoint: the shipped weights (merge/weights/superpoint_maps.npz, `fleetslam "
    "train-features --minutes 6 --seed 0`), trained on every sim floor plan (the loop plan of "
    "these maps among them) and on SLAM maps of other drives; it is run only when torch (the "
    "`learned` extra) is installed. KAZE+SIFT is the feature merger's default pairing."
)


def available_features() -> list[tuple[str, str]]:
    """FEATURES without superpoint when torch is absent (the learned extra is optional)."""
    import importlib.util

    has_torch = importlib.util.find_spec("torch") is not None
    return [f for f in FEATURES if f[0] != "superpoint" or has_torch]


def feature_label(detector: str, descriptor: str) -> str:
    """ "kaze" for a detector with its own descriptor, "kaze+sift" otherwise."""
    return detector if descriptor == detector else f"{detector}+{descriptor}"


def detector_cases(runs: int, quick: bool) -> list[dict]:
    quick_set = [("akaze", "akaze"), ("orb", "orb")]
    dets, duration = (quick_set, 15.0) if quick else (available_features(), DRIVE_S)
    levels = [("resolution", r, REF[1]) for r in ([10] if quick else RS)]
    levels += [("scan-rate", REF[0], T) for T in ([1.25] if quick else TS[1:])]
    return [
        {
            "scenario": SCENARIO,
            "duration": duration,
            "drive_seed": 0,
            "detector": d,
            "descriptor": desc,
            "model": m,
            "variation": v,
            "r": r,
            "T": T,
            "run": run,
            "seed": run,
        }
        for v, r, T in levels
        for d, desc in dets
        for m in MODELS
        for run in range(runs)
    ]


def detector_run(p: dict) -> dict:
    """Fixed map M{20, 2.5}; moving map M{r, T} turned by a random angle and shifted (the run's
    seed draws both, and seeds MSAC); feature method with the detector's own descriptor and no
    ICP refinement (the paper's detect, describe, match, MSAC)."""
    fixed, _, _, _, frame_f = slam_map(p["scenario"], p["drive_seed"], p["duration"], *REF)
    moving, _, _, _, frame_m = slam_map(
        p["scenario"], p["drive_seed"], p["duration"], p["r"], p["T"]
    )
    rng = rng_for(p["seed"], 7)
    theta = float(rng.uniform(-np.pi, np.pi))
    copy, to_moving = turned_copy(moving, theta, rng.uniform(-1.0, 1.0, 2))
    # both maps are of one drive: moving -> fixed through the true start frame, each SLAM
    # map's own small offset from it fitted on its trajectory (not the identity)
    moving_to_fixed = map_to_truth(frame_f).inverse().compose(map_to_truth(frame_m))
    truth = moving_to_fixed.compose(to_moving)
    theta = truth.theta
    pair = pair_method("feature")(
        fixed,
        copy,
        detector=p["detector"],
        descriptor=p.get("descriptor", p["detector"]),
        estimator="msac",
        model=p["model"],
        refine=False,  # the paper's pipeline ends at MSAC; ICP would hide the detectors
        rng=rng,
    )
    err = transform_error(pair.transform, truth, copy) if pair.transform is not None else None
    return {
        "keypoints_fixed": pair.keypoints_a,
        "keypoints_moving": pair.keypoints_b,
        "matches": pair.matches,
        "inliers": pair.inliers,
        "precision": inlier_precision(min(pair.inliers, pair.matches), pair.matches),
        "accepted": pair.accepted,
        "theta_true": theta,
        "theta_est": None if pair.transform is None else pair.transform.theta,
        "rotation_error_deg": None if err is None else err.rotation_deg,
        "translation_error_m": None if err is None else err.translation_m,
        "time_s": pipeline_seconds(pair),
    }


def detector_report(pairs, out_dir: Path, quick: bool) -> list[Path]:
    groups = defaultdict(list)
    for p, r in pairs:
        level = p["r"] if p["variation"] == "resolution" else p["T"]
        label = feature_label(p["detector"], p.get("descriptor", p["detector"]))
        groups[p["variation"], level, label, p["model"]].append(r)
    summary = []
    for (variation, level, det, model), v in sorted(groups.items()):
        est = [x for x in v if x["theta_est"] is not None]
        rmse = (
            rotation_rmse_deg([x["theta_est"] - x["theta_true"] for x in est], 0.0)
            if est
            else float("nan")
        )
        summary.append(
            {
                "variation": variation,
                "level": level,
                "detector": det,
                "model": model,
                "runs": len(v),
                "keypoints": mean([x["keypoints_moving"] for x in v]),
                "precision": mean([x["precision"] for x in v]),
                "inliers": mean([x["inliers"] for x in v]),
                "rotation_rmse_deg": rmse,
                "estimated": len(est),
                "accepted": sum(x["accepted"] for x in v),
                "avg_time_s": mean([x["time_s"] for x in v]),
            }
        )
    summary_csv = write_csv(summary, out_dir, "summary.csv")
    sections = [
        "Fixed map M{20, 2.5}; moving maps M{r, 2.5} (change in resolution) and M{20, T} "
        "(change in scan rate) of the same drive, each Monte Carlo run turning the moving map "
        "by a random angle in [-180, 180) deg and shifting it by up to 1 m (100 % overlap, as "
        "in the paper's Fig. 6), MSAC with 1000 trials and 99 % confidence, no ICP "
        "refinement. Rigid: the scale "
        "is known from the resolutions (lambda = r_source / r_target); similarity: lambda is "
        "estimated. Rotation RMSE (eq. 3) is over the runs that returned a transform.",
        SURF_NOTE,
        SUPERPOINT_NOTE,
        "The paper's Figs. 3-7 are plots whose values are not in the extracted text. Its "
        "findings as stated: ORB finds the most keypoints and SIFT the fewest (Fig. 3); KAZE "
        "has the lowest rotation error but is the slowest; SURF and ORB are the fastest, SURF "
        "with the better error (Fig. 6).",
    ]
    for variation in ("resolution", "scan-rate"):
        rows = [s for s in summary if s["variation"] == variation]
        if not rows:
            continue
        sections.append(
            f"## Change in {variation}\n\n"
            + md_table(
                [
                    "level",
                    "detector",
                    "model",
                    "runs",
                    "keypoints",
                    "precision",
                    "|inliers|",
                    "rot RMSE (deg)",
                    "estimated",
                    "accepted",
                    "avg time (s)",
                ],
                [
                    [
                        s["level"],
                        s["detector"],
                        s["model"],
                        s["runs"],
                        s["keypoints"],
                        s["precision"],
                        s["inliers"],
                        s["rotation_rmse_deg"],
                        s["estimated"],
                        s["accepted"],
                        s["avg_time_s"],
                    ]
                    for s in rows
                ],
            )
        )
    plt = pyplot()
    figures = []

    def curve(ax, variation, model, key, ylabel):
        for det in sorted({s["detector"] for s in summary}):
            rows = sorted(
                (
                    s
                    for s in summary
                    if s["variation"] == variation
                    and s["detector"] == det
                    and (model is None or s["model"] == model)
                ),
                key=lambda s: s["level"],
            )
            if model is None:
                rows = [s for s in rows if s["model"] == "rigid"]
            ax.plot([s["level"] for s in rows], [s[key] for s in rows], "o-", label=det.upper())
        ax.set(xlabel="r (cells/m)" if variation == "resolution" else "T (Hz)", ylabel=ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)

    spec = [
        ("fig3_detectability", [("resolution", None, "keypoints", "#keypoints")]),
        (
            "fig4_inlier_precision",
            [("resolution", m, "precision", f"precision ({m})") for m in MODELS],
        ),
        (
            "fig5_inlier_cardinality",
            [("resolution", m, "inliers", f"|inliers| ({m})") for m in MODELS],
        ),
        (
            "fig6_rmse_time_resolution",
            [
                ("resolution", "rigid", "rotation_rmse_deg", "rotation RMSE (deg)"),
                ("resolution", "rigid", "avg_time_s", "average time (s)"),
            ],
        ),
        (
            "fig7_rmse_time_scan_rate",
            [
                ("scan-rate", "rigid", "rotation_rmse_deg", "rotation RMSE (deg)"),
                ("scan-rate", "rigid", "avg_time_s", "average time (s)"),
            ],
        ),
    ]
    for name, panels in spec:
        fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
        for ax, (variation, model, key, ylabel) in zip(axes[0], panels, strict=True):
            curve(ax, variation, model, key, ylabel)
        fig.suptitle(name.replace("_", " "))
        figures.append(save_figure(fig, out_dir, f"{name}.png"))
    files = finish_report(
        out_dir,
        "detectors: KAZE, KAZE+SIFT, AKAZE, SIFT, ORB, SuperPoint on M{r,T}",
        sections,
        pairs,
        figures,
    )
    return files + [summary_csv]
