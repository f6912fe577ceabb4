"""Certainty grid fusion (feature-based merging paper, 4.7.2 and 5.1): log-odds sums do not
depend on the order of merging; hierarchical fusion equals flat fusion; frames and thin walls
survive resampling."""

import itertools

import numpy as np
import pytest

from fleetslam.merge.fusion import fuse_hierarchical, fuse_maps, global_frame
from fleetslam.merge.result import Similarity2D
from fleetslam.slam.occupancy_map import OccupancyMap


def random_maps(seed=0):
    rng = np.random.default_rng(seed)
    maps, transforms = [], []
    for res in (0.05, 0.08, 0.1, 0.04):
        p = rng.random((40, 50)).astype(np.float32)
        p[rng.random(p.shape) < 0.3] = np.nan
        maps.append(OccupancyMap(p, res, tuple(rng.uniform(-1, 1, 2)) + (rng.uniform(-1, 1),)))
        transforms.append(Similarity2D(*rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)))
    return maps, transforms


def test_fusion_does_not_depend_on_the_order_of_merging():
    maps, transforms = random_maps()
    reference = fuse_maps(maps, transforms)
    for order in itertools.permutations(range(len(maps))):
        fused = fuse_maps([maps[i] for i in order], [transforms[i] for i in order])
        assert fused.origin == reference.origin and fused.shape == reference.shape
        assert np.array_equal(fused.known, reference.known)
        assert np.allclose(fused.log_odds(), reference.log_odds(), atol=1e-5)
        assert np.array_equal(fused.occupancy_matrix(), reference.occupancy_matrix())


def test_hierarchical_fusion_equals_flat_fusion():
    maps, transforms = random_maps(1)
    flat = fuse_maps(maps, transforms)
    tree = fuse_hierarchical([[0, 2], [1], [3]], maps, transforms)
    assert np.allclose(tree.log_odds(), flat.log_odds(), atol=1e-5)
    with pytest.raises(ValueError):
        fuse_hierarchical([[0, 1]], maps, transforms)


def test_agreeing_evidence_adds_and_conflicts_cancel():
    occ = OccupancyMap(np.full((10, 10), 0.7, np.float32), 0.1)
    free = OccupancyMap(np.full((10, 10), 0.3, np.float32), 0.1)
    same = fuse_maps([occ, occ], [Similarity2D()] * 2)
    assert np.allclose(same.log_odds(), 2 * occ.log_odds(), atol=1e-5)  # Bayes: evidence adds
    both = fuse_maps([occ, free], [Similarity2D()] * 2)
    assert np.allclose(both.probability, 0.5, atol=1e-5)


def test_placement_and_thin_walls_survive_resampling():
    # a 1-cell wall at 0.025 m/cell fused into a 0.1 m/cell grid stays a wall, in place
    p = np.zeros((80, 80), np.float32)
    p[:, 40] = 1.0  # cells x in [1.0, 1.025)
    fine = OccupancyMap(p, 0.025)
    coarse = OccupancyMap(np.zeros((20, 20), np.float32), 0.1)
    t = Similarity2D(0.5, -0.2, 0.0)
    fused = fuse_maps([coarse, fine], [Similarity2D(), t], resolution=0.1)
    rows, cols = np.nonzero(fused.occupied)
    xs = fused.cell_to_world(rows, cols)[:, 0]
    assert len(xs) > 0 and np.all(np.abs(xs - 1.5) <= 0.05 + 1e-9)
    origin, shape = global_frame([coarse, fine], [Similarity2D(), t], 0.1)
    assert origin[:2] == pytest.approx((0.0, -0.2)) and shape == (22, 25)


def test_max_compositing_keeps_the_most_occupied():
    occ = OccupancyMap(np.full((10, 10), 0.9, np.float32), 0.1)
    free = OccupancyMap(np.full((10, 10), 0.1, np.float32), 0.1)
    fused = fuse_maps([free, occ], [Similarity2D()] * 2, mode="max")
    assert np.allclose(fused.probability, 0.9, atol=1e-4)
