"""Planning on occupancy grids: clearance maths, collision-free paths, determinism, errors."""

import math

import numpy as np
import pytest
from scipy import ndimage

from fleetslam.planning import drive_segments, inflated_obstacles, plan_path, valid_cells
from fleetslam.planning.clearance import cell_clearance, min_clearance, point_clearance
from fleetslam.planning.planners import PLANNERS, register_planner
from fleetslam.planning.spaces import SPACES, register_space, turning_radius
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap

RES = 0.05


def room_map(origin=(-1.0, 2.0, 0.0), door_unknown=False):
    """5 x 4 m room: a wall from the top down to 1 m above the floor splits it in two; an unknown
    block sits in the right half. Row 0 is the top."""
    p = np.zeros((80, 100), np.float32)
    p[0, :] = p[-1, :] = p[:, 0] = p[:, -1] = 1.0
    p[:60, 48:52] = 1.0
    p[10:30, 70:90] = np.nan
    if door_unknown:
        p[60:79, 48:52] = np.nan
    return OccupancyMap(p, RES, origin)


def at(grid, row, col):
    """Map-frame centre of a cell."""
    return tuple(grid.cell_to_world([row], [col])[0])


START, GOAL = (20, 20), (50, 80)


def dense(path, step):
    """Points every <= step metres along the polyline (independent of the library's sampler)."""
    out = [path[:1, :2]]
    for a, b in zip(path[:-1, :2], path[1:, :2], strict=True):
        n = max(1, math.ceil(np.linalg.norm(b - a) / step))
        out.append(a + (b - a) * np.linspace(0, 1, n + 1)[1:, None])
    return np.concatenate(out)


def brute_clearance(grid, mask, points):
    """Exact distance (m) from points to the union of the mask's cells as closed squares."""
    px = grid.world_to_pixel(points)
    rows, cols = np.nonzero(mask)
    centres = np.stack([cols + 0.5, rows + 0.5], -1)
    gap = np.maximum(np.abs(px[:, None, :] - centres[None]) - 0.5, 0.0)
    return np.sqrt((gap**2).sum(-1)).min(1) * grid.resolution


def assert_clear(grid, result, radius, mask=None):
    samples = dense(result.path, RES / 4)
    d = brute_clearance(grid, grid.occupied if mask is None else mask, samples)
    assert d.min() >= radius, f"path comes {d.min():.3f} m from an obstacle"
    assert result.min_clearance_m == pytest.approx(
        brute_clearance(grid, grid.occupied, samples).min(), abs=1e-6
    )


def test_cell_clearance_is_the_square_to_square_distance():
    rng = np.random.default_rng(4)
    blocked = rng.random((30, 40)) < 0.02
    got = cell_clearance(blocked, 0.1)
    br, bc = np.nonzero(blocked)
    r, c = np.mgrid[:30, :40]
    dr = np.maximum(np.abs(r[..., None] - br) - 1, 0)
    dc = np.maximum(np.abs(c[..., None] - bc) - 1, 0)
    want = np.sqrt(dr**2 + dc**2).min(-1) * 0.1
    np.testing.assert_allclose(got, want, atol=1e-4)


def test_inflated_obstacles_cover_every_cell_too_close_to_a_wall():
    grid = room_map()
    inflated = inflated_obstacles(grid, 0.25, 0.05)
    # allowed cells next to an inflated one: where the test bites
    edge = ~inflated & ndimage.binary_dilation(inflated)
    rows, cols = np.nonzero(edge)
    # the corners of every allowed cell are at least radius + margin from blocked cells
    for dr, dc in ((0, 0), (0, 1), (1, 0), (1, 1)):
        corners = grid.cell_to_world(rows + dr - 0.5, cols + dc - 0.5)
        assert brute_clearance(grid, ~grid.free, corners).min() >= 0.3 - 1e-9
    assert inflated[grid.occupied].all() and inflated[~grid.known].all()
    assert (~inflated).sum() > 0.3 * inflated.size


