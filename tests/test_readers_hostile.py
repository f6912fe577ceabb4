"""Hostile inputs to the file readers and to the library functions behind replay, merge and
plan: each is one FleetslamError (exit 2 for bad input) naming the file and the field, never a
traceback and never a silent acceptance. Boundary values r = 1 and T = 1 run."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from fleetslam.merge.pipeline import MIN_MATCH_CELLS, merge_files, merge_maps
from fleetslam.planning.plan import parse_pose, plan_file
from fleetslam.scenarios.schema import load_scenario
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.evaluation import read_relations, relations_error
from fleetslam.slam.inputs import number, read_yaml_mapping
from fleetslam.slam.logs import read_carmen, read_exp2, read_intel_json
from fleetslam.slam.map_server import read_map, read_world_map, write_map
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.replay import replay_log

ROOM = """
##########
#........#
#........#
#...##...#
#........#
##########
"""


def room_grid(resolution: float = 0.1) -> OccupancyMap:
    """A small walled room with a pillar (occupied 1, free 0)."""
    rows = [line for line in ROOM.strip().splitlines()]
    m = np.array([[1 if c == "#" else 0 for c in row] for row in rows])
    m = np.kron(m, np.ones((4, 4), int))
    return OccupancyMap.from_occupancy_matrix(m, resolution)


def one_line_error(fn, *args, match: str, code: int = 2, **kw) -> str:
    """Run fn, expect a one-line FleetslamError with ``code`` whose message contains ``match``."""
    with pytest.raises(FleetslamError) as e:
        fn(*args, **kw)
    message = str(e.value)
    assert match in message, message
    assert "\n" not in message and e.value.exit_code == code
    return message


@pytest.fixture
def good_map(tmp_path):
    return write_map(room_grid(), tmp_path / "room.yaml")


def map_yaml(tmp_path, **fields) -> str:
    """A map YAML beside room.pgm with ``fields`` replacing the defaults; returns its path."""
    write_map(room_grid(), tmp_path / "room.yaml")
    meta = {"image": "room.pgm", "resolution": 0.1, "origin": [0, 0, 0], "negate": 0}
    meta.update(fields)
    text = "".join(f"{k}: {v}\n" for k, v in meta.items() if v is not None)
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return str(path)


# --- 1. YAML files -----------------------------------------------------------------------------
@pytest.mark.parametrize("reader", [read_map, load_scenario])
@pytest.mark.parametrize(
    "content, match",
    [
        (b"\xff\xfe\x00garbage\x89PNG", "not UTF-8"),
        (b"[" * 10_000 + b"]" * 10_000, "nested too deeply"),
        (b"a:\n" + b"".join(b"  " * i + b"- \n" for i in range(1, 3000)), "nested too deeply"),
        (b"", "is empty"),
        (b"# only a comment\n", "is empty"),
        (b"- 1\n- 2\n", "YAML mapping"),
        (b"image: [unclosed", "malformed YAML"),
    ],
)
def test_hostile_yaml_files(tmp_path, reader, content, match):
    path = tmp_path / "x.yaml"
    path.write_bytes(content)
    message = one_line_error(reader, str(path), match=match)
    assert str(path) in message


@pytest.mark.parametrize(
    "reader, match",
    [(read_map, "is a folder"), (read_relations, "is a folder"), (load_scenario, "not found")],
)
def test_a_folder_is_not_a_file(tmp_path, reader, match):
    folder = tmp_path / "d.yaml"
    folder.mkdir()
    one_line_error(reader, str(folder), match=match)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads every file")
def test_unreadable_yaml(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_text("image: a.pgm\nresolution: 0.1\n")
    path.chmod(0)
    one_line_error(read_yaml_mapping, path, "map file", match="cannot read")


def test_number_helper():
    assert number("2.5", "x", 0, 3) == 2.5
    for bad in (float("nan"), float("inf"), -1, "abc", None, True, [1]):
        one_line_error(number, bad, "--x", 0, 10, match="--x must be >= 0 and <= 10")


# --- 2. map_server maps ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "fields, match",
    [
        ({"image": "[1, 2]"}, "image must be a file name"),
        ({"image": "{a: 1}"}, "image must be a file name"),
        ({"negate": "abc"}, "negate must be 0 or 1"),
        ({"negate": 2}, "negate must be 0 or 1"),
        ({"mode": "fancy"}, "unknown mode 'fancy'; choose one of: trinary, scale, raw"),
        ({"resolution": ".inf"}, "resolution must be > 0"),
        ({"resolution": ".nan"}, "resolution must be > 0"),
        ({"resolution": -0.1}, "resolution must be > 0"),
        ({"resolution": "abc"}, "resolution must be > 0"),
        ({"origin": "[.nan, 0, 0]"}, "origin[0] must be a finite number"),
        ({"origin": "[0, .inf, 0]"}, "origin[1] must be a finite number"),
        ({"origin": "[0, 0, 0, 0]"}, "origin must be [x, y, yaw]"),
        ({"origin": "5"}, "origin must be [x, y, yaw]"),
        ({"occupied_thresh": ".nan"}, "occupied_thresh must be >= 0 and <= 1"),
        ({"free_thresh": 1.5}, "free_thresh must be >= 0 and <= 1"),
        ({"occupied_thresh": 0.1, "free_thresh": 0.6}, "are they swapped?"),
        ({"occupied_thresh": 0.5, "free_thresh": 0.5}, "must be above free_thresh"),
    ],
)
def test_bad_map_fields(tmp_path, fields, match):
    path = map_yaml(tmp_path, **fields)
    message = one_line_error(read_map, path, match=match)
    assert message.startswith(path)


def pgm_map(tmp_path, pgm: bytes, name: str = "img.pgm") -> str:
    (tmp_path / name).write_bytes(pgm)
    return map_yaml(tmp_path, image=name)


@pytest.mark.parametrize(
    "pgm, match",
    [
        (b"P5\n100000000 100000000\n255\n\x00\x00", "100000000 x 100000000 cells exceeds"),
        (b"P5\n# a comment\n30000 10\n255\n", "10 x 30000 cells exceeds"),
        (b"P5\n10 10\n255\n" + b"\x00" * 20, "truncated"),
        (b"P5\n0 10\n255\n", "0 x 10 pixels"),
        (b"P5\nabc\n", "PNM header does not parse"),
        (b"\x00\x01binary garbage" * 10, "cannot read its image"),
        (b"", "cannot read its image"),
    ],
)
def test_bad_map_images(tmp_path, pgm, match):
    one_line_error(read_map, pgm_map(tmp_path, pgm), match=match)


def test_huge_png_header_is_refused(tmp_path):
    head = b"\x89PNG\r\n\x1a\n" + b"\x00\x00\x00\rIHDR" + (10**8).to_bytes(4, "big") * 2
    (tmp_path / "big.png").write_bytes(head + b"\x00" * 20)
    one_line_error(read_map, map_yaml(tmp_path, image="big.png"), match="exceeds the limit")


def test_missing_image_and_image_folder(tmp_path):
    one_line_error(read_map, map_yaml(tmp_path, image="nope.pgm"), match="no such file")
    (tmp_path / "dir.pgm").mkdir()
    one_line_error(read_map, map_yaml(tmp_path, image="dir.pgm"), match="cannot read its image")


def test_modes_and_negate(tmp_path):
    grid = room_grid()
    back = read_map(map_yaml(tmp_path))
    np.testing.assert_array_equal(back.occupied, grid.occupied)
    raw = read_map(map_yaml(tmp_path, mode="raw"))
    # raw: the pixel values are occupancy percentages: 0 (PGM occupied) is 0 % here
    assert raw.free[grid.occupied].all() and not raw.known[grid.free].any()
    negated = read_map(map_yaml(tmp_path, negate=1))
    assert negated.occupied[grid.free].all()
    assert read_map(map_yaml(tmp_path, negate="true")).occupied[grid.free].all()


def test_an_all_unknown_map_cannot_be_a_world(tmp_path):
    grid = OccupancyMap(np.full((20, 20), np.nan, np.float32), 0.1)
    path = write_map(grid, tmp_path / "blank.yaml")
    one_line_error(read_world_map, path, match="has no occupied cells: it cannot be a world")
    assert read_world_map(write_map(room_grid(), tmp_path / "room.yaml")).occupied.any()


def test_opencv_prints_nothing(tmp_path):
    """OpenCV's own [ERROR...] / [WARN...] lines never reach the terminal."""
    bad = pgm_map(tmp_path, b"P5\n10 10\n255\n\x00\x00\x00", name="t.pgm")
    (tmp_path / "junk.png").write_bytes(b"\x89PNG\r\n\x1a\njunkjunkjunk")
    junk = map_yaml(tmp_path, image="junk.png")
    code = (
        "import sys\nfrom fleetslam.slam.map_server import read_map\n"
        "from fleetslam.slam.errors import FleetslamError\n"
        "for p in sys.argv[1:]:\n    try:\n        read_map(p)\n"
        "    except FleetslamError:\n        pass\n"
        "import cv2\ncv2.imread(sys.argv[1] + '.missing')\n"
    )
    # junk.png goes through OpenCV's decoder, the truncated PGM is caught before it
    run = subprocess.run([sys.executable, "-c", code, junk, bad], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert run.stderr == ""


def test_write_map_keeps_no_temporary_files(tmp_path):
    write_map(room_grid(), tmp_path / "m.yaml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pgm", "m.yaml"]


# --- 3. logs -----------------------------------------------------------------------------------
def flaser(stamp: float, ranges: list[str], x: float = 0.0) -> str:
    pose = f"{x} 0 0"
    return f"FLASER {len(ranges)} {' '.join(ranges)} {pose} {pose} {stamp} host {stamp}\n"


def carmen_log(n: int = 30, bad: str | None = None) -> str:
    """n FLASER scans in a 4 m wide corridor, moving 5 cm per scan; ``bad`` replaces one range
    of the middle scan."""
    angles = np.deg2rad(-90.0 + np.arange(180))
    lines = []
    for i in range(n):
        r = np.minimum(2.0 / np.maximum(np.abs(np.sin(angles)), 1e-3), 8.0)
        text = [f"{v:.3f}" for v in r]
        if bad is not None and i == n // 2:
            text[90] = bad
        lines.append(flaser(1.0 + 0.1 * i, text, x=0.05 * i))
    return "".join(lines)


@pytest.mark.parametrize("bad", ["nan", "NaN", "-inf"])
def test_nan_ranges_make_a_malformed_line(tmp_path, bad):
    path = tmp_path / "a.log"
    path.write_text(carmen_log(bad=bad))
    log = read_carmen(path)
    assert log.skipped_lines == 1 and len(log.scans) == 29
    assert all(np.isfinite(s.ranges).any() for s in log.scans)


def test_inf_range_is_no_return(tmp_path):
    path = tmp_path / "a.log"
    path.write_text(carmen_log(bad="inf"))
    log = read_carmen(path)
    assert log.skipped_lines == 0 and np.isinf(log.scans[15].ranges[90])


@pytest.mark.parametrize(
    "content",
    [
        b"\x00\x01\x02\xff" * 1000,
        flaser(1.0, ["nan"] * 180).encode(),
        b"FLASER 180 1.0 2.0\n",
        b"",
    ],
)
def test_logs_without_a_valid_scan(tmp_path, content):
    path = tmp_path / "a.log"
    path.write_bytes(content)
    message = one_line_error(read_carmen, path, match="no FLASER or ROBOTLASER1 scans")
    assert str(path) in message


def test_truncated_gzip_log(tmp_path):
    import gzip

    data = gzip.compress(carmen_log().encode())
    path = tmp_path / "a.log.gz"
    path.write_bytes(data[: len(data) // 2])
    one_line_error(read_carmen, path, match="truncated")


def test_other_log_formats_without_scans(tmp_path):
    js = tmp_path / "a.json"
    js.write_text('{"map": {"1.0": {"range": [NaN, 1.0], "x": 0, "y": 0, "theta": 0}}}')
    one_line_error(read_intel_json, js, match="no valid scans")
    js.write_bytes(b"\xff\xfe" + b"[" * 100_000)
    one_line_error(read_intel_json, js, match="not an intel_gfs JSON")
    dat = tmp_path / "a.dat"
    dat.write_text("x " * 800 + "\n" + "1 0 nan " + "0 " * 800 + "\n")
    one_line_error(read_exp2, dat, match="no valid scan lines")


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"max_range": 0}, "--max-range must be > 0"),
        ({"max_range": -3}, "--max-range must be > 0"),
        ({"max_range": float("nan")}, "--max-range must be > 0"),
        ({"r": float("nan")}, "--r must be >= 0.1"),
        ({"r": float("inf")}, "--r must be >= 0.1"),
        ({"r": 1e6}, "--r must be >= 0.1 and <= 1000"),
        ({"r": 1e-300}, "--r must be >= 0.1"),  # issue 25: a bound that means something
        ({"T": float("nan")}, "--T must be >= 0.01"),
        ({"T": float("inf")}, "--T must be >= 0.01"),
        ({"T": 0}, "--T must be >= 0.01"),
        ({"T": 1e-300}, "--T must be >= 0.01"),
        ({"r": 900}, "exceeds the limit"),
    ],
)
def test_bad_replay_options(tmp_path, kw, match):
    path = tmp_path / "a.log"
    path.write_text(carmen_log())
    one_line_error(replay_log, path, out_dir=tmp_path / "out", backend="none", match=match, **kw)
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_replay_reports_progress_and_writes_strict_json(tmp_path):
    path = tmp_path / "a.log"
    path.write_text(carmen_log())
    calls = []
    res = replay_log(
        path,
        r=1,
        T=1,
        out_dir=tmp_path / "out",
        backend="none",
        progress=lambda *a: calls.append(a),
    )
    assert calls[0] == (1, 30) and calls[-1] == (30, 30)
    text = (tmp_path / "out" / "metrics.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in metrics.json"))
    assert res.metrics["scans_used"] >= 1
    assert read_map(tmp_path / "out" / "map.yaml").resolution == 1.0


