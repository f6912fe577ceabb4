"""OMPL planning on an occupancy grid, and helpers to follow the planned path.

    from fleetslam.planning import plan_path, waypoints
    result = plan_path(grid, start=(1.0, 2.0, 0.0), goal=(8.0, 5.0), space="dubins")
    route = waypoints(result.path, spacing=0.2)   # (x, y) points for a pure-pursuit driver

Planners: ``planners.PLANNERS`` (rrt, rrtconnect, rrtstar); state spaces: ``spaces.SPACES``
(r2, se2, reeds-shepp, dubins). Failures raise ``slam.errors.FleetslamError`` (exit code 3 for
a request that cannot be met, 2 for invalid arguments).
"""

from fleetslam.planning.clearance import inflated_obstacles
from fleetslam.planning.following import drive_segments, reached_goal, waypoints
from fleetslam.planning.plan import PlanResult, plan_path, valid_cells
from fleetslam.planning.spaces import QCAR_TURNING_RADIUS_M, turning_radius

__all__ = [
    "QCAR_TURNING_RADIUS_M",
    "PlanResult",
    "drive_segments",
    "inflated_obstacles",
    "plan_path",
    "reached_goal",
    "turning_radius",
    "valid_cells",
    "waypoints",
]