def test_point_clearance_is_exact():
    grid = room_map(origin=(0.3, -0.2, 0.4))
    rng = np.random.default_rng(1)
    lo, hi = np.array(grid.extent()[::2]), np.array(grid.extent()[1::2])
    pts = lo + rng.random((300, 2)) * (hi - lo)
    want = brute_clearance(grid, grid.occupied, pts)
    np.testing.assert_allclose(point_clearance(grid, grid.occupied, pts), want)
    rows, cols = grid.world_to_cell(pts)
    inside = grid.contains(rows, cols)
    free = np.zeros(len(pts), bool)
    free[inside] = grid.free[rows[inside], cols[inside]]
    assert min_clearance(grid, grid.occupied, pts[free]) == pytest.approx(want[free].min())


def test_turning_radius_of_the_qcar():
    assert turning_radius() == pytest.approx(0.256 / math.tan(0.6))
    assert 0.36 < turning_radius() < 0.38


def test_registries_refuse_duplicates():
    with pytest.raises(ValueError, match="already registered"):
        register_planner(PLANNERS["rrt"])
    with pytest.raises(ValueError, match="already registered"):
        register_space(SPACES["r2"])


COMBINATIONS = [
    (p, s) for p in PLANNERS for s in SPACES
    if SPACES[s].symmetric or not PLANNERS[p].needs_symmetric_space
]  # fmt: skip


@pytest.mark.parametrize("planner, space", COMBINATIONS)
def test_every_planner_and_space_finds_a_collision_free_path(planner, space):
    grid = room_map()
    start, goal = at(grid, *START), at(grid, *GOAL)
    limit = 1.0 if planner == "rrtstar" else 5.0  # rrtstar always runs to its limit
    r = plan_path(grid, start, goal, planner=planner, space=space, time_limit=limit, seed=2)
    assert r.found and r.planner == planner and r.space == space
    assert r.path.shape[1] == (3 if SPACES[space].has_yaw else 2)
    np.testing.assert_allclose(r.path[0, :2], start, atol=1e-6)
    np.testing.assert_allclose(r.path[-1, :2], goal, atol=1e-6)
    # it has to go through the door below the wall, so it is longer than the straight line
    assert r.length_m > np.hypot(*np.subtract(goal, start)) + 0.3
    assert_clear(grid, r, 0.25)
    # forbidden unknown cells are avoided by the radius as well
    assert_clear(grid, r, 0.25, mask=~grid.free)


def test_path_is_clear_on_a_rotated_map_with_a_large_radius():
    grid = room_map(origin=(2.0, -3.0, 0.7))
    # no margin: the clearance guarantee holds for every point of the path, not only the states
    r = plan_path(grid, at(grid, *START), at(grid, *GOAL), radius=0.35, margin=0.0, seed=5)
    assert_clear(grid, r, 0.35)
    assert r.min_clearance_m >= 0.35


def test_same_seed_same_path_other_seed_other_path():
    grid = room_map()
    start, goal = at(grid, *START), at(grid, *GOAL)
    for planner in ("rrt", "rrtconnect"):
        a = plan_path(grid, start, goal, planner=planner, seed=7).path
        b = plan_path(grid, start, goal, planner=planner, seed=7).path
        c = plan_path(grid, start, goal, planner=planner, seed=8).path
        np.testing.assert_array_equal(a, b)
        assert a.shape != c.shape or not np.array_equal(a, c)


@pytest.mark.parametrize("space", ["reeds-shepp", "dubins"])
def test_car_paths_respect_the_start_and_goal_yaw(space):
    grid = room_map()
    start, goal = at(grid, *START) + (math.pi / 2,), at(grid, *GOAL) + (-math.pi / 2,)
    r = plan_path(grid, start, goal, planner="rrtconnect", space=space, seed=1, time_limit=5)
    assert r.path[0, 2] == pytest.approx(math.pi / 2)
    assert r.path[-1, 2] == pytest.approx(-math.pi / 2)
    if space == "dubins":
        assert [d for d, _ in drive_segments(r.path)] == [1]
        # forwards only, and the heading turns no faster than the turning radius allows
        d = np.diff(r.path[:, :2], axis=0)
        heading = np.stack([np.cos(r.path[:-1, 2]), np.sin(r.path[:-1, 2])], -1)
        assert np.all((d * heading).sum(1) > 0)
        turn = np.abs(np.angle(np.exp(1j * np.diff(r.path[:, 2]))))
        assert np.all(turn <= np.linalg.norm(d, axis=1) / turning_radius() + 1e-3)


