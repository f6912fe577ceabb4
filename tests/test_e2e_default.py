"""The default scenario end to end through the CLI (shortened): three cars with different r and
T map the office, the merger places every car, qcar3 is sent to its goal and drives there, and
the recording holds what the viewer's default layout shows."""

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
import yaml
from rerun.chunk import RrdReader

from fleetslam.scenarios.schema import builtin_scenarios

# Bounds of the merging issue (translation: one cell of the coarser map, r = 10 here)
MAX_ROTATION_DEG = 0.5
MAX_TRANSLATION_M = 0.1
DURATION = 100.0  # s: the plan is made at 45 s, the forward-only (Dubins) drive takes ~45 s


@pytest.fixture(scope="module")
def default_run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("default")
    spec = yaml.safe_load(builtin_scenarios()["office_3qcars"].read_text())
    spec["duration"] = DURATION
    spec["plan"]["after"] = 45.0  # do not wait for qcar3's whole route
    path = tmp / "office_short.yaml"
    path.write_text(yaml.safe_dump(spec))
    out = tmp / "run"
    done = subprocess.run(
        [sys.executable, "-m", "fleetslam.scenarios", "run", str(path), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "ATE" in done.stderr  # the summary table
    return out


def test_every_car_is_merged_within_bounds(default_run):
    m = json.loads((default_run / "metrics.json").read_text())
    merge = m["merge"]
    assert sorted(merge["merged"]) == ["qcar1", "qcar2", "qcar3"] and merge["unmerged"] == []
    for name, score in merge["robots"].items():
        assert score["rotation_error_deg"] <= MAX_ROTATION_DEG, name
        assert score["translation_error_m"] <= MAX_TRANSLATION_M, name
    assert merge["global_map_iou"] > 0.5
    assert (default_run / "merge" / "global.yaml").is_file()


def test_each_car_maps_at_its_own_resolution(default_run):
    m = json.loads((default_run / "metrics.json").read_text())
    for name, (r, T) in {"qcar1": (10, 2.5), "qcar2": (20, 2.0), "qcar3": (25, 1.66)}.items():
        robot = m["robots"][name]
        assert robot["r"] == r and robot["T"] == T
        assert robot["scans_used"] == pytest.approx(DURATION * T, rel=0.05)
        assert robot["ate_rmse_m"] < 0.1 and robot["collisions"] == 0
        grid = yaml.safe_load((default_run / "maps" / f"{name}.yaml").read_text())
        assert grid["resolution"] == pytest.approx(1 / r)


def test_the_plan_reaches_its_goal(default_run):
    plan = json.loads((default_run / "metrics.json").read_text())["plan"]
    assert plan["found"] and plan["reached_goal"], plan
    assert plan["collisions"] == 0 and plan["final_error_m"] < 0.5


def test_recording_holds_the_default_views(default_run):
    rows = Counter()
    for chunk in RrdReader(str(default_run / "recording.rrd")).stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
    for name in ("qcar1", "qcar2", "qcar3"):
        turns = int(DURATION * 10)
        assert rows[f"/world/{name}/pose"] == turns and rows[f"/world/{name}/scan"] == turns
        assert rows[f"/world/{name}/estimate"] > 0 and rows[f"/maps/{name}"] >= 10
        assert rows[f"/merge/{name}/map"] > 0
        assert rows[f"/metrics/acceptance_index/{name}"] > 0
    for entity in ("/world/walls", "/maps/global", "/plan/path", "/plan/goal", "/merge/inliers"):
        assert rows[entity] > 0, entity
