"""Tiny plug-ins for the tests, loadable by name (``tests.plugin_examples:identity``), so a CLI
subprocess finds them too (an in-process ``register_merge`` is invisible to it).

``identity``: a merge method that claims every pair is already aligned (confidently wrong on a
rotated pair, and it never refuses one). ``OdometrySlam``: a SLAM method that trusts odometry
and maps nothing but the cells it drove through (free). ``broken`` and ``BrokenSlam``: a merge
and a SLAM method that raise.
"""

from __future__ import annotations

import numpy as np

from fleetslam.merge.result import PairEstimate, Similarity2D
from fleetslam.slam.occupancy_map import OccupancyMap


def identity(a, b, *, rng):
    """b's frame is a's frame, with full confidence."""
    return PairEstimate(Similarity2D(), 1.0)


def broken(a, b, *, rng):
    raise RuntimeError("this method is broken on purpose")


class OdometrySlam:
    """Odometry as the estimate, one scan every 1/T s; the map is the driven cells, free
    (map frame = odometry frame; metres, radians)."""

    def __init__(self, r: float, T: float):
        self.resolution, self.period = 1.0 / r, 1.0 / T
        self.stamps: list[float] = []
        self.poses: list[np.ndarray] = []

    def add_scan(self, stamp, scan, odometry) -> None:
        if not self.stamps or stamp - self.stamps[-1] >= 0.99 * self.period:
            self.stamps.append(float(stamp))
            self.poses.append(np.asarray(odometry, float))

    def map(self) -> OccupancyMap | None:
        if not self.poses:
            return None
        xy = np.array(self.poses)[:, :2]
        low = xy.min(0) - self.resolution
        w, h = np.ceil((xy.max(0) + self.resolution - low) / self.resolution).astype(int) + 1
        prob = np.full((h, w), np.nan, np.float32)
        col = ((xy[:, 0] - low[0]) / self.resolution).astype(int)
        row = h - 1 - ((xy[:, 1] - low[1]) / self.resolution).astype(int)
        prob[row, col] = 0.0
        return OccupancyMap(prob, self.resolution, (float(low[0]), float(low[1]), 0.0))

    def trajectory(self):
        return np.array(self.stamps), np.array(self.poses).reshape(-1, 3)


class BrokenSlam(OdometrySlam):
    """Fails after its fifth scan."""

    def add_scan(self, stamp, scan, odometry) -> None:
        if len(self.stamps) >= 5:
            raise ValueError("this SLAM is broken on purpose")
        super().add_scan(stamp, scan, odometry)