def test_headings_left_out_follow_a_quick_r2_plan():
    grid = room_map()
    r = plan_path(grid, at(grid, *START), at(grid, *GOAL), planner="rrtconnect", space="se2")
    guide = plan_path(grid, at(grid, *START), at(grid, *GOAL), planner="rrtconnect").path
    (dx0, dy0), (dx1, dy1) = guide[1] - guide[0], guide[-1] - guide[-2]
    assert r.path[0, 2] == pytest.approx(math.atan2(dy0, dx0))
    assert r.path[-1, 2] == pytest.approx(math.atan2(dy1, dx1))


def test_reeds_shepp_backs_out_of_a_dead_end():
    # A 0.9 m dead-end corridor is far too narrow to turn a car round in: facing its end, the
    # only way out starts by reversing.
    p = np.zeros((60, 60), np.float32)
    p[0, :] = p[-1, :] = p[:, 0] = p[:, -1] = 1.0
    p[20, 30:] = p[39, 30:] = 1.0
    grid = OccupancyMap(p, RES)
    start, goal = at(grid, 30, 50) + (0.0,), at(grid, 8, 8) + (0.0,)
    r = plan_path(grid, start, goal, planner="rrtconnect", space="reeds-shepp", time_limit=5)
    assert -1 in [d for d, _ in drive_segments(r.path)]
    assert_clear(grid, r, 0.25)


def test_unknown_cells_forbidden_then_allowed():
    grid = room_map(door_unknown=True)
    start, goal = at(grid, *START), at(grid, *GOAL)
    with pytest.raises(FleetslamError, match="cannot be reached") as e:
        plan_path(grid, start, goal)
    assert e.value.exit_code == 3
    r = plan_path(grid, start, goal, allow_unknown=True, seed=3)
    assert_clear(grid, r, 0.25)
    rows, cols = grid.world_to_cell(dense(r.path, RES / 4))
    assert np.isnan(grid.probability[rows, cols]).any()  # it did go through the unknown door


def code3(grid, start, goal, match, **kw):
    with pytest.raises(FleetslamError, match=match) as e:
        plan_path(grid, start, goal, **kw)
    assert e.value.exit_code == 3
    assert "\n" not in str(e.value)


def test_planning_failures_exit_3():
    grid = room_map()
    start, goal = at(grid, *START), at(grid, *GOAL)
    code3(grid, at(grid, 30, 49), goal, "start .* occupied")
    code3(grid, start, at(grid, 20, 80), "goal .* unknown")
    code3(grid, (-5.0, 0.0), goal, "start .* outside the map")
    code3(grid, start, (100.0, 3.0), "goal .* outside the map")
    code3(grid, at(grid, 20, 4), goal, "start .* of an obstacle")
    code3(grid, start, goal, "cannot be reached", radius=0.6)
    sealed = room_map()
    sealed.probability[55:79, 48:52] = 1.0
    code3(sealed, start, goal, "cannot be reached")


def test_no_path_within_the_time_exits_3():
    # Reachable, but a tenth of a millisecond is not enough to find the way through the door.
    grid = room_map()
    code3(grid, at(grid, *START), at(grid, *GOAL), "no path", time_limit=1e-4)


