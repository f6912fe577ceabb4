"""Inputs and checks for the CLI fuzz test (tests/test_fuzz.py).

Each fuzz case is a ``Case``: the files to write into a fresh working folder, the ``fleetslam``
arguments (placeholders ``@CWD@`` and ``@OUTSIDE@`` stand for the working folder and for a
second, watched folder outside it), and whether the input is obviously invalid (then exit 0 is
a failure). ``run_case`` runs it as a subprocess and returns the failure classes it shows:

- ``hang``: no exit within the timeout;
- ``traceback``: "Traceback" in stdout or stderr;
- ``exit_code``: an exit code outside {0, 2, 3};
- ``multiline_error``: exit 2 or 3 with more than one line on stderr, or one not starting "error:";
- ``wrote_outside``: a file or folder appeared outside the output folder (and the inputs);
- ``accepted_invalid``: exit 0 on an input the case marks as obviously invalid, or a replay
  printing "nan" as its result;
- ``nonstrict_json``: a JSON file in the output folder with NaN or Infinity tokens.

Placeholders keep the cases independent of where the temporary folders are, so a case printed
by a failure (or logged with FLEETSLAM_FUZZ_LOG) can be replayed by hand.
"""

from __future__ import annotations

import copy
import gzip
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from hypothesis import strategies as st

FLEETSLAM = Path(sys.executable).parent / "fleetslam"
TIMEOUT_S = float(os.environ.get("FLEETSLAM_FUZZ_TIMEOUT", "60"))
OK_CODES = {0, 2, 3}

CWD, OUTSIDE = "@CWD@", "@OUTSIDE@"


@dataclass
class Case:
    """One CLI invocation with its input files (name -> bytes, relative to the working folder)."""

    target: str
    args: list[str]
    files: dict[str, bytes] = field(default_factory=dict)
    must_fail: str | None = None  # why the input is obviously invalid (exit 0 is a failure)
    out: str = "out"  # the output folder (or file) the command may write, relative to cwd
    summary: str = ""  # what was mutated, for the report

    def describe(self) -> str:
        lines = [f"[{self.target}] fleetslam {' '.join(self.args)}"]
        if self.summary:
            lines.append(f"  mutation: {self.summary}")
        for name, data in self.files.items():
            shown = data[:1500]
            try:
                text = shown.decode("utf-8")
                if "\x00" in text:
                    raise UnicodeDecodeError("utf-8", b"", 0, 1, "nul")
                lines.append(f"  --- {name} ({len(data)} bytes) ---\n{text}")
            except UnicodeDecodeError:
                lines.append(f"  --- {name} ({len(data)} bytes, binary) --- {shown[:300]!r}")
        return "\n".join(lines)


@dataclass
class Outcome:
    rc: int | None
    stdout: str
    stderr: str
    seconds: float
    failures: list[str]
    detail: str = ""


# --- running and checking -------------------------------------------------------------------
def _subst(text: str, cwd: Path, outside: Path) -> str:
    return text.replace(CWD, str(cwd)).replace(OUTSIDE, str(outside))


