"""A car's SLAM method as the run sees it: built from the scenario's ``slam`` entry, timed, its
failures named, and asked only through the SLAM-method protocol (slam.methods), so the built-in
grid SLAM and a user's plug-in are run and scored the same way."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fleetslam.scenarios.schema import RobotSpec
from fleetslam.slam.errors import PluginError
from fleetslam.slam.methods import SLAM_METHODS
from fleetslam.slam.occupancy_map import OccupancyMap


@dataclass
class ScanOffer:
    """A scan for a car's SLAM: ``stamp`` s (the turn's end), the scan (a LaserScan, sensor
    frame) and the odometry pose (x, y, theta) at ``stamp`` in the car's odometry frame."""

    robot: str
    stamp: float
    scan: object
    odometry: np.ndarray


def make_robot_slam(spec: RobotSpec) -> CarSlam | None:
    """The car's SLAM method at its own r and T (None when the scenario gives it none)."""
    if spec.slam is None:
        return None
    s = spec.slam
    impl = SLAM_METHODS.lookup(s.method).build(
        s.method,
        s.r,
        s.T,
        s.options,
        sensor_offset=spec.lidar.mount,
        max_range=spec.lidar.max_range,
    )
    return CarSlam(s.method, impl, s.r, s.T)


class CarSlam:
    """``impl`` (a SLAM method) under its scenario name; every call into it that raises, or
    returns what the protocol does not allow, becomes a PluginError naming it."""

    def __init__(self, method: str, impl, r: float, T: float):
        self.method, self.impl, self.r, self.T = method, impl, float(r), float(T)
        self.seconds = 0.0  # wall time inside the method
        self.failure: str | None = None  # why it failed, once it has: it is not asked again
        self.scans_used = 0  # counted here: asking the trajectory every scan would be O(N^2)

    def _call(self, what: str, *args):
        """``impl.what(*args)`` (or the attribute ``impl.what`` when it is no method)."""
        if self.failure is not None:
            raise PluginError(self.failure)
        t0 = time.perf_counter()
        try:
            value = getattr(self.impl, what)
            return value(*args) if callable(value) else value
        except Exception as e:  # noqa: BLE001 - the user's code: named, not a traceback
            self.failure = f"SLAM method {self.method!r}: {what} raised {type(e).__name__}: {e}"
            raise PluginError(self.failure) from e
        finally:
            self.seconds += time.perf_counter() - t0

    def _broken(self, what: str) -> None:
        self.failure = f"SLAM method {self.method!r}: {what}"
        raise PluginError(self.failure)

    def add_scan(self, stamp: float, scan, odometry) -> bool:
        """Offer a scan (every turn of the lidar); True when the method used it (a method that
        returns None is asked its trajectory's length)."""
        used = self._call("add_scan", stamp, scan, np.asarray(odometry, float))
        if used is None:
            used = len(self.trajectory()[0]) > self.scans_used
        self.scans_used += bool(used)
        return bool(used)

    def map(self) -> OccupancyMap | None:
        grid = self._call("map")
        if grid is not None and not isinstance(grid, OccupancyMap):
            kind = type(grid).__name__
            self._broken(f"map() returned {kind}, not an OccupancyMap or None")
        return grid

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (N,) and poses (N, 3) of its estimate, map frame."""
        stamps, poses = self._call("trajectory")
        stamps = np.asarray(stamps, float).reshape(-1)
        poses = np.asarray(poses, float).reshape(-1, 3) if len(stamps) else np.zeros((0, 3))
        if len(poses) != len(stamps):
            self._broken(f"trajectory() gave {len(stamps)} stamps and {len(poses)} poses")
        return stamps, poses

    @property
    def pose(self) -> np.ndarray:
        """The latest estimated pose (x, y, theta), map frame (the origin before any): the
        method's own ``pose`` where it has one (the grid SLAM's costs nothing), else the last
        pose of its trajectory."""
        if hasattr(type(self.impl), "pose"):
            return np.asarray(self._call("pose"), float)
        poses = self.trajectory()[1]
        return poses[-1] if len(poses) else np.zeros(3)

    def pose_graph(self) -> tuple[np.ndarray, list]:
        """Its pose graph's nodes and edges if it has one, else its trajectory as nodes."""
        if callable(getattr(self.impl, "pose_graph", None)):
            return self._call("pose_graph")
        return self.trajectory()[1], []

    @property
    def loop_closures(self) -> list | None:
        """Its loop closures if it reports them (None: a method that does not say)."""
        return getattr(self.impl, "loop_closures", None)
