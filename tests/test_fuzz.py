"""Property-based fuzz test of the ``fleetslam`` CLI (issue 10, "Tests").

Scenario files, map_server maps, CARMEN logs and relations files, and CLI options are mutated
from small valid inputs (a 6 x 6 m room, one car, 1 simulated second) and each case runs the
real CLI in a subprocess, in a fresh temporary working folder. Every case must:

- exit 0, 2 or 3 within the timeout (60 s; longer is a hang);
- on exit 2 or 3 print exactly one line on stderr, starting "error:";
- print no Python traceback;
- write nothing outside its output folder (robot names such as "/<watched folder>/x" and
  "../../x" aim at folders the test watches);
- not exit 0 on an obviously invalid input (NaN, infinity, 1e308 in a number, a hostile robot
  name, a PGM claiming 10^8 x 10^8 pixels, ...), and write only strict JSON.

CI runs a fixed, derandomized handful of cases per target (about a minute). Settings:

    FLEETSLAM_FUZZ_EXAMPLES=N   cases per target (default 6; a third of that per command for the
                                map and CLI targets; e.g. 80 for a manual run)
    FLEETSLAM_FUZZ_SHRINK=1     shrink a failure to a minimal input (slow: every step is a run)
    FLEETSLAM_FUZZ_LOG=f.jsonl  append every case and its outcome to f.jsonl
    FLEETSLAM_FUZZ_COLLECT=1    record failures in the log and keep going instead of failing
                                (for counting failures by class in a large manual run)
    FLEETSLAM_FUZZ_TIMEOUT=S    the hang timeout per case (default 60)

A large manual run that counts failures by class:

    FLEETSLAM_FUZZ_EXAMPLES=80 FLEETSLAM_FUZZ_COLLECT=1 FLEETSLAM_FUZZ_LOG=fuzz.jsonl \\
        .venv/bin/python -m pytest tests/test_fuzz.py -p no:cacheprovider
    .venv/bin/python tests/fuzz_inputs.py fuzz.jsonl     # the table of failures
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from tests import fuzz_inputs as fz

EXAMPLES = int(os.environ.get("FLEETSLAM_FUZZ_EXAMPLES", "6"))
COLLECT = os.environ.get("FLEETSLAM_FUZZ_COLLECT", "") not in ("", "0")
PHASES = [Phase.explicit, Phase.generate]
if os.environ.get("FLEETSLAM_FUZZ_SHRINK", "") not in ("", "0"):
    PHASES.append(Phase.shrink)

settings.register_profile(
    "fleetslam-fuzz",
    max_examples=EXAMPLES,
    derandomize=True,  # the same cases on every CI run
    deadline=None,  # a case is a subprocess: seconds, not milliseconds
    database=None,
    phases=PHASES,
    print_blob=False,
    suppress_health_check=list(HealthCheck),
)
FUZZ = settings.get_profile("fleetslam-fuzz")
# tests split by command share the budget: a third of the examples each (at least 2)
FUZZ_PER_COMMAND = settings(FUZZ, max_examples=max(2, EXAMPLES // 3))

pytestmark = [
    pytest.mark.fuzz,
    pytest.mark.skipif(not fz.FLEETSLAM.exists(), reason=f"no CLI at {fz.FLEETSLAM}"),
]


def check(case: fz.Case) -> None:
    outcome = fz.run_case(case)
    fz.record(case, outcome)
    if outcome.failures and not COLLECT:
        raise AssertionError(
            f"{', '.join(outcome.failures)}: {outcome.detail}\n"
            f"exit code {outcome.rc} after {outcome.seconds:.1f} s\n{case.describe()}\n"
            f"--- stderr (tail) ---\n{outcome.stderr[-3000:]}\n"
            f"--- stdout (tail) ---\n{outcome.stdout[-1500:]}"
        )


BASE_CASES = {
    "scenario": lambda: fz.scenario_case(fz.base_scenario(), None, "unmutated", record_run=True),
    "map-plan": lambda: fz.map_case(fz.base_map_meta(), fz.pgm(), None, "unmutated", "plan", 0),
    "map-merge": lambda: fz.map_case(fz.base_map_meta(), fz.pgm(), None, "unmutated", "merge", 0),
    "map-run": lambda: fz.map_case(fz.base_map_meta(), fz.pgm(), None, "unmutated", "run", 0),
    "log": lambda: fz.log_case(
        ("\n".join(fz.base_log_lines()) + "\n").encode(),
        "fuzz.log",
        "\n".join(fz.base_relations()).encode(),
        "ok",
        None,
        "unmutated",
    ),
}


@pytest.mark.parametrize("target", sorted(BASE_CASES))
def test_base_inputs_are_valid(target):
    """The unmutated inputs run (exit 0, no failure), so every mutation starts from a valid case."""
    case = BASE_CASES[target]()
    case.target = f"base-{target}"
    outcome = fz.run_case(case)
    fz.record(case, outcome)
    assert outcome.rc == 0 and not outcome.failures, (
        f"{outcome.detail}\n{case.describe()}\n{outcome.stderr[-2000:]}"
    )


def _known(command: str) -> fz.Case:
    """Cases the fuzzer found once, pinned so CI runs them every time."""
    files = {
        "scenario.yaml": fz.dump_yaml(fz.base_scenario()),
        "room.yaml": fz.dump_yaml(fz.base_map_meta()),
        "room.pgm": fz.pgm(),
        "good.yaml": fz.dump_yaml(fz.base_map_meta("good.pgm")),
        "good.pgm": fz.pgm(),
        "fuzz.log": ("\n".join(fz.base_log_lines()) + "\n").encode(),
        "empty.log": b"",
    }
    args = {
        "plan /proc/x": [
            "plan",
            "room.yaml",
            "--start",
            "1,1",
            "--goal",
            "5,5",
            "--out",
            "/proc/x",
        ],
        "run /proc/x": ["run", "scenario.yaml", "--no-record", "--out", "/proc/x"],
        "merge /proc/x": ["merge", "room.yaml", "good.yaml", "--out", "/proc/x"],
        "replay /proc/x": ["replay", "fuzz.log", "--out", "/proc/x"],
        "replay empty log": ["replay", "empty.log", "--out", "out"],
    }[command]
    out = "/proc/x" if "/proc/x" in args else "out"
    must_fail = "--out cannot be created" if out == "/proc/x" else "empty log"
    return fz.Case(f"known-{command.split()[0]}", args, files, must_fail, out=out, summary=command)


@pytest.mark.parametrize(
    "command",
    ["plan /proc/x", "run /proc/x", "merge /proc/x", "replay /proc/x", "replay empty log"],
)
def test_known_cases(command):
    check(_known(command))


@FUZZ
@given(mutated=fz.scenario_mutation(), record_run=st.sampled_from([False] * 7 + [True]))
def test_fuzz_scenario_fields(mutated, record_run):
    """Scenario mappings with keys dropped or misspelt, values replaced by NaN, inf, 1e308, -1,
    0, strings, lists, nested dicts, and hostile robot names."""
    tree, must_fail, summary = mutated
    check(fz.scenario_case(tree, must_fail, summary, record_run))


@FUZZ
@given(raw=fz.raw_scenario_bytes())
def test_fuzz_scenario_files(raw):
    """Scenario files that are random bytes, not UTF-8, truncated or nested thousands deep."""
    data, must_fail, summary = raw
    case = fz.Case(
        "scenario-file",
        ["run", "scenario.yaml", "--out", "out", "--no-record"],
        {"scenario.yaml": data},
        must_fail if must_fail not in ("deep",) else None,
        summary=summary,
    )
    check(case)


@pytest.mark.parametrize("command", ["plan", "merge", "run"])
@FUZZ_PER_COMMAND
@given(mutated=fz.map_mutation(), order=st.integers(0, 1))
def test_fuzz_map_files(command, mutated, order):
    """map_server YAML + PGM with mutated fields and broken, truncated or huge images, through
    ``plan``, ``merge`` and ``run`` (as a scenario's world)."""
    meta, image, must_fail, summary = mutated
    check(fz.map_case(meta, image, must_fail, summary, command, order))


@FUZZ
@given(mutated=fz.log_mutation())
def test_fuzz_carmen_logs(mutated):
    """CARMEN logs with NaN, inf, wrong counts, truncated and garbage lines, and relations files
    with NaN, no match or garbage, through ``replay``."""
    check(fz.log_case(*mutated))


@pytest.mark.parametrize("command", ["run", "replay", "plan", "merge", "dataset", "view"])
@FUZZ_PER_COMMAND
@given(data=st.data())
def test_fuzz_cli_options(command, data):
    """Valid inputs with hostile options: nan, inf, -1, 0, 1e9, "x"; --out at a file, inside a
    file, at /proc/x."""
    check(data.draw(fz.cli_case(command), label="case"))
