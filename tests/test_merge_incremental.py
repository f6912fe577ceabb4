"""The incremental central merger (issue 13): occupancy images and features cached by content
with bit-identical pair results, pair results reused across merges until a map changed enough
to matter (merge.options.RematchRule), an unchanged merge matching nothing, and the run's
merge metrics."""

import numpy as np
import pytest

import fleetslam.merge.feature as feature
from fleetslam.merge.feature import FeatureCache, feature_pair
from fleetslam.merge.graph import PairCache, TopologyGraph, map_change, snapshot
from fleetslam.merge.options import MergeOptions, RematchRule
from fleetslam.merge.pipeline import Merger, merge_maps
from fleetslam.merge.result import PairResult, Similarity2D
from fleetslam.scenarios.merging import RunMerger
from fleetslam.slam.occupancy_map import OccupancyMap
from tests.merge_testmaps import crop_pose, free_point, render, synthetic_floorplan, truth

TIMINGS = ("seconds", "t_detection", "t_description", "t_matching", "t_estimation")


def same_result(r: PairResult, s: PairResult) -> None:
    """Equal in everything but the timings."""
    a, b = r.to_json(), s.to_json()
    for k in TIMINGS:
        a.pop(k), b.pop(k)
    assert a == b
    assert np.array_equal(r.inlier_points_a, s.inlier_points_a)
    assert np.array_equal(r.inlier_points_b, s.inlier_points_b)


@pytest.fixture(scope="module")
def crops():
    """Three overlapping crops (8 x 6 m) of one synthetic building at mixed resolutions."""
    rng = np.random.default_rng(4)
    walls = synthetic_floorplan(rng, clutter=0.12)
    centres = [(8.0, 6.0), (9.5, 6.5), (10.0, 5.5)]
    poses = [crop_pose(c, (8.0, 6.0), rng.uniform(-np.pi, np.pi)) for c in centres]
    maps = [
        render(walls, p, (8.0, 6.0), r, [free_point(walls, rng, c, 1.0) for _ in range(3)])
        for p, r, c in zip(poses, (0.05, 0.0625, 0.05), centres, strict=True)
    ]
    return maps, poses


@pytest.fixture
def fresh_feature_cache(monkeypatch):
    cache = FeatureCache()
    monkeypatch.setattr(feature, "FEATURE_CACHE", cache)
    return cache


def test_cached_images_and_features_give_identical_pair_results(crops, fresh_feature_cache):
    a, b = crops[0][0], crops[0][1]
    with fresh_feature_cache.disabled():
        plain = feature_pair(a, b, rng=np.random.default_rng(1))
    assert len(fresh_feature_cache) == 0
    first = feature_pair(a, b, rng=np.random.default_rng(1))  # fills the cache
    copy = OccupancyMap(a.probability.copy(), a.resolution, a.origin)  # equal content
    again = feature_pair(copy, b, rng=np.random.default_rng(1))  # from the cache
    assert fresh_feature_cache.hits >= 2 and again.t_detection == 0.0
    same_result(plain, first)
    same_result(plain, again)
    # another rendering option is another entry
    feature_pair(a, b, rng=np.random.default_rng(1), blur=1.5)
    assert fresh_feature_cache.misses >= 4


def test_feature_cache_is_bounded():
    cache = FeatureCache(max_entries=2)
    o = feature.FeatureOptions()
    grids = [OccupancyMap(np.where(np.eye(40, k=k) > 0, 1.0, 0.0), 0.05) for k in range(3)]
    for g in grids:
        cache.image_features(g, 0.08, o)
    assert len(cache) == 2 and cache.misses == 3
    cache.image_features(grids[0], 0.08, o)  # the oldest went
    assert cache.misses == 4


def test_an_unchanged_merge_matches_nothing_and_keeps_the_global_map(crops):
    maps, poses = crops
    names = ["a", "b", "c"]
    merger = Merger(MergeOptions(topology="graph"))
    first = merger.merge(maps, names, rng=np.random.default_rng(0))
    assert merger.pairs_matched == 3 and merger.pairs_reused == 0
    copies = [OccupancyMap(m.probability.copy(), m.resolution, m.origin) for m in maps]
    again = merger.merge(copies, names, rng=np.random.default_rng(1))
    assert merger.pairs_matched == 3 and merger.pairs_reused == 3
    assert again.global_map is first.global_map  # not fused again
    assert [p.transform for p in again.maps] == [p.transform for p in first.maps]
    # the first merge of a fresh Merger is the one-shot merge_maps
    once = merge_maps(maps, names, topology="graph", rng=np.random.default_rng(0))
    for p, q in zip(once.pairs, first.pairs, strict=True):
        same_result(p, q)
    assert first.merged == once.merged and len(first.merged) >= 2
    for n in first.merged:
        err = first.placement(n).transform.compose(truth(poses[0], poses[names.index(n)]).inverse())
        assert abs(err.theta) < 0.02 and np.hypot(err.x, err.y) < 0.2, n


