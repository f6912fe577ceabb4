"""Real-log multi-robot merging: corrected logs cut into robots, mapped, merged, scored (issue 14).

    .venv/bin/python benchmarks/bench_log_merge.py [--quick] [--out DIR] [--seed N]

Each GMapping-corrected log of the shared data (ACES, MIT CSAIL, Freiburg 079) is cut by
``slam.log_split.split_log`` into 2 and 3 robots (equal numbers of scans; each part shares
``overlap`` seconds with the one before; CSAIL re-stamped at 1 Hz, since its 406 stamps all
read 1.13486e+09 and its data lasts about 424 s, Hess et al. 2016 Table V), so truth.json
gives the true transform between the robots' odometry frames. The parts are replayed at mixed
r and T (20 / 10 / 15 cells per metre, 2.5 / 1.25 / 2 Hz) and merged as ``fleetslam merge``
does (``scenarios.log_merge.replay_logs``), then merged again from the same maps with a right
prior (truth perturbed by N(0, 0.5 m) per axis and N(0, 10 deg), stated with sigma 0.5 m /
10 deg) and a wrong one (truth moved by 5 m and turned by 90 deg, stated with the same sigmas).

Columns: the prior check of each non-reference map (merge.prior: "agrees" with its verified
placement, "refused" when the verified transform contradicts it, "-" when nothing verified
it), merged/total (the reference included), the translation (m, at the map's centre) and
rotation (deg) errors of each non-reference map in order ("-": not merged), success (the
maps within 0.2 m and 1 deg, Hess et al. 2016 Table IV's true-positive rule, reference
included), the merge's wall time and the replays' (sum over the parts; "-" where the maps are
reused), and each part's SLAM ATE (m) against its own reference poses (the corrected log's,
re-based): the truth is the transform between the parts' *start* poses, so a map whose SLAM
drifted from the reference cannot be placed within the rule even by a perfect merger.
``--quick``: only each log's first 300 scans. Timings are on a shared machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from fleetslam.merge.pipeline import merge_files
from fleetslam.merge.prior import MapPrior
from fleetslam.merge.result import Similarity2D
from fleetslam.scenarios.experiments.report import md_table
from fleetslam.scenarios.log_merge import replay_logs, score_against_truth, truth_transforms
from fleetslam.slam.log_split import split_log
from fleetslam.slam.logs import read_log
from fleetslam.slam.se2 import wrap_angle

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
# name -> (file, split options): overlaps of a few percent of each log's duration
LOGS = {
    "aces": ("aces-corrected.log.gz", {"overlap": 150.0}),
    "csail": ("csail-corrected.log.gz", {"overlap": 60.0, "rate": 1.0}),
    "freiburg-079": ("freiburg-079-corrected.log.gz", {"overlap": 40.0}),
}
QUICK_OVERLAP = {"aces": 150.0, "csail": 60.0, "freiburg-079": 20.0}  # first 300 scans
RS = (20.0, 10.0, 15.0)  # cells per metre, robot by robot
TS = (2.5, 1.25, 2.0)  # Hz
PRIOR_SIGMA_XY = 0.5  # m
PRIOR_SIGMA_THETA = np.radians(10.0)
WRONG_OFFSET = (5.0, np.radians(90.0))  # m along the frame's x, rad
HEADER = [
    "log",
    "parts",
    "r",
    "T",
    "prior",
    "prior check",
    "merged/total",
    "trans err m",
    "rot err deg",
    "success",
    "merge s",
    "replay s",
    "slam ATE m",
]


def priors_for(truth: dict[str, Similarity2D], runs, kind: str, rng) -> dict[str, MapPrior]:
    """A prior for every non-reference map (merge names), in the first map's frame: the truth
    perturbed within its sigmas ('right') or moved 5 m and turned 90 deg ('wrong')."""
    priors = {}
    for run in runs[1:]:
        t = truth[run.stem]
        if kind == "right":
            dx, dy = rng.normal(0.0, PRIOR_SIGMA_XY, 2)
            dth = rng.normal(0.0, PRIOR_SIGMA_THETA)
        else:
            step, dth = WRONG_OFFSET
            dx, dy = step * np.cos(t.theta), step * np.sin(t.theta)
        theta = float(wrap_angle(t.theta + dth))
        priors[run.merge_name] = MapPrior(
            t.x + dx, t.y + dy, theta, PRIOR_SIGMA_XY, PRIOR_SIGMA_THETA
        )
    return priors


def errors(scores: dict) -> tuple[str, str]:
    """The non-reference maps' translation (m) and rotation (deg) errors, '/'-joined."""
    maps = [s for s in scores["maps"].values() if not s["reference"]]
    trans = "/".join("-" if not s["merged"] else f"{s['translation_error_m']:.3f}" for s in maps)
    rot = "/".join("-" if not s["merged"] else f"{s['rotation_error_deg']:.2f}" for s in maps)
    return trans, rot


