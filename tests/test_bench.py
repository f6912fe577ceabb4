"""`fleetslam bench`: a plug-in ranked beside the built-ins on the same cases, scored on the
truth, written as results.csv and table.md; unknown names refused before any work."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fleetslam.merge.methods import PAIR_METHODS, register_merge
from fleetslam.scenarios.bench import bench_merge, bench_slam
from fleetslam.slam.errors import FleetslamError
from tests.plugin_examples import identity

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "fleetslam.scenarios.cli"]
MERGE_COLUMNS = set(
    "method kind case seed accepted success false_merge rotation_error_deg translation_error_m "
    "coarse_cell_m seconds".split()
)
SLAM_COLUMNS = set("method source case r T ate_rmse_m rpe_m map_iou ms_per_scan scans_used".split())


def rows(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def table_rows(text: str) -> list[list[str]]:
    """The first Markdown table's body rows, cells stripped."""
    block = next(b for b in text.split("\n\n") if b.startswith("|"))
    return [[c.strip() for c in x.strip("|").split("|")] for x in block.splitlines()[2:]]


def test_bench_merge_ranks_an_identity_plugin_below_feature(tmp_path):
    if "test-identity" not in PAIR_METHODS:
        register_merge("test-identity", identity)
    res = bench_merge(["test-identity"], tmp_path, quick=True, workers=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv", "table.md"]
    assert res.methods == ["feature", "histogram", "baseline", "test-identity"]
    got = rows(tmp_path / "results.csv")
    assert MERGE_COLUMNS <= set(got[0])
    cases = {m: [r["case"] for r in got if r["method"] == m] for m in res.methods}
    assert len(got) == 4 * len(cases["feature"]) and all(
        c == cases["feature"] for c in cases.values()
    )  # the same cases for every method
    mine = [r for r in got if r["method"] == "test-identity"]
    rotated = [r for r in mine if r["kind"] in ("sim", "real")]
    disjoint = [r for r in mine if r["kind"] in ("apart", "other", "real-other")]
    assert rotated and disjoint
    assert not any(r["success"] == "True" for r in rotated)  # identity is never right
    assert all(r["false_merge"] == "True" for r in disjoint)  # and never refuses
    ranking = [r[1] for r in table_rows(res.table)]
    assert ranking.index("feature") < ranking.index("test-identity")
    line = next(r for r in table_rows(res.table) if r[1] == "test-identity")
    assert line[3] == "0" and line[4] == f"{len(mine)}/{len(mine)}"  # success %, false merges
    feature = next(r for r in table_rows(res.table) if r[1] == "feature")
    assert float(feature[3]) >= 75 and feature[4].startswith("0/")


def test_bench_merge_scores_a_raising_plugin_and_refuses_unknown_names(tmp_path):
    with pytest.raises(FleetslamError, match="did you mean 'feature'"):
        bench_merge(["featur"], tmp_path / "never", quick=True, workers=1)
    assert not (tmp_path / "never").exists()  # nothing ran, nothing written
    res = bench_merge(["tests.plugin_examples:broken"], tmp_path, quick=True, workers=1)
    mine = [r for r in rows(tmp_path / "results.csv") if r["method"].endswith(":broken")]
    assert mine and all("broken on purpose" in r["raised"] for r in mine)
    assert not res.errors


def test_cli_bench_merge_with_a_module_plugin(tmp_path):
    out = tmp_path / "bench"
    done = subprocess.run(
        [*CLI, "bench", "merge", "--method", "tests.plugin_examples:identity", "--quick",
         "--workers", "2", "--out", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=120,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "table.md"]
    assert "tests.plugin_examples:identity" in done.stdout  # the table, on stdout
    methods = {r["method"] for r in rows(out / "results.csv")}
    assert methods == {"feature", "histogram", "baseline", "tests.plugin_examples:identity"}


def test_cli_bench_refuses_bad_out_and_unknown_method_in_one_line(tmp_path):
    (tmp_path / "file").write_text("x")
    for args, message in [
        (["merge", "--out", str(tmp_path / "file")], "is a file"),
        (["slam", "--method", "gird", "--out", str(tmp_path / "b")], "did you mean 'grid'"),
        (["merge", "--method", "nope:X", "--out", str(tmp_path / "c")], "cannot import nope"),
    ]:
        done = subprocess.run([*CLI, "bench", *args], cwd=REPO, capture_output=True, text=True,
                              timeout=60)  # fmt: skip
        assert done.returncode == 2, done.stderr
        assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1
        assert "Traceback" not in done.stderr
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()


def test_bench_slam_quick_grid_and_a_plugin(tmp_path):
    plugin, broken = "tests.plugin_examples:OdometrySlam", "tests.plugin_examples:BrokenSlam"
    res = bench_slam([plugin, broken], tmp_path, quick=True, workers=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv", "table.md"]
    assert res.methods == ["grid", plugin, broken]
    got = rows(tmp_path / "results.csv")
    failed = [r for r in got if r["method"] == broken]
    assert failed and all("broken on purpose" in r["raised"] for r in failed)
    got = [r for r in got if r["method"] != broken]
    assert SLAM_COLUMNS <= set(got[0])
    grid = [r for r in got if r["method"] == "grid"]
    mine = [r for r in got if r["method"] == plugin]
    assert [r["case"] for r in grid] == [r["case"] for r in mine] and len(grid) == 4
    assert {r["source"] for r in grid} == {"office_3qcars", "loop_qcar"}
    assert all(0 < float(r["ate_rmse_m"]) < 1.0 for r in got)
    # the grid SLAM maps the walls; a map of driven cells only has no wall right
    assert all(float(r["map_iou"]) > 0.2 for r in grid)
    assert all(float(r["map_iou"]) == 0 for r in mine)
    summary = {r[0]: r for r in table_rows(res.table)}
    assert set(summary) == {"grid", plugin, broken}
    assert summary[broken][-1] == str(len(failed))  # cases that raised
    assert "Intel log: not run (--quick)" in res.table
