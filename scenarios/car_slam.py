"""A car's SLAM method as the run sees it: built from the scenario's ``slam`` entry, timed, its
failures named, and asked only through the SLAM-method protocol (slam.methods), so the built-in
grid SLAM and a user's plug-in are run and scored the same way.

A plug-in (any method but the built-in grid) runs under the watchdog (slam.watchdog): every
call may take ``slam.timeout_s`` seconds at most, whatever it raises (SystemExit and
KeyboardInterrupt too) is its failure, and every value it returns is checked (types, shapes,
finite numbers, stamps that are scans' stamps). A failure is a PluginError with one line that
names the method, the car and the call, e.g. "SLAM method 'm:Slow' of car 'qcar1': add_scan did
not return within 60 s"; the method is not asked again.
"""

from __future__ import annotations

import numbers
import time
from dataclasses import dataclass

import numpy as np

from fleetslam.scenarios.schema import RobotSpec
from fleetslam.slam.errors import FleetslamError, PluginError
from fleetslam.slam.methods import SLAM_METHODS
from fleetslam.slam.occupancy_map import MAX_CELLS_PER_SIDE, OccupancyMap
from fleetslam.slam.watchdog import DEFAULT_TIMEOUT_S, CallFailed, Interrupted, guarded_call


@dataclass
class ScanOffer:
    """A scan for a car's SLAM: ``stamp`` s (the turn's end), the scan (a LaserScan, sensor
    frame) and the odometry pose (x, y, theta) at ``stamp`` in the car's odometry frame."""

    robot: str
    stamp: float
    scan: object
    odometry: np.ndarray


class PluginStartError(FleetslamError):
    """A SLAM plug-in whose constructor raised or did not return: the run is refused before
    its folder exists (exit 2, as for any input that cannot run)."""


def is_plugin(method: str) -> bool:
    """Whether the SLAM method ``method`` is a user's plug-in (not a built-in)."""
    return SLAM_METHODS.origins.get(method, "") != "built-in"


def build_slam(method: str, r: float, T: float, options: dict, car: str = "",
               timeout_s: float = DEFAULT_TIMEOUT_S, **testbed) -> CarSlam:  # fmt: skip
    """The SLAM ``method`` at ``r`` cells/m and ``T`` Hz with its ``options`` and the
    ``testbed`` values it takes, for car ``car``. A plug-in's constructor runs under the
    watchdog: one that raises or does not return within ``timeout_s`` s is a PluginStartError
    (exit 2: the run is refused before its folder exists)."""
    kind = SLAM_METHODS.lookup(method)
    keywords = kind.keywords(method, options, **testbed)
    plugin = is_plugin(method)
    if not plugin:
        return CarSlam(method, kind.cls(r, T, **keywords), r, T, car)
    try:
        impl = guarded_call(kind.cls, (r, T), keywords, timeout_s)
    except CallFailed as e:
        hint = "; raise slam.timeout_s if it needs longer" if e.timed_out else ""
        raise PluginStartError(
            f"{_named(method, car)}: its constructor {e.why}; nothing was run{hint}"
        ) from None
    return CarSlam(method, impl, r, T, car, timeout_s)


def make_robot_slam(spec: RobotSpec) -> CarSlam | None:
    """The car's SLAM method at its own r and T (None when the scenario gives it none)."""
    if spec.slam is None:
        return None
    s = spec.slam
    return build_slam(s.method, s.r, s.T, s.options, spec.name, s.timeout_s,
                      sensor_offset=spec.lidar.mount, max_range=spec.lidar.max_range)  # fmt: skip


def _named(method: str, car: str) -> str:
    return f"SLAM method {method!r}" + (f" of car {car!r}" if car else "")


