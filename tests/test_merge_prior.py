"""Known or approximate starting poses as a merge prior (issue 14): PRIORS.yaml read with
one-line errors, the pair prior's algebra, a right prior that narrows the search (the same
transform on a pair solved without it, the right one on a symmetric pair that is ambiguous
without it), a wrong prior refused with its reason and never obeyed, the incremental merger's
cache keyed by the prior, the CLI's --prior and the scenario's merge.prior."""

import json
import math

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.feature import feature_pair
from fleetslam.merge.options import MergeOptions
from fleetslam.merge.pipeline import Merger, merge_files, merge_maps
from fleetslam.merge.prior import (
    PRIOR_SIGMAS,
    MapPrior,
    agrees_with,
    check_against,
    gate_correspondences,
    pair_prior,
    prior_distance,
    read_priors,
)
from fleetslam.merge.result import Similarity2D
from fleetslam.merge.verification import PairVerifier
from fleetslam.scenarios.cli import app
from fleetslam.scenarios.merging import start_priors
from fleetslam.scenarios.robot import RobotRun
from fleetslam.scenarios.runner import run_scenario
from fleetslam.scenarios.schema import parse_scenario, resolve_scenario_path
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.inputs import read_yaml_mapping
from fleetslam.slam.map_server import write_map
from fleetslam.slam.occupancy_map import OccupancyMap
from tests.merge_testmaps import crop_pose, render, synthetic_floorplan, truth

SIZE = (11.0, 9.0)
INSIDE = np.stack(np.meshgrid(np.arange(0.5, 20, 1.5), np.arange(0.5, 14, 1.5)), -1).reshape(-1, 2)
SIGMA_XY, SIGMA_THETA = 0.5, math.radians(10.0)


def near(t: Similarity2D, dx=0.3, dy=-0.4, dtheta=math.radians(7.0)) -> MapPrior:
    """A right prior: ``t`` off by well under two sigmas of 0.5 m and 10 degrees."""
    return MapPrior(t.x + dx, t.y + dy, t.theta + dtheta, SIGMA_XY, SIGMA_THETA)


def wrong(t: Similarity2D) -> MapPrior:
    """A wrong prior: 5 m and 90 degrees off, with small sigmas."""
    return MapPrior(t.x + 5.0, t.y, t.theta + math.pi / 2, SIGMA_XY, SIGMA_THETA)


@pytest.fixture(scope="module")
def solved():
    """A pair of crops of one synthetic building (20 and 10 cells/m) the plain search solves."""
    walls = synthetic_floorplan(np.random.default_rng(11))
    pa, pb = crop_pose((8.0, 7.0), SIZE, 0.0), crop_pose((11.0, 6.0), SIZE, 0.8)
    return (
        render(walls, pa, SIZE, 0.05, INSIDE),
        render(walls, pb, SIZE, 0.1, INSIDE),
        truth(pa, pb),
    )


@pytest.fixture(scope="module")
def symmetric():
    """A room whose furniture is point-symmetric about its centre (tests/test_merge_feature):
    turned by 180 degrees it looks the same, so without a prior the pair is ambiguous."""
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
    size = (11.0, 8.0)
    pa, pb = crop_pose((5.0, 3.5), size, 0.0), crop_pose((5.0, 3.5), size, 0.7)
    a = render(walls, pa, size, 0.05, inside.reshape(-1, 2))
    b = render(walls, pb, size, 0.05, inside.reshape(-1, 2))
    return a, b, truth(pa, pb)


def right_transform(result, t: Similarity2D, b: OccupancyMap) -> bool:
    e = transform_error(result.transform, t, b)
    return e.rotation_deg <= 0.5 and e.translation_m <= 0.1


# --- PRIORS.yaml -----------------------------------------------------------------------------
def write_priors(tmp_path, text: str):
    path = tmp_path / "PRIORS.yaml"
    path.write_text(text)
    return path


def test_read_priors_in_radians_and_degrees(tmp_path):
    path = write_priors(
        tmp_path,
        "b: {x: 1.5, y: -2, theta: 0.5, sigma_xy: 0.5, sigma_theta: 0.2}\n"
        "c: {x: 0, y: 3, theta_deg: 270, sigma_xy: 1, sigma_theta_deg: 10}\n",
    )
    priors = read_priors(path, ["a", "b", "c"])
    assert priors["b"] == MapPrior(1.5, -2.0, 0.5, 0.5, 0.2)
    assert priors["c"].theta == pytest.approx(-math.pi / 2)  # wrapped to [-pi, pi)
    assert priors["c"].sigma_theta == pytest.approx(math.radians(10))