def test_the_star_reuses_its_pairs_too(crops):
    maps = crops[0][:2]
    merger = Merger(MergeOptions(topology="auto"))  # two maps: the star
    first = merger.merge(maps, ["a", "b"], rng=np.random.default_rng(0))
    again = merger.merge(maps, ["a", "b"], rng=np.random.default_rng(1))
    assert merger.pairs_matched == 1 and merger.pairs_reused == 1
    assert again.pairs[0] is first.pairs[0] and again.global_map is first.global_map


# --- the rematch rule, on maps whose growth is set cell by cell ------------------------------
def room(known_cols: int, shift: int = 0, size: int = 60) -> OccupancyMap:
    """A room ``size`` cells high whose first ``known_cols`` columns are known (free, walls on
    rows 5 and 50), the walls moved down by ``shift`` cells."""
    p = np.full((size, size), np.nan, np.float32)
    p[:, :known_cols] = 0.0
    p[5 + shift, :known_cols] = 1.0
    p[50 + shift, :known_cols] = 1.0
    return OccupancyMap(p, 0.1)


def test_map_change_counts_new_cells_and_moved_walls():
    old = snapshot(room(20))
    grown = map_change(old, snapshot(room(30)))
    assert grown.new_known == 10 * 60 and grown.growth == pytest.approx(0.5)
    assert grown.wall_change == 0.0
    # a grid that grew to the left (its origin one cell west) is the same map shifted
    p = np.full((60, 61), np.nan, np.float32)
    p[:, 1:] = room(60).probability
    wider = OccupancyMap(p, 0.1, (-0.1, 0.0, 0.0))
    assert map_change(snapshot(room(60)), snapshot(wider)).new_known == 0
    assert map_change(old, snapshot(room(20, shift=1))).wall_change == 0.0  # within a cell
    assert map_change(old, snapshot(room(20, shift=3))).wall_change == 1.0  # the walls moved
    assert map_change(old, snapshot(OccupancyMap(room(20).probability, 0.05))) is None


class Oracle:
    """A pair method by names: every pair accepted (the true transform is irrelevant here)
    except those in ``rejected``; records its calls."""

    def __init__(self, rejected=()):
        self.calls, self.rejected = [], {frozenset(p) for p in rejected}

    def __call__(self, a, b, name_a, name_b, rng, **_):
        self.calls.append(name_a + name_b)
        if frozenset((name_a, name_b)) in self.rejected:
            return PairResult(name_a, name_b, None, reason="no match")
        return PairResult(name_a, name_b, Similarity2D(), matches=20, inliers=10, accepted=True,
                          confidence=1.0)  # fmt: skip


def merge_once(oracle, cache, maps: dict) -> list[str]:
    graph = TopologyGraph(oracle, 0.0, fuse=None, rng=np.random.default_rng(0), cache=cache)
    for n, m in maps.items():
        graph.add(n, m)
    oracle.calls = []
    graph.merge()
    assert graph.matched_last + graph.reused_last == len(maps) * (len(maps) - 1) // 2
    return sorted(oracle.calls)


def test_only_the_pairs_of_a_map_that_changed_enough_are_matched_again():
    oracle = Oracle(rejected=[("a", "d"), ("b", "d"), ("c", "d"), ("a", "c")])
    rule = RematchRule(growth=0.25, min_new_cells=0, refresh_growth=1.0, partners=None)
    cache = PairCache(rule)
    maps = {"a": room(20), "b": room(20), "c": room(20), "d": room(20)}
    assert len(merge_once(oracle, cache, maps)) == 6
    assert merge_once(oracle, cache, maps) == []  # unchanged
    maps["d"] = room(24)  # grew 20 %: below the threshold
    assert merge_once(oracle, cache, maps) == []
    maps["d"] = room(30)  # 50 % since its pairs were matched: they are, d is linked to nobody
    assert merge_once(oracle, cache, maps) == ["ad", "bd", "cd"]
    maps["c"] = room(30)  # the edge bc holds under growth, ac is linked through b anyway
    assert merge_once(oracle, cache, maps) == ["cd"]
    maps["c"] = room(45)  # c more than doubled since bc was matched: the edge is refreshed
    assert merge_once(oracle, cache, maps) == ["bc", "cd"]  # and then links a and c again
    maps["a"] = room(20, shift=3)  # a re-rendered (a loop closure moved its walls)
    assert merge_once(oracle, cache, maps) == ["ab", "ac", "ad"]
    # the default refreshes edges as often as it matches other pairs again
    cache = PairCache(RematchRule(min_new_cells=0, partners=None))
    maps = {"a": room(20), "b": room(20), "c": room(20)}
    merge_once(oracle, cache, maps)
    maps["c"] = room(30)
    assert merge_once(oracle, cache, maps) == ["bc"]  # ac: linked through b


