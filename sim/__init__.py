"""The simulated world: floor plans, pymunk space, QCars, RPLIDAR-A2 scanners, odometry, drivers.

``sim`` imports nothing else of fleetslam; it hands out numpy arrays and small dataclasses.
"""

from fleetslam.sim.drivers import PurePursuit, Teleop
from fleetslam.sim.floorplans import FLOORPLANS, ROUTES, START_POSES, floorplan_walls
from fleetslam.sim.lidar import LaserScan, LidarParams, Rplidar, cast_rays
from fleetslam.sim.occupancy import (
    free_space_from_seeds,
    free_space_mask,
    rasterize,
    walls_from_occupancy,
)
from fleetslam.sim.qcar import QCar, QCarParams
from fleetslam.sim.world import Car, SensorFrame, Simulation

__all__ = [
    "FLOORPLANS", "ROUTES", "START_POSES", "Car", "LaserScan", "LidarParams", "PurePursuit",
    "QCar", "QCarParams", "Rplidar", "SensorFrame", "Simulation", "Teleop", "cast_rays",
    "floorplan_walls", "free_space_from_seeds", "free_space_mask", "rasterize",
    "walls_from_occupancy",
]  # fmt: skip
