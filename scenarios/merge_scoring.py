"""Grading the central merger against the truth, which only a simulation knows.

A car's true transform from its map frame into the global (reference car's) frame is
inv(start_ref) * start_car: both map frames are the cars' start poses in the world. The merger
itself never sees this (``scenarios.merging``); the scores go to metrics.json and the recording.
"""

from __future__ import annotations

import numpy as np

from fleetslam.merge.evaluation import transform_error
from fleetslam.merge.result import Similarity2D
from fleetslam.scenarios.merging import MergeStage
from fleetslam.scenarios.robot import RobotRun
from fleetslam.slam import se2
from fleetslam.slam.evaluation import map_score

REFERENCE_REASON = "the reference map: the others are placed on it, so it has no index of its own"


def true_transform(reference: RobotRun, robot: RobotRun) -> Similarity2D:
    """The true metric transform from ``robot``'s map frame into ``reference``'s."""
    x, y, theta = se2.relative(reference.start_pose, robot.start_pose)
    return Similarity2D(float(x), float(y), float(theta), 1.0)


class MergeScoring:
    """Scores every merge result and relocalization of a MergeStage against the truth."""

    def __init__(self, merger: MergeStage):
        self.merger = merger
        self.scores: dict[str, dict] = {}
        self.relocalizations: dict[str, dict] = {}

    def score_merge(self, robots: dict[str, RobotRun]) -> dict[str, dict]:
        """Scores of the latest result's placements, by car: merged, reason, the acceptance
        index of the best accepted pair that placed it (null for the reference car, with the
        reason) and, when merged, its rotation (deg) and translation (m) errors."""
        result, reference = self.merger.result, self.merger.reference
        self.scores = {}
        for place in result.maps:
            robot = robots[place.name]
            pairs = [p for p in result.pairs if place.name in (p.a, p.b) and p.accepted]
            best = max(pairs, key=lambda p: p.confidence, default=None)
            score = {"merged": place.merged, "reason": place.reason}
            if place.name == result.reference:
                score.update(acceptance_index=None, acceptance_index_reason=REFERENCE_REASON)
            else:
                score["acceptance_index"] = None if best is None else best.acceptance_index
            if place.merged:
                grid = self.merger.inputs[place.name]
                err = transform_error(place.transform, true_transform(reference, robot), grid)
                score.update(
                    rotation_error_deg=err.rotation_deg, translation_error_m=err.translation_m
                )
            self.scores[place.name] = score
        return self.scores

    def score_relocalization(self, robot: RobotRun, found) -> dict:
        """The merger's relocalization entry of ``robot`` with its position (m) and rotation
        (deg) errors against the true pose at the scan it was made from."""
        out = dict(self.merger.relocalizations[robot.name])
        if found.accepted:
            _, _, truth = robot.slam_trajectory()
            to_global = se2.relative(self.merger.reference.start_pose, robot.start_pose)
            true_pose = se2.compose(to_global, truth[-1])
            out["position_error_m"] = float(np.hypot(*(found.pose[:2] - true_pose[:2])))
            out["rotation_error_deg"] = float(
                np.degrees(abs(se2.wrap_angle(found.pose[2] - true_pose[2])))
            )
        self.relocalizations[robot.name] = out
        return out

    def metrics(self, method: str, truth_raster=None) -> dict:
        """The ``merge`` entry of metrics.json: the merger's own figures, the scores and, with
        ``truth_raster(resolution)`` (the ground-truth raster and its origin), the global
        map's IoU (left out at checkpoints: it costs about a second)."""
        metrics = {
            **self.merger.metrics(method),
            "robots": self.scores,
            "relocalization": self.relocalizations,
        }
        merger = self.merger
        if truth_raster is not None and merger.result is not None:
            g = merger.result.global_map
            truth = truth_raster(g.resolution)
            metrics["global_map_iou"] = map_score(g, *truth, merger.reference.start_pose)
        return metrics
