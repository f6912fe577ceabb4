"""Exploration (issue 15): frontiers and their coordinated assignment on grids with known
answers, the fused decision map, coverage, the schema, and a short run that explores a small
floor plan to 90 % coverage."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from fleetslam.merge.result import Similarity2D
from fleetslam.planning.frontiers import (
    assign_frontiers,
    best_pair,
    discounted_gains,
    find_frontiers,
    frontier_mask,
    fuse_coarse,
    passable,
    travel_distances,
)
from fleetslam.scenarios.exploration import CoverageMeter
from fleetslam.scenarios.runner import run_scenario
from fleetslam.scenarios.schema import parse_scenario
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap
from tests.test_scenarios_run import fleetslam

RES = 0.1  # m/cell of the synthetic grids
CLEAR = 0.375  # m: a car's radius + margin + slack, as the exploration stage asks


def corridor_grid() -> OccupancyMap:
    """A 12 m x 4 m corridor (walls round it), known free in x 4..8 only: two frontiers, one
    at x = 4 (west) and one at x = 8 (east), each 3.8 m long."""
    p = np.full((40, 120), np.nan, np.float32)
    p[:, 40:80] = 0.0
    p[0, :] = p[-1, :] = 1.0
    return OccupancyMap(p, RES)


def test_two_frontiers_with_goals_on_free_standable_cells():
    grid = corridor_grid()
    standable = passable(grid, CLEAR)
    frontiers = find_frontiers(grid, standable)
    assert len(frontiers) == 2
    xs = sorted(f.centroid[0] for f in frontiers)
    assert xs == pytest.approx([4.05, 7.95], abs=0.06)  # the free cells next to the unknown
    for f in frontiers:
        assert standable[f.goal_cell] and grid.free[f.goal_cell]
        assert abs(f.goal[0] - f.centroid[0]) <= 1.0  # within reach of its frontier
        assert f.size_m2 == pytest.approx(f.cells * RES**2)
        assert f.gain_m2 > 4.0  # half its 4 m x 4 m window is unknown


def test_no_frontier_in_a_fully_known_map():
    p = np.zeros((40, 60), np.float32)
    p[0, :] = p[-1, :] = p[:, 0] = p[:, -1] = 1.0
    grid = OccupancyMap(p, RES)
    assert not frontier_mask(grid).any()
    assert find_frontiers(grid, passable(grid, CLEAR)) == []


def test_a_frontier_behind_a_wall_costs_more():
    """A frontier beyond a wall (with a door at its north end) costs the detour: more than the
    same frontier without the wall, which costs its straight-line distance."""

    def hall(wall: bool) -> OccupancyMap:
        p = np.zeros((60, 100), np.float32)  # 10 m x 6 m, all known free
        p[0, :] = p[-1, :] = p[:, 0] = p[:, -1] = 1.0
        if wall:
            p[20:60, 50] = 1.0  # x = 5 m, from the south wall up to y = 4 (a door above)
        p[25:35, -1] = np.nan  # a gap in the east wall: unknown beyond (x = 10, y 2.5..3.5)
        p[25:35, 0] = np.nan  # and in the west wall
        return OccupancyMap(p, RES)

    car = (30, 25)  # (row, col): x = 2.55, y = 2.95, west of the wall
    costs = {}
    for wall in (False, True):
        grid = hall(wall)
        walkable = passable(grid, CLEAR)
        frontiers = sorted(find_frontiers(grid, walkable), key=lambda f: f.centroid[0])
        assert len(frontiers) == 2
        cost = travel_distances(walkable, RES, [car])[0]
        costs[wall] = [cost[f.goal_cell] for f in frontiers]
        crow = [np.hypot(f.goal[0] - 2.55, f.goal[1] - 2.95) for f in frontiers]
    assert costs[False] == pytest.approx(crow, abs=0.3)  # straight there, both
    assert costs[True][0] == pytest.approx(costs[False][0])  # the west one: no wall between
    assert np.isfinite(costs[True][1]) and costs[True][1] > costs[False][1] + 1.0


def test_travel_distances_metric_and_blocked():
    walkable = np.ones((5, 5), bool)
    walkable[:, 2] = False  # a wall cuts the grid in two
    cost = travel_distances(walkable, 0.5, [(0, 0), (2, 2)])
    assert cost[0, 0, 1] == pytest.approx(0.5) and cost[0, 1, 1] == pytest.approx(0.5 * 2**0.5)
    assert np.isinf(cost[0, 0, 3])  # beyond the wall
    assert np.isinf(cost[1]).all()  # a source on a blocked cell reaches nothing


def test_two_cars_get_two_different_frontiers():
    """Both cars are nearer the west frontier; without coordination both would go there. The
    discount round the first car's goal sends the second east."""
    grid = corridor_grid()
    walkable = passable(grid, CLEAR)
    frontiers = find_frontiers(grid, walkable)
    cars = [(20, 45), (20, 50)]  # x = 4.55 and 5.05, mid-corridor: both nearer the west
    rows, cols = zip(*(f.goal_cell for f in frontiers), strict=True)
    costs = travel_distances(walkable, RES, cars)[:, rows, cols]
    gains = [f.gain_m2 for f in frontiers]
    goals = [f.goal for f in frontiers]
    west = int(np.argmin([f.centroid[0] for f in frontiers]))
    alone = assign_frontiers(gains, costs, goals, beta=0.3, spread=12.0)
    assert [f for _, f in alone] != [west, west]
    assert sorted(f for _, f in alone) == [0, 1]
    assert alone[0] == (0, west)  # the nearest pair first (greedy)
    # a single car takes the nearer one; a goal already taken elsewhere lowers its share
    assert assign_frontiers(gains, costs[:1], goals, 0.3, 12.0) == [(0, west)]
    lowered = discounted_gains(gains, goals, [goals[west]], spread=12.0)
    assert lowered[west] == 0.0 and lowered[1 - west] < gains[1 - west]


