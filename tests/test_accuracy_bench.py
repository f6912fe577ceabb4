"""benchmarks/accuracy.py: the drift model's mathematics (zero drift is the truth, a scale error
scales the path, seeded is reproducible) and the comparison with the previous figures."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from fleetslam.slam import se2

PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "accuracy.py"
spec = importlib.util.spec_from_file_location("accuracy_bench", PATH)
acc = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = acc  # dataclasses look their module up
spec.loader.exec_module(acc)


def wiggly_path(n: int = 200) -> np.ndarray:
    """True poses (n, 3) along a curving path with a turn on the spot (m, rad)."""
    t = np.linspace(0.0, 4.0 * np.pi, n)
    poses = np.stack([3.0 * np.cos(t) + 0.2 * t, 2.0 * np.sin(t), se2.wrap_angle(t + 0.5)], 1)
    poses[50:55, :2] = poses[50, :2]  # standing still, turning
    return poses


def test_zero_drift_gives_the_truth_back():
    truth = wiggly_path()
    odom = acc.odometry_with_drift(truth, np.random.default_rng(0), acc.Drift())
    np.testing.assert_allclose(odom[:, :2], truth[:, :2], atol=1e-9)
    np.testing.assert_allclose(se2.wrap_angle(odom[:, 2] - truth[:, 2]), 0.0, atol=1e-12)
    np.testing.assert_array_equal(odom[0], truth[0])  # the first pose exactly: the frames agree


@pytest.mark.parametrize("scale", [0.03, -0.05])
def test_scale_error_scales_the_path_length(scale):
    truth = wiggly_path()
    drift = acc.Drift(scale=scale, random_sign=False)
    odom = acc.odometry_with_drift(truth, np.random.default_rng(1), drift)
    assert acc.path_length(odom) == pytest.approx((1 + scale) * acc.path_length(truth), rel=1e-9)
    # a scale error alone leaves every heading as it is
    np.testing.assert_allclose(se2.wrap_angle(odom[:, 2] - truth[:, 2]), 0.0, atol=1e-9)


def test_heading_bias_grows_with_distance():
    truth = np.stack([np.linspace(0, 10, 101), np.zeros(101), np.zeros(101)], 1)  # 10 m east
    drift = acc.Drift(heading_per_m=0.01, random_sign=False)
    odom = acc.odometry_with_drift(truth, np.random.default_rng(2), drift)
    assert odom[-1, 2] == pytest.approx(0.1)  # 0.01 rad/m over 10 m
    assert acc.path_length(odom) == pytest.approx(10.0)


@pytest.mark.parametrize("kind", sorted(acc.DRIFT_KINDS))
def test_seeded_drift_is_reproducible(kind):
    truth = wiggly_path()
    a = acc.odometry_with_drift(truth, np.random.default_rng(7), kind)
    b = acc.odometry_with_drift(truth, np.random.default_rng(7), kind)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[0], truth[0])
    if kind in ("walk", "slip", "mixed"):  # random: another seed, other odometry
        c = acc.odometry_with_drift(truth, np.random.default_rng(8), kind)
        assert not np.allclose(a, c)


def test_ratio_and_flag():
    assert acc.compare(0.105, 0.1) == (pytest.approx(1.05), False)  # 5 % worse: allowed
    ratio, worse = acc.compare(0.1051, 0.1)
    assert worse and ratio == pytest.approx(1.051)
    assert acc.compare(0.05, 0.1) == (pytest.approx(0.5), False)  # better
    assert acc.compare(0.1, None) == (None, False)
    assert acc.compare(float("nan"), 0.1) == (None, False)
    assert acc.compare(0.1, 0.0) == (None, False)


def test_row_comparison_needs_the_same_seeds():
    new = {"error_m": 0.2, "cpu_ms_per_scan": 3.0, "seeds": [0, 1]}
    cmp = acc.row_comparison(new, {"error_m": 0.1, "cpu_ms_per_scan": 2.0, "seeds": [0, 1]})
    assert cmp["worse"] and cmp["ratio"] == pytest.approx(2.0)
    assert cmp["cpu_ratio"] == pytest.approx(1.5)
    other = acc.row_comparison(new, {"error_m": 0.1, "seeds": [0, 1, 2]})
    assert other["ratio"] is None and not other["worse"] and other["why"] == "other seeds"
    assert acc.row_comparison(new, None)["ratio"] is None


def test_merged_keeps_other_rows_and_their_previous():
    info = {"command": "benchmarks/accuracy.py", "date": "-", "commit": "-", "machine": "-"}
    run = {"id": "new", "quick": False, **info}
    current = {
        "runs": [{"id": "old", "quick": True, **info}],
        "rows": {"real-intel-910": {"error_m": 0.03, "seeds": [], "run": "old"},
                 "sim-loop-r20": {"error_m": 0.05, "seeds": [0], "run": "old"}},
        "previous": {},
    }  # fmt: skip
    measured = {"sim-loop-r20": {"error_m": 0.06, "seeds": [0], "run": "new"}}
    data = acc.merged(current, measured, {"sim-loop-r20": current["rows"]["sim-loop-r20"]}, run)
    assert data["rows"]["real-intel-910"]["error_m"] == 0.03  # a row not run is kept
    assert data["previous"]["sim-loop-r20"]["error_m"] == 0.05
    assert data["comparison"]["sim-loop-r20"]["worse"]  # 0.06 / 0.05 = 1.2
    assert [r["id"] for r in data["runs"]] == ["old", "new"]
    assert "WORSE" in acc.markdown(data)