def test_replay_out_that_is_a_file_fails_before_the_slam(tmp_path):
    path = tmp_path / "a.log"
    path.write_text(carmen_log())
    (tmp_path / "out").write_text("")
    one_line_error(replay_log, path, out_dir=tmp_path / "out", match="is a file")


# --- 4. relations ------------------------------------------------------------------------------
def test_relations_with_nan_name_the_line(tmp_path):
    path = tmp_path / "r.relations"
    path.write_text("1.0 1.1 0.1 0 0 0 0 0\n1.1 1.2 nan 0 0 0 0 0\n")
    message = one_line_error(read_relations, path, match="line 2 has a NaN or infinite value")
    assert str(path) in message
    path.write_text("1.0 inf 0.1 0 0 0 0 0\n")
    one_line_error(read_relations, path, match="line 1")
    path.write_bytes(b"\xff\xfe\x00\x00")
    one_line_error(read_relations, path, match="not UTF-8")


def test_relations_that_match_nothing_are_an_error(tmp_path):
    path = tmp_path / "r.relations"
    path.write_text("5.0 6.0 0.1 0 0 0 0 0\n")
    rel = read_relations(path)
    message = one_line_error(relations_error, ["1.0", "2.0"], np.zeros((2, 3)), rel, match="no rel")
    assert str(path) in message and "is it the relations file of this log?" in message
    log = tmp_path / "a.log"
    log.write_text(carmen_log())
    one_line_error(
        replay_log, log, relations=path, backend="none", match="matches a scan of the log"
    )


