"""Every built-in scenario's cars drive most of their routes without running into each other.

Issue 13: in warehouse_6qcars two cars met head-on in an aisle and stalled after 3.3 m each, so
their maps stopped growing. Only the simulation runs here (no SLAM, no merging, no plan, no
recording), so a scenario takes seconds. Cars that explore (``route: explore``) decide on
their SLAM maps and the merged map, so a scenario with them keeps both and is driven for
EXPLORE_SECONDS: its explorers must not meet either, and must get somewhere.
"""

import numpy as np
import pytest

from fleetslam.scenarios.runner import run_scenario
from fleetslam.scenarios.schema import RobotSpec, builtin_scenarios, load_scenario

COVERED = 0.8  # the share of its route's length (m) a car must drive within the duration
SLOW = {"campus_24qcars"}  # many cars: tens of seconds even without SLAM
EXPLORE_SECONDS = 60.0  # simulated s an exploring scenario is driven (with SLAM and merging)
EXPLORED = 10.0  # m each exploring car drives at least in that time


def route_length(robot: RobotSpec) -> float:
    """Length (m) of the polyline from the car's start through its route's waypoints, with the
    leg back to the first waypoint for a looping route."""
    points = np.array([robot.start[:2], *robot.route], float)
    if robot.loop_route:
        points = np.vstack([points, points[1]])
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def drive_only(name: str, tmp_path):
    """The built-in scenario ``name`` and the per-car metrics of a run of its simulation alone
    (its cars keep their routes, speeds, faults and late joins)."""
    spec, path = load_scenario(name)
    if spec.world.map is not None and not (path.parent / spec.world.map).is_file():
        pytest.skip(f"{name}: its map {spec.world.map} is not here")
    if any(r.explores for r in spec.robots):
        robots = [r if r.explores else r.model_copy(update={"slam": None}) for r in spec.robots]
        duration = min(spec.duration, EXPLORE_SECONDS)
        bare = spec.model_copy(update={"robots": robots, "plan": None, "duration": duration})
    else:
        robots = [r.model_copy(update={"slam": None}) for r in spec.robots]
        # the searchers of a target search stay parked until it switches on, which needs the
        # merged map: the mapping cars' routes are driven by its switch-on time
        duration = spec.search.after if spec.search and spec.search.after else spec.duration
        bare = spec.model_copy(
            update={
                "robots": robots,
                "merge": None,
                "plan": None,
                "search": None,
                "duration": duration,
            }  # fmt: skip
        )
    result = run_scenario(bare, tmp_path / "run", path.parent, record=False)
    return spec, result.metrics["robots"]


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n
        for n in sorted(builtin_scenarios())
    ],
)
def test_cars_cover_their_routes_without_meeting(name, tmp_path):
    """No car touches another; every car drives >= 80 % of its route's length within the
    scenario's duration (a late joiner in the time left after it joins) without touching a
    wall. A kidnapped car is carried off its route (office_faults' qcar4 also drives into a
    wall on purpose first): for it only the first holds. An exploring car has no route: it
    drives EXPLORED metres at least (it may bump a wall: it backs off and re-plans)."""
    spec, metrics = drive_only(name, tmp_path)
    for robot in spec.robots:
        m = metrics[robot.name]
        assert m["car_collisions"] == 0, f"{name}: {robot.name} ran into another car"
        if robot.explores:
            assert m["distance_m"] >= EXPLORED, f"{name}: {robot.name} explored {m['distance_m']} m"
            continue
        if robot.faults.kidnap is not None or robot.route is None:
            continue
        assert m["collisions"] == 0, f"{name}: {robot.name} touched a wall"
        length = route_length(robot)
        assert m["distance_m"] >= COVERED * length, (
            f"{name}: {robot.name} drove {m['distance_m']:.1f} m of its {length:.1f} m route"
        )
