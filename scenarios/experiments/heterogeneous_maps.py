"""heterogeneous-maps: the cooperative SLAM paper's Table I and Fig. 1 (Sunil et al. 2022).

One fresh GridSlam per (r, T) on one stored drive of the ring corridor: Ns (scans used), the
map size m x n, computation time, ATE, IoU, wall precision and failures of each M{r,T}.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict
from pathlib import Path

from fleetslam.scenarios.dataset import FAIL_ATE_M, FAIL_PRECISION, RS, TS
from fleetslam.scenarios.experiments.inputs import DRIVE_S, SCENARIO, slam_map
from fleetslam.scenarios.experiments.report import (
    finish_report,
    md_table,
    median,
    pyplot,
    save_figure,
)

# Sunil et al. 2022, Table I as extracted: Ns and m x n for T ~ 2.5, 2, 1.66 Hz (the T = 1.25
# column, and the values of Fig. 1 (Ct), are not in the text). r = 8 at 1.66 Hz is "NA".
PAPER_NS = {2.5: 204, 2.0: 164, 1.66: 136}
PAPER_SIZE = {
    8: "248 x 272",
    10: "310 x 340",
    12: "372 x 408",
    14: "434 x 476",
    16: "496 x 544",
    18: "558 x 612",
    20: "620 x 680",
}


def hetero_cases(runs: int, quick: bool) -> list[dict]:
    rs, Ts, duration = ([8, 20], [2.5, 1.25], 15.0) if quick else (RS, TS, DRIVE_S)
    return [
        {"scenario": SCENARIO, "duration": duration, "seed": run, "run": run, "r": r, "T": T}
        for run in range(runs)
        for r in rs
        for T in Ts
    ]


def hetero_run(p: dict) -> dict:
    row = slam_map(p["scenario"], p["seed"], p["duration"], p["r"], p["T"])[1]
    out = asdict(row)
    out.pop("robot"), out.pop("r"), out.pop("T")
    return out


def hetero_report(pairs, out_dir: Path, quick: bool) -> list[Path]:
    by = defaultdict(list)
    for p, r in pairs:
        by[p["r"], p["T"]].append(r)
    rs = sorted({k[0] for k in by})
    Ts = sorted({k[1] for k in by}, reverse=True)
    runs = max(len(v) for v in by.values())
    t1 = []
    for r in rs:
        row = [r]
        for T in Ts:
            v = by.get((r, T), [])
            ns = median([x["scans_used"] for x in v])
            size = f"{int(median([x['rows'] for x in v]))} x {int(median([x['cols'] for x in v]))}"
            paper_ns = "NA" if (r == 8 and T == 1.66) else PAPER_NS.get(T, "not in text")
            row += [int(ns), size, paper_ns, PAPER_SIZE.get(r, "-") if T in PAPER_NS else "-"]
        t1.append(row)
    head1 = ["r (cells/m)"]
    for T in Ts:
        head1 += [f"Ns T={T:g}", f"m x n T={T:g}", "paper Ns", "paper m x n"]
    metrics = []
    for r in rs:
        for T in Ts:
            v = by.get((r, T), [])
            metrics.append(
                [
                    r,
                    T,
                    median([x["ct_s"] for x in v]),
                    median([x["cpu_s"] for x in v]),
                    median([x["ate_m"] for x in v]),
                    median([x["map_iou"] for x in v]),
                    median([x["precision"] for x in v]),
                    f"{sum(x['failed'] for x in v)}/{len(v)}",
                ]
            )
    failed = [f"M{{{m[0]:g},{m[1]:g}}}" for m in metrics if not m[-1].startswith("0/")]
    least = min(metrics, key=lambda m: m[3])
    most = max(metrics, key=lambda m: m[3])
    sections = [
        f"Scenario `{SCENARIO}`, {pairs[0][0]['duration']:g} s drive at 10 Hz, {runs} run(s) "
        "(seed = run); one fresh GridSlam per (r, T) on the stored drive. Medians over runs.",
        "## Table I: Ns and m x n beside the paper (Sunil et al. 2022, Table I)\n\n"
        + md_table(head1, t1)
        + "\n\nThe paper's map is of a ~31 x 34 m real indoor floor; ours is the 20 x 16 m "
        "`loop` plan, so m x n differ in size but both grow linearly with r and do not "
        "depend on T. The paper's T = 1.25 Hz column is not in the extracted text.",
        "## Ct, ATE, IoU, wall precision and failures (Fig. 1: Ct per map)\n\n"
        + md_table(
            ["r", "T (Hz)", "Ct (s)", "CPU (s)", "ATE (m)", "IoU", "precision", "failed runs"],
            metrics,
        )
        + f"\n\nFailure: ATE RMSE > {FAIL_ATE_M} m or wall precision < {FAIL_PRECISION}. "
        "The paper's Fig. 1 values (Ct) cannot be recovered from the text; it reports that "
        "mapping fails (inaccurate maps) for T ~ 1.25 Hz and r >= 14 cells/m. "
        + (f"Here failed: {', '.join(failed)}." if failed else "Here no combination failed.")
        + f" The paper's Fig. 2a names the maps of least (r = 8, T = 1.25) and most (r = 20, "
        f"T = 2.5) computation time; here the least CPU time is M{{{least[0]:g},{least[1]:g}}} "
        f"and the most M{{{most[0]:g},{most[1]:g}}}.",
    ]
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for T in Ts:
        axes[0].plot(
            rs, [median([x["cpu_s"] for x in by[r, T]]) for r in rs], "o-", label=f"T={T:g} Hz"
        )
        axes[1].plot(
            rs, [median([x["ate_m"] for x in by[r, T]]) for r in rs], "o-", label=f"T={T:g} Hz"
        )
    axes[0].set(xlabel="r (cells/m)", ylabel="CPU s", title="Computation time per map (Fig. 1)")
    axes[1].axhline(FAIL_ATE_M, color="r", ls="--", lw=1, label="failure threshold")
    axes[1].set(xlabel="r (cells/m)", ylabel="ATE RMSE (m)", title="Trajectory error per map")
    for ax in axes:
        ax.legend()
        ax.grid(alpha=0.3)
    png = save_figure(fig, out_dir, "fig1_ct_ate.png", dpi=100)
    return finish_report(out_dir, "heterogeneous-maps: M{r,T} data set", sections, pairs, [png])
