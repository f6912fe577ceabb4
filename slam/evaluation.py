"""Scoring SLAM output: ATE, RPE, the relations metric of Kuemmerle et al. 2009, and map IoU.

All functions are pure: trajectories are (stamps (N,), poses (N, 3)) in metres / radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.inputs import read_text_file
from fleetslam.slam.occupancy_map import OccupancyMap


def align_se2(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Rigid SE2 transform (x, y, theta) minimising sum |A * est_i - truth_i|^2 over positions
    (Umeyama without scale); apply with ``se2.compose(A, estimate)``."""
    p, q = np.asarray(estimate, float)[:, :2], np.asarray(truth, float)[:, :2]
    mp, mq = p.mean(0), q.mean(0)
    h = (p - mp).T @ (q - mq)
    theta = np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    t = mq - se2.rotation(theta) @ mp
    return np.array([t[0], t[1], theta])


def ate_rmse(estimate, truth, align: bool = False) -> float:
    """Absolute trajectory error: RMSE (m) of the position differences of poses (N, 3) given at
    the same instants; ``align`` first applies the best SE2 alignment (the runner gives truth
    already in the robot's map frame, so the default is none)."""
    est, gt = np.asarray(estimate, float).reshape(-1, 3), np.asarray(truth, float).reshape(-1, 3)
    if len(est) != len(gt):
        raise ValueError("estimate and truth need the same number of poses")
    if len(est) == 0:
        return float("nan")
    if align:
        est = se2.compose(align_se2(est, gt), est)
    return float(np.sqrt(np.mean(np.sum((est[:, :2] - gt[:, :2]) ** 2, axis=1))))


def rpe(estimate, truth, delta: int = 1) -> tuple[float, float]:
    """Relative pose error over pose pairs ``delta`` apart: (translational RMSE m, rotational
    RMSE rad) of inv(inv(gt_i) gt_j) * inv(est_i) est_j."""
    est, gt = np.asarray(estimate, float).reshape(-1, 3), np.asarray(truth, float).reshape(-1, 3)
    if len(est) <= delta:
        return float("nan"), float("nan")
    e = se2.compose(
        se2.inverse(se2.relative(gt[:-delta], gt[delta:])), se2.relative(est[:-delta], est[delta:])
    )
    return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))), float(
        np.sqrt(np.mean(e[:, 2] ** 2))
    )


@dataclass
class Relations:
    """Kuemmerle relations: stamp texts (M, 2) as written, relative poses (M, 3), and the file
    they came from (for messages)."""

    stamps: list[tuple[str, str]]
    poses: np.ndarray
    source: str = "the relations"


def read_relations(path) -> Relations:
    """Read a relations file: ``t1 t2 x y z roll pitch yaw`` per line (m, rad); the relative
    pose of the robot at t2 seen from t1 (Kuemmerle et al. 2009). Comments, short lines and
    lines that are not numbers (headers) are ignored; a line whose numbers are NaN or infinite
    is an error naming the line, and so is a file without any relation."""
    path = Path(path)
    text = read_text_file(path, "relations file")
    stamps, poses = [], []
    for number, line in enumerate(text.splitlines(), 1):
        tok = line.split()
        if len(tok) < 8 or tok[0].startswith("#"):
            continue
        try:
            values = [float(v) for v in tok[:8]]
        except ValueError:
            continue
        if not all(math.isfinite(v) for v in values):
            raise FleetslamError(
                f"{path}: line {number} has a NaN or infinite value ({' '.join(tok[:8])}); "
                "fix or delete that relation"
            )
        poses.append([values[2], values[3], values[7]])
        stamps.append((tok[0], tok[1]))
    if not stamps:
        raise FleetslamError(f"{path}: no relation lines 't1 t2 x y z roll pitch yaw'")
    return Relations(stamps, np.array(poses, float), str(path))


@dataclass
class RelationsScore:
    """Relations metric: number of relations used, translational error mean/std (m),
    rotational error mean/std (deg), and the per-relation errors."""

    used: int
    trans_mean: float
    trans_std: float
    rot_mean_deg: float
    rot_std_deg: float
    trans_errors: np.ndarray
    rot_errors_deg: np.ndarray


def _ms(text: str) -> int:
    return int(round(float(text) * 1000.0))