# --- 6. merge ----------------------------------------------------------------------------------
@pytest.fixture
def two_maps(tmp_path):
    a = write_map(room_grid(), tmp_path / "a.yaml")
    b = write_map(room_grid(), tmp_path / "b.yaml")
    return [str(a), str(b)]


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"resolution": float("nan")}, "--resolution must be > 0"),
        ({"resolution": float("inf")}, "--resolution must be > 0"),
        ({"resolution": 0.0}, "--resolution must be > 0"),
        ({"resolution": -1.0}, "--resolution must be > 0"),
        ({"resolution": 1e-6}, "exceeds the limit"),
        ({"method": "magic"}, "unknown merge method 'magic'; choose one of: "),
        ({"detector": "surf"}, "unknown detector 'surf'; choose one of: akaze, kaze, orb, sift"),
        ({"descriptor": "brief"}, "unknown descriptor 'brief'; choose one of:"),
        ({"estimator": "lmeds"}, "unknown estimator 'lmeds'; choose one of: msac, ransac"),
        ({"model": "affine"}, "unknown model 'affine'; choose one of: rigid, similarity"),
        ({"topology": "ring"}, "unknown topology 'ring'; choose one of: auto, graph, star"),
    ],
)
def test_bad_merge_options(tmp_path, two_maps, kw, match):
    one_line_error(merge_files, two_maps, tmp_path / "out", match=match, **kw)
    assert not (tmp_path / "out" / "merge.json").exists()