def _snapshot(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


def _under(p: Path, folder: Path) -> bool:
    try:
        p.relative_to(folder)
        return True
    except ValueError:
        return False


def _traceback_line(text: str) -> str:
    """The exception line closing the last traceback in ``text`` (its last unindented line)."""
    lines = text.splitlines()
    idx = max(i for i, l in enumerate(lines) if "Traceback" in l)
    tail = [l for l in lines[idx + 1 :] if l.strip() and not l[0].isspace()]
    return (tail[-1] if tail else lines[idx])[:300]


def _strict_json_problems(out: Path) -> list[str]:
    bad = []
    if not out.is_dir():
        return bad

    def refuse(tok):
        raise ValueError(tok)

    for p in out.rglob("*.json"):
        try:
            json.loads(p.read_text(), parse_constant=refuse)
        except (ValueError, UnicodeDecodeError) as e:
            bad.append(f"{p.relative_to(out)}: {str(e)[:80]}")
    return bad


def run_case(case: Case, timeout: float = TIMEOUT_S) -> Outcome:
    """Run ``case`` in a fresh temporary folder and check it; the folders are removed after."""
    root = Path(tempfile.mkdtemp(prefix="fleetslam-fuzz-"))
    outside = Path(tempfile.mkdtemp(prefix="fleetslam-fuzz-outside-"))
    cwd = root / "cwd"
    cwd.mkdir()
    try:
        for name, data in case.files.items():
            p = cwd / name
            p.parent.mkdir(parents=True, exist_ok=True)
            data = data.replace(CWD.encode(), str(cwd).encode())
            p.write_bytes(data.replace(OUTSIDE.encode(), str(outside).encode()))
        before = _snapshot(root)
        args = [_subst(a, cwd, outside) for a in case.args]
        env = dict(os.environ, COLUMNS="100", TERM="dumb", NO_COLOR="1", PYTHONUNBUFFERED="1")
        t0 = time.monotonic()
        proc = subprocess.Popen(
            [str(FLEETSLAM), *args],
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )
        try:
            out_b, err_b = proc.communicate(timeout=timeout)
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out_b, err_b = proc.communicate()
            rc = None
        seconds = time.monotonic() - t0
        stdout = out_b.decode("utf-8", "replace")
        stderr = err_b.decode("utf-8", "replace")
        failures, details = [], []
        if rc is None:
            failures.append("hang")
            details.append(f"no exit after {timeout:.0f} s")
        if "Traceback" in stdout or "Traceback" in stderr:
            failures.append("traceback")
            details.append(_traceback_line(stderr if "Traceback" in stderr else stdout))
        if rc is not None and rc not in OK_CODES:
            failures.append("exit_code")
            details.append(f"exit {rc}")
        err_lines = [l for l in stderr.splitlines() if l.strip()]
        if rc in (2, 3) and (len(err_lines) != 1 or not err_lines[0].startswith("error:")):
            failures.append("multiline_error")
            details.append(f"{len(err_lines)} stderr lines, first: {err_lines[:1]}")
        out_dir = cwd / _subst(case.out, cwd, outside)
        new = [p for p in _snapshot(root) - before if not _under(p, out_dir) and p != out_dir]
        # parents of the output folder may be created (--out a/b/c)
        new = [p for p in new if not (p.is_dir() and _under(out_dir, p))]
        escaped = sorted(str(p.relative_to(root)) for p in new) + sorted(
            str(p) for p in outside.rglob("*")
        )
        if escaped:
            failures.append("wrote_outside")
            details.append(f"wrote outside {case.out}: {escaped[:6]}")
        if rc == 0 and case.must_fail:
            failures.append("accepted_invalid")
            details.append(f"exit 0 on invalid input ({case.must_fail})")
        elif rc == 0 and case.target.startswith("log") and re.search(r"\bnan\b", stdout, re.I):
            failures.append("accepted_invalid")
            details.append("replay printed nan and exited 0")
        if rc == 0:
            bad = _strict_json_problems(out_dir)
            if bad:
                failures.append("nonstrict_json")
                details.append(f"not strict JSON: {bad[:3]}")
        return Outcome(rc, stdout, stderr, seconds, failures, "; ".join(details))
    finally:
        shutil.rmtree(root, ignore_errors=True)
        shutil.rmtree(outside, ignore_errors=True)


def record(case: Case, outcome: Outcome) -> None:
    """Append the case and its outcome to $FLEETSLAM_FUZZ_LOG (JSON lines), if set."""
    path = os.environ.get("FLEETSLAM_FUZZ_LOG")
    if not path:
        return
    entry = {
        "target": case.target,
        "args": case.args,
        "summary": case.summary,
        "must_fail": case.must_fail,
        "rc": outcome.rc,
        "seconds": round(outcome.seconds, 2),
        "failures": outcome.failures,
        "detail": outcome.detail,
        "stderr_tail": outcome.stderr[-1500:],
        "stdout_tail": outcome.stdout[-600:],
        "input": case.describe()[:4000],
    }
    with open(path, "a") as f:
        f.write(json.dumps(entry) + "\n")


# --- hostile values ---------------------------------------------------------------------------
NAN, INF = float("nan"), float("inf")
BAD_NUMBERS = [NAN, INF, -INF, 1e308, 10**30]  # obviously invalid for any field here
EDGE_NUMBERS = [-1, 0, -0.0, 1e-9]  # invalid for many fields, valid for some
OTHER_VALUES = ["x", "", [], [1, 2, 3, 4, 5], {"a": {"b": 1}}, None, True, "1e3"]
HOSTILE_NAMES = [
    f"{OUTSIDE}/x",  # absolute path into the watched folder
    "../../x",  # out/trajectories/../../x -> cwd/x
    "../../../x",  # -> the temp root, outside cwd
    "",
    ".hidden",
    "a/b",
    "..",
    ".",
    "x" * 300,
    "qcär😀",
    "con\x00x",
    "name with spaces",
    "-rf",
]


def typo(key: str, i: int) -> str:
    """A misspelling of ``key`` (the ``i``-th of a few kinds)."""
    kinds = [
        key[:-1],
        key + "s",
        key[:1].upper() + key[1:],
        key[1:] + key[:1],
        key.replace("_", "-") if "_" in key else key + "_",
        key[: len(key) // 2] + key[len(key) // 2 + 1 :] if len(key) > 1 else key + key,
    ]
    k = kinds[i % len(kinds)]
    return k if k != key else key + "x"


def _paths(tree, prefix=()):
    """Every path (tuple of keys / indices) in a nested dict/list tree."""
    out = []
    if isinstance(tree, dict):
        for k, v in tree.items():
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            out.append(prefix + (i,))
            out += _paths(v, prefix + (i,))
    return out


def _get(tree, path):
    for p in path:
        tree = tree[p]
    return tree


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# --- scenarios ----------------------------------------------------------------------------------
ROOM_WALLS = [
    [0.0, 0.0, 6.0, 0.0],
    [6.0, 0.0, 6.0, 6.0],
    [6.0, 6.0, 0.0, 6.0],
    [0.0, 6.0, 0.0, 0.0],
]


def base_scenario() -> dict:
    """A valid scenario that runs in about 2 s: a 6 x 6 m room, one car, slam r 10 T 2, 1 s,
    with every optional section present so that mutations reach them."""
    return {
        "name": "fuzz_room",
        "seed": 1,
        "duration": 1,
        "dt": 0.01,
        "world": {"walls": copy.deepcopy(ROOM_WALLS)},
        "robots": [
            {
                "name": "qcar1",
                "start": [2.0, 3.0, 0.0],
                "route": [[4.0, 3.0]],
                "loop_route": False,
                "speed": 0.5,
                "lidar": {
                    "rate": 10,
                    "beams": 200,
                    "max_range": 8.0,
                    "range_noise": 0.01,
                    "dropout": 0.0,
                    "mount": [0.0, 0.0, 0.0],
                },
                "slam": {"r": 10, "T": 2},
                "car": {
                    "max_speed": 1.0,
                    "slip_noise": 0.01,
                    "gyro_noise": 0.001,
                    "gyro_bias": 0.0,
                },
                "join_at": 0,
                "faults": {
                    "map_delay": 0.0,
                    "link_lost_at": 5.0,
                    "dropout_bursts": {"every": 5.0, "duration": 0.1, "first": 0.5},
                    "kidnap": {"at": 0.6, "to": [3.0, 3.0, 0.0]},
                },
            }
        ],
        "merge": {"method": "feature", "every": 0.5, "detector": "kaze", "descriptor": "sift"},
        "plan": {"robot": "qcar1", "goal": [4.5, 4.5], "time": 0.2, "radius": 0.2, "after": 0.8},
    }


def dump_yaml(tree) -> bytes:
    return yaml.safe_dump(tree, sort_keys=False, allow_unicode=True).encode("utf-8")


@st.composite
def scenario_mutation(draw, base=None, max_mutations: int = 3):
    """A mutated scenario tree and (must_fail reason or None, summary)."""
    tree = copy.deepcopy(base or base_scenario())
    n = draw(st.integers(1, max_mutations))
    must_fail, notes, typos = None, [], []
    for _ in range(n):
        kind = draw(
            st.sampled_from(["value", "value", "value", "drop", "typo", "name", "extra", "list"])
        )
        paths = _paths(tree)
        if not paths:
            break
        if kind == "name":
            name = draw(st.sampled_from(HOSTILE_NAMES))
            robots = tree.get("robots")
            if isinstance(robots, list) and robots and isinstance(robots[0], dict):
                robots[0]["name"] = name
                if isinstance(tree.get("plan"), dict):
                    tree["plan"]["robot"] = name
                must_fail = must_fail or f"robot name {name!r}"
                notes.append(f"robots[0].name = {name!r}")
            continue
        path = draw(st.sampled_from(paths))
        parent, key = _get(tree, path[:-1]), path[-1]
        where = ".".join(str(p) for p in path)
        if kind == "value":
            old = parent[key]
            value = draw(st.sampled_from(BAD_NUMBERS + EDGE_NUMBERS + OTHER_VALUES))
            parent[key] = value
            if _is_number(value) and (
                isinstance(value, float) and not math.isfinite(value) or abs(value) >= 1e300
            ):
                must_fail = must_fail or f"{where} = {value!r}"
            notes.append(f"{where}: {old!r} -> {value!r}")
        elif kind == "drop":
            if isinstance(parent, dict):
                del parent[key]
            else:
                parent.pop(key)
            notes.append(f"drop {where}")
        elif kind == "typo" and isinstance(parent, dict):
            new = typo(str(key), draw(st.integers(0, 5)))
            if new not in parent:
                parent[new] = parent.pop(key)
                typos.append(path[:-1] + (new,))
                notes.append(f"rename {where} -> {new}")
        elif kind == "extra" and isinstance(parent, dict):
            parent[draw(st.sampled_from(["extra", "Name", "robot", "walls", "r", "T"]))] = 1
            notes.append(f"extra key beside {where}")
        elif kind == "list":
            old = parent[key]
            parent[key] = draw(st.sampled_from([[old], [old, old], {"value": old}, [[old]]]))
            notes.append(f"{where} wrapped")
    return tree, _scenario_invalid(tree, typos), "; ".join(notes)


def _scenario_invalid(tree, typos) -> str | None:
    """Why the final mutated ``tree`` is obviously invalid (a non-finite or absurd number, a
    hostile robot name, a misspelt key), or None."""
    for path in _paths(tree):
        v = _get(tree, path)
        where = ".".join(str(p) for p in path)
        if _is_number(v) and (isinstance(v, float) and not math.isfinite(v) or abs(v) >= 1e300):
            return f"{where} = {v!r}"
    robots = tree.get("robots") if isinstance(tree, dict) else None
    for r in robots if isinstance(robots, list) else []:
        if isinstance(r, dict) and r.get("name") in HOSTILE_NAMES:
            return f"robot name {r['name']!r}"
    for path in typos:
        try:
            _get(tree, path)
            return f"unknown key {'.'.join(str(p) for p in path)!r}"
        except (KeyError, IndexError, TypeError):
            pass
    return None


def scenario_case(tree, must_fail, summary, record_run: bool, extra_args=()) -> Case:
    args = ["run", "scenario.yaml", "--out", "out", *extra_args]
    if not record_run:
        args.append("--no-record")
    return Case("scenario", args, {"scenario.yaml": dump_yaml(tree)}, must_fail, summary=summary)


def raw_scenario_bytes():
    """Scenario files that are not a valid YAML mapping: random bytes, non-UTF-8, deep nesting,
    odd top-level values. Yields (bytes, must_fail reason, summary)."""
    good = dump_yaml(base_scenario())
    deep = st.sampled_from([50, 1000, 10_000, 100_000])
    return st.one_of(
        st.binary(max_size=300).map(lambda b: (b, "random bytes", "random bytes")),
        st.integers(0, len(good)).map(lambda i: (good[:i], None, f"truncated at {i}")),
        deep.map(lambda d: (b"name: " + b"[" * d + b"]" * d + b"\n", "deep", f"[ nested {d} deep")),
        deep.map(
            lambda d: (
                good + b"extra: " + b"{a: " * d + b"1" + b"}" * d + b"\n",
                "deep",
                f"{{a: nested {d} deep",
            )
        ),
        deep.map(
            lambda d: (
                b"".join(b"  " * i + b"a:\n" for i in range(min(d, 3000))) + b"  " * d + b"1\n",
                "deep",
                f"block mapping nested {min(d, 3000)} deep",
            )
        ),
        st.sampled_from([b"\xff\xfe", b"\xe4", b"\xc3\x28", b"\x00", b"\x80\x81"]).map(
            lambda b: (
                good.replace(b"fuzz_room", b"fuzz" + b + b"room"),
                "not UTF-8",
                f"name contains {b!r}",
            )
        ),
        st.sampled_from(
            [
                b"",
                b"~\n",
                b"[]\n",
                b"- 1\n- 2\n",
                b"42\n",
                b"'x'\n",
                b"!!binary AAAA\n",
                b"a: !!python/object:os.system x\n",
                b"a: &a [*a]\n",
                b"---\n...\n---\n",
                b"\xef\xbb\xbfname: x\n",
                b"a: 1\na: 2\n",
                b"x: &a [&b [&c [&d [1]]]]\ny: [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n",
            ]
        ).map(lambda b: (b, "not a scenario mapping", f"file {b[:40]!r}")),
        st.just((good * 3, None, "three copies of the same mapping (duplicate keys)")),
    )


# --- map_server maps ----------------------------------------------------------------------------
MAP_RES, MAP_CELLS = 0.1, 64  # a 6.4 m square map; the room's walls run along cells 2 and 61


def room_pgm_pixels() -> bytes:
    """64 x 64 trinary pixels: unknown fringe, occupied walls on rows/cols 2 and 61, free inside."""
    n = MAP_CELLS
    rows = []
    for r in range(n):
        row = bytearray()
        for c in range(n):
            if r < 2 or c < 2 or r > 61 or c > 61:
                row.append(205)
            elif r in (2, 61) or c in (2, 61):
                row.append(0)
            elif 20 <= r <= 40 and c == 32:  # a short wall so images have features
                row.append(0)
            else:
                row.append(254)
        rows.append(bytes(row))
    return b"".join(rows)


def pgm(width=MAP_CELLS, height=MAP_CELLS, maxval=255, pixels=None, magic=b"P5") -> bytes:
    pixels = room_pgm_pixels() if pixels is None else pixels
    return magic + b"\n" + f"{width} {height}\n{maxval}\n".encode() + pixels


def base_map_meta(image="room.pgm") -> dict:
    return {
        "image": image,
        "mode": "trinary",
        "resolution": MAP_RES,
        "origin": [-0.25, -0.25, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }


PGM_MUTATIONS = {
    "huge header": (lambda: pgm(100_000_000, 100_000_000, pixels=b"\x00" * 64), "huge PGM header"),
    "wide header": (lambda: pgm(2_000_000_000, 1, pixels=b"\x00" * 64), "huge PGM header"),
    "zero size": (lambda: pgm(0, 0, pixels=b""), "empty PGM"),
    "negative size": (lambda: pgm(-64, 64), "negative PGM size"),
    "truncated": (lambda: pgm()[:2000], "truncated PGM"),
    "header only": (lambda: pgm(pixels=b""), "truncated PGM"),
    "maxval 0": (lambda: pgm(maxval=0), "PGM maxval 0"),
    "maxval 65535": (lambda: pgm(maxval=65535), None),
    "P6 magic": (lambda: pgm(magic=b"P6"), None),
    "P2 binary": (lambda: pgm(magic=b"P2"), "P2 header with binary data"),
    "garbage": (lambda: bytes(range(256)) * 4, "not an image"),
    "empty file": (lambda: b"", "empty image file"),
    "all unknown": (lambda: pgm(pixels=b"\xcd" * MAP_CELLS * MAP_CELLS), None),
    "tiny 1x1": (lambda: pgm(1, 1, pixels=b"\xfe"), None),
}


@st.composite
def map_mutation(draw):
    """A mutated map (YAML meta, PGM bytes) with (must_fail, summary)."""
    meta = base_map_meta()
    image = pgm()
    must_fail, notes = None, []
    for _ in range(draw(st.integers(1, 2))):
        kind = draw(st.sampled_from(["field", "field", "field", "pgm", "drop", "typo", "swap"]))
        if kind == "field":
            key = draw(st.sampled_from(sorted(meta) or ["resolution"]))
            if key == "image":
                value = draw(
                    st.sampled_from(
                        [
                            ["room.pgm"],
                            5,
                            None,
                            "",
                            "missing.pgm",
                            ".",
                            "/proc/self/status",
                            "/dev/zero",
                            {"a": 1},
                            "room.pgm\x00x",
                            "../room.pgm",
                        ]
                    )
                )
                bad = value not in ("../room.pgm",)
            elif key == "origin":
                value = draw(
                    st.sampled_from(
                        [
                            [NAN, 0.0, 0.0],
                            [0.0, INF, 0.0],
                            [0.0, 0.0, NAN],
                            [1e308, 0.0, 0.0],
                            [0.0],
                            [0.0, 0.0, 0.0, 0.0],
                            "x",
                            {"x": 0},
                            None,
                            [],
                            [0.0, 0.0],
                        ]
                    )
                )
                bad = value != [0.0, 0.0]
            elif key == "mode":
                value = draw(st.sampled_from(["scale", "raw", "bogus", "", 1, None, ["trinary"]]))
                bad = value not in ("scale", "raw")
            elif key == "negate":
                value = draw(st.sampled_from(["abc", 2, -1, NAN, 1, True, [0], "1", None]))
                bad = value not in (1, True, "1", 2)  # 2 is odd but int-truthy
            elif key in ("occupied_thresh", "free_thresh"):
                value = draw(st.sampled_from([NAN, INF, -1, 0, 1, 2, 1e308, "x", None]))
                bad = not (_is_number(value) and 0 <= value <= 1)
            else:  # resolution
                value = draw(
                    st.sampled_from(
                        [NAN, INF, -INF, -1, 0, 1e308, 1e-300, "x", [0.1], None, 10**30]
                    )
                )
                bad = True
            meta[key] = value
            notes.append(f"{key} = {value!r}")
            if bad:
                must_fail = must_fail or f"{key} = {value!r}"
        elif kind == "pgm":
            name = draw(st.sampled_from(sorted(PGM_MUTATIONS)))
            make, why = PGM_MUTATIONS[name]
            image = make()
            notes.append(f"pgm: {name}")
            must_fail = must_fail or why
        elif kind == "drop" and meta:
            key = draw(st.sampled_from(sorted(meta)))
            del meta[key]
            notes.append(f"drop {key}")
            if key in ("image", "resolution"):
                must_fail = must_fail or f"no {key}"
        elif kind == "typo" and meta:
            key = draw(st.sampled_from(sorted(meta)))
            meta[typo(key, draw(st.integers(0, 5)))] = meta.pop(key)
            notes.append(f"typo {key}")
            if key in ("image", "resolution"):
                must_fail = must_fail or f"typo in {key}"
        elif kind == "swap":
            meta["occupied_thresh"], meta["free_thresh"] = 0.196, 0.65
            notes.append("thresholds swapped")
            must_fail = must_fail or "occupied_thresh below free_thresh"
    return meta, image, must_fail, "; ".join(notes)


def map_case(meta, image, must_fail, summary, command: str, order: int) -> Case:
    files = {
        "room.yaml": dump_yaml(meta),
        "room.pgm": image,
        "good.yaml": dump_yaml(base_map_meta("good.pgm")),
        "good.pgm": pgm(),
    }
    if command == "plan":
        args = [
            "plan",
            "room.yaml",
            "--start",
            "1,1",
            "--goal",
            "5,5",
            "--out",
            "out/path.json",
            "--time",
            "0.5",
        ]
        out = "out"
    elif command == "merge":
        maps = ["room.yaml", "good.yaml"] if order == 0 else ["good.yaml", "room.yaml"]
        args = ["merge", *maps, "--out", "out"]
        out = "out"
    else:  # run with the map as the world
        tree = base_scenario()
        tree["world"] = {"map": "room.yaml"}
        tree["robots"][0].update(start=[1.5, 1.5, 0.0], route=[[2.5, 1.5]])
        tree["robots"][0]["faults"]["kidnap"]["to"] = [1.5, 1.0, 0.0]
        del tree["plan"], tree["merge"]
        files["scenario.yaml"] = dump_yaml(tree)
        args = ["run", "scenario.yaml", "--out", "out", "--no-record"]
        out = "out"
    return Case(f"map-{command}", args, files, must_fail, out=out, summary=summary)


# --- CARMEN logs and relations ------------------------------------------------------------------
def _box_range(x, y, a, size=6.0):
    """Distance from (x, y) along angle ``a`` to the walls of the [0, size]^2 room."""
    c, s = math.cos(a), math.sin(a)
    ds = []
    if c > 1e-12:
        ds.append((size - x) / c)
    if c < -1e-12:
        ds.append(-x / c)
    if s > 1e-12:
        ds.append((size - y) / s)
    if s < -1e-12:
        ds.append(-y / s)
    return min(ds)


LOG_SCANS = 16


def base_log_lines() -> list[str]:
    """A CARMEN log of a robot driving along x in the 6 x 6 room: PARAM, ODOM and FLASER."""
    lines = ["# fuzz log", "PARAM robot_front_laser_max 50.0 nohost 0.0"]
    for i in range(LOG_SCANS):
        t = 1000.0 + 0.25 * i
        x, y, th = 2.0 + 0.05 * i, 3.0, 0.02 * i
        ranges = [_box_range(x, y, th + math.radians(-90 + k)) for k in range(180)]
        r = " ".join(f"{v:.3f}" for v in ranges)
        lines.append(f"ODOM {x:.6f} {y:.6f} {th:.6f} 0.2 0.0 0.0 {t:.6f} nohost {t:.6f}")
        lines.append(
            f"FLASER 180 {r} {x:.6f} {y:.6f} {th:.6f} {x:.6f} {y:.6f} {th:.6f} {t:.6f} nohost "
            f"{t:.6f}"
        )
    return lines


def base_relations() -> list[str]:
    out = []
    for i in range(LOG_SCANS - 1):
        t1, t2 = 1000.0 + 0.25 * i, 1000.0 + 0.25 * (i + 1)
        dth = 0.02
        out.append(f"{t1:.6f} {t2:.6f} 0.05 0.0 0.0 0.0 0.0 {dth:.6f}")
    return out


TOKEN_VALUES = [
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1",
    "0",
    "x",
    "",
    "1e-320",
    "999999999999",
    "0x10",
    "\u00e4",
]


@st.composite
def log_mutation(draw):
    """Mutated log and relations texts/bytes: (log bytes, log name, relations bytes or None,
    must_fail, summary)."""
    lines = base_log_lines()
    rel = base_relations()
    notes, must_fail = [], None
    data_lines = [i for i, l in enumerate(lines) if l.startswith(("FLASER", "ODOM"))]
    whole = draw(
        st.sampled_from(
            [None] * 6 + ["gzip", "bad gzip", "random", "empty", "all nan", "no newline", "crlf"]
        )
    )
    for _ in range(draw(st.integers(0 if whole else 1, 4))):
        i = draw(st.sampled_from(data_lines))
        tok = lines[i].split(" ")
        if len(tok) < 2:  # already garbage or dropped
            continue
        op = draw(st.sampled_from(["token", "token", "count", "truncate", "garbage", "drop"]))
        if op == "token":
            j = draw(st.integers(1, len(tok) - 1))
            v = draw(st.sampled_from(TOKEN_VALUES))
            tok[j] = v
            lines[i] = " ".join(tok)
            notes.append(f"line {i} token {j} -> {v!r}")
        elif op == "count" and tok[0] == "FLASER":
            v = draw(st.sampled_from(["0", "-5", "181", "179", "1", "1000000000", "x", "360"]))
            tok[1] = v
            lines[i] = " ".join(tok)
            notes.append(f"line {i} count -> {v}")
        elif op == "truncate":
            k = draw(st.integers(1, len(tok) - 1))
            lines[i] = " ".join(tok[:k])
            notes.append(f"line {i} truncated to {k} tokens")
        elif op == "garbage":
            g = draw(st.binary(min_size=1, max_size=80)).decode("latin-1")
            lines[i] = g
            notes.append(f"line {i} -> garbage {g[:20]!r}")
        elif op == "drop":
            lines[i] = ""
            notes.append(f"line {i} dropped")
    if draw(st.booleans()):
        v = draw(st.sampled_from(["nan", "-1", "0", "x", "inf", "1e308"]))
        lines[1] = f"PARAM robot_front_laser_max {v} nohost 0.0"
        notes.append(f"robot_front_laser_max {v}")
    text = "\n".join(lines) + "\n"
    data = text.encode("latin-1", "replace")
    if whole == "gzip":
        data = gzip.compress(data, mtime=0)
    elif whole == "bad gzip":
        data = gzip.compress(data, mtime=0)[: draw(st.integers(2, 300))]
        must_fail = "truncated gzip"
    elif whole == "random":
        data = draw(st.binary(max_size=400))
        must_fail = "random bytes"
    elif whole == "empty":
        data = b""
        must_fail = "empty log"
    elif whole == "all nan":
        data = "\n".join(
            re.sub(r"^(FLASER 180) (\S+ ){180}", lambda m: m.group(1) + " " + "nan " * 180, l)
            for l in lines
        ).encode()
        must_fail = "every range is NaN"
    elif whole == "no newline":
        data = data.rstrip(b"\n")[:-7]
    elif whole == "crlf":
        data = data.replace(b"\n", b"\r\n")
    if whole:
        notes.append(f"whole file: {whole}")
    name = draw(
        st.sampled_from(["fuzz.log"] * 6 + ["fuzz.log.gz", "fuzz.json", "fuzz.dat", "fuzz"])
    )
    if name.endswith((".json", ".dat")) and whole != "random":
        must_fail = must_fail or f"CARMEN text in a {name} file"
    relations = None
    rel_kind = draw(
        st.sampled_from([None, "ok", "ok", "nan", "nomatch", "garbage", "empty", "missing", "inf"])
    )
    if rel_kind == "ok":
        relations = "\n".join(rel).encode()
    elif rel_kind == "nan":
        relations = "\n".join(l.rsplit(" ", 1)[0] + " nan" for l in rel).encode()
        must_fail = must_fail or "relations with NaN"
    elif rel_kind == "inf":
        relations = "\n".join(l.replace(" 0.05 ", " inf ") for l in rel).encode()
        must_fail = must_fail or "relations with inf"
    elif rel_kind == "nomatch":
        shifted = [
            " ".join([f"{float(t) + 4000:.6f}" for t in l.split()[:2]] + l.split()[2:]) for l in rel
        ]
        relations = "\n".join(shifted).encode()
        must_fail = must_fail or "no relation matches the log"
    elif rel_kind == "garbage":
        relations = draw(st.binary(max_size=200))
    elif rel_kind == "empty":
        relations = b""
        must_fail = must_fail or "empty relations file"
    if rel_kind:
        notes.append(f"relations: {rel_kind}")
    return data, name, relations, rel_kind, must_fail, "; ".join(notes)


def log_case(data, name, relations, rel_kind, must_fail, summary) -> Case:
    files = {name: data}
    args = ["replay", name, "--r", "10", "--T", "10", "--out", "out"]
    if rel_kind is not None:
        args += ["--relations", "rel.relations"]
        if relations is not None:
            files["rel.relations"] = relations
        else:
            must_fail = must_fail or "relations file missing"
    return Case("log", args, files, must_fail, summary=summary)


# --- CLI options ------------------------------------------------------------------------------
NUMBER_TEXTS = ["nan", "inf", "-inf", "-1", "0", "1e9", "x", "", "1e308", "-0", "0x10", "1_0"]
# Never a device or system file here (/dev/null, ...): the fuzzer runs as whoever runs the tests,
# and an atomic write replaces its target with a regular file.
OUT_VALUES = {
    "file": ("afile", "--out is an existing file"),
    "inside a file": ("afile/sub", "--out inside a file"),
    "/proc/x": ("/proc/x", "--out cannot be created"),
    "empty": ("", None),
    "nested": ("a/b/c", None),
    "dot": (".", None),
}


def _invalid_number(text: str, positive: bool, upper: float | None, integer=False) -> str | None:
    """Why ``text`` is obviously invalid for an option, or None if it may be valid."""
    try:
        v = float(text)
    except ValueError:
        return None  # typer rejects it (exit 2): not an "accepted" worry
    if integer and not re.fullmatch(r"-?\d+", text):
        return None
    if not math.isfinite(v):
        return f"{text} is not finite"
    if positive and v <= 0:
        return f"{text} is not > 0"
    if upper is not None and v > upper:
        return f"{text} is absurdly large"
    return None


# option -> (positive, upper bound, integer)
CLI_OPTIONS = {
    "run": {"--duration": (True, 1e6, False), "--seed": (False, None, True)},
    "replay": {
        "--r": (True, 1e4, False),
        "--T": (True, None, False),
        "--max-range": (True, None, False),
    },
    "plan": {
        "--radius": (True, 1e6, False),
        "--margin": (False, 1e6, False),
        "--time": (True, 1e6, False),
        "--seed": (False, None, True),
    },
    "merge": {"--resolution": (True, 1e6, False), "--seed": (False, None, True)},
    "dataset": {
        "--duration": (True, 1e6, False),
        "--r": (True, 1e4, False),
        "--T": (True, None, False),
        "--workers": (True, 64, True),
        "--seed": (False, None, True),
    },
}
CHOICE_OPTIONS = {
    "replay": {"--backend": ["graph", "none", "bogus", ""]},
    "plan": {
        "--planner": ["rrt", "rrtconnect", "bogus", ""],
        "--space": ["r2", "se2", "dubins", "reeds-shepp", "bogus"],
        "--start": ["1,1", "nan,1", "inf,inf", "1", "1,1,1,1", "x,y", "100,100", "-5,1"],
        "--goal": ["5,5", "5,nan", "1e308,5", "5", "", "5,5,x"],
    },
    "merge": {
        "--method": ["feature", "histogram", "baseline", "bogus"],
        "--detector": ["kaze", "orb", "surf", "bogus", ""],
        "--descriptor": ["sift", "orb", "bogus"],
        "--estimator": ["msac", "ransac", "bogus"],
        "--model": ["rigid", "similarity", "bogus"],
        "--topology": ["auto", "star", "graph", "bogus"],
    },
    "dataset": {"--robot": ["qcar1", "nobody", "", "../x"]},
}
BAD_CHOICES = {
    "bogus",
    "",
    "surf",
    "nobody",
    "../x",
    "nan,1",
    "inf,inf",
    "5,nan",
    "1e308,5",
    "x,y",
    "1",
    "1,1,1,1",
    "5",
    "5,5,x",
    "100,100",
    "-5,1",
}


@st.composite
def cli_case(draw, command: str):
    """``command`` with valid inputs and one or two mutated options."""
    files = {"afile": b"not a folder\n"}
    scen = base_scenario()
    del scen["plan"], scen["merge"]
    scen_b = dump_yaml(scen)
    if command == "view":
        target = draw(st.sampled_from(["missing", "emptydir", "garbage", "afile"]))
        if target == "emptydir":
            files["emptydir/.keep"] = b""
        if target == "garbage":
            files["garbage/recording.rrd"] = b"\x00garbage" * 10
        return Case("cli-view", ["view", target], files, None, summary=f"view {target}")
    opts: dict[str, str] = {}
    out_key, out_value, notes, reasons = "--out", "out", [], {}
    if command == "run":
        files["scenario.yaml"] = scen_b
        head = ["run", "scenario.yaml", "--no-record"]
    elif command == "replay":
        files["fuzz.log"] = ("\n".join(base_log_lines()) + "\n").encode()
        head = ["replay", "fuzz.log"]
        opts = {"--r": "10", "--T": "10"}
    elif command == "plan":
        files.update({"room.yaml": dump_yaml(base_map_meta()), "room.pgm": pgm()})
        head = ["plan", "room.yaml"]
        opts = {"--start": "1,1", "--goal": "5,5", "--time": "0.5"}
        out_value = "out/path.json"
    elif command == "merge":
        files.update(
            {
                "room.yaml": dump_yaml(base_map_meta()),
                "room.pgm": pgm(),
                "good.yaml": dump_yaml(base_map_meta("good.pgm")),
                "good.pgm": pgm(),
            }
        )
        head = ["merge", "room.yaml", "good.yaml"]
    else:
        files["scenario.yaml"] = scen_b
        head = ["dataset", "heterogeneous", "scenario.yaml"]
        opts = {"--r": "10", "--T": "2", "--duration": "1"}
    numeric = CLI_OPTIONS[command]
    choices = CHOICE_OPTIONS.get(command, {})
    for _ in range(draw(st.integers(1, 2))):
        what = draw(
            st.sampled_from(
                ["number", "number", "choice", "out"] if choices else ["number", "number", "out"]
            )
        )
        if what == "number":
            opt = draw(st.sampled_from(sorted(numeric)))
            if command == "dataset" and opt in ("--r", "--T") and draw(st.booleans()):
                text = draw(st.sampled_from(["10,nan", "10,,", ",", "inf", "10;20", "1e9", "-1"]))
                why = None if text in ("10,,", ",", "10;20") else f"{opt} {text}"
                if text == "1e9" and opt == "--T":
                    why = None
            else:
                text = draw(st.sampled_from(NUMBER_TEXTS))
                pos, upper, integer = numeric[opt]
                why = _invalid_number(text, pos, upper, integer)
            opts[opt] = text
            notes.append(f"{opt} {text!r}")
            reasons[opt] = why
        elif what == "choice":
            opt = draw(st.sampled_from(sorted(choices)))
            text = draw(st.sampled_from(choices[opt]))
            opts[opt] = text
            notes.append(f"{opt} {text!r}")
            reasons[opt] = f"{opt} {text!r}" if text in BAD_CHOICES else None
        else:
            name = draw(st.sampled_from(sorted(OUT_VALUES)))
            out_value, why = OUT_VALUES[name]
            if command == "plan" and name in ("nested", "dot", "empty", "file"):
                out_value = {"nested": "a/b/c.json", "dot": ".", "empty": "", "file": "afile"}[name]
                why = {"dot": "--out is a folder", "empty": "--out is empty"}.get(name)
            notes.append(f"--out {out_value!r}")
            reasons["--out"] = why
            if command == "run" and name == "empty" and draw(st.booleans()):
                out_key = None  # no --out at all: the default runs/<name>-<time>
                notes[-1] = "no --out"
    must_fail = next((why for why in reasons.values() if why), None)
    args = list(head)
    for k, v in opts.items():
        args += [k, v]
    out_rel = "out"
    if out_key is None:
        out_rel = "runs"
    else:
        args += [out_key, out_value]
        if out_value.startswith("/"):
            out_rel = out_value
        elif command == "plan":
            out_rel = str(Path(out_value).parent) if out_value not in ("", ".") else out_value
        else:
            out_rel = out_value
    if out_rel in ("", "."):
        out_rel = "."  # --out "" or ".": the working folder itself is the output folder
    return Case(f"cli-{command}", args, files, must_fail, out=out_rel, summary="; ".join(notes))


# --- the report of a logged run ---------------------------------------------------------------
def summarize(path: str) -> str:
    """Counts of a FLEETSLAM_FUZZ_LOG file: cases per target, failures by class, and the
    distinct failure details (traceback exception lines, ...) with one example command each."""
    from collections import Counter, defaultdict

    entries = [json.loads(l) for l in open(path) if l.strip()]
    per_target = Counter(e["target"] for e in entries)
    failed = Counter(e["target"] for e in entries if e["failures"])
    classes = Counter(c for e in entries for c in e["failures"])
    by_class = defaultdict(Counter)
    example = {}
    for e in entries:
        for c, d in zip(e["failures"], e["detail"].split("; "), strict=False):
            key = re.sub(r"/tmp/\S+", "<tmp>", d)
            key = re.sub(r"\s+", " ", re.sub(r"[\u2500-\u28ff]+", "", key))[:160]
            by_class[c][key] += 1
            example.setdefault((c, key), e)
    lines = [f"{len(entries)} cases, {sum(failed.values())} failed"]
    lines.append(
        "per target (cases / failed): "
        + ", ".join(f"{t} {n}/{failed[t]}" for t, n in sorted(per_target.items()))
    )
    lines.append("failures by class: " + ", ".join(f"{c} {n}" for c, n in classes.most_common()))
    for c, details in by_class.items():
        lines.append(f"\n== {c} ({classes[c]})")
        for d, n in details.most_common():
            e = example[(c, d)]
            lines.append(
                f"  {n:3d} x {d}\n        e.g. [{e['target']}] fleetslam "
                f"{' '.join(e['args'])}  ({e['summary'][:200]})"
            )
    return "\n".join(lines)


if __name__ == "__main__":
    print(summarize(sys.argv[1]))
