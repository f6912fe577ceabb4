"""``fleetslam merge`` and its library function: the merge.json contract of issue 4, the files
written, exit codes, names, and many maps placed through the reference or the graph."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.pipeline import map_names, merge_files, merge_maps
from fleetslam.merge.result import Similarity2D
from fleetslam.scenarios.cli import app
from fleetslam.slam.map_server import read_map, write_map
from fleetslam.slam.occupancy_map import OccupancyMap
from tests.merge_testmaps import crop_pose, render, synthetic_floorplan, truth

SIZE = (11.0, 9.0)
INSIDE = np.stack(np.meshgrid(np.arange(0.5, 20, 1.5), np.arange(0.5, 14, 1.5)), -1).reshape(-1, 2)
MAP_KEYS = {"name", "file", "merged", "x", "y", "theta", "scale", "reason"}
PAIR_KEYS = {
    "a",
    "b",
    "matches",
    "inliers",
    "acceptance_index",
    "confidence",
    "accepted",
    "seconds",
}


@pytest.fixture(scope="module")
def crops():
    """Three crops of one synthetic building at 20, 10 and 16 cells/m, and their poses."""
    rng = np.random.default_rng(11)
    walls = synthetic_floorplan(rng)
    poses = [
        crop_pose((8.0, 7.0), SIZE, 0.0),
        crop_pose((11.0, 6.0), SIZE, 0.8),
        crop_pose((12.5, 8.0), SIZE, -2.0),
    ]
    maps = [
        render(walls, p, SIZE, r, INSIDE) for p, r in zip(poses, (0.05, 0.1, 0.0625), strict=True)
    ]
    return maps, poses


def write(tmp_path, maps, names):
    return [str(write_map(m, tmp_path / f"{n}.yaml")) for m, n in zip(maps, names, strict=True)]


def test_cli_writes_the_contract(tmp_path, crops):
    maps, poses = crops
    files = write(tmp_path, maps[:2], ["a", "b"])
    res = CliRunner().invoke(app, ["merge", *files, "--out", str(tmp_path / "out"), "--seed", "3"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "out"
    assert (out / "global.yaml").is_file() and (out / "global.pgm").is_file()
    doc = json.loads((out / "merge.json").read_text())
    assert doc["reference"] == "a"
    assert [m["name"] for m in doc["maps"]] == ["a", "b"]
    for m in doc["maps"]:
        assert MAP_KEYS <= set(m)
    for p in doc["pairs"]:
        assert PAIR_KEYS <= set(p)
    a, b = doc["maps"]
    assert a["merged"] and (a["x"], a["y"], a["theta"], a["scale"]) == (0.0, 0.0, 0.0, 1.0)
    assert b["merged"] and b["reason"] is None and b["file"] == files[1]
    est = Similarity2D(b["x"], b["y"], b["theta"], b["scale"])
    err = transform_error(est, truth(poses[0], poses[1]), maps[1])
    assert err.rotation_deg <= 0.5 and err.translation_m <= 0.1
    glob = read_map(out / "global.yaml")
    assert glob.resolution == pytest.approx(0.05)  # the finest input


def test_cli_resolution_and_bad_input(tmp_path, crops):
    maps, _ = crops
    files = write(tmp_path, maps[:2], ["a", "b"])
    runner = CliRunner()
    res = runner.invoke(app, ["merge", *files, "--out", str(tmp_path / "o"), "--resolution", "0.2"])
    assert res.exit_code == 0, res.output
    assert read_map(tmp_path / "o" / "global.yaml").resolution == pytest.approx(0.2)
    missing = runner.invoke(app, ["merge", files[0], str(tmp_path / "nope.yaml"), "--out", "x"])
    assert missing.exit_code == 2 and "not found" in missing.output
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: [unclosed\n")
    res = runner.invoke(app, ["merge", files[0], str(bad), "--out", str(tmp_path / "o2")])
    assert res.exit_code == 2 and "YAML" in res.output
    res = runner.invoke(app, ["merge", files[0], files[1], "--out", "o3", "--detector", "surf"])
    assert res.exit_code == 2 and "detector" in res.output
    res = runner.invoke(app, ["merge", files[0], files[1], "--out", "o4", "--resolution", "-1"])
    assert res.exit_code == 2


def test_rejected_map_still_exits_zero(tmp_path, crops):
    maps, _ = crops
    blank = OccupancyMap(np.full((60, 60), np.nan, np.float32), 0.05)
    files = write(tmp_path, [maps[0], blank], ["a", "blank"])
    res = CliRunner().invoke(app, ["merge", *files, "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "out" / "merge.json").read_text())
    blank_entry = doc["maps"][1]
    assert not blank_entry["merged"] and blank_entry["reason"] and blank_entry["x"] is None
    assert doc["pairs"][0]["accepted"] is False


def test_duplicate_stems_get_distinct_names():
    names = map_names(["r1/map.yaml", "r2/map.yaml", "r3/other.yaml", "r1/x/map.yaml"])
    assert len(set(names)) == 4 and names[2] == "other"


@pytest.mark.parametrize("topology", ["star", "graph"])
def test_three_maps_and_an_outlier_are_placed(crops, topology):
    maps, poses = crops
    other = render(
        synthetic_floorplan(np.random.default_rng(99)),
        crop_pose((6, 5), SIZE, 0.3),
        SIZE,
        0.05,
        INSIDE,
    )
    result = merge_maps(
        [*maps, other],
        ["a", "b", "c", "x"],
        topology=topology,
        rng=np.random.default_rng(0),
        min_confidence=0.5,
    )
    assert result.reference == "a"
    assert result.merged == ["a", "b", "c"] and result.unmerged == ["x"]
    assert result.placement("x").reason
    for name, grid, pose in zip("bc", maps[1:], poses[1:], strict=True):
        err = transform_error(result.placement(name).transform, truth(poses[0], pose), grid)
        assert err.rotation_deg <= 0.5 and err.translation_m <= 0.1
    assert result.global_map is not None and result.global_map.resolution == pytest.approx(0.05)


def test_mapcuts_pair_through_the_cli(tmp_path, data_dir):
    import importlib.util

    tool = data_dir.parent / "tools" / "mapcuts.py"
    if not tool.is_file():
        pytest.skip("mapcuts.py not found")
    spec = importlib.util.spec_from_file_location("mapcuts", tool)
    mapcuts = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mapcuts)
    case = mapcuts.cut(
        str(data_dir / "maps" / "depot.yaml"),
        str(tmp_path),
        "depot",
        np.random.default_rng(77),
        2.0,
    )
    files = [str(tmp_path / case["a"]), str(tmp_path / case["b"])]
    result = merge_files(files, tmp_path / "out", seed=0)
    doc = json.loads((tmp_path / "out" / "merge.json").read_text())
    b = doc["maps"][1]
    assert b["merged"], b["reason"]
    rot, err = mapcuts.error(case, b)
    assert rot <= 0.5 and err <= case["cell"]
    assert result.merged == ["depot_a", "depot_b"]