def test_merge_out_is_checked_before_reading_maps(tmp_path):
    (tmp_path / "f").write_text("")
    missing = [str(tmp_path / "no1.yaml"), str(tmp_path / "no2.yaml")]
    one_line_error(merge_files, missing, tmp_path / "f", match="is a file")


def test_merge_writes_strict_json(tmp_path, two_maps):
    merge_files(two_maps, tmp_path / "out", method="histogram")
    text = (tmp_path / "out" / "merge.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in merge.json"))
    assert read_map(tmp_path / "out" / "global.yaml").shape


# --- 7. plan -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw, match",
    [
        ({"radius": float("nan")}, "--radius must be >= 0"),
        ({"radius": float("inf")}, "--radius must be >= 0"),
        ({"margin": -1}, "--margin must be >= 0"),
        ({"time_limit": 1e9}, "time limit) must be > 0 and <= 3600 s"),
        ({"time_limit": float("nan")}, "time limit"),
    ],
)
def test_bad_plan_numbers(tmp_path, good_map, kw, match):
    one_line_error(
        plan_file, good_map, tmp_path / "p.json", (0.9, 1.0), (3.1, 1.0), match=match, **kw
    )


def test_plan_on_an_invalid_map_exits_2(tmp_path):
    path = map_yaml(tmp_path, origin="[.nan, 0, 0]")
    one_line_error(plan_file, path, tmp_path / "p.json", (0.9, 1.0), (3.1, 1.0), match="origin")