def test_a_map_linked_to_nobody_is_matched_again_with_a_few_partners_per_merge():
    """The partners budget: a growing map that no edge links is matched again with at most
    ``partners`` maps per merge, the longest unmatched first among equals, so all its pairs
    come round."""
    oracle = Oracle(rejected=[(x, "e") for x in "abcd"])
    cache = PairCache(RematchRule(min_new_cells=0, settle_growth=0.0, partners=2))
    maps = {n: room(20, size=100) for n in "abcde"}
    assert len(merge_once(oracle, cache, maps)) == 10  # new pairs are never held back
    maps["e"] = room(30, size=100)
    assert merge_once(oracle, cache, maps) == ["ae", "be"]
    maps["e"] = room(45, size=100)  # ce, de: matched longest ago, first; ae, be wait
    assert merge_once(oracle, cache, maps) == ["ce", "de"]
    maps["e"] = room(60, size=100)
    assert merge_once(oracle, cache, maps) == ["ae", "be"]
    oracle.rejected.discard(frozenset("de"))  # d and e overlap now
    maps["e"] = room(80, size=100)
    assert merge_once(oracle, cache, maps) == ["ce", "de"]  # de an edge: e is linked
    maps["e"] = room(100, size=100)  # an edge is refreshed whatever the budget
    assert merge_once(oracle, cache, maps) == ["de"]  # the others: linked through it


def test_the_budget_goes_first_to_the_pairs_whose_maps_gained_the_most_area():
    """Held-back pairs compete for the budget by the area their maps came to know since they
    were matched (where a new overlap can be), not by pair order."""
    names = "abcde"
    oracle = Oracle(rejected=[(x, y) for i, x in enumerate(names) for y in names[i + 1 :]])
    cache = PairCache(RematchRule(min_new_cells=0, settle_growth=0.0, partners=1))
    maps = {n: room(20, size=100) for n in names}
    assert len(merge_once(oracle, cache, maps)) == 10
    maps["e"], maps["c"] = room(30, size=100), room(60, size=100)
    assert merge_once(oracle, cache, maps) == ["ce"]  # pair order would take ac and be


def test_a_map_that_settles_after_growing_has_its_pairs_matched_once_more():
    oracle = Oracle()
    cache = PairCache(RematchRule(min_new_cells=0))
    maps = {"a": room(100, size=200), "b": room(100, size=200)}
    assert merge_once(oracle, cache, maps) == ["ab"]
    maps["b"] = room(110, size=200)  # 10 % more: below the thresholds, and b is busy
    assert merge_once(oracle, cache, maps) == []
    # b is quiet now (unchanged since the previous merge): ab is matched on its latest content
    assert merge_once(oracle, cache, maps) == ["ab"]
    assert merge_once(oracle, cache, maps) == []
    maps["b"] = room(111, size=200)  # slow drift, 1 % a merge: quiet all along
    assert merge_once(oracle, cache, maps) == []
    maps["b"] = room(113, size=200)  # 2.7 % since ab was matched, but no burst since
    assert merge_once(oracle, cache, maps) == []


def test_incremental_false_matches_every_pair_every_merge(crops):
    maps = crops[0]
    names = ["a", "b", "c"]
    options = MergeOptions(method="baseline", topology="graph")
    old, new = RunMerger(options, incremental=False), RunMerger(options, incremental=True)
    counts = {"old": [], "new": []}
    for k in range(2):
        for label, runner in (("old", old), ("new", new)):
            report = runner.merge(maps, names, [0, k])
            counts[label].append((report.pairs_matched, report.pairs_reused))
            assert report.cpu_seconds >= 0.0
    assert counts == {"old": [(3, 0), (3, 0)], "new": [(3, 0), (0, 3)]}


def test_a_run_reports_the_merger_work(tmp_path):
    from fleetslam.scenarios.runner import run_scenario
    from fleetslam.scenarios.schema import load_scenario

    spec, path = load_scenario("office_3qcars", duration=25)
    run = run_scenario(spec, tmp_path / "run", path.parent, record=False)
    merge = run.metrics["merge"]
    for key in ("merges", "merged", "merge_seconds", "robots", "global_map_iou"):
        assert key in merge
    assert merge["incremental"] is True and merge["merges"] >= 2
    assert merge["pairs_matched"] >= 1 and merge["pairs_reused"] >= 0
    assert merge["pairs_matched"] + merge["pairs_reused"] >= merge["merges"]
    assert 0.0 < merge["merge_cpu_seconds"]


def test_the_scenario_sets_the_partners_budget():
    from fleetslam.scenarios.schema import MergeSpec
    from fleetslam.slam.errors import FleetslamError

    assert MergeSpec().merge_options().rematch == RematchRule()
    assert MergeSpec(partners=None).merge_options().rematch.partners is None
    assert MergeSpec(partners=5).merge_options().rematch.partners == 5
    with pytest.raises(ValueError, match="partners"):
        MergeSpec(partners=0)
    with pytest.raises(FleetslamError, match="partners"):
        RematchRule(partners=0)
