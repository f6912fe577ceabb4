"""The pose graph of the back end: key-scan nodes, sequential and loop edges, robust optimisation.

Nodes are robot poses (x m, y m, theta rad) in the map frame; an edge (i, j) measures pose_j in
the frame of pose_i with a 3x3 information matrix (x, y, theta). A robust kernel sits on the loop
edges (the graph optimisation of Corso & Zakhor, Remote Sensing 2013, Sec. 2.6; Hess et al. ICRA
2016 Sec. IV uses the same kind of sparse pose adjustment). Two solvers, ``GraphSettings.solver``:

* ``"isam2"`` (default): gtsam iSAM2 (Kaess et al., "iSAM2: Incremental smoothing and mapping
  using the Bayes tree", IJRR 2012). New nodes and edges are added to the Bayes tree as they
  come; a closure re-eliminates only the cliques between its two nodes and the root, and only
  variables that moved more than ``relinearize_threshold`` are relinearised.
* ``"batch"``: gtsam Levenberg-Marquardt over every node, from the current estimate, on every
  optimisation (the solver before issue 13; kept for the before/after benchmark).

A closure is tried as a transaction (``PoseGraph.try_edges``): the graph is optimised with it,
the caller's test sees the result, and a rejected closure is taken out again, leaving the graph
as if it had never been added.
"""

from __future__ import annotations

from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gtsam
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from fleetslam.slam import se2
from fleetslam.slam.correlative import clip_eigenvalues
from fleetslam.slam.errors import FleetslamError

ROBUST_KERNELS = {
    "cauchy": gtsam.noiseModel.mEstimator.Cauchy.Create,
    "huber": gtsam.noiseModel.mEstimator.Huber.Create,
    "dcs": gtsam.noiseModel.mEstimator.DCS.Create,
}
SOLVERS = ("isam2", "batch")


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
    """``solver`` "isam2" (incremental) or "batch" (Levenberg-Marquardt over all nodes);
    ``robust_kernel`` (cauchy, huber, dcs) and ``kernel_width`` (whitened units) on loop
    edges (2: the match covariances are calibrated so that a correct closure's squared
    Mahalanobis error has about the 3-dof chi-square median, i.e. it sits near 1.5 sigma,
    where a Cauchy kernel of width 2 keeps weight 0.64 and one of width 1 only 0.3; a closure
    30 sigma off keeps 0.004); ``odom_sigma_xy`` (m) / ``odom_sigma_theta`` (rad) replace
    unusable front-end information; ``max_iterations`` of each Levenberg-Marquardt pass
    (batch) or of iSAM2 updates per pass (isam2); ``relinearize_threshold`` (m and rad, one
    number for both: the largest component of a node's tangent-space change) above which
    iSAM2 relinearises a node."""

    solver: str = "isam2"
    robust_kernel: str = "cauchy"
    kernel_width: float = 2.0
    odom_sigma_xy: float = 0.05
    odom_sigma_theta: float = 0.02
    max_iterations: int = 50
    relinearize_threshold: float = 1e-3

    def __post_init__(self):
        if self.robust_kernel not in ROBUST_KERNELS:
            raise FleetslamError(
                f"unknown robust_kernel {self.robust_kernel!r}: use one of {sorted(ROBUST_KERNELS)}"
            )
        if self.solver not in SOLVERS:
            raise FleetslamError(f"unknown solver {self.solver!r}: use one of {list(SOLVERS)}")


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


def _prior(pose: np.ndarray):
    """Node 0 held where it is: the map frame is the first node's frame."""
    return gtsam.PriorFactorPose2(0, gtsam.Pose2(*pose), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6))


def _poses(values) -> np.ndarray:
    out = gtsam.utilities.extractPose2(values)
    out[:, 2] = se2.wrap_angle(out[:, 2])
    return out


