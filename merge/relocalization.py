"""Relocalization of a new robot in the global map (image-stitching map fusion paper, section
3.3): the robot builds a small local map with its own lidar; matching that map against the global
map (the pairwise method of section 3.1) gives the local map's transform into the global frame,
and so the robot's pose in the global frame."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from fleetslam.merge.graph import matching_options
from fleetslam.merge.methods import pair_method as lookup_pair_method
from fleetslam.merge.result import PairResult, Similarity2D
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.se2 import wrap_angle


@dataclass
class Relocalization:
    """The robot's ``pose`` (x, y, theta: metres, radians) in the global frame, or None when the
    match was rejected; ``pair`` is the match of the local map (b) against the global map (a)."""

    pose: np.ndarray | None
    pair: PairResult

    @property
    def accepted(self) -> bool:
        return self.pose is not None

    @property
    def reason(self) -> str | None:
        return self.pair.reason

    @property
    def transform(self) -> Similarity2D | None:
        """The local map's frame -> the global frame (None if rejected)."""
        return self.pair.transform if self.accepted else None


def pose_in_frame(transform: Similarity2D, pose) -> np.ndarray:
    """A pose (x, y, theta) of the source frame carried into the target frame by a similarity:
    its position mapped, its heading turned by the transform's rotation."""
    pose = np.asarray(pose, float)
    xy = transform.apply(pose[:2])[0]
    return np.array([xy[0], xy[1], float(wrap_angle(pose[2] + transform.theta))])


def relocalize(
    local: OccupancyMap,
    global_map: OccupancyMap,
    robot_pose=(0.0, 0.0, 0.0),
    pair_method: str | Callable = "feature",
    names: tuple[str, str] = ("global", "local"),
    rng: np.random.Generator | None = None,
    **options,
) -> Relocalization:
    """The pose in the global frame of a robot at ``robot_pose`` (x, y, theta in its local map's
    frame, e.g. its latest SLAM pose) from matching its ``local`` map against ``global_map``
    with ``pair_method`` (``options`` go to it; its verification decides acceptance). The
    feature method matches by brute force by default, as section 3.1 does (merge.graph)."""
    match = lookup_pair_method(pair_method) if isinstance(pair_method, str) else pair_method
    options = matching_options(pair_method, options)
    pair = match(global_map, local, name_a=names[0], name_b=names[1], rng=rng, **options)
    pair = replace(pair, a=names[0], b=names[1])
    if not pair.accepted or pair.transform is None:
        return Relocalization(None, pair)
    return Relocalization(pose_in_frame(pair.transform, robot_pose), pair)
