"""Dead reckoning as a fleetslam SLAM plugin: every scan drawn at the odometry pose, nothing
matched, nothing corrected. Its ATE is the odometry's drift, the lower bound any SLAM should beat.

The plugin protocol (see fleetslam's README, "Test your own algorithm"): a class built as
``cls(r, T, **options)`` with ``add_scan(stamp, scan, odometry)``, ``map()`` and ``trajectory()``.
Frames: the map frame is the car's odometry frame (its start pose); metres, radians, seconds.
"""

from __future__ import annotations

import numpy as np

from fleetslam import LaserScan, OccupancyMap


class DeadReckoning:
    """Scans at the odometry poses, on a grid of ``r`` cells per metre, ``T`` scans per second.

    ``sensor_offset`` (x, y, yaw) is the lidar's mount on the car (the testbed passes it);
    ``max_range`` (m) bounds the beams drawn.
    """

    def __init__(self, r: float, T: float, sensor_offset=(0.0, 0.0, 0.0), max_range: float = 12.0):
        self.resolution = 1.0 / float(r)
        self.period = 1.0 / float(T)
        self.mount = np.asarray(sensor_offset, float)
        self.max_range = float(max_range)
        self.stamps: list[float] = []
        self.poses: list[np.ndarray] = []
        self.hits: list[np.ndarray] = []  # scan end points, map frame (M, 2)
        self.free: list[np.ndarray] = []  # points sampled along the beams before their ends
        self._map: tuple[int, OccupancyMap] | None = None  # (scans in it, the map)

    def add_scan(self, stamp: float, scan: LaserScan, odometry) -> None:
        """Use the scan if 1/T s have passed since the last one used (1 % slack)."""
        if self.stamps and stamp - self.stamps[-1] < 0.99 * self.period:
            return
        pose = np.asarray(odometry, float)
        sensor = _compose(pose, self.mount)
        angles, ranges = scan.angles(), np.asarray(scan.ranges, float)
        ok = np.isfinite(ranges) & (ranges <= self.max_range)
        c, s = np.cos(sensor[2] + angles[ok]), np.sin(sensor[2] + angles[ok])
        r = ranges[ok]
        self.hits.append(np.stack([sensor[0] + r * c, sensor[1] + r * s], -1))
        # free space: a point per cell along each beam, short of its end by one cell
        steps = np.arange(0.0, r.max(initial=0.0), self.resolution)
        along = steps[None, :] < (r[:, None] - self.resolution)
        fx = sensor[0] + steps[None, :] * c[:, None]
        fy = sensor[1] + steps[None, :] * s[:, None]
        self.free.append(np.stack([fx[along], fy[along]], -1))
        self.stamps.append(float(stamp))
        self.poses.append(pose)

    def map(self) -> OccupancyMap | None:
        """Cells with more hits than free passes are occupied, the other seen cells free
        (rebuilt only when scans were added since the last call)."""
        if not self.hits:
            return None
        if self._map is None or self._map[0] != len(self.hits):
            self._map = (len(self.hits), self._build_map())
        return self._map[1]

    def _build_map(self) -> OccupancyMap:
        hits, free = np.vstack(self.hits), np.vstack(self.free)
        everything = np.vstack([hits, free, np.array(self.poses)[:, :2]])
        low = np.floor(everything.min(0) / self.resolution) * self.resolution - self.resolution
        high = everything.max(0) + self.resolution
        w, h = np.ceil((high - low) / self.resolution).astype(int)
        counts = np.zeros((2, h, w))
        for k, points in enumerate((hits, free)):
            col = ((points[:, 0] - low[0]) / self.resolution).astype(int)
            row = h - 1 - ((points[:, 1] - low[1]) / self.resolution).astype(int)
            np.add.at(counts[k], (row, col), 1.0)
        seen = counts.sum(0) > 0
        occupied = counts[0] > counts[1]
        probability = np.where(seen, np.where(occupied, 1.0, 0.0), np.nan)
        return OccupancyMap(probability, self.resolution, (float(low[0]), float(low[1]), 0.0))

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (N,) s and poses (N, 3) of the scans used, map frame."""
        return np.array(self.stamps), np.array(self.poses).reshape(-1, 3)


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]])