@pytest.mark.parametrize(
    "text, words",
    [
        ("b: {y: 0, theta: 0, sigma_xy: 1, sigma_theta: 0.1}", ["map b", "missing x"]),
        ("b: {x: 0, y: 0, sigma_xy: 1, sigma_theta: 0.1}", ["map b", "missing theta"]),
        ("b: {x: 0, y: 0, theta: 0, sigma_xy: 1}", ["map b", "missing sigma_theta"]),
        ("b: {x: .nan, y: 0, theta: 0, sigma_xy: 1, sigma_theta: 0.1}", ["map b: x", "nan"]),
        ("b: {x: 0, y: .inf, theta: 0, sigma_xy: 1, sigma_theta: 0.1}", ["map b: y", "finite"]),
        ("b: {x: 0, y: 0, theta: 0, sigma_xy: -1, sigma_theta: 0.1}", ["sigma_xy", "> 0"]),
        ("b: {x: 0, y: 0, theta: 0, sigma_xy: 1, sigma_theta_deg: 0}", ["sigma_theta_deg"]),
        ("b: {x: 1e9, y: 0, theta: 0, sigma_xy: 1, sigma_theta: 0.1}", ["map b: x", "<= 100000"]),
        ("b: {x: 0, y: 0, theta: 0, theta_deg: 0, sigma_xy: 1, sigma_theta: 1}", ["not both"]),
        ("b: {x: 0, y: 0, theta: 0, sigma_xy: 1, sigma_theta: 1, sigma: 1}", ["unknown key"]),
        ("b: {x: 0, y: 0, theta: 0, sigma_xy: 1, sigmatheta: 1}", ["did you mean 'sigma_theta'"]),
        ("b: {x: yes, y: 0, theta: 0, sigma_xy: 1, sigma_theta: 1}", ["map b: x"]),
        ("b: [1, 2, 3]", ["map b", "give a mapping"]),
        ("z: {x: 0, y: 0, theta: 0, sigma_xy: 1, sigma_theta: 0.1}", ["unknown map 'z'", "a, b"]),
        ("[1, 2]", ["a YAML mapping"]),
        ("{}", ["no prior"]),
    ],
)
def test_read_priors_refuses_bad_files_in_one_line(tmp_path, text, words):
    path = write_priors(tmp_path, text)
    with pytest.raises(FleetslamError) as e:
        read_priors(path, ["a", "b"])
    message = str(e.value)
    assert "\n" not in message and str(path) in message
    for w in words:
        assert w in message, message


def test_read_priors_refuses_binary_and_missing_files(tmp_path):
    binary = tmp_path / "PRIORS.yaml"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(FleetslamError, match="not UTF-8"):
        read_priors(binary)
    with pytest.raises(FleetslamError, match="not found"):
        read_priors(tmp_path / "missing.yaml")


# --- the algebra -----------------------------------------------------------------------------
def test_pair_prior_composes_the_two_poses_and_combines_sigmas():
    pa = MapPrior(2.0, 1.0, 0.4, 0.3, 0.05)
    pb = MapPrior(-1.0, 5.0, -2.0, 0.4, 0.1)
    p = pair_prior(pa, pb)
    # exact part: inv(A) * B, so A * (b in a) = B
    back = pa.transform().compose(p.transform())
    assert (back.x, back.y, back.theta) == pytest.approx((pb.x, pb.y, pb.theta))
    arm = math.hypot(pb.x - pa.x, pb.y - pa.y)
    assert p.sigma_xy == pytest.approx(math.sqrt(0.3**2 + 0.4**2 + (arm * 0.05) ** 2))
    assert p.sigma_theta == pytest.approx(math.hypot(0.05, 0.1))
    # a prior of a map against the exact reference frame is itself
    assert pair_prior(MapPrior(0, 0, 0, 0, 0), pb) == pytest.approx(pb)


