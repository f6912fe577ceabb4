"""Faults as scenario options: each does what it says, the run keeps going, and the metrics
say what happened."""

import numpy as np
import pytest

from fleetslam.scenarios.faults import CarFaults
from fleetslam.scenarios.robot import RobotRun
from fleetslam.scenarios.runner import Every, run_scenario
from fleetslam.scenarios.schema import FaultSpec, load_scenario, parse_scenario
from fleetslam.slam.occupancy_map import OccupancyMap


def robot_with(**faults) -> RobotRun:
    return RobotRun("r", np.zeros(3), faults=CarFaults(spec=FaultSpec(**faults)))


def test_dropout_bursts_follow_their_schedule():
    robot = robot_with(dropout_bursts={"every": 10, "duration": 2, "first": 5})
    blind = [t for t in np.arange(0, 30, 0.5) if robot.faults.blind(t)]
    assert blind == [5.0, 5.5, 6.0, 6.5, 15.0, 15.5, 16.0, 16.5, 25.0, 25.5, 26.0, 26.5]


def published(robot: RobotRun, times) -> dict:
    """Publish a distinct one-cell map at each time; returns map id -> time."""
    ids = {}
    for t in times:
        grid = OccupancyMap(np.array([[t / 100.0]]), 0.1)
        robot.map = lambda g=grid: g  # the car's SLAM map at that time
        robot.publish(t)
        ids[id(grid)] = t
    return ids


def test_late_map_updates_arrive_late():
    robot = robot_with(map_delay=15)
    ids = published(robot, [10, 20])
    assert robot.received_map(20) is None
    assert ids[id(robot.received_map(25))] == 10
    assert ids[id(robot.received_map(40))] == 20


def test_a_lost_link_leaves_the_last_map_sent():
    robot = robot_with(link_lost_at=25)
    ids = published(robot, [10, 20, 30, 40])
    assert ids[id(robot.received_map(40))] == 20


def test_every_fires_once_per_period_even_after_a_gap():
    clock = Every(10.0, first=10.0)
    fired = [t for t in np.arange(0, 45, 0.01) if clock.due(t)]
    assert len(fired) == 4 and fired[0] == pytest.approx(10.0)
    assert clock.due(100.0) and not clock.due(100.5)


FAULTS = {
    "name": "faults_short",
    "seed": 4,
    "duration": 32.0,
    "world": {"floorplan": "office"},
    "robots": [
        {
            "name": "a",
            "start": [2.0, 8.75, 0.0],
            "route": [[26.5, 8.75]],
            "slam": {"r": 10, "T": 2.5},
            "lidar": {"range_noise": 0.03},
            "faults": {
                "dropout_bursts": {"every": 10, "duration": 1, "first": 4},
                "link_lost_at": 25,
            },
        },
        {
            "name": "b",
            "start": [28.0, 9.75, 3.14159],
            "route": [[3.5, 9.75]],
            "slam": {"r": 10, "T": 2.5},
            "faults": {"map_delay": 10},
        },
        {
            "name": "c",
            "start": [25.0, 4.0, 1.5708],
            "route": [[25, 6.0], [27.5, 6.0], [30.0, 6.0]],
            "slam": {"r": 10, "T": 2.5},
            "faults": {"kidnap": {"at": 20, "to": [20.0, 9.25, 3.14159]}},
        },
    ],
    "merge": {"method": "feature", "every": 10},
}


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults")
    return run_scenario(parse_scenario(FAULTS), out, record=False).metrics


def test_faulty_run_completes_and_reports(faulty_run):
    m = faulty_run
    assert m["interrupted"] is False and m["sim_seconds"] == pytest.approx(32.0)
    events = {(e["kind"], e["robot"]): e["at_s"] for e in m["events"]}
    assert events[("link_lost", "a")] == pytest.approx(25.0)
    assert events[("kidnap", "c")] == pytest.approx(20.0)
    a = m["robots"]["a"]
    assert a["blind_scans"] == 3 * 10  # bursts at 4, 14, 24 s, 1 s each at 10 Hz
    assert a["link_lost_at_s"] == 25 and m["robots"]["b"]["map_delay_s"] == 10
    assert np.isfinite(a["ate_rmse_m"]) and a["scans_used"] > 50


def test_car_driven_into_a_wall_is_stopped_and_counted(faulty_run):
    c = faulty_run["robots"]["c"]
    assert c["collisions"] >= 1


def test_merger_accepts_no_wrong_transform(faulty_run):
    for name, score in faulty_run["merge"]["robots"].items():
        if score["merged"] and name != faulty_run["merge"]["reference"]:
            assert score["rotation_error_deg"] < 2.0, name
            assert score["translation_error_m"] < 0.5, name


@pytest.fixture(scope="module")
def office_faults_run(tmp_path_factory):
    spec, path = load_scenario("office_faults", duration=70.0)
    return run_scenario(
        spec, tmp_path_factory.mktemp("office_faults"), path.parent, record=False
    ).metrics


def test_kidnapped_car_is_never_merged_wrongly(office_faults_run):
    """The built-in faults scenario: the merger keeps merging the healthy cars, and the
    kidnapped car's corrupted map is either refused or placed right."""
    merge = office_faults_run["merge"]
    others = [n for n in merge["merged"] if n != merge["reference"]]
    assert others, merge  # merging still works beside the faults
    kidnapped = merge["robots"]["qcar4"]
    if kidnapped["merged"]:
        assert kidnapped["rotation_error_deg"] < 2.0 and kidnapped["translation_error_m"] < 0.5
    assert office_faults_run["robots"]["qcar4"]["collisions"] >= 1  # it drove into the wall
    kinds = {(e["kind"], e["robot"]) for e in office_faults_run["events"]}
    assert {("kidnap", "qcar4"), ("link_lost", "qcar2")} <= kinds
