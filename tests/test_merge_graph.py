"""Matching topology graph (image-stitching map fusion paper, 3.1-3.2): edges with c >= 1, the
largest connected component, the maximum spanning tree, transforms composed along tree paths,
maps joining late and leaving."""

import numpy as np
import pytest

from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.graph import TopologyGraph, merge_by_graph, place_maps
from fleetslam.merge.result import PairResult, Similarity2D
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap
from tests.merge_testmaps import crop_pose, free_point, render, synthetic_floorplan, truth

POSES = {
    "a": (0.0, 0.0, 0.0),
    "b": (3.0, 1.0, 0.4),
    "c": (6.0, -1.0, -1.2),
    "d": (2.0, 5.0, 2.5),
    "e": (-4.0, 2.0, 3.0),
}


def pair(a, b, confidence=2.0, transform=None, accepted=True):
    t = truth(POSES[a], POSES[b]) if transform is None else transform
    inliers = int(round(confidence * (8 + 0.3 * 40)))
    return PairResult(
        a, b, t, matches=40, inliers=inliers, confidence=confidence, accepted=accepted
    )


def assert_placed(placed, names):
    for n in names:
        true = truth(POSES["a"], POSES[n])
        err = transform_error(placed[n], true, at=(1.0, 1.0))
        assert err.rotation_deg < 1e-6 and err.translation_m < 1e-9, n


def test_transforms_compose_along_the_tree_and_the_outlier_stays_out():
    pairs = [pair("a", "b"), pair("b", "c"), pair("d", "c"), pair("a", "e", 0.4)]
    ref, placed, reasons = place_maps(list(POSES), pairs)
    assert ref == "a"
    assert_placed(placed, "abcd")
    assert set(reasons) == {"e"} and "confidence 0.40 < 1" in reasons["e"]


def test_maximum_spanning_tree_avoids_the_weak_wrong_edge():
    wrong = Similarity2D(10.0, 0.0, 1.0)
    pairs = [pair("a", "b", 3.0), pair("b", "c", 3.0), pair("a", "c", 1.2, wrong)]
    _, placed, _ = place_maps(["a", "b", "c"], pairs)
    assert_placed(placed, "abc")
    # and a rejected pair is no edge, whatever its confidence
    pairs = [pair("a", "b", 3.0), pair("a", "c", 5.0, wrong, accepted=False)]
    _, placed, reasons = place_maps(["a", "b", "c"], pairs)
    assert "c" not in placed and "c" in reasons


def test_largest_component_without_the_reference_takes_its_best_map_as_frame():
    pairs = [pair("b", "c", 2.0), pair("c", "d", 3.0)]
    ref, placed, reasons = place_maps(["a", "b", "c", "d"], pairs)
    assert ref == "c" and set(placed) == {"b", "c", "d"}
    assert "largest connected component" in reasons["a"]
    assert placed["c"] == Similarity2D()
    # keep_reference fuses the reference's component instead
    ref, placed, _ = place_maps(["a", "b", "c", "d"], pairs, keep_reference=True)
    assert ref == "a" and set(placed) == {"a"}
    # a tie goes to the reference
    ref, placed, _ = place_maps(["a", "b", "c"], [pair("a", "b"), pair("c", "b", 0.0)])
    assert ref == "a" and set(placed) == {"a", "b"}


NAME = {}  # id of a test map -> its name, for the oracle


def grid(name, value):
    g = np.full((4, 4), np.nan, np.float32)
    g[0, 0] = value
    m = OccupancyMap(g, 0.1)
    NAME[id(m)] = name
    return m


class Oracle:
    """A pair method that knows the truth (tests the graph, not the matching); counts calls."""

    def __init__(self, outliers=()):
        self.calls, self.outliers = [], set(outliers)

    def __call__(self, a, b, rng, **_):
        names = (NAME[id(a)], NAME[id(b)])
        self.calls.append(names)
        if self.outliers & set(names):
            return PairResult(
                *names, None, matches=30, inliers=3, confidence=0.2, reason="no match"
            )
        return pair(*names)


def test_robots_join_late_and_leave_and_unchanged_maps_are_not_matched_again():
    oracle = Oracle(outliers={"e"})
    g = TopologyGraph(oracle, fuse=None, rng=np.random.default_rng(0))
    for n in "abc":
        g.add(n, grid(n, 1.0))
    r = g.merge()
    assert r.merged == ["a", "b", "c"] and g.matched_last == 3
    assert g.merge().merged == ["a", "b", "c"] and g.matched_last == 0  # all cached
    g.add("d", grid("d", 1.0))  # joins late
    g.add("e", grid("e", 1.0))  # an unrelated map
    r = g.merge()
    assert g.matched_last == 7 and r.merged == ["a", "b", "c", "d"]
    assert r.placement("e").reason.startswith("no match accepted")
    assert_placed({m.name: m.transform for m in r.maps if m.merged}, "abcd")
    g.update("b", grid("b", 1.0))  # same content: same version, nothing to match
    g.merge()
    assert g.matched_last == 0
    g.update("b", grid("b", 0.0))  # b's map grew: its 4 pairs are matched again
    g.merge()
    assert g.matched_last == 4
    g.remove("a")  # the reference leaves: the earliest remaining map is the frame
    r = g.merge()
    assert r.reference == "b" and g.matched_last == 0
    assert [m.name for m in r.maps] == ["b", "c", "d", "e"]
    with pytest.raises(FleetslamError):
        g.remove("a")
    with pytest.raises(FleetslamError):
        g.add("b", grid("b", 1.0))


