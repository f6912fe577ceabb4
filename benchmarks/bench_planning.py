"""Planning speed and path quality for every planner and state space, on the office floor plan
and on the real map_server maps in ../shared/data/maps. Prints a table of medians over seeds.

    .venv/bin/python benchmarks/bench_planning.py [--seeds 5] [--time 10] [--rrtstar-time 1]

Start and goal: on the office, documented fixed points (south-west room S1 to the north-east room
N3, across the corridor); on the real maps, two far-apart cells of the largest region where the
robot fits (the farthest valid cell from the region's first cell, then the farthest from that).
``med s``/``max s``: wall time of the whole ``plan_path`` call (inflation, solve, simplification,
final check) over the seeds that found a path (``ok``); ``cpu s``: its process CPU time, less
sensitive to a shared machine's load; ``clear m``: the smallest clearance of any path. RRT*
always spends its whole time limit, by design, and is not run on the asymmetric Dubins space.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

from fleetslam.planning import plan_path
from fleetslam.planning.clearance import blocked_cells, cell_clearance
from fleetslam.planning.planners import PLANNERS
from fleetslam.planning.spaces import SPACES
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.map_server import read_map
from fleetslam.slam.occupancy_map import OccupancyMap

DATA = Path(os.environ.get("FLEETSLAM_DATA", Path(__file__).resolve().parents[2] / "shared/data"))
REAL_MAPS = ["willow-2010-02-18-0.10", "depot", "warehouse", "tb3_sandbox", "aws_small_house/map"]
OFFICE_START, OFFICE_GOAL = (3.0, 5.5), (25.0, 16.5)
RADIUS, MARGIN = 0.25, 0.05
ENDPOINT_EXTRA = 0.1  # automatic start and goal keep this much more from walls


def office_map(resolution: float = 0.05) -> OccupancyMap:
    """The ground-truth office floor: free inside the building, occupied walls, unknown outside."""
    from fleetslam.sim.floorplans import floorplan_walls
    from fleetslam.sim.occupancy import free_space_mask, rasterize

    occupied, origin = rasterize(floorplan_walls("office"), resolution)
    inside = free_space_mask(occupied, resolution, origin, OFFICE_START)
    p = np.where(occupied, 1.0, np.where(inside, 0.0, np.nan)).astype(np.float32)
    return OccupancyMap(p, resolution, (origin[0], origin[1], 0.0))


def far_apart(grid: OccupancyMap, required: float) -> tuple[tuple, tuple]:
    """Two far-apart cell centres (map frame, metres) in the largest region of cells at least
    ``required`` metres from blocked cells."""
    valid = cell_clearance(blocked_cells(grid), grid.resolution) >= required
    _, labels = cv2.connectedComponents(valid.astype(np.uint8), connectivity=8)
    largest = np.bincount(labels[valid]).argmax()
    pts = grid.cell_to_world(*np.nonzero(labels == largest))
    a = pts[np.argmax(np.linalg.norm(pts - pts[0], axis=1))]
    b = pts[np.argmax(np.linalg.norm(pts - a, axis=1))]
    return tuple(a), tuple(b)


def maps(only: list[str] | None = None) -> list[tuple[str, OccupancyMap, tuple, tuple]]:
    """(name, map, start, goal) of the office and the real maps whose names contain a word
    of ``only`` (all when None)."""
    out = []
    try:
        out.append(("office (sim 0.05)", office_map(), OFFICE_START, OFFICE_GOAL))
    except ImportError as e:
        print(f"office floor plan unavailable ({e}); real maps only")
    for name in REAL_MAPS:
        path = DATA / "maps" / f"{name}.yaml"
        if path.is_file():
            grid = read_map(path)
            out.append((name, grid, *far_apart(grid, RADIUS + MARGIN + ENDPOINT_EXTRA)))
    return [m for m in out if not only or any(w in m[0] for w in only)]


def run(seeds: int, time_limit: float, rrtstar_time: float, only=None) -> None:
    header = (
        f"{'map':24} {'cells':>10} {'planner':10} {'space':11} {'ok':>5} "
        f"{'med s':>7} {'max s':>7} {'cpu s':>7} {'len m':>7} {'clear m':>7}"
    )
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(header)
    print("-" * len(header))
    for name, grid, start, goal in maps(only):
        cells = f"{grid.shape[1]}x{grid.shape[0]}"
        for planner, pkind in PLANNERS.items():
            for space, skind in SPACES.items():
                if pkind.needs_symmetric_space and not skind.symmetric:
                    continue
                limit = rrtstar_time if planner == "rrtstar" else time_limit
                secs, cpu, lengths, clear = [], [], [], []
                for seed in range(seeds):
                    c0 = time.process_time()
                    try:
                        r = plan_path(
                            grid, start, goal, planner, space, RADIUS, MARGIN, limit, seed
                        )
                    except FleetslamError:
                        continue
                    cpu.append(time.process_time() - c0)
                    secs.append(r.seconds)
                    lengths.append(r.length_m)
                    clear.append(r.min_clearance_m)
                med = statistics.median
                cols = (
                    f"{med(secs):7.3f} {max(secs):7.3f} {med(cpu):7.3f} {med(lengths):7.2f} "
                    f"{min(clear):7.3f}"
                    if secs
                    else " ".join([f"{'-':>7}"] * 5)
                )
                ok = f"{len(secs)}/{seeds}"
                print(f"{name:24} {cells:>10} {planner:10} {space:11} {ok:>5} {cols}", flush=True)
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds per planner and space")
    ap.add_argument("--time", type=float, default=10.0, help="time limit of rrt, rrtconnect (s)")
    ap.add_argument("--rrtstar-time", type=float, default=1.0, help="time limit of rrtstar (s)")
    ap.add_argument("--maps", nargs="*", help="only maps whose names contain one of these")
    a = ap.parse_args()
    run(a.seeds, a.time, a.rrtstar_time, a.maps)


if __name__ == "__main__":
    main()
