"""SLAM methods a car can run: the built-in grid SLAM and plug-ins, behind one protocol.

A SLAM method is a class built as ``cls(r, T, **options)`` (r cells per metre, T scans per
second) with
- ``add_scan(stamp, scan, odometry)``: every scan the car's lidar produces (``scan`` shaped like
  a ROS LaserScan: ``ranges``, ``angles()``, ``stamp``; sensor frame), with the car's odometry
  pose (x, y, theta) at ``stamp`` s in its odometry frame; the method applies its own T;
- ``map() -> OccupancyMap | None``: its map in its own map frame (the car's start pose);
- ``trajectory() -> (stamps (N,), poses (N, 3))``: its estimate in that frame.
The testbed passes ``sensor_offset`` (the lidar's mount, x y yaw on the car) and ``max_range``
(m) when the constructor takes them. Plug-ins come by ``module:attribute``, by entry point
(group ``fleetslam.slam``) or from ``register_slam``; options are checked against the
constructor's signature (or a declared ``cls.options`` dataclass) before a run starts.
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass

from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.registry import (
    Registry,
    check_signature,
    options_of,
    plugin_options,
    positional_names,
)

# the protocol's methods: how the testbed calls each, and its positional arguments besides self
PROTOCOL = {
    "add_scan": ("add_scan(stamp, scan, odometry)", 3),
    "map": ("map()", 0),
    "trajectory": ("trajectory()", 0),
}


class GridSlamMethod:
    """The built-in grid SLAM (slam.grid_slam) behind the SLAM-method protocol; ``backend`` is
    'graph' (pose graph with loop closure) or 'none' (front end alone). ``join_surfaces`` and
    ``odom_prior`` switch on the long-corridor front-end options (GridSlam's
    ``join_surfaces`` and ``odom_sigma=ODOM_SIGMA``)."""

    def __init__(self, r: float, T: float, sensor_offset=(0.0, 0.0, 0.0),
                 max_range: float = 12.0, backend: str = "graph",
                 join_surfaces: bool = False, odom_prior: bool = False):  # fmt: skip
        from fleetslam.slam.grid_slam import (  # numba kernels: only when a car uses it
            ODOM_SIGMA,
            make_grid_slam,
        )

        for name, value in (("join_surfaces", join_surfaces), ("odom_prior", odom_prior)):
            if not isinstance(value, bool):  # YAML's "yes"/"maybe"/.nan are not switches
                raise FleetslamError(f"slam option {name}: give true or false, not {value!r:.40}")
        self.slam = make_grid_slam(
            r,
            T,
            backend=backend,
            sensor_offset=tuple(sensor_offset),
            max_range=max_range,
            join_surfaces=join_surfaces,
            odom_sigma=ODOM_SIGMA if odom_prior else None,
        )

    def add_scan(self, stamp: float, scan, odometry) -> bool:
        """Offer a scan; True when the grid SLAM used it (1/T s after the last one)."""
        return self.slam.add_scan(stamp, scan.ranges, scan.angles(), odometry)

    def map(self) -> OccupancyMap | None:
        return self.slam.map() if self.slam.scans_used else None

    def trajectory(self):
        return self.slam.trajectory()

    @property
    def pose(self):
        """The latest estimated pose (x, y, theta), map frame."""
        return self.slam.pose

    def pose_graph(self):
        """Nodes (N, 3) and edges (i, j, kind) of its pose graph, map frame."""
        return self.slam.pose_graph()

    @property
    def loop_closures(self) -> list:
        return self.slam.loop_closures


@dataclass(frozen=True)
class SlamMethod:
    """A SLAM method: its class and the dataclass of the options it takes."""

    cls: type
    options: type

    def keywords(self, name: str, options: dict, **testbed) -> dict:
        """The keyword arguments of its constructor: the user's ``options`` (checked: unknown
        ones are a FleetslamError with "did you mean") and the ``testbed`` values it takes."""
        opts = dataclasses.asdict(check_options(self, name, options))
        taken = {f.name for f in dataclasses.fields(self.options)}
        given = {k: v for k, v in testbed.items() if k in taken and k not in options}
        return {**opts, **given}

    def build(self, name: str, r: float, T: float, options: dict, **testbed):
        """An instance at ``r`` and ``T`` with the user's ``options`` and the ``testbed``
        values it takes (``keywords``)."""
        return self.cls(r, T, **self.keywords(name, options, **testbed))


def check_options(method: SlamMethod, name: str, options: dict):
    """The method's options dataclass filled with ``options``; FleetslamError naming the
    first unknown or missing one."""
    return options_of(method.options, None, options, name)


def adopt(name: str, cls) -> SlamMethod:
    """A SLAM plug-in as a SlamMethod, after checking it follows the protocol: a class whose
    constructor takes (r, T) positionally (its first two parameters, whatever their names)
    and whose ``add_scan``, ``map`` and ``trajectory`` take the testbed's arguments
    (FleetslamError naming what to change, exit 2)."""
    missing = [m for m in PROTOCOL if not callable(getattr(cls, m, None))]
    if not isinstance(cls, type) or missing:
        raise FleetslamError(
            f"SLAM method {name!r}: {cls!r} does not follow the protocol: a class with "
            f"{', '.join(PROTOCOL)} (missing: {', '.join(missing) or 'it is not a class'})"
        )
    what = f"SLAM method {name!r}"
    check_signature(cls, what, f"{cls.__name__}(r, T, **options)", 2)
    for method, (call, count) in PROTOCOL.items():
        static = inspect.getattr_static(cls, method, None)
        # a plain function is called with self first; a static or class method without
        bound = isinstance(static, staticmethod | classmethod) or not inspect.isfunction(static)
        given = count + (0 if bound else 1)
        check_signature(getattr(cls, method), f"{what}: its {method}", call, given, exact=True)
    skip = positional_names(cls, 2) or ["r", "T"]
    return SlamMethod(cls, plugin_options(cls.__init__, skip, what))


SLAM_METHODS: Registry[SlamMethod] = Registry("SLAM method", "fleetslam.slam", adopt)
SLAM_METHODS.add("grid", adopt("grid", GridSlamMethod))


def register_slam(name: str, cls: type) -> None:
    """Register a SLAM plug-in class under ``name`` for use in this process (scenario
    ``slam.method``)."""
    SLAM_METHODS.add(name, adopt(name, cls), f"register_slam in {cls.__module__}")
