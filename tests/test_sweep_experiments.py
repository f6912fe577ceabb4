"""Every built-in experiment in its reduced form produces its table, figure and report."""

import csv

import pytest

from fleetslam.scenarios.experiments import EXPERIMENTS, Experiment, experiment_named, register
from fleetslam.scenarios.sweep import run_sweep
from fleetslam.slam.errors import FleetslamError


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_experiment_reduced_form_writes_tables_figures_report(name, tmp_path):
    res = run_sweep(name, tmp_path, runs=1, workers=1, quick=True, progress=False)
    assert res.computed == len(res.cases) > 0 and res.reused == 0
    folder = tmp_path / name
    with open(folder / "results.csv") as f:
        assert len(list(csv.DictReader(f))) == len(res.cases)
    report = (folder / "report.md").read_text()
    assert "|---|" in report  # at least one Markdown table
    pngs = list(folder.glob("*.png"))
    assert pngs and all(p.stat().st_size > 5000 for p in pngs)
    for png in pngs:
        assert f"({png.name})" in report
    assert all(p.exists() for p in res.files)


def test_reports_quote_the_papers():
    # the published numbers beside ours, where the paper texts kept them
    from fleetslam.scenarios.experiments import PAPER_COVERAGE, PAPER_NS, PAPER_SIZE

    assert PAPER_NS[2.5] == 204 and PAPER_SIZE[20] == "620 x 680"
    assert PAPER_COVERAGE["exp1"]["overlap"] == (169804, 92.2)


def test_unknown_experiment_says_did_you_mean():
    with pytest.raises(FleetslamError, match="did you mean 'detectors'"):
        experiment_named("detector")


def test_duplicate_experiment_name_is_refused():
    exp = EXPERIMENTS["detectors"]
    with pytest.raises(ValueError, match="already registered"):
        register(Experiment(exp.name, "x", exp.cases, exp.run, exp.report))


def test_cases_carry_seed_and_run_and_grow_with_runs():
    for exp in EXPERIMENTS.values():
        one, two = exp.cases(1, True), exp.cases(2, True)
        assert all("seed" in c and "run" in c for c in two)
        assert len(two) == 2 * len(one)
        assert all(c in two for c in one)  # more runs never change earlier cases