def test_bad_input():
    with pytest.raises(FleetslamError):
        merge_by_graph([])
    with pytest.raises(FleetslamError):
        merge_by_graph([grid("a", 1.0), grid("b", 1.0)], names=["x", "x"])
    with pytest.raises(FleetslamError):
        merge_by_graph([grid("a", 1.0)], reference="nope")
    with pytest.raises(FleetslamError):
        merge_by_graph([grid("a", 1.0)], pair_method="nope")


@pytest.mark.parametrize("seed", [0, 1])
def test_four_overlapping_maps_and_an_unrelated_one_with_the_feature_method(seed):
    rng = np.random.default_rng(seed)
    walls = synthetic_floorplan(rng, clutter=0.12)
    size = (12.0, 10.0)
    centres = [(8.0, 6.0), (10.5, 7.0), (12.0, 6.0), (9.0, 8.5)]
    poses = [crop_pose(c, size, rng.uniform(-np.pi, np.pi)) for c in centres]
    resolutions = [0.05, 0.05, 0.05, 0.0625]
    maps = [
        render(walls, p, size, r, [free_point(walls, rng, c, 1.0) for _ in range(3)])
        for p, r, c in zip(poses, resolutions, centres, strict=True)
    ]
    other = synthetic_floorplan(np.random.default_rng(seed + 1000), clutter=0.12)
    vp = [free_point(other, rng, (10.0, 7.0), 1.0) for _ in range(3)]
    maps.append(render(other, crop_pose((10.0, 7.0), size, 0.3), size, 0.05, vp))
    names = ["m0", "m1", "m2", "m3", "outlier"]
    # the synthetic maps give 20-80 matches a pair, where c = inliers / (8 + 0.3 matches) stays
    # below 1 for many true pairs (the paper's constants suit SuperPoint's hundreds of matches)
    graph = TopologyGraph("feature", 0.5, rng=np.random.default_rng(0), fuse=None)
    for n, m in zip(names[:3], maps[:3], strict=True):
        graph.add(n, m)
    graph.add("outlier", maps[4])
    first = graph.merge()
    assert graph.matched_last == 6
    graph.add("m3", maps[3])  # a robot joins late: only its 4 pairs are matched
    result = graph.merge()
    assert graph.matched_last == 4
    assert result.reference == "m0"
    assert not result.placement("outlier").merged and result.placement("outlier").reason
    merged = [n for n in names[:4] if result.placement(n).merged]
    assert len(merged) >= 3
    for i, n in enumerate(names[:4]):
        if n in merged:
            err = transform_error(result.placement(n).transform, truth(poses[0], poses[i]), maps[i])
            assert err.rotation_deg < 0.6 and err.translation_m < 0.15, n
    graph.remove("outlier")  # a robot leaves: nothing to match, the placements stay
    again = graph.merge()
    assert graph.matched_last == 0 and again.merged == merged
    for n in merged:
        assert again.placement(n).transform == result.placement(n).transform
    assert set(first.merged) <= set(merged) | {"outlier"} and "outlier" not in first.merged


def test_global_map_fuses_the_merged_maps_only():
    oracle = Oracle(outliers={"e"})
    maps = []
    for n in "abe":
        g = np.full((20, 30), np.nan, np.float32)
        g[5, 2:28] = 1.0
        g[6:15, 2:28] = 0.0
        m = OccupancyMap(g, 0.1)
        NAME[id(m)] = n
        maps.append(m)
    r = merge_by_graph(maps, list("abe"), oracle, rng=np.random.default_rng(0))
    assert r.merged == ["a", "b"] and r.global_map is not None
    xmin, xmax, ymin, ymax = r.global_map.extent()
    corners = [r.placement(n).transform.apply([[0, 0], [3, 0], [0, 2], [3, 2]]) for n in "ab"]
    c = np.concatenate(corners)
    # the global grid spans a and b as placed (b turned by 0.4 rad, 3 m away), within a cell
    assert xmin <= c[:, 0].min() + 0.1 and xmax >= c[:, 0].max() - 0.1
    assert ymin <= c[:, 1].min() + 0.1 and ymax >= c[:, 1].max() - 0.1
    assert r.global_map.occupied.sum() > 26
