"""The shared map, pose and trajectory helpers of slam/: frames and file formats."""

import numpy as np
import pytest

from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.map_server import read_map, write_map
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.trajectory import read_tum, write_tum


def test_compose_with_inverse_is_identity():
    rng = np.random.default_rng(1)
    poses = np.column_stack([rng.uniform(-5, 5, (50, 2)), rng.uniform(-np.pi, np.pi, 50)])
    np.testing.assert_allclose(se2.compose(poses, se2.inverse(poses)), 0, atol=1e-12)
    np.testing.assert_allclose(se2.compose(se2.inverse(poses), poses), 0, atol=1e-12)


def test_relative_and_transform_points_agree():
    a, b = np.array([1.0, 2.0, 0.7]), np.array([-3.0, 0.5, -2.0])
    p_in_b = np.array([[0.3, -0.2]])
    world = se2.transform_points(b, p_in_b)
    in_a = se2.transform_points(se2.relative(a, b), p_in_b)
    np.testing.assert_allclose(se2.transform_points(a, in_a), world, atol=1e-12)
    np.testing.assert_allclose(se2.from_matrix(se2.to_matrix(a)), a)


def test_cell_centres_follow_the_map_server_frame():
    # 4 rows x 3 cols at 0.5 m, origin (10, 20): row 3 col 0 is the lower-left cell.
    grid = OccupancyMap(np.zeros((4, 3)), 0.5, (10.0, 20.0, 0.0))
    np.testing.assert_allclose(grid.cell_to_world([3], [0]), [[10.25, 20.25]])
    np.testing.assert_allclose(grid.cell_to_world([0], [2]), [[11.25, 21.75]])
    rows, cols = grid.world_to_cell([[10.25, 20.25], [11.25, 21.75]])
    assert rows.tolist() == [3, 0] and cols.tolist() == [0, 2]
    assert grid.extent() == (10.0, 11.5, 20.0, 22.0)


def test_rotated_origin_round_trips():
    grid = OccupancyMap(np.zeros((5, 7)), 0.1, (1.0, -2.0, 0.6))
    rows, cols = np.meshgrid(np.arange(5), np.arange(7), indexing="ij")
    centres = grid.cell_to_world(rows.ravel(), cols.ravel())
    r2, c2 = grid.world_to_cell(centres)
    assert (r2 == rows.ravel()).all() and (c2 == cols.ravel()).all()


def test_occupancy_matrix_and_log_odds():
    p = np.array([[0.9, 0.1, np.nan]], np.float32)
    grid = OccupancyMap(p, 0.05)
    assert grid.occupancy_matrix().tolist() == [[1, 0, -1]]
    l = grid.log_odds()
    assert l[0, 0] > 0 > l[0, 1] and l[0, 2] == 0
    back = OccupancyMap.from_log_odds(l, 0.05)
    np.testing.assert_allclose(back.probability[0, :2], p[0, :2], atol=1e-5)
    assert np.isnan(back.probability[0, 2])


def test_map_server_round_trip(tmp_path):
    m = np.array([[1, 0, -1], [0, 0, 1]])
    grid = OccupancyMap.from_occupancy_matrix(m, 0.05, (-1.5, 2.0, 0.0))
    path = write_map(grid, tmp_path / "m.yaml")
    back = read_map(path)
    assert back.occupancy_matrix().tolist() == m.tolist()
    assert back.resolution == 0.05 and back.origin == (-1.5, 2.0, 0.0)


def test_real_map_reads(data_dir):
    grid = read_map(data_dir / "maps" / "warehouse.yaml")
    assert grid.resolution == pytest.approx(0.03)
    assert grid.shape == (1674, 1006)
    assert grid.occupied.any() and grid.free.any() and (~grid.known).any()


@pytest.mark.parametrize(
    "content, message",
    [
        ("image: [unclosed", "not valid YAML"),
        ("image: x.pgm\n", "'image' and 'resolution'"),
        ("image: x.pgm\nresolution: -1\n", "resolution must be > 0"),
        ("image: missing.pgm\nresolution: 0.05\n", "cannot read its image"),
    ],
)
def test_bad_map_files_are_one_line_errors(tmp_path, content, message):
    path = tmp_path / "bad.yaml"
    path.write_text(content)
    with pytest.raises(FleetslamError, match=message) as e:
        read_map(path)
    assert "\n" not in str(e.value)


def test_tum_round_trip_keeps_text_stamps(tmp_path):
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [1.0, 2.0, -2.5]])
    path = write_tum(tmp_path / "t.tum", ["976052892.4424", "976052892.5", "1.0"], poses)
    assert path.read_text().split()[0] == "976052892.4424"
    stamps, back = read_tum(path)
    np.testing.assert_allclose(back, poses, atol=1e-12)
    assert stamps[0] == 976052892.4424
