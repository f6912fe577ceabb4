"""loop-closure-robustness: the loop-closure paper's three tables (Corso & Zakhor 2013, Sec. 3.1).

The success rate of the wide-window loop matcher against the error of its initial guess
(sigma_T, sigma_theta and both), on revisit pairs of a simulated ring drive and, when the real
data is present, of the Intel lab log; the protocol is in ``loop_protocol``.
"""

from __future__ import annotations

import functools
import os
from collections import defaultdict
from pathlib import Path

import numpy as np

from fleetslam.scenarios.dataset import cached_drive
from fleetslam.scenarios.experiments.inputs import SCENARIO, rng_for
from fleetslam.scenarios.experiments.loop_protocol import (
    JOINT_LEVELS,
    PAPER_JOINT,
    PAPER_SIGMA_T,
    PAPER_SIGMA_THETA,
    SIGMA_T_LEVELS,
    SIGMA_THETA_LEVELS_DEG,
    loop_pairs,
    success_rates,
)
from fleetslam.scenarios.experiments.report import (
    finish_report,
    md_table,
    median,
    pyplot,
    save_figure,
)
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.logs import read_carmen
from fleetslam.slam.se2 import transform_points

LOOP_DRIVE_S = 120.0  # one and a half laps of the ring: revisits 30 s or more apart
TRIALS_PER_CASE = 10
LOOP_TABLES = ["sigma_t", "sigma_theta", "joint"]


def loop_levels(quick: bool) -> list[tuple[str, int, float, float]]:
    """(table, index, sigma_T m, sigma_theta rad) of the paper's three tables."""
    t = [("sigma_t", i, s, 0.0) for i, s in enumerate(SIGMA_T_LEVELS)]
    th = [
        ("sigma_theta", i, 0.0, float(np.deg2rad(d))) for i, d in enumerate(SIGMA_THETA_LEVELS_DEG)
    ]
    j = [("joint", i, s, float(np.deg2rad(d))) for i, (s, d) in enumerate(JOINT_LEVELS)]
    if quick:
        t, th, j = t[:2], th[:2], j[:1]
    return t + th + j


INTEL = "carmen/intel.gfs.log"  # GMapping-corrected Intel Research Lab log (../shared/data)


def data_dir() -> Path:
    """The shared real-data folder: $FLEETSLAM_DATA, else ../shared/data beside the repo."""
    default = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
    return Path(os.environ.get("FLEETSLAM_DATA", default))


def loop_sources(quick: bool) -> list[str]:
    """The simulated ring drive, and the Intel log when the real data is present here."""
    sources = [f"sim:{SCENARIO}"]
    if not quick and (data_dir() / INTEL).exists():
        sources.append(f"carmen:{INTEL}")
    return sources


def loop_cases(runs: int, quick: bool) -> list[dict]:
    return [
        {
            "source": source,
            "duration": 100.0 if quick else LOOP_DRIVE_S,
            "drive_seed": 0,
            "table": table,
            "level": i,
            "sigma_t": st,
            "sigma_theta": sth,
            "trials": 2 if quick else TRIALS_PER_CASE,
            "run": run,
            "seed": run,
        }
        for source in loop_sources(quick)
        for table, i, st, sth in loop_levels(quick)
        for run in range(runs)
    ]


@functools.lru_cache(maxsize=4)
def loop_test_pairs(source: str, duration: float, drive_seed: int):
    """Revisit pairs (loop_protocol.loop_pairs) from a simulated drive: true poses and
    scans of the car at 2.5 Hz in its map frame."""
    kind, name = source.split(":", 1)
    if kind == "carmen":
        # the corrected poses of a GMapping log stand in for the truth, as in the paper's
        # use of corrected trajectories; every scan is a candidate (the log is ~1 Hz)
        records = read_carmen(data_dir() / name).scans
        stamps = np.array([x.stamp for x in records])
        poses = np.array([x.odom for x in records])
        scans = []
        for x in records:
            ok = np.isfinite(x.ranges) & (x.ranges < 30.0)
            r, a = x.ranges[ok], x.angles[ok]
            scans.append(np.stack([r * np.cos(a), r * np.sin(a)], axis=1))
        return loop_pairs(stamps, poses, scans, rng_for(drive_seed, 11), n_pairs=30)
    if kind != "sim":
        raise FleetslamError(f"unknown loop-closure source {source!r}")
    log = next(iter(cached_drive(name, drive_seed, duration).logs.values()))
    keep = np.arange(0, len(log.stamps), 4)
    poses = log.truth_local()[keep]
    scans = []
    for k in keep:
        r = log.ranges[k].astype(float)
        ok = np.isfinite(r) & (r < log.max_range) & (r > 0.15)
        pts = np.stack([r[ok] * np.cos(log.angles[ok]), r[ok] * np.sin(log.angles[ok])], -1)
        scans.append(transform_points(log.sensor_offset, pts))
    return loop_pairs(log.stamps[keep], poses, scans, rng_for(drive_seed, 11), n_pairs=30)


