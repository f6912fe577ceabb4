"""Every YAML block in the README runs as written (issue 10: its example scenario once put
qcar1 inside a wall): each block is validated by the scenario schema and run, shortened to a
few simulated seconds without a recording, with no car starting in or driving into a wall."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from fleetslam.scenarios.runner import run_scenario
from fleetslam.scenarios.schema import parse_scenario

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SHORT = 3.0  # simulated seconds


def yaml_blocks(text: str) -> list[str]:
    """The bodies of the ```yaml fenced blocks of a Markdown text."""
    return re.findall(r"^```ya?ml[ \t]*\n(.*?)^```[ \t]*$", text, re.S | re.M)


BLOCKS = yaml_blocks(README.read_text(encoding="utf-8"))


def test_the_readme_has_a_scenario_block():
    assert BLOCKS, "README.md has no ```yaml block"
    assert yaml_blocks("x\n```yaml\na: 1\n```\n```yml\nb: 2\n```\n") == ["a: 1\n", "b: 2\n"]


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_yaml_block_runs(index, tmp_path):
    raw = yaml.safe_load(BLOCKS[index])
    spec = parse_scenario(raw, source=f"README.md yaml block {index + 1}")  # as written
    short = parse_scenario({**raw, "duration": min(SHORT, float(raw["duration"]))})
    result = run_scenario(short, tmp_path / "run", base_dir=ROOT, record=False)
    metrics = result.metrics
    assert metrics["interrupted"] is False
    assert metrics["sim_seconds"] == pytest.approx(short.duration)
    for robot in spec.robots:
        got = metrics["robots"][robot.name]
        assert got["collisions"] == 0, f"{robot.name} bumps into a wall"
        if robot.join_at < short.duration:
            assert got["distance_m"] > 0, f"{robot.name} does not move"
