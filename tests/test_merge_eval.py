"""Ground-truth evaluation functions on hand-made cases."""

import numpy as np
import pytest

from fleetslam.merge import evaluation as E
from fleetslam.merge.result import PairResult, Similarity2D
from fleetslam.slam.occupancy_map import OccupancyMap


def test_identity_has_zero_error():
    t = Similarity2D(1.5, -2.0, 0.3, 1.0)
    err = E.transform_error(t, t)
    assert err.rotation_deg == 0 and err.translation_m == 0 and err.parameter_m == 0
    assert err.scale_ratio == 1


def test_one_degree_error_about_the_map_centre():
    grid = OccupancyMap(np.zeros((100, 200), np.float32), 0.1, (5.0, 3.0, 0.0))
    centre = E.map_centre(grid)
    assert centre == pytest.approx([15.0, 8.0])
    true = Similarity2D(1.0, 2.0, 0.5)
    # the estimate turns one more degree about the true image of the map centre
    c = true.apply(centre)[0]
    turn = Similarity2D(*(c - E.Similarity2D(0, 0, np.radians(1)).apply(c)[0]), np.radians(1))
    est = turn.compose(true)
    err = E.transform_error(est, true, grid)
    assert err.rotation_deg == pytest.approx(1.0)
    assert err.translation_m == pytest.approx(0.0, abs=1e-9)
    # the same turn seen at the source origin, 17 m away from the centre
    assert err.parameter_m == pytest.approx(2 * np.linalg.norm(centre) * np.sin(np.radians(0.5)))


def test_rotation_error_wraps_around():
    assert E.rotation_error_deg(
        Similarity2D(theta=np.radians(179)), Similarity2D(theta=np.radians(-179))
    ) == pytest.approx(2.0)


def test_rotation_from_a_scaled_matrix_and_rmse():
    m = Similarity2D(0, 0, 0.25, 2.5).matrix()
    assert E.rotation_from_matrix(m) == pytest.approx(0.25)
    runs = np.radians([1.0, -1.0, 1.0, -1.0]) + 0.3
    assert E.rotation_rmse_deg(runs, 0.3) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        E.rotation_rmse_deg([], 0.0)


def test_counts_and_times():
    assert E.inlier_precision(30, 120) == 0.25
    assert E.inlier_precision(0, 0) == 0.0
    assert E.inlier_cardinality(np.array([True, False, True])) == 2
    assert E.inlier_cardinality(np.array([4, 9, 11])) == 3
    assert E.keypoint_detectability([object()] * 7) == 7
    pairs = [
        PairResult(
            "a", "b", None, t_detection=0.1, t_description=0.2, t_matching=0.05, t_estimation=0.05
        ),
        PairResult(
            "a", "b", None, t_detection=0.3, t_description=0.2, t_matching=0.05, t_estimation=0.05
        ),
    ]
    assert E.average_time(pairs) == pytest.approx(0.5)


def test_pixel_coverage_like_tables_1_and_2():
    a = np.full((10, 10), np.nan, np.float32)
    a[2, 1:9] = 1.0  # 8 wall cells
    b = np.full((10, 10), np.nan, np.float32)
    b[2, 3:9] = 1.0  # 6 of them
    b[7, 0:4] = 1.0  # and 4 of its own
    ga, gb = OccupancyMap(a, 0.1), OccupancyMap(b, 0.1, (2.0, 0.0, 0.0))
    cov = E.pixel_coverage(ga, gb, Similarity2D(-2.0, 0.0))
    assert (cov.only_a, cov.only_b, cov.overlap, cov.total) == (2, 4, 6, 12)
    assert cov.fractions == pytest.approx((2 / 12, 4 / 12, 6 / 12))
    # a finer copy of a counts once per pixel of a's raster
    fine = OccupancyMap(np.kron(a, np.ones((2, 2), np.float32)), 0.05)
    assert E.pixel_coverage(ga, fine, Similarity2D()).overlap == 8
    assert E.occupied_iou(fine, ga) == pytest.approx(1.0)


def test_pixel_coverage_tolerance_counts_a_wall_one_pixel_off_as_overlap():
    a = np.full((10, 10), np.nan, np.float32)
    a[2, 1:9] = 1.0
    b = np.full((10, 10), np.nan, np.float32)
    b[3, 1:9] = 1.0
    ga, gb = OccupancyMap(a, 0.1), OccupancyMap(b, 0.1)
    exact = E.pixel_coverage(ga, gb, Similarity2D())
    assert (exact.only_a, exact.only_b, exact.overlap) == (8, 8, 0)
    near = E.pixel_coverage(ga, gb, Similarity2D(), tolerance=1)
    assert (near.only_a, near.only_b, near.overlap, near.total) == (0, 0, 16, 16)


def test_displacement_error_over_points():
    true = Similarity2D(0.0, 0.0, 0.0)
    est = Similarity2D(0.0, 0.0, np.radians(1.0))
    pts = np.array([[1.0, 0.0], [10.0, 0.0]])
    mean, worst = E.displacement_error_m(est, true, pts)
    assert worst == pytest.approx(10 * 2 * np.sin(np.radians(0.5)))
    assert mean == pytest.approx(5.5 * 2 * np.sin(np.radians(0.5)))