def test_plan_out_paths(tmp_path, good_map):
    folder = tmp_path / "folder"
    folder.mkdir()
    one_line_error(plan_file, good_map, folder, (0.9, 1.0), (3.1, 1.0), match="is a folder")
    (tmp_path / "file").write_text("")
    one_line_error(
        plan_file, good_map, tmp_path / "file" / "p.json", (0.9, 1.0), (3.1, 1.0), match="--out"
    )
    out = tmp_path / "new" / "p.json"
    plan_file(good_map, out, (0.9, 1.0), (3.1, 1.0), radius=0.1, margin=0.0)
    assert json.loads(out.read_text())["found"] is True


@pytest.mark.parametrize("text", ["nan,1", "1,inf", "1", "1,2,3,4", "a,b", ""])
def test_parse_pose_refuses(text):
    one_line_error(parse_pose, text, "start", match="--start must be X,Y")


# --- 8. boundary values: r = 1 and T = 1 ---------------------------------------------------------
@pytest.mark.parametrize("n", [1, 2, MIN_MATCH_CELLS - 1, MIN_MATCH_CELLS, 6, 12])
@pytest.mark.parametrize("method", ["feature", "histogram", "baseline"])
def test_tiny_maps_at_one_cell_per_metre_merge_or_say_why(n, method):
    """Maps of a few cells (what r = 1 cell/m gives early in a run) never crash a pair method:
    they merge or are left out with a reason."""
    rng = np.random.default_rng(n)
    maps = [
        OccupancyMap.from_occupancy_matrix(rng.choice([-1, 0, 1], size=(n, n + k)), 1.0)
        for k in range(3)
    ]
    for topology in ("star", "graph"):
        res = merge_maps(maps, ["a", "b", "c"], method=method, topology=topology, rng=rng)
        assert all(m.merged or m.reason for m in res.maps)
        if n < MIN_MATCH_CELLS:
            assert "too small to match" in res.maps[1].reason


def test_no_feature_matches_with_dense_hypotheses_do_not_crash():
    """The case that crashed `_distinct` (zero-size array): no feature match at all, hypotheses
    from the dense fallback only."""
    from fleetslam.merge.feature import probe_points

    grid = OccupancyMap.from_occupancy_matrix(np.zeros((5, 8)), 1.0)
    pts = probe_points(grid, np.zeros((0, 2)))
    assert pts.shape == (4, 2)
    rng = np.random.default_rng(0)
    for n in (3, 5, 8, 12):  # 12 x 12, third draw: two dense hypotheses, no feature match
        for k in range(3):
            a, b = (
                OccupancyMap.from_occupancy_matrix(
                    rng.choice([-1, 0, 1], size=(n, n), p=[0.3, 0.5, 0.2]), 1.0
                )
                for _ in range(2)
            )
            res = merge_maps([a, b], ["a", "b"], rng=np.random.default_rng(k))
            assert res.maps[1].merged or res.maps[1].reason


def test_replay_at_r_1_and_T_1(tmp_path):
    path = tmp_path / "a.log"
    path.write_text(carmen_log())
    res = replay_log(path, r=1, T=1, backend="none")
    assert res.metrics["r"] == 1 and res.metrics["T"] == 1


def test_relations_of_skipped_scans_keep_the_output_and_say_raise_T(tmp_path):
    log = tmp_path / "a.log"
    log.write_text(carmen_log())
    rel = tmp_path / "r.relations"
    rel.write_text("1.1 1.2 0.05 0 0 0 0 0\n")  # scans of the log that T = 1 Hz skips
    out = tmp_path / "out"
    one_line_error(
        replay_log, log, r=1, T=1, relations=rel, out_dir=out, backend="none", match="raise --T"
    )
    assert "raise --T" in json.loads((out / "metrics.json").read_text())["relations_error"]
