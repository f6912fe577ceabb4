"""The pose graph of the back end: key-scan nodes, sequential and loop edges, robust optimisation.

Nodes are robot poses (x m, y m, theta rad) in the map frame; an edge (i, j) measures pose_j in
the frame of pose_i with a 3x3 information matrix (x, y, theta). Optimisation is gtsam
Levenberg-Marquardt, a robust kernel on the loop edges (the graph optimisation of Corso &
Zakhor, Remote Sensing 2013, Sec. 2.6; Hess et al. ICRA 2016 Sec. IV uses the same kind of
sparse pose adjustment).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from fleetslam.slam import se2
from fleetslam.slam.correlative import clip_eigenvalues
from fleetslam.slam.errors import FleetslamError

ROBUST_KERNELS = {
    "cauchy": gtsam.noiseModel.mEstimator.Cauchy.Create,
    "huber": gtsam.noiseModel.mEstimator.Huber.Create,
    "dcs": gtsam.noiseModel.mEstimator.DCS.Create,
}


@dataclass(frozen=True)
class LoopClosure:
    """An accepted loop closure: node ``i`` (newer) seen from node ``j`` (older);
    ``relative_pose`` is pose_i in the frame of pose_j (m, rad); ``score`` the match score in
    [0, 1]; ``information`` the 3x3 information matrix of the edge (x, y, theta)."""

    i: int
    j: int
    relative_pose: np.ndarray
    score: float
    information: np.ndarray


@dataclass(frozen=True)
class GraphSettings:
    """``robust_kernel`` (cauchy, huber, dcs) and ``kernel_width`` (whitened units) on loop
    edges; ``odom_sigma_xy`` (m) / ``odom_sigma_theta`` (rad) replace unusable front-end
    information; ``max_iterations`` of each Levenberg-Marquardt pass."""

    robust_kernel: str = "cauchy"
    kernel_width: float = 1.0
    odom_sigma_xy: float = 0.05
    odom_sigma_theta: float = 0.02
    max_iterations: int = 50

    def __post_init__(self):
        if self.robust_kernel not in ROBUST_KERNELS:
            raise FleetslamError(
                f"unknown robust_kernel {self.robust_kernel!r}: use one of {sorted(ROBUST_KERNELS)}"
            )


@dataclass
class _Edge:
    """A graph edge with its gtsam factors built once (Gaussian, and robust for loops)."""

    i: int
    j: int
    measured: np.ndarray  # pose_j in the frame of pose_i
    information: np.ndarray
    kind: str
    factor: object = None
    robust_factor: object = None


def _edge(i, j, measured, information, kind, kernel=None) -> _Edge:
    noise = gtsam.noiseModel.Gaussian.Information(information)
    pose = gtsam.Pose2(*measured)
    factor = gtsam.BetweenFactorPose2(i, j, pose, noise)
    robust = factor
    if kernel is not None:
        robust = gtsam.BetweenFactorPose2(i, j, pose, gtsam.noiseModel.Robust.Create(kernel, noise))
    return _Edge(i, j, np.asarray(measured, float), information, kind, factor, robust)


def sane_information(information, fallback: np.ndarray) -> np.ndarray:
    """Symmetric positive-definite 3x3 information, eigenvalues in [1e-6, 1e9]; the fallback if
    the input is unusable (wrong shape, not finite, no positive direction)."""
    info = np.asarray(information, float)
    if info.shape != (3, 3) or not np.all(np.isfinite(info)):
        return fallback.copy()
    info = 0.5 * (info + info.T)
    if np.linalg.eigh(info)[0].max() <= 0:
        return fallback.copy()
    return clip_eigenvalues(info, 1e-6, 1e9)


def residual_ok(closure: LoopClosure, poses: np.ndarray, max_xy: float, max_theta: float) -> bool:
    """Whether ``poses`` (N, 3) agree with the closure within ``max_xy`` m and ``max_theta``
    rad (the closure's measurement against the poses' relative pose)."""
    res = se2.relative(closure.relative_pose, se2.relative(poses[closure.j], poses[closure.i]))
    return bool(np.hypot(*res[:2]) <= max_xy and abs(res[2]) <= max_theta)


class PoseGraph:
    """Nodes, edges and the current estimate; ``optimise`` returns new poses without storing
    them (the closure verification decides whether they are kept, ``set_estimate``)."""

    def __init__(self, settings: GraphSettings = GraphSettings()):
        self.settings = settings
        s = settings
        self.odom_information = np.diag(
            [s.odom_sigma_xy**-2, s.odom_sigma_xy**-2, s.odom_sigma_theta**-2]
        )
        self.edges: list[tuple[int, int, str]] = []  # (i, j, kind) for reports
        self.estimate = np.zeros((0, 3))  # (N, 3) map frame
        self.travel = np.zeros(0)  # path length from node 0 (m), along the front-end poses
        self._edges: list[_Edge] = []

    def add_node(self, pose: np.ndarray, information) -> None:
        """Append a node at ``pose`` (map frame) tied to the previous one by the sequential edge
        with the front end's ``information`` (its fallback if unusable)."""
        if len(self.estimate) == 0:
            self.estimate = pose[None].copy()
            self.travel = np.zeros(1)
            return
        idx = len(self.estimate)
        rel = se2.relative(self.estimate[-1], pose)
        info = sane_information(information, self.odom_information)
        self._edges.append(_edge(idx - 1, idx, rel, info, "odom"))
        self.edges.append((idx - 1, idx, "odom"))
        self.estimate = np.vstack([self.estimate, pose])
        self.travel = np.append(self.travel, self.travel[-1] + float(np.hypot(*rel[:2])))

    def loop_edges(self, closures) -> list[_Edge]:
        """Robust edges (j -> i) of ``closures``, not yet in the graph."""
        kernel = ROBUST_KERNELS[self.settings.robust_kernel](self.settings.kernel_width)
        return [_edge(c.j, c.i, c.relative_pose, c.information, "loop", kernel) for c in closures]

    def keep(self, edge: _Edge) -> None:
        """Add a verified loop edge to the graph."""
        self._edges.append(edge)
        self.edges.append((edge.i, edge.j, "loop"))

    def optimise(self, extra: list[_Edge] = ()) -> np.ndarray:
        """(N, 3) poses optimised with the graph's edges plus ``extra``, from the estimate, in two
        Levenberg-Marquardt passes: loop edges Gaussian first, so a large drift correction is not
        stalled by the kernel's flat tails, then robust, so an outlier closure loses its pull."""
        edges = self._edges + list(extra)
        values = gtsam.Values()
        for k, p in enumerate(self.estimate):
            values.insert(k, gtsam.Pose2(*p))
        prior = gtsam.PriorFactorPose2(
            0, gtsam.Pose2(*self.estimate[0]), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)
        )
        for robust in (False, True):
            graph = gtsam.NonlinearFactorGraph()
            graph.add(prior)
            for e in edges:
                graph.add(e.robust_factor if robust else e.factor)
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(self.settings.max_iterations)
            values = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
        out = gtsam.utilities.extractPose2(values)
        out[:, 2] = se2.wrap_angle(out[:, 2])
        return out
