"""The feature pair method (feature-based merging paper, Algorithm 2) on synthetic floor plans
and on crops of real maps cut by ../shared/tools/mapcuts.py: known transforms recovered at
several resolutions, rigid and similarity; non-overlapping, ambiguous and featureless pairs
rejected with a reason."""

import importlib.util
import json

import numpy as np
import pytest

from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.feature import feature_pair
from fleetslam.merge.methods import PAIR_METHODS, pair_method, register_pair_method
from fleetslam.merge.result import Similarity2D
from fleetslam.merge.verification import verify
from fleetslam.slam.map_server import read_map
from fleetslam.slam.occupancy_map import OccupancyMap
from tests.conftest import data_file
from tests.merge_testmaps import crop_pose, render, synthetic_floorplan, truth

SIZE = (11.0, 9.0)
SEEDS = np.stack(np.meshgrid(np.arange(0.5, 20, 1.5), np.arange(0.5, 14, 1.5)), -1).reshape(-1, 2)


def pair(seed, res_a, res_b, shift=3.0, theta=None):
    """Two crops of one synthetic building, b shifted by ``shift`` metres and rotated."""
    rng = np.random.default_rng(seed)
    walls = synthetic_floorplan(rng)
    ca = np.array([10.0, 7.0]) + rng.uniform(-3, 3, 2)
    cb = ca + shift * np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)])
    theta = rng.uniform(-np.pi, np.pi) if theta is None else theta
    pose_a, pose_b = crop_pose(ca, SIZE, 0.0), crop_pose(cb, SIZE, theta)
    a = render(walls, pose_a, SIZE, res_a, viewpoints=SEEDS)
    b = render(walls, pose_b, SIZE, res_b, viewpoints=SEEDS)
    return a, b, truth(pose_a, pose_b)


CASES = [(0, 25, 25), (1, 20, 10), (2, 10, 16), (3, 8, 25), (4, 16, 20), (8, 25, 8)]


def test_known_transforms_recovered_at_heterogeneous_resolutions():
    """Every accepted merge is right; nearly all are accepted (a crop pair whose overlap is an
    empty room may be rejected: a rejection is safe, a wrong merge is not)."""
    accepted = 0
    for seed, r_a, r_b in CASES:
        a, b, t = pair(seed, 1 / r_a, 1 / r_b)
        r = feature_pair(a, b, rng=np.random.default_rng(seed))
        assert r.confidence == pytest.approx(r.inliers / (8 + 0.3 * r.matches))
        if not r.accepted:
            assert r.reason
            continue
        accepted += 1
        err = transform_error(r.transform, t, b)
        assert err.rotation_deg <= 0.5, (seed, r_a, r_b)
        assert err.translation_m <= max(1 / r_a, 1 / r_b), (seed, r_a, r_b)
        assert r.transform.scale == 1.0
        if r.method == "feature":  # not a dense-fallback hypothesis (merge.correlation)
            assert r.inliers >= 6
        assert r.matches >= r.inliers
        assert r.acceptance_index > 0.9
        assert len(r.inlier_points_a) == r.inliers
        # inliers are metric correspondences under the transform
        if r.inliers:
            d = np.linalg.norm(r.transform.apply(r.inlier_points_b) - r.inlier_points_a, axis=1)
            assert np.median(d) < 2 * max(a.resolution, b.resolution)
    assert accepted >= len(CASES) - 1


@pytest.mark.parametrize("descriptor,detector", [("kaze", "kaze"), ("orb", "orb")])
def test_other_detectors_and_ransac_work(descriptor, detector):
    a, b, t = pair(5, 0.05, 0.08)
    r = feature_pair(
        a,
        b,
        detector=detector,
        descriptor=descriptor,
        estimator="ransac",
        rng=np.random.default_rng(0),
    )
    assert r.accepted, r.reason
    assert transform_error(r.transform, t, b).rotation_deg <= 0.5


