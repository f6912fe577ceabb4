"""``fleetslam plan``: JSON output, exit 3 for planning failures, exit 2 for unreadable input."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fleetslam.scenarios.cli import app
from fleetslam.slam.map_server import write_map
from tests.test_planning_plan import GOAL, START, at, room_map


@pytest.fixture
def map_yaml(tmp_path):
    return write_map(room_map(), tmp_path / "room.yaml")


def xy(pose):
    return ",".join(f"{v:.3f}" for v in pose)


def invoke(*args):
    return CliRunner().invoke(app, ["plan", *map(str, args)])


def test_plan_writes_the_path_json(map_yaml, tmp_path):
    grid = room_map()
    out = tmp_path / "sub" / "path.json"
    r = invoke(map_yaml, "--start", xy(at(grid, *START)), "--goal", xy(at(grid, *GOAL)),
               "--space", "se2", "--seed", "4", "--out", out)  # fmt: skip
    assert r.exit_code == 0, r.output
    js = json.loads(out.read_text())
    assert set(js) == {
        "found",
        "planner",
        "space",
        "length_m",
        "min_clearance_m",
        "seconds",
        "path",
    }
    assert js["found"] and js["planner"] == "rrt" and js["space"] == "se2"
    assert js["min_clearance_m"] >= 0.25 and js["length_m"] > 0
    path = np.array(js["path"])
    assert path.shape[1] == 3
    np.testing.assert_allclose(path[-1, :2], at(grid, *GOAL), atol=2e-3)


@pytest.mark.parametrize(
    "start, goal, code, message",
    [
        ((30, 49), GOAL, 3, "occupied"),
        (START, (20, 80), 3, "unknown"),
        (START, GOAL, 2, "--start must be X,Y"),
    ],
)
def test_plan_errors(map_yaml, tmp_path, start, goal, code, message):
    grid = room_map()
    s = "1,two" if code == 2 else xy(at(grid, *start))
    r = invoke(map_yaml, "--start", s, "--goal", xy(at(grid, *goal)), "--out", tmp_path / "p.json")
    assert r.exit_code == code
    assert message in r.output and "Traceback" not in r.output
    assert not (tmp_path / "p.json").exists()


def test_plan_outside_and_unreadable_through_the_console_script(map_yaml, tmp_path):
    exe = Path(sys.executable).with_name("fleetslam")
    out = tmp_path / "p.json"
    outside = subprocess.run(
        [exe, "plan", map_yaml, "--start", "-9,0", "--goal", "1,3", "--out", out],
        capture_output=True, text=True,
    )  # fmt: skip
    assert outside.returncode == 3 and "outside the map" in outside.stderr
    assert outside.stderr.count("\n") == 1 and "Traceback" not in outside.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: nothing.pgm\nresolution: 0.05\n")
    unreadable = subprocess.run(
        [exe, "plan", bad, "--start", "0,3", "--goal", "1,3", "--out", out],
        capture_output=True, text=True,
    )  # fmt: skip
    assert unreadable.returncode == 2 and "cannot read its image" in unreadable.stderr
    assert "Traceback" not in unreadable.stderr and not out.exists()


@pytest.mark.parametrize("start", ["1e308,0", "0,-2e6", "1,3,1e300"])
def test_plan_refuses_absurd_coordinates_in_one_line_without_warnings(map_yaml, tmp_path, start):
    # issue 25: 1e308 used to reach numpy and print four RuntimeWarning lines
    exe = Path(sys.executable).with_name("fleetslam")
    out = tmp_path / "p.json"
    done = subprocess.run(
        [exe, "plan", map_yaml, "--start", start, "--goal", "1,3", "--out", out, "--time", "0.2"],
        capture_output=True, text=True, env={**os.environ, "PYTHONWARNINGS": "default"},
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Warning" not in done.stderr, done.stderr
    assert "--start must be X,Y or X,Y,YAW" in done.stderr and "-1000000 and 1000000" in done.stderr
    assert not out.exists()
