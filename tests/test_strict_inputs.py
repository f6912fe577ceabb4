"""Inputs that used to be accepted and are refused now (issue 25, item 13): a boolean taken as a
number anywhere in a scenario, a search target on or inside a wall, ``search.after`` past the
end, and ranges that mean something on the command line (r, T, --rate, merge options). Each is
one line on stderr and exit 2, before anything is written."""

from __future__ import annotations

import copy

import pytest
import yaml

from fleetslam.scenarios.cli import cli
from fleetslam.scenarios.schema import builtin_scenarios, merge_settings, parse_scenario
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.replay import check_replay_options
from tests.conftest import data_file
from tests.test_log_split import flaser_log

SEARCH = yaml.safe_load(builtin_scenarios()["office_search"].read_text())


def changed(change) -> dict:
    """office_search with ``change(raw)`` applied (the built-in file is left alone)."""
    raw = copy.deepcopy(SEARCH)
    change(raw)
    return raw


def one_error(capsys, argv, code=2) -> str:
    got = cli([str(a) for a in argv])
    err = capsys.readouterr().err
    assert got == code, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


# --- booleans are not numbers ---------------------------------------------------------------
@pytest.mark.parametrize(
    "change, where, given",
    [
        (lambda r: r["robots"][0]["slam"].update(T=True), "robots.0.slam.T", "true"),
        (lambda r: r["robots"][0]["slam"].update(r=False), "robots.0.slam.r", "false"),
        (lambda r: r["search"].update(detect_range=True), "search.detect_range", "true"),
        (lambda r: r["search"].update(after=True), "search.after", "true"),
        (lambda r: r.update(explore={"until_coverage": True}), "explore.until_coverage", "true"),
        (lambda r: r.update(merge={"prior": {"sigma_xy": True}}), "merge.prior.sigma_xy", "true"),
        (lambda r: r.update(seed=True), "seed", "true"),
        (lambda r: r.update(duration=True), "duration", "true"),
        (lambda r: r["robots"][0].update(start=[1.0, True, 0.0]), "robots.0.start", "true"),
        (lambda r: r["robots"][0].update(route=[[1, 2], [False, 3]]), "robots.0.route", "false"),
        (lambda r: r["robots"][0].update(speed=True), "robots.0.speed", "true"),
        (lambda r: r["robots"][0]["lidar"].update(beams=True), "robots.0.lidar.beams", "true"),
        (lambda r: r["search"].update(target=[True, 3]), "search.target", "true"),
        (lambda r: r["search"]["robots"][0].update(start=[1, 1, False]), "search.robots.0.start",
         "false"),
        (lambda r: r.update(world={"walls": [[0, 0, 1, True]]}), "world.walls", "true"),
        (lambda r: r["merge"].update(every=True), "merge.every", "true"),
    ],
)  # fmt: skip
def test_a_boolean_is_never_a_number(change, where, given):
    with pytest.raises(FleetslamError) as e:
        parse_scenario(changed(change))
    assert str(e.value) == f"scenario: {where}: give a number, not {given}"


def test_integers_and_switches_stay_accepted():
    spec = parse_scenario(changed(lambda r: r["robots"][0]["slam"].update(T=3, r=10)))
    assert spec.robots[0].slam.T == 3.0 and isinstance(spec.robots[0].slam.T, float)
    spec = parse_scenario(changed(lambda r: r["robots"][0].update(loop_route=True)))
    assert spec.robots[0].loop_route is True
    spec = parse_scenario(changed(lambda r: r["merge"].update(incremental=False)))
    assert spec.merge.incremental is False


@pytest.mark.parametrize(
    "options, message",
    [
        ({"ratio": True}, "feature method option ratio: give a number, not true"),
        ({"max_trials": False}, "feature method option max_trials: give a number, not false"),
        ({"ratio": float("nan")}, "feature method option ratio: give a finite number, got nan"),
        ({"fallback_pixel_sizes": [0.1, float("inf")]},
         "feature method option fallback_pixel_sizes: give a finite number, got inf"),
    ],
)  # fmt: skip
def test_merge_options_refuse_booleans_for_numbers_and_non_finite_numbers(options, message):
    with pytest.raises(FleetslamError) as e:
        parse_scenario(changed(lambda r: r["merge"].update(options=options)))
    assert message in str(e.value)
    with pytest.raises(FleetslamError, match=message):
        merge_settings("feature", "auto", None, options)
    assert (
        merge_settings("feature", "auto", None, {"ratio": 0.8, "refine": False}).pair.ratio == 0.8
    )