def test_similarity_model_estimates_a_wrong_resolution():
    # b's YAML claims 0.05 m/cell but its cells are 0.06 m: the metric scale is 0.06 / 0.05
    a, b, t = pair(6, 0.05, 0.06)
    lying = OccupancyMap(b.probability, 0.05, b.origin)
    rigid = feature_pair(a, lying, rng=np.random.default_rng(0))
    sim = feature_pair(a, lying, model="similarity", rng=np.random.default_rng(0))
    assert sim.accepted, sim.reason
    assert sim.transform.scale == pytest.approx(1.2, abs=0.01)
    err = transform_error(sim.transform, t.compose(Similarity2D(scale=1.2)), lying)
    assert err.rotation_deg <= 0.5 and err.translation_m <= 0.06
    assert not (rigid.accepted and transform_error(rigid.transform, t, b).translation_m < 0.06)


def test_non_overlapping_crops_are_rejected():
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        walls = synthetic_floorplan(rng, width=40.0, height=14.0)
        seeds = np.stack(np.meshgrid(np.arange(0.5, 40, 1.5), np.arange(0.5, 14, 1.5)), -1)
        pa, pb = crop_pose((8.0, 7.0), SIZE, 0.0), crop_pose((30.0, 7.0), SIZE, 1.0)
        a = render(walls, pa, SIZE, 0.05, viewpoints=seeds.reshape(-1, 2))
        b = render(walls, pb, SIZE, 0.1, viewpoints=seeds.reshape(-1, 2))
        r = feature_pair(a, b, rng=np.random.default_rng(seed))
        assert not r.accepted and r.reason


def repeated_rooms(n=6, period=4.0):
    """A corridor with ``n`` identical rooms, every ``period`` metres: a repeated structure."""
    segs = [
        (0, 0, n * period, 0),
        (0, 6, n * period, 6),
        (0, 0, 0, 6),
        (n * period, 0, n * period, 6),
    ]
    for k in range(n):
        x = k * period
        segs += [(x, 3, x + 1.5, 3), (x + 2.5, 3, x + period, 3), (x + period, 3, x + period, 6)]
        segs += [(x + 1.0, 4.5, x + 2.0, 4.5), (x + 1.0, 4.5, x + 1.0, 5.2)]  # a shelf
    return np.asarray(segs, float)


def test_repeated_structure_is_rejected_as_ambiguous():
    walls = repeated_rooms()
    seeds = np.stack(np.meshgrid(np.arange(0.5, 24, 1.0), np.arange(0.5, 6, 1.0)), -1)
    pose_a = crop_pose((12.0, 3.0), (24.5, 6.5), 0.0)
    pose_b = crop_pose((9.0, 3.0), (7.0, 6.5), 0.3)
    a = render(walls, pose_a, (24.5, 6.5), 0.05, seeds.reshape(-1, 2))
    b = render(walls, pose_b, (7.0, 6.5), 0.05, seeds.reshape(-1, 2))
    # the ratio test drops the matches of identical rooms; without it, still no merge
    for ratio in (0.95, 1.0):
        r = feature_pair(a, b, ratio=ratio, rng=np.random.default_rng(0))
        assert not r.accepted and r.reason
    # even the true transform is refused: shifted by a room period it fits as well
    v = verify(a, b, truth(pose_a, pose_b), 50, max_self_similarity=0.9)
    assert v.wall_agreement > 0.95
    assert not v.accepted and "ambiguous" in v.reason


def test_symmetric_room_is_rejected_as_ambiguous():
    # a room whose furniture is point-symmetric about its centre: turned by 180 degrees it
    # looks the same, so two transforms explain the crops equally well
    rng = np.random.default_rng(4)
    centre = np.array([5.0, 3.5, 5.0, 3.5])
    half = []
    for _ in range(6):
        x, y = rng.uniform(1.0, 4.0), rng.uniform(0.8, 6.2)
        a, length = rng.uniform(0, np.pi), rng.uniform(0.5, 1.2)
        half.append((x, y, x + length * np.cos(a), y + length * np.sin(a)))
        half.append((x, y, x + 0.4 * np.cos(a + 1.6), y + 0.4 * np.sin(a + 1.6)))
    half = np.asarray(half)
    walls = np.concatenate(
        [[(0, 0, 10, 0), (10, 0, 10, 7), (10, 7, 0, 7), (0, 7, 0, 0)], half, 2 * centre - half]
    )
    inside = np.stack(np.meshgrid(np.arange(0.3, 10, 0.7), np.arange(0.3, 7, 0.7)), -1)
    inside = inside.reshape(-1, 2)
    size = (11.0, 8.0)
    a = render(walls, crop_pose((5.0, 3.5), size, 0.0), size, 0.05, inside)
    b = render(walls, crop_pose((5.0, 3.5), size, 0.7), size, 0.05, inside)
    r = feature_pair(a, b, rng=np.random.default_rng(0))
    assert not r.accepted and "ambiguous" in r.reason