def relations_error(stamps, poses, relations: Relations) -> RelationsScore:
    """The metric of Kuemmerle et al., "On measuring the accuracy of SLAM algorithms", Auton.
    Robots 27(4), 2009, sec. 3: for each relation whose both timestamps are trajectory stamps
    (matched to the millisecond), error = inv(expected) * inv(P1) * P2; returns mean +- std of
    |translation| (m) and |rotation| (deg). ``stamps`` may be floats or the log's texts.
    Raises FleetslamError when no relation joins two of the stamps (a mean of nothing is not a
    score: the relations belong to another log, or too few scans were used)."""
    keys = {}
    for i, t in enumerate(stamps):
        keys.setdefault(_ms(t if isinstance(t, str) else repr(float(t))), i)
    poses = np.asarray(poses, float).reshape(-1, 3)
    te, re = [], []
    for (t1, t2), expected in zip(relations.stamps, relations.poses, strict=True):
        i, j = keys.get(_ms(t1)), keys.get(_ms(t2))
        if i is None or j is None:
            continue
        e = se2.compose(se2.inverse(expected), se2.relative(poses[i], poses[j]))
        te.append(np.hypot(e[0], e[1]))
        re.append(abs(np.rad2deg(se2.wrap_angle(e[2]))))
    te, re = np.array(te), np.array(re)
    if len(te) == 0:
        raise FleetslamError(
            f"no relation of {relations.source} matches a scan of the log "
            f"({len(relations.stamps)} relations, {len(keys)} scan stamps): is it the relations "
            "file of this log?"
        )
    return RelationsScore(
        len(te), float(te.mean()), float(te.std()), float(re.mean()), float(re.std()), te, re
    )


def map_iou(
    grid: OccupancyMap,
    truth_occupied: np.ndarray,
    truth_resolution: float,
    truth_origin=(0.0, 0.0, 0.0),
    map_to_world=(0.0, 0.0, 0.0),
    tolerance_cells: int = 0,
) -> float:
    """Occupied-cell agreement (intersection over union) between ``grid`` (map frame) and a
    ground-truth bool raster (row 0 = top) with its resolution (m/cell) and origin (world
    frame); ``map_to_world`` is the SE2 pose of the map frame in the world. The truth is
    resampled (nearest) onto the grid's cells; ``tolerance_cells`` dilates each side by that
    many cells before counting its hits on the other (0 = exact cell agreement)."""
    truth = OccupancyMap(
        np.asarray(truth_occupied, bool).astype(np.float32), truth_resolution, tuple(truth_origin)
    )
    h, w = grid.shape
    rows, cols = np.mgrid[0:h, 0:w]
    centres = grid.cell_to_world(rows.ravel(), cols.ravel())
    world = se2.transform_points(np.asarray(map_to_world, float), centres)
    tr, tc = truth.world_to_cell(world)
    inside = truth.contains(tr, tc)
    gt = np.zeros(h * w, bool)
    gt[inside] = truth.probability[tr[inside], tc[inside]] > 0.5
    gt = gt.reshape(h, w)
    est = grid.occupied
    if tolerance_cells > 0:
        import cv2

        k = np.ones((2 * tolerance_cells + 1,) * 2, np.uint8)
        gt_d = cv2.dilate(gt.astype(np.uint8), k).astype(bool)
        est_d = cv2.dilate(est.astype(np.uint8), k).astype(bool)
        inter = 0.5 * ((est & gt_d).sum() + (gt & est_d).sum())
        union = est.sum() + gt.sum() - inter
    else:
        inter = (est & gt).sum()
        union = (est | gt).sum()
    return float(inter / union) if union else float("nan")


MAP_TOLERANCE_CELLS = 1  # a wall on a cell border may land in either neighbour


def trajectory_errors(estimate, truth) -> tuple[float, float]:
    """(ATE RMSE, RPE) in metres of estimated poses (N, 3) against true poses in the same frame:
    the two trajectory scores every run, dataset and sweep reports."""
    return ate_rmse(estimate, truth), rpe(estimate, truth)[0]


def map_score(grid: OccupancyMap, truth_occupied, truth_origin, map_to_world) -> float:
    """Occupied-cell IoU of ``grid`` against a ground-truth raster at the grid's resolution
    (lower-left corner ``truth_origin`` (x, y) m, world frame), with the map frame placed in the
    world by ``map_to_world`` (x, y, theta), allowing MAP_TOLERANCE_CELLS of offset: the map
    score every run, dataset and merge reports."""
    origin = (float(truth_origin[0]), float(truth_origin[1]), 0.0)
    return map_iou(grid, truth_occupied, grid.resolution, origin, map_to_world,
                   tolerance_cells=MAP_TOLERANCE_CELLS)  # fmt: skip
