"""Building the simulated world of a scenario: its walls, and a pymunk Simulation with every car
(QCar and RPLIDAR parameters with the scenario's overrides, and its driver).

Everything is checked before a run starts: the world's extent against routes, goals, kidnap
targets and grid sizes, every car's start pose and kidnap target against the walls.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fleetslam.scenarios.schema import RobotSpec, Scenario, check_against_world
from fleetslam.sim.drivers import PurePursuit, Teleop
from fleetslam.sim.floorplans import floorplan_walls
from fleetslam.sim.lidar import LidarParams
from fleetslam.sim.occupancy import walls_bounds, walls_from_occupancy
from fleetslam.sim.qcar import QCarParams
from fleetslam.sim.world import Simulation
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.map_server import read_world_map


def build_world(scenario: Scenario, base_dir: Path) -> tuple[np.ndarray, Simulation]:
    """The walls (N, 4) in metres and the Simulation with every car, after every check that
    needs the world (FleetslamError on the first problem); ``base_dir`` resolves a relative
    map path (the scenario file's folder)."""
    walls = world_walls(scenario, base_dir)
    check_against_world(scenario, walls_bounds(walls), walls)
    return walls, build_simulation(scenario, walls)


def world_walls(scenario: Scenario, base_dir: Path) -> np.ndarray:
    """Wall segments (N, 4) in metres for the scenario's world (floor plan, walls or map)."""
    world = scenario.world
    if world.floorplan is not None:
        try:
            return floorplan_walls(world.floorplan)
        except (KeyError, ValueError) as e:
            raise FleetslamError(f"world.floorplan: {e}") from None
    if world.walls is not None:
        walls = np.asarray(world.walls, float).reshape(-1, 4)
        if len(walls) == 0:
            raise FleetslamError("world.walls is empty: give at least one [x1, y1, x2, y2]")
        return walls
    path = Path(world.map)
    grid = read_world_map(path if path.is_absolute() else base_dir / path)
    return walls_from_occupancy(grid.occupied, grid.resolution, grid.origin[:2])


def car_params(spec: RobotSpec) -> QCarParams:
    """QCar parameters with the scenario's overrides."""
    overrides = {k: v for k, v in spec.car.model_dump().items() if v is not None}
    return QCarParams(**overrides)


def lidar_params(spec: RobotSpec) -> LidarParams:
    """RPLIDAR parameters from the scenario entry."""
    return LidarParams(**spec.lidar.model_dump())


def driver_for(spec: RobotSpec, parked: bool = False):
    """The car's driver: pure pursuit on its route, a teleop timeline, or standing still
    (``parked``: a late joiner waits where it starts; an exploring car until the exploration
    stage sends it somewhere)."""
    if parked or spec.explores:
        return PurePursuit([spec.start[:2]], spec.speed)
    if spec.teleop is not None:
        return Teleop(spec.teleop)
    route = spec.route if spec.route is not None else [spec.start[:2]]
    return PurePursuit(route, spec.speed, loop=spec.loop_route)


def build_simulation(scenario: Scenario, walls: np.ndarray) -> Simulation:
    """The pymunk world with every car; a car that cannot start where asked is a user error."""
    sim = Simulation(walls, dt=scenario.dt, rng=np.random.default_rng(scenario.seed))
    for spec in scenario.robots:
        try:
            sim.add_car(
                spec.name,
                np.array(spec.start, float),
                car_params(spec),
                lidar_params(spec),
                driver_for(spec, parked=spec.join_at > 0),
            )
            if spec.faults.kidnap is not None:
                sim.check_pose_free(spec.name, spec.faults.kidnap.to)
        except ValueError as e:
            raise FleetslamError(str(e)) from None
    # the searchers of a target search, added last so the mapping cars' noise is unchanged;
    # parked (no driver) until the search stage drives them
    for spec in scenario.search.robots if scenario.search else ():
        try:
            start = np.array(spec.start, float)
            sim.add_car(spec.name, start, car_params(spec), lidar_params(spec), None)
        except ValueError as e:
            raise FleetslamError(f"search.robots: {e}") from None
    return sim
