"""Histogram map fusion (histogram map fusion paper, Algorithm 1) on its own assumptions: maps of
the same, complete area, the same pixel size after resampling from metadata, a small rotation."""

import numpy as np
import pytest

from fleetslam.merge import histogram as H
from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.methods import pair_method
from tests.merge_testmaps import crop_pose, render, synthetic_floorplan, truth

SIZE = (24.0, 18.0)  # crops larger than the 20 x 14 m building: complete maps


def complete_pair(seed, res_a=0.05, res_b=0.05, max_deg=3.0, max_shift=1.5):
    rng = np.random.default_rng(seed)
    walls = synthetic_floorplan(rng)
    pose_a = crop_pose((10.0, 7.0), SIZE, 0.0)
    theta = np.radians(rng.uniform(-max_deg, max_deg))
    pose_b = crop_pose(np.array([10.0, 7.0]) + rng.uniform(-max_shift, max_shift, 2), SIZE, theta)
    a = render(walls, pose_a, SIZE, res_a, viewpoints=[(10.0, 7.0)])
    b = render(walls, pose_b, SIZE, res_b, viewpoints=[(10.0, 7.0)])
    return a, b, truth(pose_a, pose_b)


def test_bins_and_window_follow_eqs_1_to_4():
    hist = np.array([0, 0, 1, 5, 5, 0, 0, 9, 1, 0, 0, 0])
    assert H.bins(hist, 2).tolist() == [0, 6, 5, 9, 1, 0]
    # 10% of the largest bin (9) is 0.9: bins 1..4 exceed it -> pixels [2, 10)
    assert H.window_of_interest(H.bins(hist, 2), 2, 0.1) == (2, 10)
    # moved by 7 pixels, the bins (aligned to pixel 0) regroup: [8,10):1 [10,12):10 [14,16):10
    assert H.axis_window(np.repeat(np.arange(12), hist) + 7, 2, 0.1) == (10, 16)


def test_best_shift_finds_the_least_manhattan_distance():
    rng = np.random.default_rng(3)
    base = np.zeros(200, int)
    base[40:160] = rng.integers(0, 20, 120)
    source = np.roll(base, -17)  # the source sits 17 pixels lower
    s, d = H.best_shift(base, source, (40, 160), 2)
    assert (s, d) == (17, 0.0)


def test_regression_angle_of_a_line():
    x = np.linspace(0, 10, 50)
    pts = np.stack([x, 0.1 * x + 2], -1)
    assert H.regression_angle(pts) == pytest.approx(np.arctan(0.1))
    steep = pts[:, ::-1]  # x = 0.1 y + 2
    assert H.regression_angle(steep, along_y=True) == pytest.approx(np.pi / 2 - np.arctan(0.1))
    assert H.regression_angle(pts, method="tls") == pytest.approx(np.arctan(0.1))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_translation_and_small_rotation_on_complete_maps(seed):
    a, b, true = complete_pair(seed)
    result = pair_method("histogram")(a, b)
    err = transform_error(result.transform, true, b)
    assert result.accepted, result.reason
    assert err.rotation_deg < 0.5
    assert err.translation_m < 2 * a.resolution
    assert result.confidence >= 1.0


def test_heterogeneous_resolutions_are_resampled_from_metadata():
    a, b, true = complete_pair(4, res_a=0.05, res_b=0.1)
    result = H.histogram_pair(a, b)
    err = transform_error(result.transform, true, b)
    assert result.accepted, result.reason
    assert err.rotation_deg < 0.5
    assert err.translation_m < 1.5 * b.resolution


def test_tls_regression_variant_converges_too():
    a, b, true = complete_pair(5)
    result = H.histogram_pair(a, b, regression="tls")
    assert transform_error(result.transform, true, b).rotation_deg < 0.5


@pytest.mark.parametrize("seed", [0, 1])
def test_rejects_another_building_with_the_same_outline(seed):
    pose = crop_pose((10.0, 7.0), SIZE, 0.0)
    a = render(synthetic_floorplan(np.random.default_rng(seed)), pose, SIZE, 0.05, [(10, 7)])
    b = render(synthetic_floorplan(np.random.default_rng(seed + 100)), pose, SIZE, 0.05, [(10, 7)])
    result = H.histogram_pair(a, b)
    assert not result.accepted and result.reason


def test_empty_map_is_a_rejected_pair_not_a_crash():
    a, b, _ = complete_pair(0)
    empty = type(b)(np.full((50, 50), np.nan, np.float32), 0.05)
    result = H.histogram_pair(a, empty)
    assert not result.accepted and "no occupied" in result.reason


@pytest.mark.parametrize("theta_deg, factor", [(0.2, 1.0), (2.9, 1.0), (1.3, 1.5)])
def test_a_real_complete_map_and_its_moved_copy(data_dir, theta_deg, factor):
    # the AWS small house map (500 x 500 cells of 5 cm) against a complete copy of itself, turned,
    # moved and resampled: the paper's setting of two complete maps of one place
    from fleetslam.slam.map_server import read_map
    from tests.merge_testmaps import moved_copy

    a = read_map(data_dir / "maps" / "aws_small_house" / "map.yaml")
    b, true = moved_copy(a, np.radians(theta_deg), (0.4, -0.7), factor)
    result = H.histogram_pair(a, b)
    err = transform_error(result.transform, true, b)
    assert result.accepted, result.reason
    assert err.rotation_deg < 1.2
    assert err.translation_m < 2 * b.resolution
