"""The heterogeneous data set M{r,T} (cooperative SLAM paper, Table I) on a short drive."""

import csv

import numpy as np
import pytest
from typer.testing import CliRunner

from fleetslam.scenarios.cli import app
from fleetslam.scenarios.dataset import build_heterogeneous_dataset, is_failure, map_precision
from fleetslam.slam.map_server import read_map
from fleetslam.slam.occupancy_map import OccupancyMap


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("hetero")
    return build_heterogeneous_dataset("loop_qcar", out, rs=[8, 20], Ts=[2.5, 1.25], duration=15)


def test_table_has_one_row_per_combination_with_paper_quantities(dataset):
    rows = {(x.r, x.T): x for x in dataset.rows}
    assert set(rows) == {(8, 2.5), (8, 1.25), (20, 2.5), (20, 1.25)}
    # 15 s of 10 Hz turns: T = 2.5 Hz uses every 4th turn, 1.25 Hz every 8th
    assert 36 <= rows[8, 2.5].scans_used <= 38
    assert 18 <= rows[8, 1.25].scans_used <= 19
    # the map covers the same area at every r, so m x n grows with r (Table I)
    ratio = rows[20, 2.5].rows / rows[8, 2.5].rows
    assert 2.2 < ratio < 2.8
    for x in dataset.rows:
        assert x.ct_s > 0 and np.isfinite(x.ate_m)
        assert x.ate_m < 0.15 and x.precision > 0.8 and not x.failed
    with open(dataset.csv_path) as f:
        assert len(list(csv.DictReader(f))) == 4
    md = dataset.markdown_path.read_text()
    assert "| qcar1 | 20 | 1.25 |" in md and "fails" in md


def test_maps_are_written_as_map_server_and_matrix(dataset):
    grid = read_map(dataset.out_dir / "maps" / "qcar1_r20_T2.5.yaml")
    m = np.load(dataset.out_dir / "maps" / "qcar1_r20_T2.5.npy")
    assert grid.resolution == pytest.approx(0.05)
    assert m.shape == grid.shape and set(np.unique(m)) <= {-1, 0, 1}
    assert (m == 1).sum() > 100 and (m == 0).sum() > (m == 1).sum()
    assert np.array_equal(m, grid.occupancy_matrix())


def test_failure_rule_and_precision():
    assert is_failure(0.5, 0.99) and is_failure(0.01, 0.3) and is_failure(float("nan"), 1.0)
    assert not is_failure(0.05, 0.95)
    truth = np.zeros((10, 10), bool)
    truth[:, 5] = True  # a wall at x in [0.5, 0.6) m
    p = np.full((10, 10), np.nan, np.float32)
    p[:, 5] = 1.0
    grid = OccupancyMap(p, 0.1)
    assert map_precision(grid, truth, (0.0, 0.0), (0.0, 0.0, 0.0), 0) == 1.0
    assert map_precision(grid, truth, (0.0, 0.0), (0.3, 0.0, 0.0), 1) == 0.0  # 3 cells off


def test_cli_dataset_heterogeneous(tmp_path):
    res = CliRunner().invoke(
        app,
        [
            "dataset",
            "heterogeneous",
            "loop_qcar",
            "--out",
            str(tmp_path),
            "--r",
            "10",
            "--T",
            "2",
            "--duration",
            "6",
        ],
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "maps" / "qcar1_r10_T2.yaml").exists()
    bad = CliRunner().invoke(app, ["dataset", "heterogeneous", "nope", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "nope" in bad.output
