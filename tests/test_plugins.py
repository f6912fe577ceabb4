"""Bring your own algorithm: the public API, SLAM and merge plug-ins (by module:attribute, by
registration, by an installed entry point), their options checked at load, their failures
named, and the shipped examples scored like the built-ins."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import fleetslam
from fleetslam.merge.evaluation import transform_error
from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.evaluation import ate_rmse
from fleetslam.slam.trajectory import read_tum
from tests.conftest import data_file
from tests.merge_testmaps import crop_pose, moved_copy, render, synthetic_floorplan, truth

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
CLI = [sys.executable, "-m", "fleetslam.scenarios"]
ROOM = [[0, 0, 10, 0], [10, 0, 10, 8], [10, 8, 0, 8], [0, 8, 0, 0], [5, 0, 5, 3]]


def test_the_public_api_is_importable_from_fleetslam():
    for name in ("OccupancyMap", "LaserScan", "Similarity2D", "PairEstimate", "load_scenario",
                 "run_scenario", "merge_maps", "plan_path", "read_map", "write_map",
                 "register_slam", "register_merge"):  # fmt: skip
        assert hasattr(fleetslam, name), name


def scenario(slam: dict, duration: float = 20.0, **changes) -> dict:
    raw = {
        "name": "plugin_room",
        "seed": 4,
        "duration": duration,
        "world": {"walls": ROOM},
        "robots": [
            {"name": "q1", "start": [2.0, 2.0, 0.0], "route": [[8, 6], [2, 6], [8, 2]],
             "loop_route": True, "slam": slam},
        ],
    }  # fmt: skip
    raw.update(changes)
    return raw


@pytest.fixture
def dead_reckoning(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES / "dead_reckoning"))
    return "dead_reckoning_slam:DeadReckoning"


def test_dead_reckoning_plugin_is_scored_like_the_builtin(tmp_path, dead_reckoning):
    """Its estimate is the odometry, so its ATE is the odometry's drift, scored by the testbed
    from the trajectory it reports."""
    spec = fleetslam.parse_scenario(scenario({"method": dead_reckoning, "r": 10, "T": 2}))
    result = fleetslam.run_scenario(spec, tmp_path / "run", record=False)
    m = result.metrics["robots"]["q1"]
    assert m["method"] == dead_reckoning and m["scans_used"] > 30
    _, gt = read_tum(tmp_path / "run" / "trajectories" / "q1.gt.tum")
    _, odom = read_tum(tmp_path / "run" / "trajectories" / "q1.odom.tum")
    drift = ate_rmse(odom, se2.relative(np.array([2.0, 2.0, 0.0]), gt))
    assert drift > 0.005
    assert m["ate_rmse_m"] == pytest.approx(drift, rel=0.25)
    assert 0.2 < m["map_iou"] <= 1.0  # its map is scored against the truth too
    assert (tmp_path / "run" / "maps" / "q1.yaml").is_file()


def test_the_builtin_grid_options_reach_its_front_end():
    """The long-corridor options of README's 'Real robots' section, as a scenario gives them."""
    from fleetslam.slam.grid_slam import ODOM_SIGMA
    from fleetslam.slam.methods import SLAM_METHODS

    grid = SLAM_METHODS.lookup("grid")
    slam = grid.build("grid", 20, 2.5, {"join_surfaces": True, "odom_prior": True}).slam
    assert slam.join_surfaces and slam.odom_sigma == ODOM_SIGMA
    default = grid.build("grid", 20, 2.5, {}).slam
    assert not default.join_surfaces and default.odom_sigma is None
    with pytest.raises(FleetslamError, match="join_surfaces"):
        grid.build("grid", 20, 2.5, {"join_surface": True})
    for bad in ("maybe", float("nan"), 1):
        with pytest.raises(FleetslamError, match="odom_prior: give true or false"):
            grid.build("grid", 20, 2.5, {"odom_prior": bad})


