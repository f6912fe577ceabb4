"""Plug-ins that break, for the tests: the testbed must name them, not print a traceback, hang
or exit. Loadable by name (``tests.failing_plugins:SlowSlam``), so a CLI subprocess finds them.

Some read the environment, so one class serves several tests: ``FLEETSLAM_TEST_SLEEP`` (s, how
long the sleeping ones sleep; default an hour), ``FLEETSLAM_TEST_MARK`` (a file the sleeping
ones create as they start sleeping: the test then knows the run is inside the plug-in) and
``FLEETSLAM_TEST_BAD`` (which value the lying ones return, see ``WrongTypesSlam`` and
``bad_pair``).
"""

from __future__ import annotations

import os
import signal
import sys
import time

import numpy as np

from fleetslam.merge.result import PairEstimate, Similarity2D
from tests.plugin_examples import OdometrySlam


def _sleep() -> None:
    mark = os.environ.get("FLEETSLAM_TEST_MARK")
    if mark:
        with open(mark, "a") as f:
            f.write(f"{os.getpid()}\n")
    time.sleep(float(os.environ.get("FLEETSLAM_TEST_SLEEP", 3600)))


class ExplodingSlam:
    """A SLAM method whose ``add_scan`` raises after ``after`` scans."""

    def __init__(self, r: float, T: float, after: int = 5):
        self.after, self.seen = after, 0

    def add_scan(self, stamp, scan, odometry) -> None:
        self.seen += 1
        if self.seen > self.after:
            raise RuntimeError("the plug-in gave up")

    def map(self):
        return None

    def trajectory(self):
        return [], []


class NotASlam:
    """Has no ``add_scan``: does not follow the protocol."""

    def __init__(self, r: float, T: float):
        pass


class SlowSlam(OdometrySlam):
    """``add_scan`` sleeps (FLEETSLAM_TEST_SLEEP s) from its ``after``-th scan on."""

    def __init__(self, r: float, T: float, after: int = 3):
        super().__init__(r, T)
        self.after, self.seen = after, 0

    def add_scan(self, stamp, scan, odometry) -> None:
        self.seen += 1
        if self.seen >= self.after:
            _sleep()
        super().add_scan(stamp, scan, odometry)


class StubbornSlam(OdometrySlam):
    """Sleeps in ``add_scan`` and swallows whatever interrupts it, once."""

    def add_scan(self, stamp, scan, odometry) -> None:
        try:
            _sleep()
        except BaseException:  # noqa: BLE001 - on purpose: a plug-in that resists
            _sleep()
        super().add_scan(stamp, scan, odometry)


class ExitingSlam(OdometrySlam):
    """``add_scan`` calls sys.exit(0) (``how="exit"``) or raises KeyboardInterrupt."""

    def __init__(self, r: float, T: float, how: str = "exit"):
        super().__init__(r, T)
        self.how = how

    def add_scan(self, stamp, scan, odometry) -> None:
        if self.how == "exit":
            sys.exit(0)
        raise KeyboardInterrupt


class FailingInitSlam(OdometrySlam):
    """Its constructor raises, with a message over two lines."""

    def __init__(self, r: float, T: float):
        raise ValueError("no calibration file\nlooked in /nowhere")


class NoMapSlam(OdometrySlam):
    """Uses scans and reports a trajectory, but never has a map (``map()`` None is allowed)."""

    def map(self):
        return None


class WrongTypesSlam(OdometrySlam):
    """Returns what the protocol does not allow, from its third scan on; FLEETSLAM_TEST_BAD
    says what: ``map`` (a str), ``trajectory`` (poses (N, 2)), ``nan`` (a NaN pose), ``stamps``
    (stamps no scan had), ``add_scan`` (the string "yes")."""

    def __init__(self, r: float, T: float):
        super().__init__(r, T)
        self.bad = os.environ.get("FLEETSLAM_TEST_BAD", "map")

    def add_scan(self, stamp, scan, odometry):
        super().add_scan(stamp, scan, odometry)
        if self.bad == "add_scan" and len(self.stamps) >= 3:
            return "yes"
        return None

    def map(self):
        if self.bad == "map" and len(self.stamps) >= 3:
            return "a map"
        return super().map()

    def trajectory(self):
        stamps, poses = super().trajectory()
        if len(stamps) < 3:
            return stamps, poses
        if self.bad == "trajectory":
            return stamps, poses[:, :2]
        if self.bad == "nan":
            poses = poses.copy()
            poses[-1, 0] = np.nan
        if self.bad == "stamps":
            stamps = stamps + 0.001
        return stamps, poses


class WrongSignatureSlam(OdometrySlam):
    """``add_scan`` takes two arguments, not three."""

    def add_scan(self, stamp, scan):
        pass


# --- merge plug-ins --------------------------------------------------------------------------
def slow_pair(a, b, *, rng):
    """Sleeps (FLEETSLAM_TEST_SLEEP s) on every pair."""
    _sleep()
    return PairEstimate(None, 0.0, "slept")


def exiting_pair(a, b, *, rng):
    sys.exit(0)


def interrupting_pair(a, b, *, rng):
    raise KeyboardInterrupt


def bad_pair(a, b, *, rng):
    """A PairEstimate with a value that is not allowed; FLEETSLAM_TEST_BAD says which:
    ``nan`` (x NaN), ``huge`` (x 1e300), ``scale`` (scale 0), ``confidence`` ("high"),
    ``type`` (a tuple, not a Similarity2D), ``newline`` (raises with a two-line message)."""
    bad = os.environ.get("FLEETSLAM_TEST_BAD", "nan")
    if bad == "newline":
        raise ValueError("first line\nsecond line")
    if bad == "type":
        return PairEstimate((0.0, 0.0, 0.0), 1.0)
    if bad == "confidence":
        return PairEstimate(Similarity2D(), "high")
    x, scale = {"nan": (float("nan"), 1.0), "huge": (1e300, 1.0), "scale": (0.0, 0.0)}[bad]
    return PairEstimate(Similarity2D(x, 0.0, 0.0, scale), 5.0)


def nan_pair(a, b, *, rng):
    """Always a NaN transform, confidently."""
    return PairEstimate(Similarity2D(float("nan"), 0.0, 0.0), 10.0)


def one_map_pair(a):
    """Takes one map: does not follow the protocol fn(a, b, *, rng)."""
    return PairEstimate(None)


def no_rng_pair(a, b):
    """Takes no ``rng`` keyword."""
    return PairEstimate(None)


def renamed_pair(first, second, *, rng, ratio: float = 0.5):
    """Follows the protocol with its own names for the maps."""
    return PairEstimate(None, 0.0, f"ratio {ratio}")


def dying_pair(a, b, *, rng):
    """Ends the merger's process at once (no exception to catch)."""
    os._exit(3)


def _blocked_sleep() -> None:
    """Sleeps with SIGALRM blocked: a call stuck where the watchdog's timer cannot reach, as in
    C code (only the process that waits on it can end it)."""
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
    _sleep()


def blocking_pair(a, b, *, rng):
    _blocked_sleep()


class BlockingSlam(OdometrySlam):
    """``add_scan`` is stuck where the watchdog cannot reach (see ``_blocked_sleep``)."""

    def add_scan(self, stamp, scan, odometry) -> None:
        _blocked_sleep()
