"""Scenario validation: every mistake is one line naming the problem."""

import pytest

from fleetslam.scenarios.schema import builtin_scenarios, load_scenario, parse_scenario
from fleetslam.slam.errors import FleetslamError

BASE = {
    "name": "t",
    "duration": 5,
    "world": {"floorplan": "office"},
    "robots": [{"name": "q1", "start": [2.0, 3.0, 0.0]}],
}


def with_(**changes):
    raw = {**BASE, **changes}
    raw["robots"] = [dict(r) for r in raw["robots"]]
    return raw


def test_minimal_scenario_gets_defaults():
    s = parse_scenario(with_())
    assert s.seed == 0 and s.robots[0].lidar.rate == 10 and s.robots[0].slam.r == 20


@pytest.mark.parametrize(
    "raw, message",
    [
        (with_(duraton=3), "unknown key 'duraton'; did you mean 'duration'?"),
        (with_(robots=[{"name": "q", "start": [0, 0, 0], "lidr": {}}]), "did you mean 'lidar'?"),
        (with_(robots=[{"name": "q", "start": [0, 0, 0], "slam": {"R": 1}}]), "did you mean 'r'?"),
        (with_(merge={"methd": "feature"}), "did you mean 'method'?"),
        (with_(duration=0), "duration: Input should be greater than 0"),
        (with_(world={"floorplan": "office", "map": "m.yaml"}), "exactly one of"),
        (with_(robots=[]), "robots"),
        (with_(plan={"robot": "nobody", "goal": [1, 1]}), "plan.robot 'nobody'"),
        (with_(robots=[{"name": "q", "start": [0, 0, 0]}] * 2), "unique"),
        (with_(robots=[{"name": "q", "start": [0, 0, 0], "lidar": {"rate": 40}}]), "rate"),
    ],
)
def test_validation_errors(raw, message):
    with pytest.raises(FleetslamError, match=message.replace("?", r"\?")) as e:
        parse_scenario(raw)
    assert "\n" not in str(e.value)


def test_malformed_yaml_is_one_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nrobots: [\n")
    with pytest.raises(FleetslamError, match="malformed YAML"):
        load_scenario(str(path))


def test_unknown_scenario_name_suggests_builtin():
    with pytest.raises(FleetslamError, match="did you mean 'office_3qcars'"):
        load_scenario("office_3qcar")


def test_every_builtin_scenario_validates():
    names = builtin_scenarios()
    assert "office_3qcars" in names
    for name in names:
        spec, _ = load_scenario(name)
        assert spec.name == name


def test_builtin_routes_clear_the_walls():
    """Every leg of every built-in route keeps 0.3 m from the walls (a QCar is 0.19 m wide),
    except office_faults' qcar4, which drives into a wall on purpose."""
    from fleetslam.scenarios.world import world_walls
    from fleetslam.sim.floorplans import route_clearance

    for name in builtin_scenarios():
        spec, path = load_scenario(name)
        if spec.world.map is not None and not (path.parent / spec.world.map).is_file():
            continue  # a real map from ../shared/data that is not here
        walls = world_walls(spec, path.parent)
        for robot in spec.robots:
            on_purpose = (name, robot.name) == ("office_faults", "qcar4")
            if not isinstance(robot.route, list) or on_purpose:  # none, or route: explore
                continue
            route = [robot.start[:2], *robot.route]
            assert route_clearance(walls, route, closed=robot.loop_route) >= 0.3, (name, robot.name)