def test_agreement_is_a_mahalanobis_distance():
    prior = MapPrior(1.0, 2.0, 0.3, 0.5, math.radians(10))
    same = Similarity2D(1.0, 2.0, 0.3)
    assert prior_distance(same, prior) == pytest.approx((0, 0, 0), abs=1e-12)
    # 3 sigmas along x and 3 in heading: sqrt(18) > 4, refused; each alone agrees
    off = Similarity2D(2.5, 2.0, 0.3 + math.radians(30))
    assert prior_distance(off, prior)[2] == pytest.approx(math.sqrt(18))
    assert not agrees_with(off, prior)
    assert agrees_with(Similarity2D(2.5, 2.0, 0.3), prior)
    check = check_against(off, prior)
    assert check.agrees is False and "prior refused" in check.reason and "30.0 deg" in check.reason
    assert check_against(None, prior).agrees is None
    assert "never placed at its prior" in check_against(None, prior).reason


def test_correspondence_gate_follows_the_prediction():
    prior = MapPrior(3.0, 0.0, math.pi / 2, 0.1, 0.01)
    pb = np.array([[1.0, 0.0], [0.0, 2.0], [5.0, 5.0]])
    pa = prior.transform().apply(pb) + np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 0.0]])
    # the second is 0.3 m off, within 4 sigmas of sqrt(0.1^2 + (2 m * 0.01)^2) = 0.102 m but
    # not within 2; the third is 5 m off
    assert list(gate_correspondences(prior, pa, pb, slack=0.0)) == [True, True, False]
    assert not gate_correspondences(prior, pa, pb, slack=0.0, sigmas=2.0)[1]


