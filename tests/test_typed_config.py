"""Typed configuration (issue 11): registries, pair-method options and the merge entry are
checked when built, an unknown name or option is one line with "did you mean"."""

import pytest

from fleetslam.merge.feature import FeatureOptions, brute_force
from fleetslam.merge.options import MergeOptions
from fleetslam.merge.verification import MIN_ACCEPTANCE, MIN_INLIERS
from fleetslam.scenarios.schema import key_values, parse_scenario
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.registry import Registry

BASE = {
    "name": "t",
    "duration": 5,
    "world": {"floorplan": "office"},
    "robots": [{"name": "q1", "start": [2.0, 3.0, 0.0]}],
}


def test_registry_adds_once_and_suggests():
    reg = Registry("widget")
    reg.register("alpha")(1)
    reg.add("beta", 2)
    assert reg.lookup("beta") == 2 and reg.names() == ["alpha", "beta"]
    with pytest.raises(ValueError, match="already registered"):
        reg.add("alpha", 3)
    with pytest.raises(FleetslamError, match="did you mean 'alpha'\\? choose one of: alpha, beta"):
        reg.lookup("alpa")
    with pytest.raises(FleetslamError, match="unknown widget None"):
        reg.lookup(None)


def test_one_source_for_the_verification_thresholds():
    assert (FeatureOptions().min_inliers, FeatureOptions().min_acceptance) == (6, 0.9)
    assert (MIN_INLIERS, MIN_ACCEPTANCE) == (6, 0.9)


def test_pair_options_refuse_unknown_names_with_a_suggestion():
    with pytest.raises(FleetslamError, match="no option 'ratoi'; did you mean 'ratio'"):
        MergeOptions.of(ratoi=0.8)
    with pytest.raises(FleetslamError, match="histogram method takes no option 'detector'"):
        MergeOptions.of(method="histogram", detector="orb")
    opts = MergeOptions.of(method="histogram", regression="tls")
    assert opts.pair.regression == "tls"


def test_brute_force_fills_only_what_was_left_open():
    assert brute_force(FeatureOptions()).ratio == 1.0
    assert brute_force(FeatureOptions(ratio=0.8)).ratio == 0.8


@pytest.mark.parametrize(
    "merge, message",
    [
        ({"method": "histogram", "detector": "orb"}, "takes no option 'detector'"),
        ({"options": {"ratoi": 0.8}}, "did you mean 'ratio'"),
        ({"options": {"ratio": "abc"}}, "option ratio: Input should be a valid number"),
        ({"topology": "grap"}, "did you mean 'graph'"),
        ({"method": "graph", "topology": "star"}, "method: graph means topology: graph"),
    ],
)
def test_merge_entry_is_checked_at_load(merge, message):
    with pytest.raises(FleetslamError, match=message):
        parse_scenario({**BASE, "merge": merge})


def test_method_graph_is_the_feature_method_along_the_graph():
    spec = parse_scenario({**BASE, "merge": {"method": "graph"}}).merge
    assert (spec.method, spec.topology) == ("feature", "graph")
    options = spec.merge_options()
    assert options.topology == "graph" and isinstance(options.pair, FeatureOptions)


def test_plan_choices_come_from_the_registries():
    plan = {"robot": "q1", "goal": [1, 1]}
    with pytest.raises(FleetslamError, match="did you mean 'rrt'"):
        parse_scenario({**BASE, "plan": {**plan, "planner": "rrtt"}})
    with pytest.raises(FleetslamError, match="use rrt or rrtconnect"):
        parse_scenario({**BASE, "plan": {**plan, "planner": "rrtstar", "space": "dubins"}})
    with pytest.raises(FleetslamError, match="unknown key 'plan.start'"):
        parse_scenario({**BASE, "plan": {**plan, "start": [1, 1]}})


def test_cli_option_values_are_read_as_yaml():
    assert key_values(["ratio=0.8", "refine=false", "pixel_size=fine"]) == {
        "ratio": 0.8,
        "refine": False,
        "pixel_size": "fine",
    }
    with pytest.raises(FleetslamError, match="KEY=VALUE"):
        key_values(["ratio"])