def test_slam_options_refuse_non_finite_numbers_and_booleans_for_numbers():
    nan = {"method": "grid", "options": {"max_range": float("nan")}}
    with pytest.raises(FleetslamError, match="grid method option max_range: give a finite"):
        parse_scenario(changed(lambda r: r["robots"][0].update(slam=nan)))
    true = {"method": "grid", "options": {"max_range": True}}  # typed float in its signature
    with pytest.raises(FleetslamError, match="grid method option max_range: give a number, not"):
        parse_scenario(changed(lambda r: r["robots"][0].update(slam=true)))
    switch = {"method": "grid", "options": {"join_surfaces": True, "max_range": 8}}
    assert parse_scenario(changed(lambda r: r["robots"][0].update(slam=switch)))


# --- the search target and its time -----------------------------------------------------------
BOX = [[0, 0, 10, 0], [10, 0, 10, 10], [10, 10, 0, 10], [0, 10, 0, 0],  # the building
       [6, 6, 8, 6], [8, 6, 8, 8], [8, 8, 6, 8], [6, 8, 6, 6]]  # fmt: skip  # a closed room


def boxed_search(tmp_path, target, after=2.0, duration=5.0):
    raw = {
        "name": "box",
        "duration": duration,
        "world": {"walls": BOX},
        "robots": [{"name": "m1", "start": [2.0, 2.0, 0.0], "route": [[4.0, 2.0]]}],
        "merge": {"every": 1.0},
        "search": {
            "target": target,
            "after": after,
            "robots": [{"name": "s1", "start": [3.0, 4.0, 0.0]}],
        },
    }
    path = tmp_path / "box.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize(
    "target, message",
    [
        ([6.0, 7.0], "search.target (6, 7) is 0.00 m from a wall: move it at least 0.1 m"),
        ([8.0, 8.0], "search.target (8, 8) is 0.00 m from a wall"),  # a corner
        ([0.04, 5.0], "search.target (0.04, 5) is 0.04 m from a wall"),
        ([7.0, 7.0], "search.target (7, 7) is not in the free space the cars can reach"),
    ],
)
def test_a_search_target_must_be_in_free_space(capsys, tmp_path, target, message):
    path = boxed_search(tmp_path, target)
    line = one_error(capsys, ["run", path, "--no-record", "--out", tmp_path / "run"])
    assert message in line
    assert not (tmp_path / "run").exists()


def test_a_search_target_inside_a_thick_wall_of_a_map_world(capsys, tmp_path):
    depot = builtin_scenarios()["depot_real_map"]
    raw = yaml.safe_load(depot.read_text())
    raw["world"]["map"] = str(data_file("maps/depot.yaml"))  # skips without the real data
    raw["search"] = {"target": [0.0, 0.0], "robots": [{"name": "s1", "start": [0, 0, 0]}]}
    raw["search"]["robots"][0]["start"] = raw["robots"][0]["start"]
    from fleetslam.scenarios.world import world_walls
    from fleetslam.sim.occupancy import rasterize

    spec = parse_scenario(raw)
    walls = world_walls(spec, depot.parent)
    occupied, origin = rasterize(walls, 0.05)
    # the middle of the thickest occupied block: more than 0.1 m from its outline
    from scipy import ndimage

    depth = ndimage.distance_transform_edt(occupied)
    row, col = divmod(int(depth.argmax()), occupied.shape[1])
    assert depth[row, col] * 0.05 > 0.1
    x, y = origin[0] + (col + 0.5) * 0.05, origin[1] + (occupied.shape[0] - row - 0.5) * 0.05
    raw["search"]["target"] = [float(x), float(y)]
    path = tmp_path / "depot.yaml"
    path.write_text(yaml.safe_dump(raw))
    line = one_error(capsys, ["run", path, "--no-record", "--out", tmp_path / "run"])
    # its walls outline every occupied cell: refused as near a wall or as not reachable
    assert line.startswith(f"error: search.target ({x:g}, {y:g}) is "), line
    assert "from a wall" in line or "not in the free space the cars can reach" in line, line