# --- the pair method -------------------------------------------------------------------------
def count_verifications(monkeypatch) -> list:
    calls = []
    original = PairVerifier.verify

    def counted(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(PairVerifier, "verify", counted)
    return calls


def test_right_prior_gives_the_same_transform_with_no_more_work(solved, monkeypatch):
    a, b, t = solved
    calls = count_verifications(monkeypatch)
    plain = feature_pair(a, b, rng=np.random.default_rng(0))
    plain_calls = len(calls)
    calls.clear()
    guided = feature_pair(a, b, rng=np.random.default_rng(0), prior=near(t))
    assert plain.accepted and guided.accepted
    assert right_transform(plain, t, b) and right_transform(guided, t, b)
    e_plain, e_guided = (
        transform_error(plain.transform, t, b),
        transform_error(guided.transform, t, b),
    )
    assert e_guided.translation_m <= e_plain.translation_m + 0.02
    assert guided.prior_search == "found near the prior"
    assert len(calls) <= plain_calls  # hypotheses verified: the gate leaves fewer outliers


def test_right_prior_resolves_a_symmetric_pair(symmetric):
    a, b, t = symmetric
    plain = feature_pair(a, b, rng=np.random.default_rng(0))
    assert not plain.accepted and "ambiguous" in plain.reason
    guided = feature_pair(a, b, rng=np.random.default_rng(0), prior=near(t))
    assert guided.accepted, guided.reason
    assert right_transform(guided, t, b)
    # the verification it passed is the unchanged one: the costly self-similarity check ran
    assert guided.self_similarity is not None and guided.self_similarity < 0.97


def test_wrong_prior_on_a_symmetric_pair_places_nothing(symmetric):
    a, b, t = symmetric
    result = merge_maps([a, b], ["a", "b"], rng=np.random.default_rng(0), priors={"b": wrong(t)})
    place = result.placement("b")
    assert not place.merged
    assert place.prior.agrees is None and "never placed at its prior" in place.prior.reason
    assert "nothing consistent with the prior" in result.pairs[0].prior_search


def test_wrong_prior_is_refused_and_the_verified_transform_wins(solved):
    a, b, t = solved
    result = merge_maps([a, b], ["a", "b"], rng=np.random.default_rng(0), priors={"b": wrong(t)})
    place = result.placement("b")
    assert place.merged and right_transform(place, t, b)
    doc = result.to_json()
    prior = doc["maps"][1]["prior"]
    assert prior["given"] is True and prior["agrees"] is False
    assert prior["offset_m"] == pytest.approx(5.0, abs=0.1)
    assert prior["offset_deg"] == pytest.approx(90.0, abs=1.0)
    assert prior["distance_sigmas"] > PRIOR_SIGMAS and "prior refused" in prior["reason"]
    assert doc["maps"][0]["prior"] == {"given": False}
    assert "searched without it" in doc["pairs"][0]["prior"]["search"]
    assert doc["priors"]["b"]["sigma_xy"] == SIGMA_XY
    json.dumps(doc, allow_nan=False)  # strict JSON


def test_map_nothing_verifies_is_not_placed_at_its_prior(solved):
    a, _, _ = solved
    blank = OccupancyMap(np.zeros((80, 80)), 0.05)  # all free: nothing to match
    prior = MapPrior(1.0, 1.0, 0.0, 0.5, 0.2)
    for topology in ("star", "graph"):
        result = merge_maps([a, blank], ["a", "blank"], topology=topology, priors={"blank": prior})
        place = result.placement("blank")
        assert not place.merged and place.transform is None
        assert "never placed at its prior" in place.prior.reason


def test_priors_of_unknown_maps_and_bad_values_are_refused(solved):
    a, b, t = solved
    with pytest.raises(FleetslamError, match="unknown map 'c'.*the maps: a, b"):
        merge_maps([a, b], ["a", "b"], priors={"c": near(t)})
    with pytest.raises(FleetslamError, match="sigma_xy"):
        merge_maps([a, b], ["a", "b"], priors={"b": MapPrior(0, 0, 0, float("nan"), 0.1)})


def test_reference_prior_defines_the_frame(solved):
    """Priors given in some other frame: only the poses relative to the reference matter."""
    a, b, t = solved
    frame = MapPrior(10.0, -3.0, 1.0, 0.01, 0.001)  # the reference in the priors' frame
    b_there = frame.transform().compose(near(t).transform())
    priors = {"a": frame, "b": MapPrior(b_there.x, b_there.y, b_there.theta, 0.5, SIGMA_THETA)}
    result = merge_maps([a, b], ["a", "b"], rng=np.random.default_rng(0), priors=priors)
    assert result.placement("b").prior.agrees is True
    assert result.pairs[0].prior_search == "found near the prior"


def test_graph_topology_uses_the_priors(solved):
    a, b, t = solved
    walls = synthetic_floorplan(np.random.default_rng(11))
    pc = crop_pose((12.5, 8.0), SIZE, -2.0)
    c = render(walls, pc, SIZE, 0.0625, INSIDE)
    tc = truth(crop_pose((8.0, 7.0), SIZE, 0.0), pc)
    priors = {"b": near(t), "c": near(tc, dx=-0.2, dy=0.3, dtheta=-0.1)}
    result = merge_maps([a, b, c], ["a", "b", "c"], topology="graph", priors=priors)
    assert result.merged == ["a", "b", "c"]
    assert all(m.prior.agrees for m in result.maps if m.name != "a")
    assert all(p.prior is not None for p in result.pairs)  # every pair: both maps have one


def test_incremental_cache_is_keyed_by_the_prior(solved):
    a, b, t = solved
    merger = Merger(MergeOptions(topology="star"))
    merger.merge([a, b], ["a", "b"], rng=np.random.default_rng(0), priors={"b": near(t)})
    assert merger.pairs_matched == 1
    merger.merge([a, b], ["a", "b"], rng=np.random.default_rng(1), priors={"b": near(t)})
    assert (merger.pairs_matched, merger.pairs_reused) == (1, 1)  # same maps, same prior
    result = merger.merge([a, b], ["a", "b"], rng=np.random.default_rng(2), priors={"b": wrong(t)})
    assert merger.pairs_matched == 2  # another prior: matched again, and refused
    assert result.placement("b").prior.agrees is False
    result = merger.merge([a, b], ["a", "b"], rng=np.random.default_rng(3))
    assert merger.pairs_matched == 3 and result.pairs[0].prior is None


# --- the CLI ---------------------------------------------------------------------------------
def test_cli_merge_with_a_prior(tmp_path, solved):
    a, b, t = solved
    files = [str(write_map(m, tmp_path / f"{n}.yaml")) for m, n in ((a, "a"), (b, "b"))]
    p = wrong(t)
    priors = write_priors(
        tmp_path,
        yaml.safe_dump(
            {
                "b": {
                    "x": p.x,
                    "y": p.y,
                    "theta_deg": math.degrees(p.theta),
                    "sigma_xy": 0.5,
                    "sigma_theta_deg": 10,
                }
            }
        ),  # fmt: skip
    )
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["merge", *files, "--out", str(out), "--prior", str(priors)])
    assert res.exit_code == 0, res.output
    assert "b: prior refused" in res.output
    doc = json.loads((out / "merge.json").read_text())
    assert doc["maps"][1]["merged"] and doc["maps"][1]["prior"]["agrees"] is False
    # an unknown name: one line listing the maps, before anything is written
    bad = write_priors(tmp_path, "q: {x: 0, y: 0, theta: 0, sigma_xy: 1, sigma_theta: 1}")
    res = CliRunner().invoke(
        app, ["merge", *files, "--out", str(tmp_path / "out2"), "--prior", str(bad)]
    )
    assert res.exit_code == 2 and "unknown map 'q'" in res.output and "a, b" in res.output
    assert not (tmp_path / "out2").exists()


