"""Target search (issue 15): the signal, the improved PSO, the central localization service,
and office_search end to end."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from fleetslam.merge.localization import MapLocalizer, ScanTracker
from fleetslam.planning.pso import FreeSpace, ParticleSwarm, PsoParams, RandomSearch, repulsion
from fleetslam.scenarios.schema import parse_scenario, resolve_scenario_path
from fleetslam.sim.floorplans import floorplan_walls
from fleetslam.sim.lidar import LidarParams, Rplidar
from fleetslam.sim.occupancy import free_space_mask, rasterize
from fleetslam.sim.signal import SignalParams, TargetSignal, walls_crossed
from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap

WALL = np.array([[5.0, -5.0, 5.0, 5.0]])  # one wall x = 5 from y -5 to 5


def signal(walls=WALL, noise=0.0, seed=0):
    return TargetSignal(
        (0.0, 0.0), walls, SignalParams(noise_db=noise), np.random.default_rng(seed)
    )


# --- the signal ----------------------------------------------------------------------------------
def test_signal_falls_with_distance_and_follows_the_log_distance_law():
    s = signal(walls=np.array([[50.0, 50.0, 51.0, 50.0]]))  # a wall far away
    d = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    values = s.strength(np.stack([d, np.zeros_like(d)], axis=1))
    assert np.all(np.diff(values) < 0)
    # n = 2: 6.02 dB per doubling of the distance
    np.testing.assert_allclose(np.diff(values), -20 * np.log10(2), atol=1e-9)


def test_a_wall_lowers_the_signal_by_its_loss_and_blocks_the_line_of_sight():
    s = signal()
    before, behind = s.strength(np.array([[4.9, 0.0], [5.1, 0.0]]))
    clean = 20 * np.log10(5.1 / 4.9)
    assert before - behind == pytest.approx(clean + SignalParams().wall_loss_db)
    assert s.line_of_sight((4.9, 0.0)) and not s.line_of_sight((5.1, 0.0))
    assert s.detects((1.0, 0.5), 1.5) and not s.detects((5.5, 0.0), 1.5)
    # crossing counts: a box crossed through counts its two sides
    box = np.array([[2, -1, 2, 1], [2, 1, 3, 1], [3, 1, 3, -1], [3, -1, 2, -1]], float)
    assert walls_crossed(box, (0, 0), [[4, 0], [1, 0], [4, 3]]).tolist() == [2, 0, 0]


def test_signal_noise_is_seeded():
    a = [signal(noise=2.0, seed=3).measure((2.0, 1.0)) for _ in range(2)]
    b = signal(noise=2.0, seed=4).measure((2.0, 1.0))
    assert a[0] == a[1] != b


# --- PSO on a synthetic map ------------------------------------------------------------------
def open_room(size=20.0, res=0.1, block=None) -> OccupancyMap:
    """A free square room of ``size`` m with walls around (and an optional blocked box)."""
    n = int(size / res)
    p = np.zeros((n, n), np.float32)
    p[0, :] = p[-1, :] = p[:, 0] = p[:, -1] = 1.0
    if block is not None:
        r0, r1, c0, c1 = block
        p[r0:r1, c0:c1] = 1.0
    return OccupancyMap(p, res, (0.0, 0.0, 0.0))


def test_pso_converges_on_a_smooth_signal_with_goals_always_on_free_cells():
    grid = open_room(block=(60, 140, 90, 110))  # a pillar in the middle
    free = FreeSpace(grid, clearance=0.35)
    source = np.array([16.0, 15.0])
    rng = np.random.default_rng(1)
    swarm = ParticleSwarm(6, PsoParams(), np.random.default_rng(2))
    x = np.column_stack([rng.uniform(1, 5, 6), rng.uniform(1, 5, 6)])
    for _ in range(25):
        for _ in range(5):  # readings along the way (here: at the goal, with noise)
            for i, xi in enumerate(x):
                swarm.observe(i, xi, -np.linalg.norm(xi - source) + rng.normal(0, 0.1))
        goals = swarm.next_goals(x, free)
        assert all(free.is_valid(g) for g in goals)
        x = goals
    assert np.linalg.norm(swarm.best.position - source) < 1.0
    assert np.median(np.linalg.norm(x - source, axis=1)) < 3.0


def test_asynchronous_steps_move_only_the_idle_robots_away_from_busy_goals():
    grid = open_room()
    free = FreeSpace(grid, clearance=0.35)
    swarm = ParticleSwarm(3, PsoParams(), np.random.default_rng(0))
    x = np.array([[5.0, 5.0], [10.0, 10.0], [15.0, 5.0]])
    for i, xi in enumerate(x):
        for _ in range(5):
            swarm.observe(i, xi, -np.linalg.norm(xi - [10.0, 10.0]))
    active = np.array([True, False, False])
    busy = np.array([[10.0, 10.0]])  # robot 1 drives to the best place found so far
    goals = swarm.next_goals(x, free, active, busy_goals=busy)
    np.testing.assert_array_equal(goals[1:], x[1:])  # the others drive on
    assert free.is_valid(goals[0]) and not np.allclose(goals[0], x[0])
    alone = ParticleSwarm(3, PsoParams(), np.random.default_rng(0))
    for i, xi in enumerate(x):
        for _ in range(5):
            alone.observe(i, xi, -np.linalg.norm(xi - [10.0, 10.0]))
    unpushed = alone.next_goals(x, free, active)
    # the same draws: only the busy goal's push differs, and it pushes away from that goal
    assert np.linalg.norm(goals[0] - busy[0]) >= np.linalg.norm(unpushed[0] - busy[0]) - 1e-9


def test_repulsion_pushes_close_goals_apart_and_leaves_far_ones():
    push = repulsion([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]], gain=1.0, radius=2.0)
    np.testing.assert_allclose(push, [[-0.5, 0], [0.5, 0], [0, 0]])
    fixed = repulsion([[0.0, 0.0]], gain=1.0, radius=2.0, fixed=[[1.0, 0.0]])
    np.testing.assert_allclose(fixed, [[-0.5, 0]])
    assert np.isfinite(repulsion([[1.0, 1.0], [1.0, 1.0]], 1.0, 2.0)).all()


def test_random_goals_are_free_and_reachable():
    grid = open_room(block=(0, 200, 95, 105))  # a wall splitting the room in two
    free = FreeSpace(grid, clearance=0.35)
    search = RandomSearch(3, np.random.default_rng(0))
    x = np.array([[2.0, 10.0], [3.0, 3.0], [17.0, 10.0]])
    for _ in range(10):
        goals = search.next_goals(x, free)
        assert all(free.is_valid(g) for g in goals)
        assert (goals[:2, 0] < 9.5).all() and goals[2, 0] > 10.5  # never across the wall


# --- the central localization service --------------------------------------------------------
@pytest.fixture(scope="module")
def office_map():
    """The office as a perfect global map (walls occupied, the inside free), 5 cm cells."""
    walls = floorplan_walls("office")
    res = 0.05
    occ, origin = rasterize(walls, res)
    inside = free_space_mask(occ, res, origin, (2.0, 8.75))
    p = np.where(occ, 1.0, np.where(inside, 0.0, np.nan))
    return walls, OccupancyMap(p, res, (origin[0], origin[1], 0.0))


def test_searcher_is_relocalized_then_tracked_within_10_cm_median(office_map):
    walls, grid = office_map
    localizer = MapLocalizer(grid)
    lidar = Rplidar(LidarParams(beams=360, max_range=8.0), np.random.default_rng(0))
    tracker = ScanTracker(localizer, relocalize_every=1)
    rng = np.random.default_rng(3)
    # a drive out of S3 into the corridor: truth, and odometry with drift
    xs = np.linspace(16.0, 20.0, 40)
    truth = np.column_stack([xs, 6.5 + 0.5 * np.sin(xs), np.full_like(xs, 0.3)])
    odometry, errors = truth[0].copy(), []
    for k, pose in enumerate(truth):
        if k:
            step = se2.relative(truth[k - 1], pose)
            odometry = se2.compose(odometry, step * (1 + rng.normal(0, 0.05, 3)))
        estimate = tracker.update(lidar.scan(walls, 0.0, pose).points(), odometry)
        assert estimate is not None, f"not localized at scan {k}"
        errors.append(np.hypot(*(estimate[:2] - pose[:2])))
    assert np.median(errors) < 0.1 and max(errors) < 0.2


def test_a_scan_that_sees_too_little_is_not_localized(office_map):
    walls, grid = office_map
    lidar = Rplidar(LidarParams(beams=360, max_range=1.0), np.random.default_rng(0))
    found = MapLocalizer(grid).relocalize(lidar.scan(walls, 0.0, np.array([26.5, 4.0, 0])).points())
    assert found.pose is None and "returns" in found.reason


# --- office_search, trimmed ------------------------------------------------------------------
def trimmed_search(seed: int) -> dict:
    """office_search (mapping for 100 s) with four searchers (one blind: its 0.5 m lidar sees
    nothing in a corner of S4) and a target in S3 the searchers reach in tens of seconds."""
    raw = yaml.safe_load(resolve_scenario_path("office_search").read_text())
    raw["seed"], raw["duration"] = seed, 220
    search = raw["search"]
    search["after"], search["target"] = 100, [22.0, 6.0]
    search["robots"] = search["robots"][1:3] + search["robots"][5:6]
    search["robots"] += [{"name": "blind", "start": [28.5, 1.0, 1.57],
                          "lidar": {"beams": 360, "max_range": 0.5}}]  # fmt: skip
    return raw


@pytest.mark.parametrize("seed", [1, 3])
def test_pso_finds_the_target_in_office_search(seed, fleetslam_run):
    result = fleetslam_run(trimmed_search(seed))
    m = result.metrics["search"]
    assert m["found"] and m["found_by"] in ("s2", "s3", "s6"), m
    assert 0 < m["time_s"] < 120 and m["iterations"] >= 1 and m["distance_m"] > 0
    assert result.metrics["sim_seconds"] < 220  # the run stopped once the target was found
    assert isinstance(m["restarts"], int) and m["restarts"] >= 0
    for name in ("s2", "s3", "s6"):
        assert m["localization_error_m"][name] < 0.15
        s = m["searchers"][name]
        assert s["relocalizations"] >= 1 and s["relocalizations"] >= s["lost"]
        assert 0.0 < s["last_score"] <= 1.0
    # the blind searcher says it is not localized and was never moved
    blind = m["searchers"]["blind"]
    assert not blind["localized"] and m["localization_error_m"]["blind"] is None
    assert blind["distance_m"] < 0.01 and blind["goals"] == 0
    assert blind["relocalizations"] == 0
    written = json.loads((result.out_dir / "metrics.json").read_text())["search"]
    assert written["searchers"]["blind"]["last_score"] is None  # never matched a scan
    assert "returns" in blind["relocalization_failure"]


# --- the schema ---------------------------------------------------------------------------------
BASE = {
    "name": "t",
    "duration": 5,
    "world": {"floorplan": "office"},
    "robots": [{"name": "q1", "start": [2.0, 3.0, 0.0]}],
    "search": {"target": [25.0, 15.0], "robots": [{"name": "s1", "start": [3.0, 6.0, 0.0]}]},
}


def with_search(**changes):
    return {**BASE, "search": {**BASE["search"], **changes}}


@pytest.mark.parametrize(
    "raw, message",
    [
        (with_search(detect_range=0), "search.detect_range"),
        (with_search(after=-1), "search.after"),
        (with_search(algorithm="psoo"), "did you mean 'pso'"),
        (with_search(targt=[1, 1]), "did you mean 'target'"),
        (with_search(robots=[]), "search.robots"),
        (with_search(robots=[{"name": "q1", "start": [3, 6, 0]}]), "mapping robots' names"),
        (with_search(robots=[{"name": "s", "start": [3, 6, 0]}] * 2), "unique"),
        (with_search(robots=[{"name": "s", "start": [3, 6, 0], "lidar": {"rate": 40}}]), "rate"),
    ],
)
def test_bad_search_entries_are_one_line_errors(raw, message):
    with pytest.raises(FleetslamError, match=message) as e:
        parse_scenario(raw)
    assert "\n" not in str(e.value)


def test_cli_refuses_a_target_outside_the_world_with_exit_2(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(with_search(target=[45.0, 5.0])))
    done = subprocess.run(
        [sys.executable, "-m", "fleetslam", "run", str(path), "--no-record",
         "--out", str(tmp_path / "out")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert "search.target (45, 5) is outside the world" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_without_after_the_search_switches_on_once_the_map_stops_growing(tmp_path):
    """No ``after``: the searchers switch on when the mapping is done, here when the mapping
    car's map (no merger: its own map is the global one) stops growing after its route."""
    from fleetslam.scenarios.runner import run_scenario
    from tests.test_exploration import ROOMS

    raw = {
        "name": "rooms_search",
        "seed": 2,
        "duration": 70,
        "world": {"walls": ROOMS},
        "robots": [{"name": "m", "start": [1.5, 1.5, 0.0], "route": [[10.5, 1.5]],
                    "slam": {"r": 10, "T": 2.5}}],
        "search": {"target": [6.0, 2.3], "robots": [
            {"name": "s", "start": [2.5, 2.4, 0.0], "lidar": {"beams": 360, "max_range": 8}}
        ]},
    }  # fmt: skip
    result = run_scenario(parse_scenario(raw), tmp_path / "run", record=False, slam_workers=0)
    m = result.metrics["search"]
    assert m["switched_on_s"] is not None and m["switched_on_s"] > 12.0  # after the route
    assert "stopped growing" in m["switch_reason"] or "coverage" in m["switch_reason"]
    s = m["searchers"]["s"]
    assert s["localized"] and s["goals"] > 0 and m["localization_error_m"]["s"] < 0.15, m