class PoseGraph:
    """Nodes, edges and the current estimate (``estimate``, (N, 3) map frame). The estimate
    moves only when a transaction (``try_edges``) is accepted; ``optimise`` only looks."""

    def __init__(self, settings: GraphSettings = GraphSettings()):
        self.settings = s = settings
        self.odom_information = np.diag(
            [s.odom_sigma_xy**-2, s.odom_sigma_xy**-2, s.odom_sigma_theta**-2]
        )
        self.edges: list[tuple[int, int, str]] = []  # (i, j, kind) for reports
        self.estimate = np.zeros((0, 3))  # (N, 3) map frame
        self.travel = np.zeros(0)  # path length from node 0 (m), along the front-end poses
        self._edges: list[_Edge] = []
        # for path_lengths: the two nodes of every edge and the travel (m) of a sequential edge
        # (NaN for a loop), as typed arrays numpy reads without a copy
        self._ends_i, self._ends_j, self._odom_length = array("q"), array("q"), array("d")
        self._solver = _Isam2(s) if s.solver == "isam2" else _Batch(s)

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
        self._ends_i.append(idx - 1)
        self._ends_j.append(idx)
        self._odom_length.append(float(np.hypot(*rel[:2])))
        self.estimate = np.vstack([self.estimate, pose])
        self.travel = np.append(self.travel, self.travel[-1] + float(np.hypot(*rel[:2])))

    def loop_edges(self, closures) -> list[_Edge]:
        """Robust edges (j -> i) of ``closures``, not yet in the graph."""
        kernel = ROBUST_KERNELS[self.settings.robust_kernel](self.settings.kernel_width)
        return [_edge(c.j, c.i, c.relative_pose, c.information, "loop", kernel) for c in closures]

    def keep(self, edge: _Edge) -> None:
        """Add a verified loop edge to the graph without optimising (it already agrees with the
        estimate; the next optimisation includes it)."""
        self._add(edge)

    def _add(self, edge: _Edge) -> None:
        self._edges.append(edge)
        self.edges.append((edge.i, edge.j, "loop"))
        self._ends_i.append(edge.i)
        self._ends_j.append(edge.j)
        self._odom_length.append(np.nan)

    def try_edges(self, edges: Sequence[_Edge], accept: Callable[[np.ndarray], bool]) -> bool:
        """Optimise with the loop ``edges`` added; if ``accept(poses)`` (the (N, 3) result) the
        edges are kept and the estimate becomes the result, else they are taken out again and
        the graph is as it was. Returns whether they were kept."""
        edges = list(edges)
        result = self._solver.solve(self, edges)
        if accept(result):
            for e in edges:
                self._add(e)
            self.estimate = result
            return True
        self._solver.discard(self)
        return False

    def optimise(self, extra: Sequence[_Edge] = ()) -> np.ndarray:
        """(N, 3) poses optimised with the graph's edges plus ``extra``, from the estimate; the
        graph (edges, estimate) is left as it was."""
        seen = []

        def look(poses):
            seen.append(poses)
            return False

        self.try_edges(extra, look)
        return seen[0]

    def path_lengths(self, source: int, loop_length: float) -> np.ndarray:
        """(N,) length (m) of the shortest path from node ``source`` to every node through the
        graph: a sequential edge counts the travel between its nodes, a loop edge
        ``loop_length`` (> 0). Odometry error grows with the path, so this is a proxy for how
        uncertain each node's pose is relative to ``source``."""
        n = len(self.estimate)
        if not self._ends_i:
            return np.where(np.arange(n) == source, 0.0, np.inf)
        i, j = np.frombuffer(self._ends_i, np.int64), np.frombuffer(self._ends_j, np.int64)
        length = np.frombuffer(self._odom_length, np.float64).copy()
        length[np.isnan(length)] = loop_length
        # a stationary robot's sequential edges have zero travel; csgraph needs weights > 0
        length = np.maximum(length, 1e-9)
        # parallel edges (two closures of one pair, a closure beside a sequential edge): the
        # shortest counts, where the sparse matrix would add them up
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        order = np.lexsort((length, hi, lo))
        pair = lo[order] * n + hi[order]
        first = np.r_[True, pair[1:] != pair[:-1]]
        keep = order[first]
        graph = csr_matrix((length[keep], (lo[keep], hi[keep])), shape=(n, n))
        return dijkstra(graph, directed=False, indices=source)

    @property
    def committed(self) -> list[_Edge]:
        """The edges kept so far, sequential and loop, in the order they were added."""
        return self._edges


class _Batch:
    """Levenberg-Marquardt over every node from the estimate, on every optimisation."""

    def __init__(self, settings: GraphSettings):
        self.settings = settings

    def solve(self, graph: PoseGraph, extra: list[_Edge]) -> np.ndarray:
        """Two passes: loop edges Gaussian first, so a large drift correction is not stalled by
        the kernel's flat tails, then robust, so an outlier closure loses its pull."""
        edges = graph.committed + extra
        values = gtsam.Values()
        for k, p in enumerate(graph.estimate):
            values.insert(k, gtsam.Pose2(*p))
        prior = _prior(graph.estimate[0])
        for robust in (False, True):
            factors = gtsam.NonlinearFactorGraph()
            factors.add(prior)
            for e in edges:
                factors.add(e.robust_factor if robust else e.factor)
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(self.settings.max_iterations)
            values = gtsam.LevenbergMarquardtOptimizer(factors, values, params).optimize()
        return _poses(values)

    def discard(self, graph: PoseGraph) -> None:
        """Nothing to undo: every solve starts from the graph's committed edges."""


