"""``fleetslam train-features``: SuperPoint for occupancy maps trained on the simulator's own
ground truth (merge.superpoint_training does the training on plain arrays; this module makes
its map sources, since only the scenarios layer knows both the simulator and the SLAM).

Sources: every floor plan of sim.floorplans rasterised from its walls (free space flood-filled
from its route) at several pixel sizes, and SLAM maps M{r,T} of short simulated drives (the
loop_qcar and office_3qcars scenarios' first car), which carry the real artefacts of our grid
SLAM (ray fans, unseen walls, noise) on top of the synthetic ones the training adds.

Held out: the real map_server maps of ../shared/data (the bench's real-map cuts) are never
seen in training; the bench's simulated pairs are windows of the office and warehouse plans,
which are among the training floor plans (as a robot fleet's own building would be).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fleetslam.merge.superpoint_training import Schedule, Source, TrainingResult, train
from fleetslam.scenarios.experiments.map_pairs import route_points
from fleetslam.sim.floorplans import FLOORPLANS, ROUTES, floorplan_walls
from fleetslam.sim.occupancy import free_space_from_seeds, rasterize
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.inputs import number

PIXEL_SIZES = (0.05, 0.08, 0.1, 0.125)  # metres: the merger renders at 0.08 m or coarser
# (scenario, r cells/m, T Hz) of the SLAM maps; drives of SLAM_DRIVE_S seconds, seed 0
SLAM_MAPS = (("loop_qcar", 10.0, 2.5), ("loop_qcar", 20.0, 5.0), ("office_3qcars", 12.5, 2.5))
SLAM_DRIVE_S = 40.0
DEFAULT_MINUTES = 6.0


@functools.lru_cache(maxsize=64)
def floorplan_matrix(name: str, pixel_size: float) -> np.ndarray:
    """The ground-truth occupancy matrix (occupied 1, free 0, unknown -1) of floor plan
    ``name`` at ``pixel_size`` metres: walls rasterised exactly, free the cells reachable
    from its route, the rest (outside, closed rooms) unknown."""
    walls = floorplan_walls(name)
    occ, origin = rasterize(walls, pixel_size)
    seeds = route_points(name) if name in ROUTES else np.zeros((0, 2))
    free = free_space_from_seeds(occ, pixel_size, origin, seeds)
    m = np.full(occ.shape, -1, np.int8)
    m[free] = 0
    m[occ] = 1
    return m


def floorplan_sources(pixel_sizes=PIXEL_SIZES) -> list[Source]:
    """Every floor plan at every pixel size."""
    return [
        Source(f"{name}@{p:g}", floorplan_matrix(name, p), p)
        for name in FLOORPLANS
        for p in pixel_sizes
    ]


def slam_sources(maps=SLAM_MAPS, duration: float = SLAM_DRIVE_S) -> list[Source]:
    """SLAM maps M{r,T} of the scenarios' first car after ``duration`` s, at r's pixels."""
    from fleetslam.scenarios.experiments.inputs import slam_map

    out = []
    for scenario, r, T in maps:
        grid = slam_map(scenario, 0, float(duration), float(r), float(T))[0]
        out.append(Source(f"slam:{scenario} r{r:g} T{T:g}", grid.occupancy_matrix(), 1.0 / r))
    return out


@dataclass
class FeatureTraining:
    """What ``train_features`` did: the training result and the sources it saw."""

    result: TrainingResult
    sources: list[str]


def train_features(
    out_dir: str | Path,
    minutes: float = DEFAULT_MINUTES,
    seed: int = 0,
    slam_maps: bool = True,
    log=lambda s: None,
) -> FeatureTraining:
    """Train SuperPoint for about ``minutes`` minutes of this 2-core reference machine (the
    schedule is a step count, ``Schedule.for_minutes``: the same seed and minutes give the same
    weights anywhere, at one torch thread) and write ``out_dir/superpoint_maps.npz`` and
    ``training.json``. The shipped weights are ``train_features(out, 6.0, 0)``.
    FleetslamError for minutes outside (0, 600] or without torch."""
    from fleetslam.merge.superpoint import require_torch

    minutes = number(minutes, "--minutes", 0.0, 600.0, low_open=True)
    require_torch()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FleetslamError(f"--out {out} is a file: give a folder")
    out.mkdir(parents=True, exist_ok=True)
    sources = floorplan_sources()
    if slam_maps:
        log("simulating the SLAM maps of the training set")
        sources += slam_sources()
    log(f"{len(sources)} sources: " + ", ".join(s.name for s in sources))
    result = train(sources, out, Schedule.for_minutes(minutes), int(seed), log)
    return FeatureTraining(result, [s.name for s in sources])