def test_merge_files_takes_priors(tmp_path, solved):
    a, b, t = solved
    files = [write_map(m, tmp_path / f"{n}.yaml") for m, n in ((a, "a"), (b, "b"))]
    result = merge_files(files, tmp_path / "out", priors={"b": near(t)})
    assert result.placement("b").prior.agrees is True
    with pytest.raises(FleetslamError, match="unknown map"):
        merge_files(files, tmp_path / "out3", priors={"x": near(t)})


# --- the scenario ----------------------------------------------------------------------------
def scenario_with_prior(prior: dict | None, duration: float = 30.0):
    raw = read_yaml_mapping(resolve_scenario_path("office_3qcars"), "scenario")
    raw.pop("plan", None)
    raw["duration"] = duration
    raw["merge"] = {"method": "feature", "every": 10, **({"prior": prior} if prior else {})}
    return parse_scenario(raw)


@pytest.mark.parametrize(
    "prior, word",
    [
        ({"sigma_xy": float("nan")}, "sigma_xy"),
        ({"sigma_xy": -1}, "sigma_xy"),
        ({"sigma_theta_deg": 0}, "sigma_theta_deg"),
        ({"sigma_thta_deg": 5}, "sigma_theta_deg"),
    ],
)
def test_scenario_prior_numbers_are_checked(prior, word):
    with pytest.raises(FleetslamError, match=word):
        scenario_with_prior(prior)


def test_start_priors_are_noisy_true_start_poses_and_deterministic():
    spec = scenario_with_prior({"sigma_xy": 0.5, "sigma_theta_deg": 10})
    robots = [RobotRun.of(r) for r in spec.robots]
    priors = start_priors(robots, spec.seed, spec.merge.prior)
    assert set(priors) == {"qcar2", "qcar3"}  # the reference car has its own frame
    assert priors == start_priors(robots, spec.seed, spec.merge.prior)
    assert priors != start_priors(robots, spec.seed + 1, spec.merge.prior)
    tiny = spec.merge.prior.model_copy(update={"sigma_xy": 1e-9, "sigma_theta_deg": 1e-9})
    exact = start_priors(robots, spec.seed, tiny)["qcar2"]
    # qcar1 at (2, 8.75, 0), qcar2 at (28, 9.75, pi): 26 m ahead, 1 m left, turned round
    assert (exact.x, exact.y) == pytest.approx((26.0, 1.0), abs=1e-6)
    assert abs(abs(exact.theta) - math.pi) < 1e-4


def test_scenario_run_with_a_prior(tmp_path):
    spec = scenario_with_prior({"sigma_xy": 0.5, "sigma_theta_deg": 10})
    result = run_scenario(spec, tmp_path / "run", record=False, slam_workers=0)
    merge = result.metrics["merge"]
    assert set(merge["priors"]) == {"qcar2", "qcar3"}
    assert merge["merged"] == ["qcar1", "qcar2", "qcar3"]
    for name in ("qcar2", "qcar3"):
        assert merge["prior_checks"][name]["agrees"] is True
        assert merge["robots"][name]["translation_error_m"] < 0.5
    doc = json.loads((tmp_path / "run" / "merge" / "merge.json").read_text())
    assert doc["priors"] == merge["priors"]
    assert doc["maps"][1]["prior"]["given"] is True
    resolved = yaml.safe_load((tmp_path / "run" / "scenario.yaml").read_text())
    assert resolved["merge"]["prior"] == {"sigma_xy": 0.5, "sigma_theta_deg": 10.0}
