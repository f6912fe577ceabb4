"""OMPL geometric planners by name.

``rrt`` is the default, as the cooperative SLAM papers plan with RRT on the merged map;
``rrtconnect`` grows two trees and is usually faster; ``rrtstar`` is asymptotically optimal
and, by design, keeps improving its path until the time limit runs out.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import ompl.geometric as og

from fleetslam.slam.registry import Registry


@dataclass(frozen=True)
class PlannerKind:
    """An OMPL planner: ``factory(space_information) -> planner``."""

    name: str
    factory: Callable
    needs_symmetric_space: bool = False  # rewiring assumes d(a, b) == d(b, a)


PLANNERS: Registry[PlannerKind] = Registry("planner")


def register_planner(kind: PlannerKind) -> PlannerKind:
    """Add a planner to ``PLANNERS``; each name only once."""
    return PLANNERS.add(kind.name, kind)


register_planner(PlannerKind("rrt", og.RRT))
register_planner(PlannerKind("rrtconnect", og.RRTConnect))
register_planner(PlannerKind("rrtstar", og.RRTstar, needs_symmetric_space=True))