def test_an_iteration_budget_plans_alike_however_long_it_takes():
    # A busy CPU must not change a run: the budget counts iterations, not seconds, so a time
    # limit too short for the search does not cut it short.
    grid = room_map()
    start, goal = at(grid, *START), at(grid, *GOAL)
    a = plan_path(grid, start, goal, space="dubins", seed=7, iterations=5000).path
    b = plan_path(grid, start, goal, space="dubins", seed=7, iterations=5000, time_limit=1e-4)
    np.testing.assert_array_equal(a, b.path)
    code3(grid, start, goal, "within 3 iterations", iterations=3)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"planner": "rrtt"}, "did you mean 'rrt'"),
        ({"iterations": 0}, "iterations"),
        ({"iterations": 2.5}, "iterations"),
        ({"space": "se3"}, "unknown state space"),
        ({"radius": -1.0}, "radius"),
        ({"time_limit": 0.0}, "time limit"),
        ({"seed": -1}, "seed"),
        ({"planner": "rrtstar", "space": "dubins"}, "use rrt or rrtconnect"),
    ],
)
def test_bad_arguments_exit_2(kw, match):
    grid = room_map()
    with pytest.raises(FleetslamError, match=match) as e:
        plan_path(grid, at(grid, *START), at(grid, *GOAL), **kw)
    assert e.value.exit_code == 2


def test_to_json_has_exactly_the_cli_keys():
    grid = room_map()
    js = plan_path(grid, at(grid, *START), at(grid, *GOAL), space="se2").to_json()
    assert list(js) == [
        "found", "planner", "space", "length_m", "min_clearance_m", "seconds", "path",
    ]  # fmt: skip
    assert js["found"] is True and all(len(p) == 3 for p in js["path"])


def test_plans_on_a_real_map(data_dir):
    from scipy.spatial import cKDTree

    from fleetslam.slam.map_server import read_map

    grid = read_map(data_dir / "maps" / "aws_small_house" / "map.yaml")
    # two far-apart cells with room to spare, in the largest region the robot fits in
    ok = cell_clearance(~grid.free, grid.resolution) >= 0.4
    labels, _ = ndimage.label(ok, structure=np.ones((3, 3)))
    pts = grid.cell_to_world(*np.nonzero(labels == np.bincount(labels[ok]).argmax()))
    a = pts[np.argmax(np.linalg.norm(pts - pts[0], axis=1))]
    b = pts[np.argmax(np.linalg.norm(pts - a, axis=1))]
    r = plan_path(grid, a, b, planner="rrtconnect", time_limit=10.0, seed=1)
    assert r.length_m >= np.linalg.norm(b - a) > 10.0
    # independent and conservative: distance to an occupied cell's centre minus its half diagonal
    centres = grid.cell_to_world(*np.nonzero(grid.occupied))
    d, _ = cKDTree(centres).query(dense(r.path, grid.resolution / 4))
    assert (d - grid.resolution / np.sqrt(2)).min() >= 0.25


def test_valid_cells_are_where_plan_path_lets_the_centre_be():
    grid = room_map()
    clear = cell_clearance(~grid.free, grid.resolution)
    r2 = valid_cells(grid, 0.25, 0.05)
    assert np.array_equal(r2, clear >= 0.25 + 0.05 + 0.5 * RES / 2)  # half a motion step
    assert np.array_equal(valid_cells(grid, 0.25, 0.05, clearance=clear), r2)
    assert not (r2 & ~grid.free).any()
    dubins = valid_cells(grid, 0.25, 0.05, "dubins", turning_radius=0.01)
    assert (dubins <= r2).all() and dubins.sum() < r2.sum()  # and the chords' sagitta
    # a precomputed clearance plans the same path
    kw = {"planner": "rrtconnect", "seed": 3, "iterations": 5000}
    given = plan_path(grid, at(grid, *START), at(grid, *GOAL), clearance=clear, **kw)
    assert np.array_equal(given.path, plan_path(grid, at(grid, *START), at(grid, *GOAL), **kw).path)
    with pytest.raises(FleetslamError, match="one value per map cell"):
        plan_path(grid, at(grid, *START), at(grid, *GOAL), clearance=clear[1:], **kw)
