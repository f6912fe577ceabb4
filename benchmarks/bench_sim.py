"""Simulator speed: lidar ms per scan and the real-time factor of 4 QCars in the office.

Run: .venv/bin/python benchmarks/bench_sim.py [--seconds 60] [--repeats 3]

Prints medians. Wall-clock figures depend on what else the machine runs (the load average is
printed); CPU-time figures (process_time) are the same measurement without the waiting.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from fleetslam.scenarios.recording import Recording
from fleetslam.sim.drivers import PurePursuit
from fleetslam.sim.floorplans import ROUTES, START_POSES, floorplan_walls, rotate_route
from fleetslam.sim.lidar import (
    LidarParams,
    Rplidar,
    cast_brute_force,
    cast_rays,
    cast_rays_numpy,
)
from fleetslam.sim.occupancy import walls_from_occupancy
from fleetslam.sim.world import Simulation
from fleetslam.slam import se2

N_BEAMS = 800


def lidar_table(repeats: int) -> list[tuple[str, float]]:
    """Median ms per 800-beam scan in the office for each ray-casting path."""
    walls = floorplan_walls("office")
    rng = np.random.default_rng(0)
    # free points along the suggested route, with random headings
    route = np.asarray(ROUTES["office"])
    origins = route + rng.normal(0, 0.05, route.shape)
    angles0 = -np.pi + 2 * np.pi / N_BEAMS * np.arange(N_BEAMS)
    yaws = rng.uniform(-np.pi, np.pi, len(origins))
    # motion distortion: the sensor moves 0.2 m and turns 0.5 rad during the turn
    k = np.arange(N_BEAMS) / N_BEAMS

    def moving(o, a):
        return o + 0.2 * k[:, None] * [np.cos(a[0]), np.sin(a[0])], a + 0.5 * k

    lidar = Rplidar(LidarParams(dropout=0.01), np.random.default_rng(1))
    cases = {
        "Rplidar.scan: sweep + noise + dropout + record": lambda o, a: lidar.scan(
            walls, 0.0, np.array([o[0], o[1], a[0] + np.pi])
        ),
        "numba angular sweep, one pose per turn": lambda o, a: cast_rays(walls, o, a, 12.0),
        "numba angular sweep, pose per beam (distortion)": lambda o, a: cast_rays(
            walls, *moving(o, a), 12.0
        ),
        "numba brute force, beams x segments": lambda o, a: cast_brute_force(walls, o, a, 12.0),
        "numpy float32 broadcasting (reference)": lambda o, a: cast_rays_numpy(walls, o, a, 12.0),
    }
    rows = []
    for name, fn in cases.items():
        fn(origins[0], angles0)  # compile / warm up
        times = []
        for _ in range(repeats):
            for o, yaw in zip(origins, yaws, strict=True):
                t0 = time.perf_counter()
                fn(o, angles0 + yaw)
                times.append(time.perf_counter() - t0)
        rows.append((name, 1e3 * float(np.median(times))))
    return rows


def split_segments(walls: np.ndarray, pieces: int) -> np.ndarray:
    """The same walls cut into ``pieces`` collinear parts each (same scene, more segments)."""
    f = np.linspace(0, 1, pieces + 1)
    a, b = walls[:, None, :2], walls[:, None, 2:]
    pts = a + f[None, :, None] * (b - a)
    return np.concatenate([pts[:, :-1], pts[:, 1:]], axis=2).reshape(-1, 4)


def segments_table() -> list[tuple[str, int, float, float]]:
    """Median ms per scan against more segments: (world, segments, sweep ms, numpy ms)."""
    worlds = [
        ("office", floorplan_walls("office")),
        ("office, walls cut in 4", split_segments(floorplan_walls("office"), 4)),
    ]
    willow = (
        Path(__file__).resolve().parents[2]
        / "shared"
        / "data"
        / "maps"
        / "willow-2010-02-18-0.10.yaml"
    )
    willow = Path(os.environ.get("FLEETSLAM_DATA", willow.parents[1])) / "maps" / willow.name
    if willow.exists():
        from fleetslam.slam.map_server import read_map

        grid = read_map(willow)
        walls = walls_from_occupancy(grid.occupied, grid.resolution, grid.origin[:2])
        worlds.append(("willow garage map_server map", walls))
    origins = np.asarray(ROUTES["office"])
    angles = -np.pi + 2 * np.pi / N_BEAMS * np.arange(N_BEAMS)
    rows = []
    for name, walls in worlds:
        if name.startswith("willow"):  # free cells of the real map, not office coordinates
            free = np.argwhere(grid.free)[:: max(1, int(grid.free.sum()) // 40)]
            h = grid.occupied.shape[0]
            ox = grid.origin[0] + (free[:, 1] + 0.5) * grid.resolution
            oy = grid.origin[1] + (h - free[:, 0] - 0.5) * grid.resolution
            origins = np.stack([ox, oy], axis=1)
        out = []
        for fn in (cast_rays, cast_rays_numpy):
            fn(walls, origins[0], angles, 12.0)
            times = []
            for o in origins:
                t0 = time.perf_counter()
                fn(walls, o, angles, 12.0)
                times.append(time.perf_counter() - t0)
            out.append(1e3 * float(np.median(times)))
        rows.append((name, len(walls), *out))
    return rows


def run_office(seconds: float, dt: float, distortion: bool, seed: int = 0, record: bool = False):
    """Simulate 4 QCars (800 beams, 10 Hz) on the office route; returns (wall s, cpu s, sim).
    With ``record``, every turn's true pose and scan go to a rerun recording, as in a run."""
    sim = Simulation(floorplan_walls("office"), dt=dt, rng=np.random.default_rng(seed))
    for i, start in enumerate(START_POSES["office"]):
        route = rotate_route(ROUTES["office"], start)
        sim.add_car(
            f"qcar{i + 1}",
            start,
            lidar=LidarParams(motion_distortion=distortion),
            driver=PurePursuit(route, speed=1.0, loop=True),
        )
    steps = int(round(seconds / dt))
    frames = 0
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recording(Path(tmp) / "bench.rrd", list(sim.cars)) if record else None
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            turns = sim.step()
            frames += len(turns)
            if rec is not None and turns:
                rec.set_time(sim.t)
                for f in turns:
                    rec.robot_pose(f.robot, f.true_pose)
                    rec.scan(f.robot, se2.transform_points(f.true_pose, f.scan.points()))
        if rec is not None:
            rec.close()
        return time.perf_counter() - w0, time.process_time() - c0, sim, frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    run_office(0.5, 0.01, True)  # compile the kernels outside the timing

    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores shared)")
    print(
        "\nLidar, 800 beams against the office walls "
        f"({len(floorplan_walls('office'))} segments), median ms per scan"
    )
    rows = lidar_table(args.repeats)
    ref = rows[-1][1]
    print(f"{'method':<48} {'ms/scan':>8} {'vs numpy':>9}")
    for name, ms in rows:
        print(f"{name:<48} {ms:8.3f} {ref / ms:8.1f}x")

    print("\nLidar against more segments, 800 beams, median ms per scan")
    print(f"{'world':<32} {'segments':>8} {'sweep':>7} {'numpy':>7}")
    for name, n, sweep, ref_ms in segments_table():
        print(f"{name:<32} {n:8d} {sweep:7.3f} {ref_ms:7.3f}")

    print(
        f"\nSimulation, 4 QCars with 800-beam 10 Hz lidars on the office route, "
        f"{args.seconds:g} s simulated (median of {args.repeats})"
    )
    print(
        f"{'physics step':<14} {'distortion':<11} {'recording':<10} {'RTF wall':>9} "
        f"{'RTF cpu':>8} {'scans':>6} {'collisions':>10} {'metres':>7}"
    )
    cases = [
        (0.01, False, False),
        (0.01, False, True),
        (0.01, True, False),
        (0.02, False, False),
        (0.02, True, False),
    ]
    for dt, distortion, record in cases:
        walls, cpus = [], []
        for _ in range(args.repeats):
            w, c, sim, frames = run_office(args.seconds, dt, distortion, record=record)
            walls.append(w)
            cpus.append(c)
        coll = sum(car.collisions + car.car_collisions for car in sim.cars.values())
        dist = sum(car.distance_m for car in sim.cars.values())
        rtf_wall = args.seconds / np.median(walls)
        rtf_cpu = args.seconds / np.median(cpus)
        print(
            f"{dt:<14g} {str(distortion):<11} {'on' if record else 'off':<10} "
            f"{rtf_wall:9.1f} {rtf_cpu:8.1f} {frames:6d} {coll:10d} {dist:7.0f}"
        )
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