def test_unreachable_frontiers_are_not_assigned():
    costs = np.array([[np.inf, np.inf]])
    assert assign_frontiers([5.0, 5.0], costs, [[0, 0], [1, 1]], 0.3, 12.0) == []
    assert best_pair([5.0, 5.0], costs, [[0, 0], [1, 1]], 0.3, 12.0) is None
    assert best_pair([], np.zeros((2, 0)), [], 0.3, 12.0) is None  # no frontier


def test_best_pair_is_the_first_greedy_step():
    """Car 1 is nearer the smaller frontier, car 0 far from both: the bigger gain minus the
    cheaper path wins; a goal taken at frontier 1 sends it to frontier 0."""
    gains, goals = [4.0, 6.0], [[0.0, 0.0], [5.0, 0.0]]
    costs = np.array([[9.0, 9.0], [1.0, 2.0]])
    assert best_pair(gains, costs, goals, 0.3, 3.0) == (1, 1)
    assert best_pair(gains, costs, goals, 0.3, 3.0, taken=[goals[1]]) == (1, 0)
    assert (
        best_pair(gains, costs, goals, 0.3, 3.0)
        == assign_frontiers(gains, costs, goals, 0.3, 3.0)[0]
    )


def test_fused_map_keeps_a_thin_turned_wall_closed():
    """A wall one 5 cm cell thick, in a map turned by 30 degrees, stays a closed barrier in the
    10 cm decision map: no 4-connected free path crosses it."""
    p = np.zeros((100, 100), np.float32)  # 5 m x 5 m known free
    p[:, 50] = 1.0  # a wall at x = 2.5 m (its own frame) across the whole map
    fine = OccupancyMap(p, 0.05)
    fused = fuse_coarse([(fine, Similarity2D(1.0, -2.0, np.radians(30)))], 0.1)
    assert fused.free.sum() > 0.8 * (5 * 5 / 0.1**2) / 2  # most of the area is free
    from scipy import ndimage

    labels, n = ndimage.label(fused.free)
    sizes = np.bincount(labels.ravel())[1:]
    assert n >= 2 and np.sort(sizes)[-2] > 0.3 * sizes.max()  # two big halves, not one


def test_coverage_meter_counts_the_free_space_a_map_marks():
    walls = np.array([[0, 0, 4, 0], [4, 0, 4, 3], [4, 3, 0, 3], [0, 3, 0, 0]], float)
    meter = CoverageMeter(walls, [(1.0, 1.0, 0.0)])
    p = np.zeros((40, 50), np.float32)  # free over x -0.5..4.5, y -0.5..3.5 (world)
    full = OccupancyMap(p, 0.1, (-0.5, -0.5, 0.0))
    assert meter.measure([(full, np.zeros(3))]) == pytest.approx(1.0)
    half = p.copy()
    half[:, 25:] = np.nan  # the east half (x > 2) unknown
    assert meter.measure([(OccupancyMap(half, 0.1, (-0.5, -0.5, 0.0)), np.zeros(3))]) == (
        pytest.approx(0.5, abs=0.05)
    )
    # a map in a car's own frame (its start pose) placed by that pose
    start = np.array([1.0, 1.0, np.pi / 2])
    turned = OccupancyMap(np.zeros((50, 40), np.float32), 0.1, (-1.5, -3.5, 0.0))
    assert meter.measure([(turned, start)]) == pytest.approx(1.0)
    assert meter.measure([]) == 0.0