def prior_checks(result) -> str:
    """Per non-reference map: how its placement compares with its prior ('agrees', 'refused'
    when a verified transform contradicts it, '-' when nothing was verified or no prior)."""
    words = {True: "agrees", False: "refused", None: "-"}
    maps = [m for m in result.maps if m.name != result.reference]
    return "/".join("-" if m.prior is None else words[m.prior.agrees] for m in maps)


def slam_ate(run) -> float:
    """ATE RMSE (m) of a replayed part's SLAM trajectory against the reference poses its log
    carries as odometry (a split corrected log), no alignment: both start at the origin."""
    return run.result.log_pose_error(read_log(run.log).scans)


def row(name, parts, kind, result, scores, merge_s, replay_s, ates="-") -> list:
    trans, rot = errors(scores)
    rs = "/".join(f"{r:g}" for r in RS[:parts])
    ts = "/".join(f"{t:g}" for t in TS[:parts])
    merged = f"{scores['merged']}/{scores['total']}"
    success = f"{scores['successes']}/{scores['total']}"
    checks = prior_checks(result) if kind != "none" else "-"
    return [name, parts, rs, ts, kind, checks, merged, trans, rot, success, merge_s, replay_s,
            ates]  # fmt: skip


def bench(name: str, parts: int, work: Path, quick: bool, seed: int) -> list[list]:
    """Split, replay, merge (no prior, right prior, wrong prior) one log into ``parts``."""
    file, options = LOGS[name]
    options = dict(options)
    if quick:
        options.update(max_scans=300, overlap=QUICK_OVERLAP[name])
    split = split_log(DATA / "carmen" / file, parts, work / "split", **options)
    res = replay_logs(
        [p.path for p in split.parts],
        work / "out",
        r=list(RS[:parts]),
        T=list(TS[:parts]),
        merge=True,
        truth=split.truth,
    )
    replay_s = sum(run.seconds for run in res.logs)
    ates = "/".join(f"{slam_ate(run):.3f}" for run in res.logs)
    rows = [row(name, parts, "none", res.merge, res.scores, res.merge_seconds, replay_s, ates)]
    truth = truth_transforms(split.truth, [run.stem for run in res.logs])
    maps = [run.folder / "map.yaml" for run in res.logs]
    rng = np.random.default_rng(seed)
    for kind in ("right", "wrong"):
        start = time.perf_counter()
        priors = priors_for(truth, res.logs, kind, rng)
        result = merge_files(maps, work / f"merge-{kind}", priors=priors)
        seconds = time.perf_counter() - start
        scores = score_against_truth(result, truth, res.logs)
        rows.append(row(name, parts, kind, result, scores, seconds, None))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only each log's first 300 scans")
    ap.add_argument("--out", type=Path, default=None, help="keep the folders here")
    ap.add_argument("--seed", type=int, default=0, help="seed of the right priors' noise")
    args = ap.parse_args()
    if not DATA.is_dir():
        raise SystemExit(f"the shared data is not at {DATA}")
    rows, start = [], time.perf_counter()
    print(md_table(HEADER, []), flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-log-merge-") as tmp:
        root = args.out or Path(tmp)
        for name in LOGS:
            for parts in (2, 3):
                new = bench(name, parts, root / f"{name}-{parts}", args.quick, args.seed)
                print("\n".join(md_table(HEADER, new).splitlines()[2:]), flush=True)
                rows += new
    print(f"\n{'quick' if args.quick else 'full'} run: {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