class CarSlam:
    """``impl`` (a SLAM method) of car ``car`` under its scenario name; every call into it
    that raises, or returns what the protocol does not allow, becomes a PluginError naming it.
    ``timeout_s``: a plug-in's calls run under the watchdog with this limit (None: the
    built-in, called directly)."""

    def __init__(self, method: str, impl, r: float, T: float, car: str = "",
                 timeout_s: float | None = None):  # fmt: skip
        self.method, self.impl, self.r, self.T = method, impl, float(r), float(T)
        self.car, self.timeout_s = car, timeout_s
        self.seconds = 0.0  # wall time inside the method
        self.failure: str | None = None  # why it failed, once it has: it is not asked again
        self.scans_used = 0  # counted here: asking the trajectory every scan would be O(N^2)
        self.offered: set[float] = set()  # the stamps of the scans offered (a plug-in's)

    @property
    def name(self) -> str:
        """ "SLAM method 'x' of car 'y'", as its messages begin."""
        return _named(self.method, self.car)

    def _call(self, what: str, *args):
        """``impl.what(*args)`` (or the attribute ``impl.what`` when it is no method)."""
        if self.failure is not None:
            raise PluginError(self.failure)
        t0 = time.perf_counter()
        try:
            if self.timeout_s is None:  # the built-in
                try:
                    return _invoke(self.impl, what, args)
                except Exception as e:  # noqa: BLE001 - named, not a traceback
                    self._broken(f"{what} raised {type(e).__name__}: {e}")
            try:
                return guarded_call(_invoke, (self.impl, what, args), None, self.timeout_s)
            except CallFailed as e:
                hint = "; raise slam.timeout_s if it needs longer" if e.timed_out else ""
                self._broken(f"{what} {e.why}{hint}")
            except Interrupted as e:  # stopped inside the call: its state is unknown now
                self.failure = f"{self.name}: stopped by {e} inside {what}"
                raise
        finally:
            self.seconds += time.perf_counter() - t0

    def _broken(self, what: str) -> None:
        self.failure = " ".join(f"{self.name}: {what}".split())  # one line
        raise PluginError(self.failure)

    def add_scan(self, stamp: float, scan, odometry) -> bool:
        """Offer a scan (every turn of the lidar); True when the method used it (a method that
        returns None is asked its trajectory's length)."""
        if self.timeout_s is not None:
            self.offered.add(float(stamp))
        used = self._call("add_scan", stamp, scan, np.asarray(odometry, float))
        if used is None:
            used = len(self.trajectory()[0]) > self.scans_used
        elif not isinstance(used, bool | np.bool_) and not (
            isinstance(used, numbers.Integral) and used in (0, 1)
        ):
            self._broken(
                f"add_scan returned {type(used).__name__} {used!r:.40}; return True (the scan "
                "was used), False or None"
            )
        self.scans_used += bool(used)
        return bool(used)

    def map(self) -> OccupancyMap | None:
        """Its map (its own frame) or None (no map yet)."""
        grid = self._call("map")
        if grid is None or self.timeout_s is None:
            return grid
        if not isinstance(grid, OccupancyMap):
            self._broken(f"map() returned {type(grid).__name__}, not an OccupancyMap or None")
        if not isinstance(grid.probability, np.ndarray) or grid.probability.ndim != 2:
            self._broken("map() returned an OccupancyMap whose probability is no 2-D array")
        rows, cols = grid.shape
        if not (0 < rows <= MAX_CELLS_PER_SIDE and 0 < cols <= MAX_CELLS_PER_SIDE):
            self._broken(
                f"map() returned a grid of {rows} x {cols} cells; give 1 to "
                f"{MAX_CELLS_PER_SIDE} cells a side"
            )
        if not (np.isfinite(grid.resolution) and np.all(np.isfinite(grid.origin))):
            self._broken(
                f"map() returned a map with resolution {grid.resolution!r} and origin "
                f"{grid.origin!r}; give finite metres"
            )
        p = grid.probability
        with np.errstate(invalid="ignore"):
            wrong = ~np.isnan(p) & ~((p >= 0) & (p <= 1))
        if wrong.any():
            self._broken(
                f"map() returned {int(wrong.sum())} cells outside [0, 1] (e.g. "
                f"{float(p[wrong][0])!r}); give probabilities, NaN where unknown"
            )
        return grid

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (N,) and poses (N, 3) of its estimate, map frame."""
        value = self._call("trajectory")
        try:
            stamps, poses = value
            stamps = np.asarray(stamps, float).reshape(-1)
            poses = np.asarray(poses, float)
        except (TypeError, ValueError):
            self._broken(
                f"trajectory() returned {type(value).__name__} {value!r:.60}; return (stamps "
                "(N,), poses (N, 3)) of numbers"
            )
        if not len(stamps) and not poses.size:
            poses = np.zeros((0, 3))
        if poses.shape != (len(stamps), 3):
            self._broken(
                f"trajectory() gave {len(stamps)} stamps and poses of shape {poses.shape}; "
                "give poses (N, 3): x, y, theta for each stamp"
            )
        if self.timeout_s is not None:
            if not (np.all(np.isfinite(stamps)) and np.all(np.isfinite(poses))):
                self._broken("trajectory() returned a non-finite stamp or pose; give numbers")
            unknown = [s for s in stamps.tolist() if s not in self.offered]
            if unknown:
                self._broken(
                    f"trajectory() has {len(unknown)} stamps that are no scan's (e.g. "
                    f"{unknown[0]!r} s); give each pose the stamp add_scan was given"
                )
        return stamps, poses

    @property
    def pose(self) -> np.ndarray:
        """The latest estimated pose (x, y, theta), map frame (the origin before any): the
        method's own ``pose`` where it has one (the grid SLAM's costs nothing), else the last
        pose of its trajectory."""
        if hasattr(type(self.impl), "pose"):
            value = self._call("pose")
            try:
                pose = np.asarray(value, float)
            except (TypeError, ValueError):
                pose = np.zeros(0)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                self._broken(f"pose is {value!r:.60}; give (x, y, theta), 3 finite numbers")
            return pose
        poses = self.trajectory()[1]
        return poses[-1] if len(poses) else np.zeros(3)

    def pose_graph(self) -> tuple[np.ndarray, list]:
        """Its pose graph's nodes (N, 3) and edges (i, j, kind) if it has one, else its
        trajectory as nodes."""
        if not callable(getattr(type(self.impl), "pose_graph", None)):
            return self.trajectory()[1], []
        value = self._call("pose_graph")
        if self.timeout_s is None:
            return value
        try:
            nodes, edges = value
            nodes = np.asarray(nodes, float).reshape(-1, 3)
            edges = [(int(i), int(j), str(kind)) for i, j, kind in edges]
        except (TypeError, ValueError):
            self._broken(
                f"pose_graph() returned {type(value).__name__} {value!r:.60}; return (nodes "
                "(N, 3), [(i, j, kind), ...])"
            )
        if not np.all(np.isfinite(nodes)) or any(
            not (0 <= i < len(nodes) and 0 <= j < len(nodes)) for i, j, _ in edges
        ):
            self._broken("pose_graph() returned a non-finite node or an edge to no node")
        return nodes, edges

    @property
    def loop_closures(self) -> list | None:
        """Its loop closures if it reports them (None: a method that does not say, or one
        that has failed)."""
        if self.timeout_s is None:
            return getattr(self.impl, "loop_closures", None)
        if self.failure is not None or not _has(self.impl, "loop_closures"):
            return None
        value = self._call("loop_closures")
        if value is not None and not hasattr(type(value), "__len__"):
            self._broken(f"loop_closures is {type(value).__name__}; give a list or None")
        return value


def _has(impl, name: str) -> bool:
    """Whether ``impl`` has the attribute ``name``, without running a property's code."""
    return hasattr(type(impl), name) or name in getattr(impl, "__dict__", {})


def _invoke(impl, what: str, args: tuple):
    """``impl.what(*args)``, or the attribute ``impl.what`` when it is no method (a property
    such as ``pose`` runs here, under the caller's watchdog)."""
    value = getattr(impl, what)
    return value(*args) if callable(value) else value