BASE = {
    "name": "t",
    "duration": 5,
    "world": {"floorplan": "office"},
    "robots": [{"name": "q1", "start": [2.0, 3.0, 0.0], "route": "explore"}],
}


@pytest.mark.parametrize(
    "changes, message",
    [
        (
            {"route": "somethingelse"},
            "robots.0.route: give a list of [x, y] waypoints or 'explore'",
        ),
        ({"route": 3}, "robots.0.route: give a list"),
        ({"slam": None}, "route: explore needs its SLAM"),
    ],
)
def test_schema_refuses_other_routes_in_one_line(changes, message):
    raw = {**BASE, "robots": [{**BASE["robots"][0], **changes}]}
    with pytest.raises(FleetslamError) as e:
        parse_scenario(raw)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_schema_explore_entry():
    assert (
        parse_scenario({**BASE, "explore": {"until_coverage": 0.9}}).explore.until_coverage == 0.9
    )
    assert parse_scenario(BASE).robots[0].explores
    for bad, message in [
        ({"until_coverage": 0}, "greater than 0"),
        ({"until_coverage": 1.5}, "less than or equal to 1"),
        ({"until_coverage": float("nan")}, "finite"),
        ({"until_coverag": 0.9}, "did you mean 'until_coverage'"),
    ]:
        with pytest.raises(FleetslamError, match=message):
            parse_scenario({**BASE, "explore": bad})
    waypoints = {**BASE, "robots": [{**BASE["robots"][0], "route": [[3, 3]]}]}
    with pytest.raises(FleetslamError, match="no robot has route: explore"):
        parse_scenario({**waypoints, "explore": {}})


def test_cli_refuses_an_unknown_route_with_exit_2(tmp_path):
    path = tmp_path / "bad.yaml"
    raw = {**BASE, "robots": [{**BASE["robots"][0], "route": "somethingelse"}]}
    path.write_text(yaml.safe_dump(raw))
    done = fleetslam("run", path, "--out", tmp_path / "run")
    assert done.returncode == 2
    assert "robots.0.route" in done.stderr and "'explore'" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr


# Three rooms off a corridor, 14 m x 9 m: the corridor (y 0..3) with a box in it, and rooms
# north of it (y 4..9) behind 1.2 m doors; a car in the corridor cannot see into the rooms'
# far corners, so it has to drive in.
ROOMS = [
    [0, 0, 14, 0], [14, 0, 14, 9], [14, 9, 0, 9], [0, 9, 0, 0],
    [0, 3, 1.9, 3], [3.1, 3, 6.4, 3], [7.6, 3, 10.9, 3], [12.1, 3, 14, 3],
    [4.5, 3, 4.5, 9], [9.5, 3, 9.5, 9],
    [6.5, 1.0, 7.5, 1.0], [7.5, 1.0, 7.5, 1.6], [7.5, 1.6, 6.5, 1.6], [6.5, 1.6, 6.5, 1.0],
]  # fmt: skip


def test_two_cars_explore_three_rooms_to_90_percent(tmp_path):
    """Two cars on their own maps (no merger: coverage is what either car's map marks free)
    explore the rooms: >= 90 % coverage, measured on the truth, without driving into each
    other or into a wall."""
    raw = {
        "name": "rooms",
        "seed": 3,
        "duration": 60,
        "world": {"walls": ROOMS},
        "robots": [
            {"name": "a", "start": [1.5, 1.5, 0.0], "route": "explore", "slam": {"r": 10, "T": 2.5},
             "lidar": {"max_range": 6.0}},
            {"name": "b", "start": [12.5, 1.5, 3.14159], "route": "explore",
             "slam": {"r": 10, "T": 2.5}, "lidar": {"max_range": 6.0}},
        ],
        "explore": {"until_coverage": 0.95},
    }  # fmt: skip
    result = run_scenario(parse_scenario(raw), tmp_path / "run", record=False, slam_workers=0)
    explored = result.metrics["exploration"]
    assert explored["coverage"] >= 0.9, explored
    assert explored["time_to_90_s"] is not None and explored["time_to_90_s"] <= 60
    assert explored["distance_m"] > 5.0
    assert result.metrics["sim_seconds"] <= 60  # until_coverage ends the run early or on time
    robots = result.metrics["robots"]
    assert all(robots[n]["car_collisions"] == 0 for n in ("a", "b"))
    # the safety stop on the car's own lidar: it backs off before the wall (3 bumps without)
    assert all(robots[n]["collisions"] == 0 for n in ("a", "b"))
    assert explored["safety_stops"] >= 1
    assert explored["distance_m"] == pytest.approx(
        robots["a"]["distance_m"] + robots["b"]["distance_m"]
    )
