"""Inputs shared by many experiment cases, memoised per process: a worker computes each drive
and SLAM map once. They are functions of the case's parameters only."""

from __future__ import annotations

import functools

import numpy as np

from fleetslam.merge.result import Similarity2D
from fleetslam.scenarios.dataset import cached_drive, map_log_aligned

SCENARIO = "loop_qcar"  # one QCar, two-lane ring corridor (the paper's single-robot data set)
DRIVE_S = 80.0  # the paper's Ns = 204 at T = 2.5 Hz is about 82 s of scans


@functools.lru_cache(maxsize=64)
def slam_map(scenario: str, seed: int, duration: float, r: float, T: float):
    """(M{r,T} of the scenario's first car as an OccupancyMap, its MapRun, the car's start pose
    in the world, the world's walls, the pose of the map frame in the true start frame) for a
    drive of ``duration`` s with ``seed``."""
    d = cached_drive(scenario, int(seed), float(duration))
    log = next(iter(d.logs.values()))
    run, grid, frame = map_log_aligned(log, d.walls, float(r), float(T))
    return grid, run, log.start_pose.copy(), d.walls, frame


def map_to_truth(frame) -> Similarity2D:
    """The fitted SLAM map frame -> true start frame as a Similarity2D."""
    return Similarity2D(*(float(v) for v in frame), 1.0)


def rng_for(*key: int) -> np.random.Generator:
    """A Generator from integer parts of a case (seed, stream number, ...)."""
    return np.random.default_rng([int(k) for k in key])
