"""One robot's occupancy-grid SLAM, and the common currency every package shares.

The common currency (``OccupancyMap``, map_server I/O, SE2 helpers, TUM trajectories and the
project exception) lives here because SLAM is what makes maps; ``merge`` and ``planning`` import
it from here.
"""

from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap

__all__ = ["FleetslamError", "OccupancyMap"]
