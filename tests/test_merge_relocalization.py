"""Relocalization (image-stitching map fusion paper, 3.3): a new robot's small local map, built by
scanning from a few places, matched against the global map gives its pose in the global frame."""

import numpy as np
import pytest

from fleetslam.merge.relocalization import pose_in_frame, relocalize
from fleetslam.merge.result import Similarity2D
from fleetslam.slam import se2
from tests.merge_testmaps import crop_pose, free_point, render, synthetic_floorplan

LOCAL = (12.0, 12.0)
ROBOT_LOCAL = np.array([6.0, 6.0, 0.3])  # the robot's pose in its own local map frame


def test_pose_in_frame():
    t = Similarity2D(1.0, 2.0, np.pi / 2, 2.0)
    assert pose_in_frame(t, (1.0, 0.0, 0.25)) == pytest.approx([1.0, 4.0, np.pi / 2 + 0.25])


def scene(seed):
    rng = np.random.default_rng(seed)
    walls = synthetic_floorplan(rng, clutter=0.12)
    size, pose_g = (22.0, 16.0), crop_pose((10.0, 7.0), (22.0, 16.0), 0.0)
    seeds = [free_point(walls, rng, (x, y), 1.0) for x in (3, 8, 13, 18) for y in (3, 7, 11)]
    global_map = render(walls, pose_g, size, 0.05, seeds)
    robot = free_point(walls, rng, (10.0, 7.0), 6.0)
    pose_l = crop_pose(robot, LOCAL, rng.uniform(-np.pi, np.pi))
    scans = [robot] + [free_point(walls, rng, robot, 3.0) for _ in range(6)]
    local = render(walls, pose_l, LOCAL, rng.choice([0.05, 0.1]), scans, "rays", max_range=6.0)
    true_pose = se2.compose(se2.relative(pose_g, pose_l), ROBOT_LOCAL)
    other = synthetic_floorplan(np.random.default_rng(seed + 50), clutter=0.12)
    spot = free_point(other, rng, (10.0, 7.0), 5.0)
    stranger = render(
        other, crop_pose(spot, LOCAL, 0.2), LOCAL, 0.05, [spot], "rays", max_range=6.0
    )
    return global_map, local, true_pose, stranger


def test_a_new_robot_finds_its_pose_and_a_stranger_is_rejected():
    # benchmarks/merge_graph.py: 6 to 10 of seeds 0-9 relocalize as the feature method evolved
    # (the misses find 5-7 inliers, short of the 8 required), all within 3 cm and 0.1 deg
    found = 0
    for seed in range(4):
        global_map, local, true_pose, stranger = scene(seed)
        r = relocalize(local, global_map, ROBOT_LOCAL, rng=np.random.default_rng(0))
        if r.accepted:
            found += 1
            assert np.linalg.norm(r.pose[:2] - true_pose[:2]) < 0.15
            assert abs(np.degrees(se2.wrap_angle(r.pose[2] - true_pose[2]))) < 1.0
            assert r.pair.a == "global" and r.pair.b == "local"
        lost = relocalize(stranger, global_map, ROBOT_LOCAL, rng=np.random.default_rng(0))
        assert not lost.accepted and lost.pose is None and lost.reason
    assert found >= 2
