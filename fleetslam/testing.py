"""fleetslam in another project's test suite: a pytest plugin (entry point ``pytest11``).

    def test_my_slam_maps_the_office(fleetslam_run):
        result = fleetslam_run("office_3qcars", duration=60,
                               slam={"method": "mypkg.myslam:MySlam"})
        assert_ate_below(result, 0.15)
        assert_merged(result, max_rotation_deg=1.0, max_translation_m=0.2)

``fleetslam_run(scenario, record=False, **overrides)`` runs a built-in name, a scenario file or a
scenario dict into a folder under pytest's ``tmp_path`` and returns the RunResult. Overrides:
top-level keys (``duration``, ``seed``, ...) replace the scenario's; ``slam`` and ``merge`` are
merged into every robot's ``slam`` entry and into ``merge``. The assertion helpers fail with
messages that name the robot and the numbers.
"""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from fleetslam.scenarios.runner import RunResult, run_scenario
from fleetslam.scenarios.schema import parse_scenario, resolve_scenario_path
from fleetslam.slam.inputs import read_yaml_mapping


def scenario_with(scenario: str | Path | dict, **overrides) -> tuple[dict, Path]:
    """The scenario mapping (and the folder its relative paths start from) with overrides."""
    if isinstance(scenario, dict):
        raw, base = copy.deepcopy(scenario), Path.cwd()
    else:
        path = resolve_scenario_path(str(scenario))
        raw, base = read_yaml_mapping(path, "scenario"), path.parent
    slam, merge = overrides.pop("slam", None), overrides.pop("merge", None)
    raw.update(overrides)
    if slam is not None:
        for robot in raw.get("robots", []):
            robot["slam"] = {**(robot.get("slam") or {}), **slam}
    if merge is not None:
        raw["merge"] = {**(raw.get("merge") or {}), **merge}
    return raw, base


@pytest.fixture
def fleetslam_run(tmp_path):
    """A function ``run(scenario, record=False, **overrides) -> RunResult`` (see the module)."""
    runs = iter(range(1_000_000))

    def run(scenario, record: bool = False, **overrides) -> RunResult:
        raw, base = scenario_with(scenario, **overrides)
        source = "scenario" if isinstance(scenario, dict) else str(scenario)
        spec = parse_scenario(raw, source=source)
        return run_scenario(spec, tmp_path / f"run{next(runs)}", base, record=record)

    return run


def _robots(result: RunResult, robots) -> list[str]:
    names = list(result.metrics["robots"]) if robots is None else list(robots)
    unknown = [n for n in names if n not in result.metrics["robots"]]
    assert not unknown, f"no robot {unknown} in the run (robots: {list(result.metrics['robots'])})"
    return names


def assert_ate_below(result: RunResult, limit_m: float, robots=None) -> None:
    """Every (named) robot with SLAM has an ATE RMSE below ``limit_m`` metres."""
    for name in _robots(result, robots):
        m = result.metrics["robots"][name]
        if "ate_rmse_m" not in m and robots is None:
            continue  # a car without SLAM
        ate = m.get("ate_rmse_m")
        assert ate is not None and ate < limit_m, (
            f"{name}: ATE {ate} m is not below {limit_m} m ({m.get('scans_used')} scans used)"
        )


def assert_merged(result: RunResult, max_rotation_deg: float = 0.5,
                  max_translation_m: float = 0.1, robots=None) -> None:  # fmt: skip
    """Every (named) robot was merged, placed within the given rotation (deg) and translation
    (m) errors of the truth."""
    merge = result.metrics.get("merge")
    assert merge is not None, "the run has no merger (give the scenario a 'merge' entry)"
    for name in _robots(result, robots):
        score = merge["robots"].get(name)
        assert score is not None and score["merged"], (
            f"{name} was not merged: {None if score is None else score['reason']}"
        )
        rot, trans = score["rotation_error_deg"], score["translation_error_m"]
        assert rot <= max_rotation_deg and trans <= max_translation_m, (
            f"{name} merged {rot:.3f} deg / {trans:.3f} m off the truth "
            f"(allowed {max_rotation_deg} deg / {max_translation_m} m)"
        )


def assert_plan_reached(result: RunResult, max_error_m: float | None = None) -> None:
    """The plan was found and driven to the goal (within ``max_error_m`` if given)."""
    plan = result.metrics.get("plan")
    assert plan is not None, "the run has no plan (give the scenario a 'plan' entry)"
    assert plan["found"], f"no plan found for {plan['robot']}: {plan['failure']}"
    assert plan["reached_goal"], (
        f"{plan['robot']} did not reach the goal: {plan['final_error_m']:.2f} m from it"
    )
    if max_error_m is not None:
        assert plan["final_error_m"] <= max_error_m, (
            f"{plan['robot']} stopped {plan['final_error_m']:.2f} m from the goal (> {max_error_m})"
        )