def loop_run(p: dict) -> dict:
    pairs = loop_test_pairs(p["source"], p["duration"], p["drive_seed"])
    if not pairs:
        raise FleetslamError(f"no revisit pairs in {p['source']} ({p['duration']} s)")
    # success_rates cycles over the pairs from the first; start each run where the previous
    # run stopped, so that the runs together use every pair
    start = (p["run"] * p["trials"]) % len(pairs)
    pairs = pairs[start:] + pairs[:start]
    level = [(p["sigma_t"], p["sigma_theta"])]
    row = success_rates(
        pairs, level, p["trials"], rng_for(p["seed"], 13, LOOP_TABLES.index(p["table"]), p["level"])
    )[0]
    return {
        "pairs": len(pairs),
        "trials": row.trials,
        "successes": int(round(row.success * row.trials)),
        "accepted": int(round(row.accepted * row.trials)),
        "false_accepts": int(round(row.false_accept * row.trials)),
        "median_seconds": row.median_seconds,
    }


def loop_report(pairs, out_dir: Path, quick: bool) -> list[Path]:
    groups = defaultdict(list)
    for p, r in pairs:
        groups[p["source"], p["table"], p["level"]].append(r)
    sources = sorted({p["source"] for p, _ in pairs})
    tables = {
        "sigma_t": ("sigma_T (m)", SIGMA_T_LEVELS, PAPER_SIGMA_T),
        "sigma_theta": ("sigma_theta (deg)", SIGMA_THETA_LEVELS_DEG, PAPER_SIGMA_THETA),
        "joint": (
            "(sigma_T m, sigma_theta deg)",
            [f"({a}, {b})" for a, b in JOINT_LEVELS],
            PAPER_JOINT,
        ),
    }
    sections = [
        "Wide-window loop matcher (slam.loop_matcher) under the protocol of "
        "scenarios/experiments/loop_protocol.py (the paper's section body is lost from the text; "
        "protocol ours): revisit pairs (query scan against an 11-scan submap from another "
        "pass, <= 1 m apart, >= 30 s between) from `sim:loop_qcar` (a simulated drive of the "
        "ring: true poses, 800-beam scans) and, when ../shared/data is present, "
        "`carmen:...intel.gfs.log` (GMapping-corrected poses as reference); initial guess "
        "perturbed by N(0, sigma^2), "
        "success = within 0.2 m and 2 deg. 'accepted' = correct and passed verification; "
        "'false' = passed but wrong. The paper's columns are from its three tables (Corso & "
        "Zakhor 2013, Sec. 3.1), measured on its own backpack data, not on these sources."
    ]
    plt = pyplot()
    fig, axes = plt.subplots(len(sources), 3, figsize=(15, 4 * len(sources)), squeeze=False)
    for row_axes, source in zip(axes, sources, strict=True):
        for ax, (key, (label, levels, paper)) in zip(row_axes, tables.items(), strict=True):
            rows, ours = [], []
            for i, lv in enumerate(levels):
                v = groups.get((source, key, i))
                if not v:
                    continue
                n = sum(x["trials"] for x in v)
                s, a, f = (
                    100.0 * sum(x[k] for x in v) / n
                    for k in ("successes", "accepted", "false_accepts")
                )
                ms = 1e3 * median([x["median_seconds"] for x in v])
                rows.append([lv, n, s, a, f, ms] + [paper[m][i] for m in paper])
                ours.append((i, s, a))
            if not rows:
                continue
            sections.append(
                f"## {source}: success rate against {label}\n\n"
                + md_table(
                    [label, "trials", "ours %", "accepted %", "false %", "ms"]
                    + [f"{m} %" for m in paper],
                    rows,
                )
            )
            x = np.arange(len(levels))
            for m, vals in paper.items():
                ax.plot(x, vals, "--", marker=".", label=f"{m} (paper)")
            ax.plot([o[0] for o in ours], [o[1] for o in ours], "k-o", lw=2, label="ours")
            ax.plot([o[0] for o in ours], [o[2] for o in ours], "k:s", label="ours, accepted")
            ax.set_xticks(x, [str(v) for v in levels], rotation=30)
            ax.set(xlabel=label, ylabel="success rate (%)", ylim=(0, 105), title=source)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    png = save_figure(fig, out_dir, "loop_closure_success.png")
    return finish_report(out_dir, "loop-closure-robustness", sections, pairs, [png])
