"""target-search: the image-stitching paper's multi-robot target search (its section 4.2) as
a Monte Carlo comparison: the built-in ``office_search`` (three cars map the office, seven
searchers localized by the central node look for the target) with the improved PSO and with
random goals, over seeds. The paper reports no numbers for this experiment (its Fig. 4 shows
one run), so the report gives ours only.
"""

from __future__ import annotations

import tempfile
from collections import defaultdict
from pathlib import Path

import yaml

from fleetslam.scenarios.experiments.report import (
    finish_report,
    md_table,
    mean,
    median,
    pyplot,
    save_figure,
)
from fleetslam.scenarios.runner import run_scenario
from fleetslam.scenarios.schema import parse_scenario, resolve_scenario_path

SCENARIO = "office_search"
ALGORITHMS = ("pso", "random")
# the reduced form the tests run: the report's machinery on a partly mapped office
QUICK = {"duration": 60.0, "after": 40.0, "searchers": 2}


def search_cases(runs: int, quick: bool) -> list[dict]:
    """Every algorithm on the same seeds (the same mapping drive and global map per seed)."""
    return [
        {"scenario": SCENARIO, "algorithm": a, "run": run, "seed": run}
        | ({"quick": True} if quick else {})
        for a in ALGORITHMS
        for run in range(runs)
    ]


def search_run(p: dict) -> dict:
    """One run of ``office_search`` with ``p["algorithm"]`` and ``p["seed"]``; the ``search``
    metrics (quick: a shorter run with fewer searchers, for the tests)."""
    path = resolve_scenario_path(p["scenario"])
    raw = yaml.safe_load(path.read_text())
    raw["seed"] = p["seed"]
    raw["search"]["algorithm"] = p["algorithm"]
    if p.get("quick"):
        raw["duration"] = QUICK["duration"]
        raw["search"]["after"] = QUICK["after"]
        raw["search"]["robots"] = raw["search"]["robots"][: QUICK["searchers"]]
    spec = parse_scenario(raw, source=f"{p['scenario']} (target-search)")
    with tempfile.TemporaryDirectory() as tmp:
        metrics = run_scenario(spec, tmp, path.parent, record=False).metrics
    m = metrics["search"]
    errors = [e for e in m["localization_error_m"].values() if e is not None]
    return {
        "found": m["found"],
        "found_by": m["found_by"],
        "time_s": m["time_s"],
        "iterations": m["iterations"],
        "distance_m": m["distance_m"],
        "localized": sum(s["localized"] for s in m["searchers"].values()),
        "searchers": len(m["searchers"]),
        "median_localization_error_m": median(errors),
        "search_seconds": metrics["sim_seconds"] - (m["switched_on_s"] or 0.0),
    }


def search_report(pairs, out_dir: Path, quick: bool) -> list[Path]:
    groups = defaultdict(list)
    for p, r in pairs:
        groups[p["algorithm"]].append(r)
    rows = []
    for a in [a for a in ALGORITHMS if a in groups]:
        v = groups[a]
        found = [x for x in v if x["found"]]
        rows.append(
            [
                a,
                len(v),
                100.0 * mean([x["found"] for x in v]),
                median([x["time_s"] for x in found]),
                # a failure counts as its whole search: every run enters, none flatters
                median([x["time_s"] if x["found"] else x["search_seconds"] for x in v]),
                median([x["distance_m"] for x in found]),
                median([x["iterations"] for x in found]),
                f"{sum(x['localized'] for x in v)}/{sum(x['searchers'] for x in v)}",
                median([x["median_localization_error_m"] for x in v]),
            ]
        )
    table = md_table(
        [
            "algorithm",
            "runs",
            "success %",
            "median time to find (s)",
            "median time, all runs (s)",
            "median distance (m)",
            "median iterations",
            "searchers localized",
            "median localization error (m)",
        ],
        rows,
    )
    sections = [
        f"`{SCENARIO}`: three QCars map the office for 100 s, then seven searchers with other "
        "lidars (no SLAM of their own) are localized by the central node on the frozen global "
        "map and search for the target (found: a searcher within 1.5 m in line of sight). "
        "Time and distance (summed over the searchers) from switch-on to found, medians over "
        "the runs that found it; a run that does not find it within the scenario's duration "
        "counts as a failure, and in 'median time, all runs' as its whole search time (a lower "
        "bound of its time to find: a lucky early find cannot hide the failures). "
        "Localization error: each searcher's median over its localized scans (world frame, "
        "so the global map's own placement error is in it), median over "
        "searchers and runs. The paper gives no numbers for this experiment (Fig. 4 shows one "
        "run)."
        + (" Reduced form: 40 s of mapping, 20 s of search, two searchers." if quick else ""),
        "## Target search: improved PSO against random goals\n\n" + table,
    ]
    plt = pyplot()
    names = [a for a in ALGORITHMS if a in groups]
    fig, (left, right) = plt.subplots(1, 2, figsize=(8, 3.5))
    left.bar(names, [100.0 * mean([x["found"] for x in groups[a]]) for a in names])
    left.set_ylabel("success (%)")
    left.set_ylim(0, 100)
    for i, a in enumerate(names):
        times = [x["time_s"] for x in groups[a] if x["found"]]
        right.scatter([i] * len(times), times, alpha=0.7)
    right.set_xticks(range(len(names)), names)
    right.set_xlim(-0.5, len(names) - 0.5)
    right.set_ylabel("time to find (s)")
    for ax in (left, right):
        ax.grid(True, alpha=0.3)
    fig.suptitle("target search in office_search")
    figures = [save_figure(fig, out_dir, "target_search.png")]
    return finish_report(out_dir, "target-search", sections, pairs, figures)
