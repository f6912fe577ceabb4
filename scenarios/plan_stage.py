"""Planning in a run: once the plan's car is merged (and its own route is done), OMPL plans on
the global map from the car's estimated pose to the goal, and the car drives the plan.

The scenario's goal is in the world (the lab's) frame. The global map's frame is the reference
car's map frame, which the operator relates to the lab by where they put that car down (its
start pose); the path goes back to the lab through the same pose for the driver. The car follows
the path by pure pursuit; how close it gets is scored on its true pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleetslam.planning.following import reached_goal, waypoints
from fleetslam.planning.plan import PlanResult, plan_path
from fleetslam.scenarios.schema import PlanSpec
from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap

GOAL_TOLERANCE = 0.3  # m: the car counts as arrived within this distance of the goal


def finite_or_none(value: float) -> float | None:
    """JSON has no infinity (the clearance on a map without obstacles)."""
    return float(value) if np.isfinite(value) else None


@dataclass
class PlanStage:
    """One plan request: plans (retrying at later merges while it fails), then scores the drive."""

    spec: PlanSpec
    seed: int
    result: PlanResult | None = None
    failure: str | None = None
    attempts: int = 0
    planned_at: float | None = None
    collisions_before: int = 0
    reached_at: float | None = None

    @property
    def goal_world(self) -> np.ndarray:
        goal = np.zeros(3)
        goal[: len(self.spec.goal)] = self.spec.goal
        return goal

    def plan(self, grid: OccupancyMap, start_global, reference_start) -> np.ndarray | None:
        """Plan on the global map from ``start_global`` (x, y, yaw, global frame); the goal is
        brought from the world through ``reference_start`` (the reference car's start pose).
        Returns the path in the world frame (N, 2), or None (the reason is kept)."""
        self.attempts += 1
        goal = se2.relative(reference_start, self.goal_world)
        goal = goal if len(self.spec.goal) == 3 else goal[:2]  # no yaw asked: leave it free
        try:
            self.result = plan_path(
                grid,
                start_global,
                goal,
                planner=self.spec.planner,
                space=self.spec.space,
                radius=self.spec.radius,
                time_limit=self.spec.time,
                seed=self.seed,
            )
        except FleetslamError as e:
            self.failure = str(e)
            return None
        self.failure = None
        return se2.transform_points(reference_start, self.result.path[:, :2])

    def route(self, path_world: np.ndarray) -> list[tuple[float, float]]:
        """Pure-pursuit waypoints along a world-frame path."""
        return waypoints(path_world, spacing=0.2)

    def check_arrival(self, t: float, true_pose) -> None:
        """Note the first time the car, driving its plan, is within tolerance of the goal."""
        if self.planned_at is None or self.reached_at is not None:
            return
        if reached_goal(true_pose, self.goal_world, GOAL_TOLERANCE):
            self.reached_at = t

    def metrics(self, true_pose, collisions: int) -> dict:
        """The ``plan`` entry of metrics.json."""
        found = self.result is not None
        return {
            "robot": self.spec.robot,
            "goal": list(self.spec.goal),
            "found": found,
            "attempts": self.attempts,
            "failure": self.failure,
            "planned_at_s": self.planned_at,
            "length_m": self.result.length_m if found else None,
            "min_clearance_m": finite_or_none(self.result.min_clearance_m) if found else None,
            "seconds": self.result.seconds if found else None,
            "reached_goal": self.reached_at is not None,
            "reached_at_s": self.reached_at,
            "collisions": int(collisions - self.collisions_before) if found else 0,
            "final_error_m": float(np.hypot(*(np.asarray(true_pose)[:2] - self.goal_world[:2]))),
        }
