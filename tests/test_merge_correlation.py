"""The dense hypotheses of merge.correlation (issue 13): the coarse-to-fine shift search against
the full FFT cross-correlation (the same best shifts and transforms on synthetic crops of one
building, turned and shifted), its mathematics on small images, and the screens that spare the
ICP of hypotheses the verification could not accept."""

import numpy as np
import pytest

from fleetslam.merge.correlation import (
    best_shifts,
    block_sum,
    correlate_full,
    correlate_shift,
    dense_hypotheses,
    far_free_space,
    hopeless_pair,
    worth_refining,
)
from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.feature import FeatureOptions, dense_fallback_hypotheses
from fleetslam.merge.refinement import WallICP
from fleetslam.merge.result import Similarity2D
from fleetslam.merge.verification import PairVerifier
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap
from tests.merge_testmaps import crop_pose, render, synthetic_floorplan, truth

SIZE = (11.0, 9.0)
SEEDS = np.stack(np.meshgrid(np.arange(0.5, 20, 1.5), np.arange(0.5, 14, 1.5)), -1).reshape(-1, 2)
WALLS = synthetic_floorplan(np.random.default_rng(3))


def crops(shift, theta, res_a=0.05, res_b=0.1):
    """Two crops of one building, b's centre ``shift`` (x, y) metres from a's, b turned by
    ``theta`` radians; the maps and the true transform b -> a."""
    ca = np.array([10.0, 7.0])
    pose_a, pose_b = crop_pose(ca, SIZE, 0.0), crop_pose(ca + shift, SIZE, theta)
    a = render(WALLS, pose_a, SIZE, res_a, viewpoints=SEEDS)
    b = render(WALLS, pose_b, SIZE, res_b, viewpoints=SEEDS)
    return a, b, truth(pose_a, pose_b)


def verifier(a, b, pixel_size):
    o = FeatureOptions()
    return PairVerifier(
        a,
        b,
        pixel_size,
        min_wall_agreement=o.min_wall_agreement,
        min_overlap_fraction=o.min_overlap_fraction,
        tolerance_m=o.wall_tolerance,
        distinct_wall_agreement=o.distinct_wall_agreement,
    )


def test_correlate_full_is_the_sum_over_the_overlap():
    rng = np.random.default_rng(0)
    target = rng.random((9, 7)).astype(np.float32)
    kernel = rng.random((3, 4)).astype(np.float32)
    out = correlate_full(target, kernel)
    assert out.shape == (9 + 3 - 1, 7 + 4 - 1)
    for s in [(-2, -3), (0, 0), (4, 2), (8, 6), (-1, 5)]:
        direct = sum(
            kernel[i, j] * target[i + s[0], j + s[1]]
            for i in range(3)
            for j in range(4)
            if 0 <= i + s[0] < 9 and 0 <= j + s[1] < 7
        )
        assert out[s[0] + 2, s[1] + 3] == pytest.approx(direct, rel=1e-4, abs=1e-4)
    # block sums keep the total, so a thin wall counts with its length at every level
    assert block_sum(target, 4).sum() == pytest.approx(target.sum(), rel=1e-5)


def test_best_shifts_equal_the_full_correlation_on_wall_images():
    """b's walls are a's walls moved (some cells lost, some clutter added): the coarse-to-fine
    search finds the shift and the score of the full FFT search."""
    rng = np.random.default_rng(1)
    a, _, _ = crops((0.0, 0.0), 0.0, 0.05, 0.05)
    target = (a.occupancy_matrix() == 1).astype(np.float32)
    rows, cols = np.nonzero(target)
    movers = []
    for shift in [(-37, 12), (5, -60), (80, 41)]:
        keep = rng.random(len(rows)) < 0.5
        cells = np.stack([rows[keep], cols[keep]], 1) - np.array(shift)
        clutter = rng.integers(0, 150, (40, 2))
        cells = np.unique(np.vstack([cells - cells.min(0), clutter]), axis=0)
        movers.append(cells)
    for levels in (1, 2, 3):
        for cells, (shift, score) in zip(movers, best_shifts(target, movers, levels), strict=True):
            canvas = np.zeros(cells.max(0) + 1, np.float32)
            canvas[cells[:, 0], cells[:, 1]] = 1.0
            full_shift, full_score = correlate_shift(target, canvas)
            assert score == pytest.approx(full_score, abs=1e-3)
            assert tuple(shift) == tuple(full_shift)