@pytest.mark.parametrize(
    "grid",
    [
        OccupancyMap(np.zeros((80, 80)), 0.05),  # empty: all free
        OccupancyMap(np.full((80, 80), np.nan), 0.05),  # all unknown
        OccupancyMap(np.where(np.arange(80)[None, :] == 40, 1.0, 0.0) * np.ones((80, 1)), 0.05),
    ],
    ids=["empty", "unknown", "single-wall"],
)
def test_featureless_maps_are_rejected_with_a_reason(grid):
    a, _, _ = pair(7, 0.05, 0.05)
    for x, y in [(a, grid), (grid, a), (grid, grid)]:
        r = feature_pair(x, y, rng=np.random.default_rng(0))
        assert not r.accepted and r.reason


def test_registry_rejects_duplicates_and_lists_choices():
    assert pair_method("feature") is feature_pair
    with pytest.raises(ValueError):
        register_pair_method("feature")(lambda a, b, **o: None)
    assert "feature" in PAIR_METHODS
    from fleetslam.slam.errors import FleetslamError

    with pytest.raises(FleetslamError, match="feature"):
        pair_method("nope")


@pytest.fixture(scope="module")
def mapcuts_cases(tmp_path_factory):
    tool = data_file("../tools/mapcuts.py")
    maps = data_file("maps")
    spec = importlib.util.spec_from_file_location("mapcuts", tool)
    mapcuts = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mapcuts)
    out = tmp_path_factory.mktemp("mapcuts")
    rng = np.random.default_rng(2024)
    cases = []
    for name, factor in [
        ("aws_small_house/map.yaml", 2.0),
        ("depot.yaml", 1.5),
        ("willow-2010-02-18-0.10.yaml", 1.0),
    ]:
        tag = name.split("/")[0].split(".")[0]
        cases.append(mapcuts.cut(str(maps / name), str(out), tag, rng, factor))
    (out / "cases.json").write_text(json.dumps(cases))
    return mapcuts, out, cases


def test_real_map_crops_merge_back(mapcuts_cases):
    mapcuts, out, cases = mapcuts_cases
    for case in cases:
        a, b = read_map(out / case["a"]), read_map(out / case["b"])
        r = feature_pair(a, b, rng=np.random.default_rng(1))
        assert r.accepted, (case["tag"], r.reason)
        rot, err = mapcuts.error(case, r.transform.as_dict())
        assert rot <= 0.5 and err <= case["cell"], case["tag"]


def test_baseline_is_registered_and_resolution_blind():
    baseline = pair_method("baseline")
    a, b, t = pair(9, 0.05, 0.05, theta=0.3)
    r = baseline(a, b, rng=np.random.default_rng(0))
    assert r.method == "baseline" and r.matches >= r.inliers
    if r.accepted:  # same resolution: the map_merge way can work
        assert transform_error(r.transform, t, b).rotation_deg < 2.0
    # no verification: whatever it finds on featureless input is not a crash
    blank = OccupancyMap(np.full((50, 50), np.nan), 0.05)
    assert not baseline(a, blank).accepted


def test_origin_yaw_of_the_yaml_is_part_of_the_frame():
    # the same raster saved with origin (1, 2, 0.5): b -> a is the inverse of that origin pose
    a, _, _ = pair(10, 0.05, 0.05)
    b = OccupancyMap(a.probability, a.resolution, (1.0, 2.0, 0.5))
    r = feature_pair(a, b, rng=np.random.default_rng(0))
    assert r.accepted, r.reason
    truth_t = Similarity2D(1.0, 2.0, 0.5).inverse()
    err = transform_error(r.transform, truth_t, b)
    assert err.rotation_deg < 0.05 and err.translation_m < 0.01
