"""State spaces to plan in, by name: ``r2`` (a point), ``se2`` (a pose, any motion),
``reeds-shepp`` (a car that drives forwards and backwards with a minimum turning radius) and
``dubins`` (the same car driving forwards only, what a pure-pursuit follower can track).

Each entry turns plain numbers into an OMPL state space and converts states to and from
(x, y[, yaw]) tuples in the map frame (metres, radians).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import ompl.base as ob

from fleetslam.slam.registry import Registry

# Quanser QCar (../shared/DESIGN.md, hardware facts).
QCAR_WHEELBASE_M = 0.256
QCAR_MAX_STEER_RAD = 0.6


def turning_radius(
    wheelbase: float = QCAR_WHEELBASE_M, max_steer: float = QCAR_MAX_STEER_RAD
) -> float:
    """Minimum turning radius (metres) of a bicycle-model car: wheelbase / tan(max steer)."""
    return wheelbase / math.tan(max_steer)


QCAR_TURNING_RADIUS_M = turning_radius()


@dataclass(frozen=True)
class SpaceKind:
    """How to build one kind of state space and read and write its states."""

    name: str
    make: Callable[[float], ob.StateSpace]  # turning radius (m) -> space without bounds
    set_state: Callable[[object, tuple[float, ...]], None]
    get_pose: Callable[[object], tuple[float, ...]]
    has_yaw: bool
    curved: bool = False  # motions are arcs of the turning radius, not straight lines
    symmetric: bool = True  # the motion from a to b is the motion from b to a reversed


def _set_r2(state, pose):
    state[0], state[1] = float(pose[0]), float(pose[1])


def _set_se2(state, pose):
    state.setX(float(pose[0]))
    state.setY(float(pose[1]))
    state.setYaw(float(pose[2]) if len(pose) > 2 else 0.0)


SPACES: Registry[SpaceKind] = Registry("state space")


def register_space(kind: SpaceKind) -> SpaceKind:
    """Add a state space kind to ``SPACES``; a name may be registered once."""
    return SPACES.add(kind.name, kind)


register_space(
    SpaceKind("r2", lambda _rho: ob.RealVectorStateSpace(2), _set_r2, lambda s: (s[0], s[1]), False)
)
register_space(
    SpaceKind(
        "se2",
        lambda _rho: ob.SE2StateSpace(),
        _set_se2,
        lambda s: (s.getX(), s.getY(), s.getYaw()),
        True,
    )
)
register_space(
    SpaceKind(
        "reeds-shepp",
        lambda rho: ob.ReedsSheppStateSpace(rho),
        _set_se2,
        lambda s: (s.getX(), s.getY(), s.getYaw()),
        True,
        curved=True,
    )
)
register_space(
    SpaceKind(
        "dubins",
        lambda rho: ob.DubinsStateSpace(rho),
        _set_se2,
        lambda s: (s.getX(), s.getY(), s.getYaw()),
        True,
        curved=True,
        symmetric=False,
    )
)


def make_space(kind: SpaceKind, extent: tuple[float, float, float, float], rho: float):
    """The OMPL space of ``kind`` bounded to the (xmin, xmax, ymin, ymax) box (metres)."""
    space = kind.make(rho)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, extent[0])
    bounds.setHigh(0, extent[1])
    bounds.setLow(1, extent[2])
    bounds.setHigh(1, extent[3])
    space.setBounds(bounds)
    return space
