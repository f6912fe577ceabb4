"""Benchmarks of the matching topology graph, the histogram method and relocalization on
synthetic floor-plan crops with known transforms (tests/merge_testmaps.py). Prints tables of
medians; run from the repo root:

    .venv/bin/python benchmarks/merge_graph.py [--quick] [graph] [histogram] [real] [reloc]

Targets (issue 4): 6 maps through the topology graph in <= 5 s; the histogram method's time and
error on its own assumptions (complete maps, same scale after resampling, small rotation), and
off them (partial maps) for contrast.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleetslam.merge.evaluation import displacement_error_m, pixel_coverage, transform_error  # noqa: E402
from fleetslam.merge.graph import TopologyGraph  # noqa: E402
from fleetslam.merge.histogram import histogram_pair, occupied_centres  # noqa: E402
from fleetslam.merge.relocalization import relocalize  # noqa: E402
from fleetslam.slam import se2  # noqa: E402
from fleetslam.slam.map_server import read_map  # noqa: E402
from tests.merge_testmaps import (  # noqa: E402
    crop_pose,
    floorplan,
    free_point,
    moved_copy,
    render,
    synthetic_floorplan,
    truth,
)


def graph_case(seed: int, plan: str):
    """Five overlapping crops (12 x 10 m, random headings, mixed resolutions) of one building and
    one crop of another building."""
    rng = np.random.default_rng(seed)
    if plan == "synthetic":
        walls = synthetic_floorplan(rng, clutter=0.12)
        other = synthetic_floorplan(np.random.default_rng(seed + 1000), clutter=0.12)
        centres = [(8, 6), (10.5, 7), (12, 6), (9, 8.5), (11, 8)]
    else:
        walls, other = floorplan("office"), floorplan("warehouse")
        centres = [(9, 6), (12, 8), (15, 6), (11, 12), (14, 11)]
    size = (12.0, 10.0)
    poses = [crop_pose(c, size, rng.uniform(-np.pi, np.pi)) for c in centres]
    resolutions = [0.05, 0.05, 0.0625, 0.05, 0.1]
    maps = [
        render(walls, p, size, r, [free_point(walls, rng, c, 1.0) for _ in range(3)])
        for p, r, c in zip(poses, resolutions, centres, strict=True)
    ]
    spot = (10.0, 7.0)
    vp = [free_point(other, rng, spot, 1.0) for _ in range(3)]
    maps.append(render(other, crop_pose(spot, size, 0.3), size, 0.05, vp))
    return maps, poses


def bench_graph(seeds, min_confidence: float) -> None:
    print(f"\n## topology graph: 6 maps (5 of one building + 1 unrelated), c >= {min_confidence}")
    print(
        "plan       seed  time_s  cpu_s  merged  ref  outlier  max_rot_deg  max_err_m  remerge_1_s"
    )
    times, cpus = [], []
    for plan in ("synthetic", "office"):
        for seed in seeds:
            maps, poses = graph_case(seed, plan)
            names = [f"m{i}" for i in range(5)] + ["outlier"]
            g = TopologyGraph("feature", min_confidence, fuse=None, rng=np.random.default_rng(seed))
            for n, m in zip(names, maps, strict=True):
                g.add(n, m)
            t0, c0 = time.perf_counter(), time.process_time()
            r = g.merge()
            dt, cpu = time.perf_counter() - t0, time.process_time() - c0
            times.append(dt)
            cpus.append(cpu)
            errs, ref = [], names.index(r.reference)
            for i, n in enumerate(names[:5]):
                p = r.placement(n)
                if p.merged and ref < 5:
                    e = transform_error(p.transform, truth(poses[ref], poses[i]), maps[i])
                    errs.append((e.rotation_deg, e.translation_m))
            merged = sum(r.placement(n).merged for n in names[:5])
            # a robot's map changes: only its 5 pairs are matched again
            g.update("m2", maps[2], version="v2")
            t1 = time.perf_counter()
            g.merge()
            re1 = time.perf_counter() - t1
            g.merge()
            assert g.matched_last == 0  # nothing changed, nothing matched
            rot = max(e[0] for e in errs) if errs else float("nan")
            err = max(e[1] for e in errs) if errs else float("nan")
            out = r.placement("outlier").merged
            print(
                f"{plan:9s}  {seed:4d}  {dt:6.2f}  {cpu:5.2f}  {merged}/5     {r.reference:3s}  "
                f"{str(out):7s}  {rot:11.3f}  "
                f"{err:9.3f}  {re1:11.2f}"
            )
    print(
        f"median wall time {np.median(times):.2f} s (max {np.max(times):.2f} s), median CPU time "
        f"{np.median(cpus):.2f} s (target <= 5 s); os.getloadavg() = {os.getloadavg()[0]:.1f}"
    )


def histogram_case(seed: int, res_a: float, res_b: float, max_deg: float, complete: bool):
    rng = np.random.default_rng(seed)
    walls = synthetic_floorplan(rng)
    size = (24.0, 18.0) if complete else (12.0, 10.0)
    centre = np.array([10.0, 7.0])
    pose_a = crop_pose(centre, size, 0.0)
    theta = np.radians(rng.uniform(-max_deg, max_deg))
    shift = rng.uniform(-1.5, 1.5, 2) if complete else rng.uniform(-3.0, 3.0, 2)
    pose_b = crop_pose(centre + shift, size, theta)
    vp = [free_point(walls, rng, centre, 1.0)]
    a = render(walls, pose_a, size, res_a, vp)
    b = render(walls, pose_b, size, res_b, vp)
    return a, b, truth(pose_a, pose_b)


def bench_histogram(n: int) -> None:
    print(f"\n## histogram method (Algorithm 1), {n} seeds per row; success = accepted with")
    print("## rotation error <= 0.5 deg and error at b's centre <= one cell of the coarser map")
    print("maps      res_a  res_b  max_rot  regression  success  med_rot_deg  med_err_m  med_s")
    rows = [
        (True, 0.05, 0.05, 1.0),
        (True, 0.05, 0.05, 3.0),
        (True, 0.05, 0.05, 5.0),
        (True, 0.05, 0.05, 10.0),
        (True, 0.05, 0.1, 3.0),
        (True, 0.1, 0.0625, 3.0),
        (False, 0.05, 0.05, 3.0),
    ]
    for complete, ra, rb, deg in rows:
        for regression in ("ols", "tls"):
            ok, rot, err, secs = 0, [], [], []
            for seed in range(n):
                a, b, true = histogram_case(seed, ra, rb, deg, complete)
                t0 = time.perf_counter()
                r = histogram_pair(a, b, regression=regression)
                secs.append(time.perf_counter() - t0)
                e = transform_error(r.transform, true, b)
                rot.append(e.rotation_deg)
                err.append(e.translation_m)
                cell = max(ra, rb)
                ok += r.accepted and e.rotation_deg <= 0.5 and e.translation_m <= cell
            kind = "complete" if complete else "partial"
            print(
                f"{kind:8s}  {ra:5.3f}  {rb:5.3f}  {deg:7.1f}  {regression:10s}  {ok:3d}/{n:<3d}  "
                f"{np.median(rot):11.3f}  {np.median(err):9.3f}  {np.median(secs):5.3f}"
            )
    a, b, _ = histogram_case(0, 0.05, 0.05, 3.0, True)
    r = histogram_pair(a, b)
    print("\npixel coverage after histogram fusion (as the paper's Tables I-II), seed 0")
    print("tolerance_px  only_a        only_b        overlap        total")
    for tol in (0, 1):
        cov = pixel_coverage(a, b, r.transform, tolerance=tol)
        fa, fb, fo = cov.fractions
        print(
            f"{tol:12d}  {cov.only_a:5d} {fa:6.1%}  {cov.only_b:5d} {fb:6.1%}  "
            f"{cov.overlap:6d} {fo:6.1%}  {cov.total:6d}"
        )


def bench_histogram_real(n: int) -> None:
    data = Path(__file__).resolve().parents[2] / "shared" / "data" / "maps"
    if not data.is_dir():
        print(f"\n(real maps not found at {data}; skipped)")
        return
    print("\n## histogram method on real maps: each map against a complete copy of itself, turned")
    print(f"## by up to max_rot, moved up to 1 m, resampled by factor; {n} seeds per row.")
    print("## max_disp: the largest displacement of b's occupied cells, in b's cells; success:")
    print("## accepted with max_disp <= 1 cell; false_acc: accepted with max_disp > 3 cells")
    print(
        "map               factor  max_rot  accepted  success  false_acc  med_rot_deg  med_max_disp"
    )
    for name in (
        "aws_small_house/map.yaml",
        "depot.yaml",
        "willow-2010-02-18-0.10.yaml",
        "tb3_sandbox.yaml",
    ):
        a = read_map(data / name)
        for factor in (1.0, 1.5, 2.0):
            for deg in (1.0, 3.0):
                rng = np.random.default_rng(0)
                acc = ok = false = 0
                rot, err, secs = [], [], []
                for _ in range(n):
                    theta = np.radians(rng.uniform(-deg, deg))
                    b, true = moved_copy(a, theta, rng.uniform(-1, 1, 2), factor)
                    t0 = time.perf_counter()
                    r = histogram_pair(a, b)
                    secs.append(time.perf_counter() - t0)
                    e = transform_error(r.transform, true, b)
                    _, worst = displacement_error_m(r.transform, true, occupied_centres(b))
                    acc += r.accepted
                    ok += r.accepted and worst <= b.resolution
                    false += r.accepted and worst > 3 * b.resolution
                    rot.append(e.rotation_deg)
                    err.append(worst / b.resolution)
                print(
                    f"{name.split('/')[0][:16]:16s}  {factor:6.1f}  {deg:7.1f}  {acc:4d}/{n:<3d}  "
                    f"{ok:3d}/{n:<3d}  {false:5d}/{n:<3d}  {np.median(rot):11.3f}  "
                    f"{np.median(err):12.2f}  (median {np.median(secs):.2f} s)"
                )


def bench_relocalization(n: int) -> None:
    print(f"\n## relocalization: 12 x 12 m local map (7 scans) vs 22 x 16 m global map, {n} seeds")
    print("seed  res    found  pos_err_m  heading_err_deg  inliers  matches  time_s")
    found, secs = 0, []
    for seed in range(n):
        rng = np.random.default_rng(seed)
        walls = synthetic_floorplan(rng, clutter=0.12)
        size = (22.0, 16.0)
        pose_g = crop_pose((10.0, 7.0), size, 0.0)
        seeds = [free_point(walls, rng, (x, y), 1.0) for x in (3, 8, 13, 18) for y in (3, 7, 11)]
        g = render(walls, pose_g, size, 0.05, seeds)
        robot = free_point(walls, rng, (10.0, 7.0), 6.0)
        pose_l = crop_pose(robot, (12.0, 12.0), rng.uniform(-np.pi, np.pi))
        scans = [robot] + [free_point(walls, rng, robot, 3.0) for _ in range(6)]
        res = float(rng.choice([0.05, 0.1]))
        local = render(walls, pose_l, (12.0, 12.0), res, scans, "rays", max_range=6.0)
        robot_local = np.array([6.0, 6.0, 0.3])
        true_pose = se2.compose(se2.relative(pose_g, pose_l), robot_local)
        t0 = time.perf_counter()
        r = relocalize(local, g, robot_local, rng=np.random.default_rng(0))
        secs.append(time.perf_counter() - t0)
        if r.accepted:
            found += 1
            pe = np.linalg.norm(r.pose[:2] - true_pose[:2])
            he = abs(np.degrees(se2.wrap_angle(r.pose[2] - true_pose[2])))
        else:
            pe = he = float("nan")
        print(
            f"{seed:4d}  {res:5.3f}  {str(r.accepted):5s}  {pe:9.3f}  {he:15.3f}  "
            f"{r.pair.inliers:7d}  {r.pair.matches:7d}  {secs[-1]:6.2f}"
        )
    print(f"relocalized {found}/{n}, median time {np.median(secs):.2f} s")


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    seeds = range(2) if quick else range(5)
    sections = [a for a in sys.argv[1:] if not a.startswith("--")] or [
        "graph",
        "histogram",
        "real",
        "reloc",
    ]
    if "graph" in sections:
        bench_graph(seeds, 1.0)
        bench_graph(seeds, 0.5)
    if "histogram" in sections:
        bench_histogram(4 if quick else 10)
    if "real" in sections:
        bench_histogram_real(2 if quick else 5)
    if "reloc" in sections:
        bench_relocalization(4 if quick else 10)