@pytest.mark.parametrize(
    "shift,theta",
    [((2.0, 1.0), 0.4), ((-1.5, 2.0), 2.3), ((1.0, -2.5), -1.9), ((-2.5, -1.0), -3.0)],
)
def test_coarse_to_fine_finds_the_transform_of_the_full_search(shift, theta):
    a, b, t = crops(shift, theta)
    pixel = max(a.resolution, b.resolution)
    full = dense_hypotheses(a, b, pixel, search="full")
    fast = dense_hypotheses(a, b, pixel, search="coarse-to-fine")
    assert len(full) == len(fast) == 16
    (t_full, s_full), (t_fast, s_fast) = full[0], fast[0]
    assert s_fast == pytest.approx(s_full, abs=1e-3)
    at = np.array(b.extent()).reshape(2, 2).T  # b's corners (xmin, ymin), (xmax, ymax)
    assert np.max(np.linalg.norm(t_full.apply(at) - t_fast.apply(at), axis=1)) < 1e-6
    # and that is the right transform up to the rotation candidate's few degrees (the ICP's job)
    err = transform_error(t_fast, t, b)
    assert err.rotation_deg < 4.0 and err.translation_m < 0.5
    # every rotation's score is that of a real shift, so never above the exhaustive search's
    full_by_turn = {round(tr.theta, 9): sc for tr, sc in full}
    assert all(sc <= full_by_turn[round(tr.theta, 9)] + 1e-3 for tr, sc in fast)


def test_both_searches_lead_the_fallback_to_the_same_accepted_transform():
    a, b, t = crops((1.5, -1.0), 1.2)
    pixel = max(a.resolution, b.resolution)
    out = {}
    for search in ("full", "coarse-to-fine"):
        v, icp = verifier(a, b, pixel), WallICP(a, b)
        none = np.zeros((0, 2))
        hyps = dense_fallback_hypotheses(a, b, pixel, icp, v, none, none, 0.2, 6, search)
        out[search] = [h.transform for h in hyps if h.verdict.accepted]
    assert out["full"] and out["coarse-to-fine"]
    for found in out.values():
        err = transform_error(found[0], t, b)
        assert err.rotation_deg <= 0.5 and err.translation_m <= 0.1


def room(size: int, walls: list[tuple[slice, slice]]) -> OccupancyMap:
    """A fully known square map of ``size`` cells of 0.1 m: free, with walls on a 1-cell
    border and on the cells ``walls`` (row and column slices)."""
    m = np.zeros((size, size), np.int8)
    m[[0, -1], :] = m[:, [0, -1]] = 1
    for rows, cols in walls:
        m[rows, cols] = 1
    return OccupancyMap.from_occupancy_matrix(m, 0.1)


def test_screens_drop_candidates_without_overlap_or_on_free_space():
    # a: an empty 10 x 10 m hall; b: a 4 x 4 m room with a cross of walls inside
    a = room(100, [])
    b = room(40, [(slice(19, 21), slice(5, 35)), (slice(5, 35), slice(19, 21))])
    v = verifier(a, b, 0.1)
    far = far_free_space(v.ma, 5)
    # far free space is free and more than 5 cells from every wall: inside the hall's border
    assert np.all(v.ma[far] == 0)
    assert far[6:-6, 6:-6].all() and not far[:6].any() and not far[:, -6:].any()
    # b in the middle of the hall: its cross lies on a's free space far from a's walls
    assert not worth_refining(v, Similarity2D(3.0, 3.0, 0.0), far)
    # b over a's left border, 0.4 of its 4 m inside: a tenth of b shared, verification needs 30 %
    assert not worth_refining(v, Similarity2D(-3.6, 3.0, 0.0), far)
    assert worth_refining(v, Similarity2D(-1.6, 3.0, 0.0), far)  # 60 % of b shared
    # b next to the hall: nothing known in common
    assert not worth_refining(v, Similarity2D(20.0, 0.0, 0.0), far)
    # the same room into itself: everything agrees
    v_same = verifier(b, b, 0.1)
    assert worth_refining(v_same, Similarity2D(), far_free_space(v_same.ma, 5))


def test_the_screens_keep_the_truth_of_an_overlapping_pair():
    a, b, t = crops((2.0, 1.0), 0.4)
    v = verifier(a, b, max(a.resolution, b.resolution))
    assert worth_refining(v, t, far_free_space(v.ma, 5))
    assert not worth_refining(v, Similarity2D(t.x + 30.0, t.y, t.theta), far_free_space(v.ma, 5))


def test_a_pair_no_transform_can_pass_is_given_up_at_once():
    a, b, _ = crops((2.0, 1.0), 0.4)
    tiny = OccupancyMap.from_occupancy_matrix(np.full((5, 5), 0, np.int8), 0.1)
    v = verifier(a, tiny, 0.1)
    assert hopeless_pair(v)
    assert not hopeless_pair(verifier(a, b, 0.1))
    hyps = dense_fallback_hypotheses(
        a, tiny, 0.1, WallICP(a, tiny), v, np.zeros((0, 2)), np.zeros((0, 2)), 0.2, 6
    )
    assert hyps == []


def test_dense_search_is_checked():
    assert FeatureOptions().dense_search == "coarse-to-fine"
    assert FeatureOptions(dense_search="full").dense_search == "full"
    with pytest.raises(FleetslamError, match="dense_search"):
        FeatureOptions(dense_search="fast")