def test_a_registered_slam_method_is_found_by_name(tmp_path, dead_reckoning):
    from dead_reckoning_slam import DeadReckoning

    fleetslam.register_slam("test-dead-reckoning", DeadReckoning)
    with pytest.raises(ValueError, match="already registered"):
        fleetslam.register_slam("test-dead-reckoning", DeadReckoning)
    spec = fleetslam.parse_scenario(scenario({"method": "test-dead-reckoning"}, duration=5))
    assert fleetslam.run_scenario(spec, tmp_path / "r", record=False).metrics["robots"]["q1"][
        "scans_used"
    ]


@pytest.mark.parametrize(
    "slam, message",
    [
        ({"method": "no_such_module:Slam"}, "cannot import no_such_module"),
        ({"method": "tests.failing_plugins:Missing"}, "has no attribute 'Missing'"),
        ({"method": "tests.failing_plugins:NotASlam"}, "does not follow the protocol"),
        ({"method": "tests.failing_plugins:ExplodingSlam", "options": {"aftr": 3}},
         "did you mean 'after'"),
        ({"method": "grdi"}, "did you mean 'grid'"),
    ],
)  # fmt: skip
def test_bad_plugins_are_one_line_errors_before_the_run(tmp_path, slam, message):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(scenario(slam)))
    done = subprocess.run([*CLI, "run", str(path), "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, cwd=REPO)  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], lines
    assert not (tmp_path / "run").exists()


def test_a_plugin_that_raises_mid_run_is_named_and_the_folder_written(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(scenario({"method": "tests.failing_plugins:ExplodingSlam"})))
    done = subprocess.run([*CLI, "run", str(path), "--no-record", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, cwd=REPO)  # fmt: skip
    assert done.returncode == 4, done.stderr
    assert "Traceback" not in done.stderr
    assert "ExplodingSlam" in done.stderr and "the plug-in gave up" in done.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["interrupted"] is True and "gave up" in metrics["error"]
    assert "gave up" in metrics["robots"]["q1"]["slam_failure"]


def rotated_pair(seed: int):
    """Two crops (14 x 11 m, 5 cm cells, free space flooded) of one synthetic building, the
    second shifted and turned at random; and the true transform."""
    walls = synthetic_floorplan(np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 100)
    size, seeds = (14.0, 11.0), np.array([[5.0, 5.0], [10.0, 7.5], [15.0, 10.0]])
    pa = crop_pose((10.0, 7.5), size, 0.0)
    pb = crop_pose((12.0, 8.5), size, float(rng.uniform(-np.pi, np.pi)))
    a = render(walls, pa, size, 0.05, viewpoints=seeds)
    return a, render(walls, pb, size, 0.05, viewpoints=seeds), truth(pa, pb)


def test_the_mexplore_example_is_the_builtin_baseline_as_a_plugin(monkeypatch):
    """Same algorithm, same seeds: the example gives the built-in baseline's confidence and
    transform on every pair, and through the testbed it places a moved copy of a real map."""
    monkeypatch.syspath_prepend(str(EXAMPLES / "mexplore_merge"))
    from mexplore_merge import pair

    from fleetslam.merge.baseline import baseline_pair

    for seed in range(3):
        a, b, _ = rotated_pair(seed)
        ours = pair(a, b, rng=np.random.default_rng(seed))
        builtin = baseline_pair(a, b, rng=np.random.default_rng(seed))
        assert ours.confidence == pytest.approx(builtin.confidence)
        if builtin.transform is not None and ours.transform is not None:
            err = transform_error(ours.transform, builtin.transform, b)
            assert err.rotation_deg < 1e-6 and err.translation_m < 1e-6
    fleetslam.register_merge("test-mexplore", pair)
    a = fleetslam.read_map(data_file("maps/willow-2010-02-18-0.10.yaml"))
    b, true = moved_copy(a, 2.0, (1.5, -1.0))  # turned by 2 rad, shifted 1.8 m
    result = fleetslam.merge_maps([a, b], ["a", "b"], rng=np.random.default_rng(0),
                                  method="test-mexplore")  # fmt: skip
    placed = result.maps[1]
    assert placed.merged, placed.reason
    err = transform_error(placed.transform, true, b)
    assert err.rotation_deg < 0.1 and err.translation_m < 0.05
    with pytest.raises(FleetslamError, match="did you mean 'match_conf'"):
        fleetslam.merge_maps([a, b], ["a", "b"], method="test-mexplore", match_cof=0.1)


def test_a_merge_plugin_that_breaks_its_protocol_is_named():
    fleetslam.register_merge("test-broken", lambda a, b, *, rng: "not an estimate")
    a, b, _ = rotated_pair(4)
    with pytest.raises(fleetslam.PluginError, match="test-broken.*not a PairEstimate"):
        fleetslam.merge_maps([a, b], ["a", "b"], method="test-broken")


@pytest.fixture(scope="module")
def installed_examples():
    """The two examples installed into this venv (as a user would), removed afterwards."""
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps"]
    for name in ("dead_reckoning", "mexplore_merge"):
        subprocess.run([*pip, "-e", str(EXAMPLES / name)], check=True, capture_output=True)
    yield
    names = ["fleetslam-dead-reckoning", "fleetslam-mexplore-merge"]
    subprocess.run(
        [sys.executable, "-m", "pip", "uninstall", "-q", "-y", *names], capture_output=True
    )


@pytest.mark.slow
def test_installed_plugins_are_listed_and_work_by_name(tmp_path, installed_examples):
    listed = subprocess.run([*CLI, "plugins"], capture_output=True, text=True, check=True).stdout
    assert "dead-reckoning" in listed and "mexplore" in listed and "entry point" in listed
    path = tmp_path / "s.yaml"
    raw = scenario({"method": "dead-reckoning", "r": 10, "T": 2}, duration=8)
    raw["robots"].append({"name": "q2", "start": [8.0, 6.0, 3.14159], "route": [[2, 6], [8, 2]],
                          "slam": {"r": 20, "T": 2}})  # fmt: skip
    raw["merge"] = {"method": "mexplore", "every": 4}
    path.write_text(yaml.safe_dump(raw))
    done = subprocess.run([*CLI, "run", str(path), "--no-record", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["robots"]["q1"]["method"] == "dead-reckoning"
    assert metrics["merge"]["method"] == "mexplore" and metrics["merge"]["merges"] >= 1


def test_fleetslam_run_fixture_and_assertion_helpers(fleetslam_run):
    from fleetslam.testing import assert_ate_below, assert_merged, assert_plan_reached

    result = fleetslam_run(scenario({"r": 10, "T": 2}, duration=6))
    assert_ate_below(result, 1.0)
    with pytest.raises(AssertionError, match=r"q1: ATE .* is not below 1e-09 m"):
        assert_ate_below(result, 1e-9)
    with pytest.raises(AssertionError, match="no merger"):
        assert_merged(result)
    with pytest.raises(AssertionError, match="no plan"):
        assert_plan_reached(result)
    shorter = fleetslam_run("loop_qcar", duration=3, slam={"T": 1})
    assert shorter.metrics["robots"]["qcar1"]["T"] == 1


@pytest.mark.slow
def test_the_wheel_holds_one_package_fleetslam(tmp_path):
    """A non-editable install puts only ``fleetslam`` into site-packages: no top-level sim,
    slam, merge, planning or scenarios to collide with other distributions."""
    import zipfile

    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path),
                    str(REPO)], check=True, capture_output=True)  # fmt: skip
    (wheel,) = tmp_path.glob("fleetslam-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {
        "fleetslam",
        wheel.name.split("-py")[0] + ".dist-info",
    }
    assert "fleetslam/scenarios/builtin/office_3qcars.yaml" in names
    assert "fleetslam/testing.py" in names and "fleetslam/slam/methods.py" in names
