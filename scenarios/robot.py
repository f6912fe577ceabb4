"""One car in a run: its buffers of truth and odometry, and its SLAM (the per-robot consumer).

The simulator hands every lidar turn here; the car's SLAM sees only what a real robot would
(ranges, beam angles, odometry), and ground truth is kept beside it for scoring.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from fleetslam.scenarios.car_slam import CarSlam, ScanOffer, make_robot_slam
from fleetslam.scenarios.faults import CarFaults
from fleetslam.scenarios.schema import RobotSpec
from fleetslam.sim.world import SensorFrame
from fleetslam.slam import se2
from fleetslam.slam.evaluation import map_score, trajectory_errors
from fleetslam.slam.occupancy_map import OccupancyMap


@dataclass
class RobotRun:
    """A car's state in the run: truth (world frame) and odometry (its own frame) at the end
    of every lidar turn, and its SLAM, whose map frame is the car's start pose."""

    name: str
    start_pose: np.ndarray
    slam: CarSlam | None = None  # or its proxy, when it runs in a worker (car_workers)
    stamps: list = field(default_factory=list)
    truth: list = field(default_factory=list)
    odometry: list = field(default_factory=list)
    faults: CarFaults = field(default_factory=CarFaults)
    sent: list = field(default_factory=list)  # (t, map) as they reach the merger

    @classmethod
    def of(cls, spec: RobotSpec) -> RobotRun:
        """A car of the scenario at its start pose, with its SLAM and its faults."""
        start = np.array(spec.start, float)
        return cls(spec.name, start, make_robot_slam(spec), faults=CarFaults.of(spec))

    def observe(self, frame: SensorFrame) -> ScanOffer | None:
        """Buffer a turn; returns the scan its SLAM is to be offered (None without SLAM). A
        parked car (before it joins) is silent; during a dropout burst its scans have no
        returns."""
        stamp = frame.scan.stamp + frame.scan.scan_time  # the odometry pose is the turn's end
        if not self.faults.joined(stamp):
            return None
        self.stamps.append(stamp)
        self.truth.append(np.asarray(frame.true_pose, float))
        self.odometry.append(np.asarray(frame.odom_pose, float))
        ranges = self.faults.seen_ranges(stamp, frame.scan.ranges)
        if self.slam is None:
            return None
        scan = frame.scan if ranges is frame.scan.ranges else replace(frame.scan, ranges=ranges)
        return ScanOffer(self.name, stamp, scan, frame.odom_pose)

    def publish(self, t: float) -> None:
        """Send the current map towards the merger (lost when the link is down)."""
        grid = self.map()
        if grid is not None and self.faults.link_up(t):
            self.sent.append((t, grid))

    def received_map(self, t: float) -> OccupancyMap | None:
        """The newest map that has reached the merger by time ``t`` (maps take
        ``faults.map_delay`` s to arrive), or None."""
        arrived = [grid for sent_at, grid in self.sent if self.faults.arrived(sent_at, t)]
        # older maps can never be needed again
        self.sent = self.sent[max(len(arrived) - 1, 0) :]
        return arrived[-1] if arrived else None

    def truth_local(self) -> np.ndarray:
        """Ground truth (N, 3) in the car's own map frame (its start pose)."""
        return se2.relative(self.start_pose, np.array(self.truth).reshape(-1, 3))

    def to_world(self, poses) -> np.ndarray:
        """Poses in the car's map frame placed in the world by its (true) start pose."""
        return se2.compose(self.start_pose, np.asarray(poses, float).reshape(-1, 3))

    def latest_truth_local(self) -> np.ndarray:
        """The latest true pose in the car's own map frame."""
        return se2.relative(self.start_pose, self.truth[-1])

    def odometry_error(self) -> float:
        """Distance (m) between the latest odometry and truth."""
        if not self.odometry:
            return 0.0
        return float(np.linalg.norm(self.latest_truth_local()[:2] - self.odometry[-1][:2]))

    def slam_error(self) -> float:
        """Distance (m) between the latest SLAM estimate and truth."""
        if self.slam is None or not self.truth:
            return float("nan")
        return float(np.linalg.norm(self.latest_truth_local()[:2] - self.slam.pose[:2]))

    def slam_trajectory(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(stamps, estimated poses, true poses) at the scans SLAM used, map frame."""
        stamps, est = self.slam.trajectory()
        index = {s: i for i, s in enumerate(self.stamps)}
        truth = self.truth_local()[[index[s] for s in stamps]] if len(stamps) else est
        return stamps, est, truth

    def slam_metrics(self, truth_raster=None) -> dict:
        """The issue's per-robot SLAM metrics; ``truth_raster(resolution)`` gives the ground-
        truth occupancy (bool raster, origin) of the world at a resolution (m/cell). Without
        it the map is not scored (``map_iou`` absent: a checkpoint skips the costly part). A
        method whose ``map()`` gives None (allowed: no map) has ``map_shape`` and ``map_iou``
        null."""
        slam = self.slam
        _, est, truth = self.slam_trajectory()
        grid = slam.map()
        ate, rpe = trajectory_errors(est, truth)
        metrics = {
            "r": slam.r,
            "T": slam.T,
            "scans_used": slam.scans_used,
            "map_shape": None if grid is None else list(grid.shape),
            "slam_seconds": float(slam.seconds),
            "ate_rmse_m": ate,
            "rpe_m": rpe,
            "method": slam.method,
            "loop_closures": None if slam.loop_closures is None else len(slam.loop_closures),
        }
        if truth_raster is not None:
            metrics["map_iou"] = (
                None
                if grid is None
                else map_score(grid, *truth_raster(grid.resolution), self.start_pose)
            )
        return metrics

    def check_plugin_outputs(self) -> None:
        """Ask a plug-in SLAM (not the built-in) for its map and trajectory once more, as the
        run folder will: a failure there (PluginError) then ends the run as any other, with
        ``error`` in metrics.json, instead of cutting the folder's writing short."""
        slam = self.slam
        if slam is None or slam.timeout_s is None or slam.failure or not slam.scans_used:
            return
        slam.map()
        slam.trajectory()
        if slam.loop_closures is not None:
            len(slam.loop_closures)

    def map(self) -> OccupancyMap | None:
        """The car's current SLAM map (its own frame and resolution), or None."""
        if self.slam is None or self.slam.failure or self.slam.scans_used == 0:
            return None
        return self.slam.map()
