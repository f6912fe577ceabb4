"""Path-following helpers: even waypoints along the path, arrival at the goal."""

import numpy as np
import pytest

from fleetslam.planning import drive_segments, reached_goal, waypoints


def test_waypoints_are_evenly_spaced_on_the_path():
    path = np.array([[0.0, 0.0, 0.3], [2.0, 0.0, 0.1], [2.0, 1.0, 1.5]])
    wp = np.array(waypoints(path, spacing=0.25))
    assert wp.shape == (13, 2)
    np.testing.assert_allclose(wp[0], [0, 0])
    np.testing.assert_allclose(wp[-1], [2, 1])
    np.testing.assert_allclose(np.linalg.norm(np.diff(wp, axis=0), axis=1), 0.25)
    # every waypoint lies on one of the two segments
    on_first = np.isclose(wp[:, 1], 0) & (wp[:, 0] <= 2 + 1e-9)
    on_second = np.isclose(wp[:, 0], 2)
    assert np.all(on_first | on_second)


def test_waypoints_drop_repeats_and_keep_a_single_point():
    assert waypoints([[1.0, 2.0], [1.0, 2.0]]) == [(1.0, 2.0)]
    with pytest.raises(ValueError):
        waypoints([[0, 0], [1, 0]], spacing=0)


def test_reached_goal_uses_the_planar_distance():
    assert reached_goal((1.0, 1.1), (1.0, 1.0, 3.0), tolerance=0.2)
    assert not reached_goal((1.3, 1.0), (1.0, 1.0), tolerance=0.2)


def test_drive_segments_split_at_cusps():
    # forwards along +x, then backwards (still facing +x) to the left, then forwards again
    path = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1.5, 0, 0], [1, 0, 0], [3, 0, 0]], float)
    segs = drive_segments(path)
    assert [d for d, _ in segs] == [1, -1, 1]
    np.testing.assert_array_equal(segs[0][1][:, 0], [0, 1, 2])
    np.testing.assert_array_equal(segs[1][1][:, 0], [2, 1.5, 1])
    np.testing.assert_array_equal(segs[2][1][:, 0], [1, 3])
    assert drive_segments(path[:, :2])[0][0] == 1