class _Isam2:
    """gtsam iSAM2 holding the committed edges; a tried closure goes in, and out if rejected.

    Settings and why:
    * ``relinearizeThreshold`` = ``relinearize_threshold`` (1e-3: 1 mm and 1 mrad, below the
      smallest loop sigmas, 0.01 m and 0.002 rad). Updates repeat until no node's change
      exceeds it, so it is also the convergence test. Replaying the closures of the Intel log
      through both solvers, the final iSAM2 estimate is within 0.7 mm of the batch one
      (kernel width 2; 0.03 mm at 1e-4 for twice the time). With the kernel at 1 sigma it was
      5.6 mm: Cauchy reweighting converges slowly when correct closures sit at 1-2 sigma, and
      the estimate stopped short of each correction (on the simulated office that cost ATE).
    * ``relinearizeSkip`` = 1: the graph is updated only when a closure is tried (new nodes wait
      for it), so every update may relinearise.
    * Gauss-Newton steps with wildfire threshold 0: every update back-substitutes the whole
      tree, so the estimate is exact for the current linearisation (a few microseconds a node);
      ``enablePartialRelinearizationCheck`` stays off (on, the Intel estimate ended 0.17 m from
      the batch one).
    * A tried closure enters with its Gaussian factor for one step and is then swapped for its
      robust one (``solve``), the batch solver's two passes in incremental form; committed loop
      edges stay robust.
    * A rejected closure is undone from the checkpoint: the Bayes tree is rebuilt from the
      committed edges, linearised at the committed estimate, so the graph is as if the closure
      had never been tried (removing its factor with ``removeFactorIndices`` would leave the
      nodes it pulled linearised at the rejected solution). Rejections are rare; the rebuild is
      one batch elimination.
    """

    def __init__(self, settings: GraphSettings):
        self.settings = settings
        self._isam = None
        self._n_nodes = 0  # nodes in the Bayes tree
        self._n_edges = 0  # committed edges in the Bayes tree
        self._tried: list[int] = []  # factor slots of the closure being tried

    def _params(self) -> gtsam.ISAM2Params:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.settings.relinearize_threshold)
        params.relinearizeSkip = 1
        params.setOptimizationParams(gtsam.ISAM2GaussNewtonParams(0.0))
        return params

    def _rebuild(self, graph: PoseGraph) -> None:
        self._isam = gtsam.ISAM2(self._params())
        self._n_nodes = self._n_edges = 0
        self._tried = []
        self._update(*self._pending(graph))

    def _pending(self, graph: PoseGraph) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """Committed nodes and edges not yet in the Bayes tree (initial values: the estimate)."""
        factors, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if self._n_nodes == 0 and len(graph.estimate):
            factors.add(_prior(graph.estimate[0]))
        for k in range(self._n_nodes, len(graph.estimate)):
            values.insert(k, gtsam.Pose2(*graph.estimate[k]))
        for e in graph.committed[self._n_edges :]:
            factors.add(e.robust_factor)  # robust for loops, the Gaussian factor for odometry
        self._n_nodes, self._n_edges = len(graph.estimate), len(graph.committed)
        return factors, values

    def _update(self, factors, values=None, remove=(), iterate=True) -> list[int]:
        """One iSAM2 update, then (``iterate``) further ones until no node needs relinearising;
        returns the factor slots of ``factors``."""
        result = self._isam.update(factors, values or gtsam.Values(), list(remove))
        slots = result.getNewFactorsIndices()
        for _ in range(self.settings.max_iterations if iterate else 0):
            if self._isam.update().getVariablesRelinearized() == 0:
                break
        return slots

    def solve(self, graph: PoseGraph, extra: list[_Edge]) -> np.ndarray:
        """The committed graph plus ``extra`` (tried) loop edges, optimised: the pending
        committed nodes and edges and the tried edges' Gaussian factors go in with one update
        (one Gauss-Newton step from the committed estimate, where the committed loop edges'
        robust weights are those of an estimate that agreed with them), then the Gaussian
        factors are swapped for the robust ones and updates repeat until converged. Iterating
        the Gaussian pass instead lets the committed loop edges, robust, give way to the tried
        one while it is still Gaussian: a wrong closure then bends the graph and passes the
        residual test (the batch solver's first pass has every loop edge Gaussian)."""
        if self._isam is None:
            self._rebuild(graph)
        factors, values = self._pending(graph)
        for e in extra:
            factors.add(e.factor)
        slots = self._update(factors, values, iterate=not extra)
        self._tried = slots[len(slots) - len(extra) :]
        if extra:
            robust = gtsam.NonlinearFactorGraph()
            for e in extra:
                robust.add(e.robust_factor)
            self._tried = self._update(robust, remove=self._tried)
        result = _poses(self._isam.calculateEstimate())
        # committed on acceptance: the tried edges then become graph edges already in the tree
        self._n_edges += len(extra)
        return result

    def discard(self, graph: PoseGraph) -> None:
        if self._tried:
            self._rebuild(graph)