def test_a_reachable_target_is_accepted(tmp_path):
    from fleetslam.scenarios.schema import check_against_world, load_scenario
    from fleetslam.sim.occupancy import walls_bounds

    spec, _ = load_scenario(str(boxed_search(tmp_path, [4.0, 8.0])))
    check_against_world(spec, walls_bounds(BOX), BOX)  # no error


@pytest.mark.parametrize("after, duration", [(5.0, 5.0), (9.0, 5.0)])
def test_search_after_the_end_is_refused(capsys, tmp_path, after, duration):
    path = boxed_search(tmp_path, [4.0, 8.0], after=after, duration=duration)
    line = one_error(capsys, ["run", path, "--no-record", "--out", tmp_path / "run"])
    assert f"search.after ({after:g} s) is not before the end of the run" in line
    assert "give a smaller search.after or a longer duration" in line
    line = one_error(capsys, ["run", boxed_search(tmp_path, [4.0, 8.0], after=4.0), "--duration",
                              "3", "--out", tmp_path / "run"])  # fmt: skip
    assert "search.after (4 s) is not before the end of the run (duration 3 s)" in line
    assert not (tmp_path / "run").exists()


# --- ranges of the command line -------------------------------------------------------------
@pytest.mark.parametrize(
    "argv, message",
    [
        (["replay", "LOG", "--r", "1e-300"], "'--r': must be >= 0.1 and <= 100 cells/m"),
        (["replay", "LOG", "--r", "10,0.05"], "'--r': must be >= 0.1"),
        (["replay", "LOG", "--T", "1e-300"], "'--T': must be >= 0.01 and <= 1000 Hz"),
        (["dataset", "split", "LOG", "--parts", "2", "--rate", "1e-300"],
         "'--rate': must be >= 0.01 and <= 1e+06 Hz"),
        (["dataset", "heterogeneous", "loop_qcar", "--r", "8,0.01"], "'--r': must be >= 0.1"),
        (["dataset", "heterogeneous", "loop_qcar", "--T", "1e-300"], "'--T': must be >= 0.01"),
        (["merge", "A", "B", "--option", "ratio=.nan"],
         "feature method option ratio: give a finite number, got nan"),
        (["merge", "A", "B", "--option", "ratio=true"],
         "feature method option ratio: give a number, not true"),
    ],
)  # fmt: skip
def test_command_line_ranges_that_mean_something(capsys, tmp_path, argv, message):
    log = flaser_log(tmp_path / "a.log")
    argv = [str(log) if a == "LOG" else a for a in argv] + ["--out", tmp_path / "out"]
    line = one_error(capsys, argv)
    assert message in line, line
    assert not (tmp_path / "out").exists()


def test_the_replay_api_takes_the_same_bounds():
    assert check_replay_options(0.1, 0.01, 40.0, 0.0)[:2] == (0.1, 0.01)
    with pytest.raises(FleetslamError, match="--r must be >= 0.1"):
        check_replay_options(1e-300, 2.5, 40.0, 0.0)
    with pytest.raises(FleetslamError, match="--T must be >= 0.01"):
        check_replay_options(10, 1e-300, 40.0, 0.0)


def test_split_restamps_at_the_least_rate(tmp_path):
    from fleetslam.slam.log_split import split_log

    log = flaser_log(tmp_path / "a.log", stamps=[5.0] * 12)
    with pytest.raises(FleetslamError, match="--rate must be >= 0.01"):
        split_log(log, 2, tmp_path / "x", rate=1e-300)
    res = split_log(log, 2, tmp_path / "out", rate=0.01)
    assert res.restamped and res.parts[1].last_stamp == "1100.000000"
