"""Pose-graph back end: nodes are key scans, edges are front-end matches and verified loop closures.

One step method, ``SlamBackend.add_node``: add the sequential edge, every so often look for loop
closures (older nodes near the current estimate, a wide-window match of the new scan against a
submap rendered from the scans around the candidate), verify them, and re-optimise the graph.
Three objects with one job each do the work: ``LoopDetector`` (candidates and the match, with
its ``SubmapCache``), ``ClosureVerifier`` (the edge's information, confirmation of large
corrections, the residual test) and ``PoseGraph`` (``slam.pose_graph``: edges and optimisation).

The steps follow the loop-closure paper's pipeline (Corso & Zakhor, "Indoor Localization
Algorithms for an Ambulatory Human Operated 3D Mobile Mapping System", Remote Sensing 2013):
loop-closure extraction (Sec. 2.4; here by proximity in the current estimate, the radius and
search window growing with the drift expected between the two nodes, the shortest path between
them through the graph, and at most ``max_candidates`` matches per attempt), a transform
estimate robust to large initial error (Sec. 2.5; here Cartographer's branch-and-bound matcher,
Hess et al. ICRA 2016 Sec. V, instead of their genetic matcher), verification before a closure
enters the graph (Sec. 2.6; here a score threshold, a distinctiveness test against the best
alternative pose, a second consistent closure for large corrections, and a residual test after
optimisation), then graph optimisation (gtsam iSAM2, incremental, or Levenberg-Marquardt over
all nodes; a robust kernel on the loop edges).

Frames: node poses are (x, y, theta) of the robot in the map frame. The pose handed to
``add_node`` is taken to be in the frame of the latest ``poses()``: after ``changed`` the caller
re-renders its map from ``poses()`` and continues tracking from ``poses()[-1]``. Submaps are
rendered, cached and matched in the frame of their candidate node.
"""

from __future__ import annotations

import difflib
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

import numpy as np

from fleetslam.slam import se2
from fleetslam.slam.correlative import floor_covariance
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.loop_matcher import (
    LoopMatch,
    PreparedGrid,
    WideWindowMatcher,
    render_submap,
)
from fleetslam.slam.pose_graph import (
    ROBUST_KERNELS,
    GraphSettings,
    LoopClosure,
    PoseGraph,
    residual_ok,
    sane_information,
)

__all__ = ["ROBUST_KERNELS", "LoopClosure", "SlamBackend", "make_backend", "resolve_backend"]


@dataclass(frozen=True)
class DetectionSettings:
    """Loop detection (metres, radians). ``resolution`` (m/cell; None: the robot's own grid cell
    1/r, which ``make_grid_slam`` fills in, and ``SUBMAP_RESOLUTION`` for a back end used on its
    own) and ``likelihood_sigma`` (m; None: one cell) of the submap likelihood grids;
    ``loop_min_travel`` path length that must separate the two nodes; ``attempt_travel`` path
    length between two detection attempts (amortises the cost); ``max_candidates`` the budget:
    at most this many wide-window matches per attempt, nearest first, at most one per submap
    window; ``submap_half_window`` nodes each side of the candidate rendered into its submap.

    The drift is the expected error (m, a rough one-sigma) of a candidate's pose relative to
    the new node: ``drift_rate`` m per m of path. ``drift_model`` "graph" (default) takes the
    shortest path between the two nodes through the graph (sequential edges count their
    travel, loop edges ``loop_sigma_xy / drift_rate``), so a candidate the robot closed against
    recently, directly or through other closures, has a small drift; "travel" (before issue 13)
    the travel since the last accepted closure anywhere. A candidate must lie within
    ``loop_radius`` + its drift of the new node (current estimate) and, the information a
    closure can bring, have a drift of at least ``min_gain``.

    ``search_xy``/``search_theta`` the wide-window search, grown by ``window_drifts`` times
    the drift (up to ``max_search_xy``; the angular window by ``drift_theta_per_m`` rad per m
    of that growth); ``min_score``/``max_ambiguity`` the matcher's acceptance thresholds;
    ``max_step_range`` (m) the range whose point moves one cell per angular step,
    ``score_floor`` and ``runner_up_fraction`` the matcher's early exits
    (``WideWindowMatcher``); ``cache_megabytes`` the memory of cached submap grids (least
    recently used dropped first), a cached grid being re-rendered once a node of its window has
    moved, relative to the candidate, by more than ``cache_tolerance`` cells at the reach of
    its scan."""

    resolution: float | None = None
    likelihood_sigma: float | None = None
    loop_radius: float = 3.0
    loop_min_travel: float = 5.0
    attempt_travel: float = 1.0
    max_candidates: int = 1
    submap_half_window: int = 8
    drift_model: str = "graph"
    min_gain: float = 0.1
    search_xy: float = 1.0
    search_theta: float = 0.3
    drift_rate: float = 0.05
    drift_theta_per_m: float = 0.3
    # one drift, not two: a window of 2 drifts (issue 13 to session 9) found the aisle next to
    # the true one in warehouse_6qcars (qcar3, r = 10: a closure 3 m off at a 1.6 m drift, ATE
    # 2.4 m on 5 of 6 seeds, 0.08-0.14 m with 1); Intel 910, the Intel and fr079 bags and the
    # simulated drives (seeds 0, 1) level or better with 1 (benchmarks/slam.py). A robot drifting
    # faster than ``drift_rate`` needs its own rate: the window is one drift wide
    window_drifts: float = 1.0
    max_search_xy: float = 5.0
    min_score: float = 0.55
    max_ambiguity: float = 0.9
    max_step_range: float = 10.0
    score_floor: float = 0.8
    runner_up_fraction: float = 0.8
    cache_megabytes: float = 64.0
    cache_tolerance: float = 0.5

    def __post_init__(self):
        if self.drift_model not in DRIFT_MODELS:
            raise FleetslamError(
                f"unknown drift_model {self.drift_model!r}: use one of {list(DRIFT_MODELS)}"
            )


DRIFT_MODELS = ("graph", "travel")

# The back end before issue 13: batch solver, detection settings (selectable for benchmarks).
LEGACY_OPTIONS = {
    "solver": "batch",
    "kernel_width": 1.0,
    "drift_model": "travel",
    "min_gain": 0.0,
    "max_candidates": 2,
    "search_xy": 2.0,
    "search_theta": 0.7,
    "window_drifts": 1.0,
    "max_step_range": 10.0,
    "score_floor": 0.0,
    "runner_up_fraction": 0.5,
}


@dataclass(frozen=True)
class VerificationSettings:
    """Closure verification (metres, radians). ``loop_sigma_xy``/``loop_sigma_theta`` the
    smallest standard deviations a closure edge may claim (its covariance comes from the match,
    or with ``match_covariance`` False is fixed at these sigmas); ``max_residual_xy`` /
    ``max_residual_theta`` the largest residual an accepted closure may keep after optimisation;
    ``agree_xy``/``agree_theta`` the residual below which a closure is kept without
    re-optimising; a closure that would move the graph by more than ``confirm_xy`` /
    ``confirm_theta`` is held until another closure (found within ``pending_travel`` m of
    travel) predicts the same pose within ``confirm_tolerance_xy`` (+ the detector's
    ``drift_rate`` times the span) / ``confirm_tolerance_theta``.

    ``confirm_drifts`` (k) lets the hold follow the candidate's drift d (the detector's
    expected error between the two nodes) and the match's distinctiveness (distinct: the
    matcher's runner-up search found no rival pose, ``LoopDetector.rival_threshold``):
    a distinct match is held only beyond ``confirm_xy`` + k d (a correction the drift
    explains, from a match with nothing like it in its window, is what a closure is for); an
    ambiguous one is held beyond ``confirm_xy`` as before, and dropped if its correction also
    exceeds k d (the drift says the truth lies near the estimate, the rival says the place
    repeats: the far pose is an alias, and two such matches of one place alias alike and
    would confirm each other). Positions only; the angular hold stays ``confirm_theta``.
    0: the fixed ``confirm_xy``, nothing dropped."""

    loop_sigma_xy: float = 0.01
    loop_sigma_theta: float = 0.002
    match_covariance: bool = True
    max_residual_xy: float = 0.3
    max_residual_theta: float = 0.1
    agree_xy: float = 0.03
    agree_theta: float = 0.01
    confirm_xy: float = 0.5
    confirm_theta: float = 0.15
    confirm_tolerance_xy: float = 0.3
    confirm_tolerance_theta: float = 0.1
    pending_travel: float = 15.0
    # off (0) by default: the full accuracy table with 1.0 (issue 23, 2026-12-25) had
    # real-fr079-carmen 0.0606 -> 0.0410 m (the last closure, 3607 -> 2836, a distinct match
    # 0.55 m off at a 2.2 m drift, was held and the log ended: its last 21 s 0.4 m off),
    # real-intel-bag 0.0238 -> 0.0226 m, sim-warehouse-qcar3-r10-wd2 2.43 -> 0.59 m (5 of 6
    # seeds), the sim rows unchanged, but truth-aces-none 0.093 -> 0.153 m (another path: an
    # ambiguous closure 0.16 m off, below confirm_xy, enters as it would by default), aces
    # walk / slip and fr079 scale / heading 13-27 % worse, aces heading 20 % better
    confirm_drifts: float = 0.0


# Submap cells of a back end not told the robot's r. Following r (rather than 0.05 m whatever
# r is) was measured on the benchmarks/slam.py drives (160 s, seeds 0 and 1, office and loop,
# r = 10 and 25): ATE 0.0588 -> 0.0495 m and map IoU 0.767 -> 0.784 on average, better in 6 of
# the 8 runs (worse: r = 10 office seed 0, 0.069 -> 0.102 m; r = 25 office seed 1, 0.028 ->
# 0.036 m). At r = 20 the two are the same number, so the Intel result is unchanged.
SUBMAP_RESOLUTION = 0.05

_SETTINGS = (DetectionSettings, VerificationSettings, GraphSettings)
OPTION_NAMES = [f.name for cls in _SETTINGS for f in fields(cls)]


@dataclass
class BackendStats:
    """Counters for reports: wide-window matches tried, matches that passed the matcher,
    closures then rejected by the residual test, closures accepted without re-optimising
    (they already agreed with the estimate), large corrections put on hold and later confirmed
    by a second closure, ambiguous ones beyond the drift dropped (``confirm_drifts``),
    optimisations run, and the seconds spent matching and optimising."""

    attempts: int = 0
    matched: int = 0
    rejected_by_residual: int = 0
    agreed: int = 0
    pending: int = 0
    confirmed: int = 0
    dropped: int = 0
    optimisations: int = 0
    match_seconds: float = 0.0
    optimise_seconds: float = 0.0


@dataclass
class _Submap:
    """A cached submap: its window ``nodes``, their poses (K, 3) in the frame of the centre node
    when it was rendered, the ``reach`` (m) of their farthest point, and the prepared grid (in
    the centre node's frame)."""

    nodes: tuple[int, int]
    local: np.ndarray
    reach: float
    prepared: PreparedGrid


class SubmapCache:
    """Likelihood grids of submaps (with their max-grid pyramids), one per centre node, in the
    centre's own frame: an optimisation that moves the whole window rigidly leaves its grid
    valid; one that bends the window (a node moved, relative to the centre, by more than
    ``tolerance`` m at the reach of its scan) has it re-rendered. Least recently used grids are
    dropped beyond ``max_bytes``."""

    def __init__(self, matcher: WideWindowMatcher, resolution, sigma, tolerance, max_bytes):
        self.matcher, self.resolution, self.sigma = matcher, resolution, sigma
        self.tolerance, self.max_bytes = tolerance, max_bytes
        self._grids: OrderedDict[int, _Submap] = OrderedDict()
        self.hits = self.renders = self.stale = 0  # counters for reports

    def get(self, centre: int, nodes: np.ndarray, poses: np.ndarray, scans) -> PreparedGrid:
        """The prepared grid of ``nodes`` (their ``scans``, robot frame) around ``centre`` at
        ``poses`` (N, 3) map frame, in the frame of ``poses[centre]``."""
        local = se2.relative(poses[centre], poses[nodes])
        key = (int(nodes[0]), int(nodes[-1]))
        entry = self._grids.get(centre)
        if entry is not None and entry.nodes == key:
            moved = se2.relative(entry.local, local)
            err = np.hypot(moved[:, 0], moved[:, 1]) + entry.reach * np.abs(moved[:, 2])
            if err.max() <= self.tolerance:
                self._grids.move_to_end(centre)
                self.hits += 1
                return entry.prepared
            self.stale += 1
        grid = render_submap(local, [scans[k] for k in nodes], self.resolution, self.sigma)
        reach = max((float(np.hypot(*scans[k].T).max()) for k in nodes if len(scans[k])), default=0)
        self._grids[centre] = _Submap(key, local, reach, self.matcher.prepare(grid))
        self._grids.move_to_end(centre)
        self.renders += 1
        while sum(e.prepared.nbytes for e in self._grids.values()) > self.max_bytes:
            if len(self._grids) == 1:
                break
            self._grids.popitem(last=False)
        return self._grids[centre].prepared


class LoopDetector:
    """Candidates for node i and the wide-window match against each one's submap (Corso &
    Zakhor 2013 Sec. 2.4-2.5). Poses (N, 3) map frame, travel (N,) m from node 0."""

    def __init__(self, settings: DetectionSettings = DetectionSettings()):
        self.settings = s = settings
        self.matcher = WideWindowMatcher(
            search_xy=s.search_xy,
            search_theta=s.search_theta,
            min_score=s.min_score,
            max_ambiguity=s.max_ambiguity,
            max_step_range=s.max_step_range,
            score_floor=s.score_floor,
            runner_up_fraction=s.runner_up_fraction,
        )
        self.cache = self._new_cache()
        self.last_attempt_travel = 0.0
        self.last_closure_node = 0

    @property
    def rival_threshold(self) -> float:
        """The ambiguity below which the matcher found no rival pose: its runner-up search
        looks for alternatives scoring at least runner_up_fraction * max_ambiguity of the best
        (``WideWindowMatcher.match``); below that a match reports ambiguity 0."""
        m = self.matcher
        return m.runner_up_fraction * m.max_ambiguity if m.max_ambiguity < 1.0 else 1.0

    def _new_cache(self) -> SubmapCache:
        s = self.settings
        res = SUBMAP_RESOLUTION if s.resolution is None else s.resolution
        tolerance = s.cache_tolerance * res
        return SubmapCache(
            self.matcher, res, s.likelihood_sigma, tolerance, s.cache_megabytes * 2**20
        )

    def follow_grid(self, settings: DetectionSettings) -> None:
        """New settings with a submap resolution (the cached grids are dropped)."""
        self.settings = settings
        self.cache = self._new_cache()

    def due(self, travel: float) -> bool:
        """Whether ``attempt_travel`` m have passed since the last attempt (then it starts)."""
        if travel - self.last_attempt_travel < self.settings.attempt_travel:
            return False
        self.last_attempt_travel = travel
        return True

    def drift(self, travel: np.ndarray, i: int) -> float:
        """The "travel" drift model: position uncertainty (m) grown since the last accepted
        closure (or the start), ``drift_rate`` m per m travelled (our addition; a crude
        stand-in for the marginal covariance of the graph)."""
        return self.settings.drift_rate * (travel[i] - travel[self.last_closure_node])

    def _far(self, travel: np.ndarray, i: int) -> np.ndarray:
        """Nodes at least ``loop_min_travel`` m of travel before node i."""
        return np.flatnonzero(travel[:i] <= travel[i] - self.settings.loop_min_travel)

    def any_near(self, poses: np.ndarray, travel: np.ndarray, i: int) -> bool:
        """Whether any node could be a candidate of node i under the "graph" drift model:
        within ``loop_radius`` plus the largest drift it could have (the sequential path bounds
        the shortest one), so the shortest paths are computed only when worth it."""
        s, far = self.settings, self._far(travel, i)
        d = np.hypot(*(poses[far, :2] - poses[i, :2]).T)
        return bool(np.any(d <= s.loop_radius + s.drift_rate * (travel[i] - travel[far])))

    def candidates(
        self, poses: np.ndarray, travel: np.ndarray, i: int, path: np.ndarray | None = None
    ) -> list[tuple[int, float]]:
        """(node, drift m) pairs to match node i against: older nodes far along the path and
        close to node i in the current estimate (within ``loop_radius`` + their drift), with a
        drift of at least ``min_gain`` (a closure must be able to correct something), nearest
        first, at most one per submap window, at most ``max_candidates`` (Corso & Zakhor 2013
        Sec. 2.4). ``path`` (N,) m: the shortest path from node i through the graph to every
        node (``PoseGraph.path_lengths``), for the "graph" drift model. Nearest first because
        the nearest view overlaps most. Measured on the Intel log (relations error, mean of 8
        runs perturbed in the last digits): nearest first 0.0210 m; the largest drift first
        0.0229 m; submaps on every 4th node (more cache hits) 0.0227 m; a failed candidate
        held back for 3 m of travel 0.0225 m."""
        s = self.settings
        far = self._far(travel, i)
        if len(far) == 0 or s.max_candidates == 0:
            return []
        if s.drift_model == "graph":
            drift = s.drift_rate * path[far]
        else:
            drift = np.full(len(far), self.drift(travel, i))
        d = np.hypot(*(poses[far, :2] - poses[i, :2]).T)
        ok = (d <= s.loop_radius + drift) & (drift >= s.min_gain)
        chosen: list[tuple[int, float]] = []
        for k in np.flatnonzero(ok)[np.argsort(d[ok], kind="stable")]:
            if all(abs(far[k] - c) > 2 * s.submap_half_window for c, _ in chosen):
                chosen.append((int(far[k]), float(drift[k])))
            if len(chosen) == s.max_candidates:
                break
        return chosen

    def submap_nodes(self, travel: np.ndarray, i: int, j: int) -> np.ndarray:
        """Nodes around j (``submap_half_window`` each side) far enough along the path from i."""
        s = self.settings
        lo = max(0, j - s.submap_half_window)
        hi = min(i, j + s.submap_half_window + 1)
        nodes = np.arange(lo, hi)
        return nodes[travel[nodes] <= travel[i] - s.loop_min_travel]

    def match(
        self,
        poses,
        travel,
        scans: list[np.ndarray],
        i: int,
        j: int,
        drift: float,
        surfaces: list[np.ndarray] | None = None,
    ) -> LoopMatch:
        """Wide-window match of node i's scan (``scans[i]``, robot frame) against the submap
        around node j rendered from the nodes' ``surfaces`` (robot frame; default: their
        scans), the window grown by ``drift`` m; the returned pose (and covariance) is node
        i's in the map frame. The match runs in node j's frame, where its cached submap
        lives."""
        s = self.settings
        nodes = self.submap_nodes(travel, i, j)
        prepared = self.cache.get(j, nodes, poses, scans if surfaces is None else surfaces)
        grow = s.window_drifts * drift
        m = self.matcher.match(
            prepared,
            scans[i],
            se2.relative(poses[j], poses[i]),
            search_xy=min(self.matcher.search_xy + grow, s.max_search_xy),
            search_theta=min(self.matcher.search_theta + grow * s.drift_theta_per_m, np.pi),
        )
        rot = np.eye(3)
        rot[:2, :2] = se2.rotation(poses[j][2])
        return replace(m, pose=se2.compose(poses[j], m.pose), covariance=rot @ m.covariance @ rot.T)


class ClosureVerifier:
    """Turns passed matches into closures and decides which enter ``graph`` (Corso & Zakhor
    2013 Sec. 2.6): large corrections wait for a confirming second closure, and a closure is
    kept only if it agrees with the graph after optimisation. ``on_keep(closure)`` is told of
    every kept closure."""

    def __init__(self, settings, graph: PoseGraph, stats: BackendStats, drift_rate: float):
        self.settings = s = settings
        self.graph, self.stats, self.drift_rate = graph, stats, drift_rate
        self.loop_information = np.diag(
            [s.loop_sigma_xy**-2, s.loop_sigma_xy**-2, s.loop_sigma_theta**-2]
        )
        self.closures: list[LoopClosure] = []
        self.changed = False
        self.on_keep = lambda closure: None
        self._pending: list[LoopClosure] = []

    def closure(self, i: int, j: int, m: LoopMatch) -> LoopClosure:
        """The closure node j -> node i of a match of node i's scan near node j."""
        est = self.graph.estimate
        return LoopClosure(i, j, se2.relative(est[j], m.pose), m.score, self.information(j, m))

    def information(self, j: int, m: LoopMatch) -> np.ndarray:
        """Information of the closure edge (in node j's frame) from the match covariance (map
        frame), each direction's sigma floored at loop_sigma_xy / loop_sigma_theta."""
        s, cov = self.settings, m.covariance
        if not s.match_covariance or not np.all(np.isfinite(cov)):
            return self.loop_information.copy()
        # the edge measures pose_i in pose_j's frame: rotate the map-frame covariance into it,
        # and floor it there (the floor is per axis of that frame)
        rot = np.eye(3)
        rot[:2, :2] = se2.rotation(-self.graph.estimate[j][2])
        floor = (s.loop_sigma_xy, s.loop_sigma_xy, s.loop_sigma_theta)
        cov = floor_covariance(rot @ cov @ rot.T, floor, 1e-12)
        return sane_information(np.linalg.inv(cov), self.loop_information)

    def offer(
        self, closure: LoopClosure, travel_now: float, drift: float = 0.0, distinct: bool = False
    ) -> None:
        """A passed match's closure: verified at once, or, if it would move the graph by more
        than confirm_xy (+ confirm_drifts times the candidate's ``drift``, m, when the match
        was ``distinct``: no rival pose) / confirm_theta, held until a second, independent
        closure implies the same correction (then both are verified together)."""
        s, travel = self.settings, self.graph.travel
        hold_xy = s.confirm_xy + (s.confirm_drifts * drift if distinct else 0.0)
        if residual_ok(closure, self.graph.estimate, hold_xy, s.confirm_theta):
            self.verify([closure])
            return
        self._pending = [p for p in self._pending if travel_now - travel[p.i] <= s.pending_travel]
        if s.confirm_drifts > 0 and not distinct:
            if not residual_ok(closure, self.graph.estimate, s.confirm_drifts * drift, np.inf):
                self.stats.dropped += 1  # ambiguous and beyond the drift: an alias
                return
        partner = self._confirming(closure)
        if partner is None:
            self._pending.append(closure)
            self.stats.pending += 1
            return
        self._pending.remove(partner)
        self.stats.confirmed += 1
        self.verify([partner, closure])

    def _confirming(self, closure: LoopClosure) -> LoopClosure | None:
        """A pending closure that predicts the same pose for ``closure.i`` as ``closure``
        itself does (pairwise consistency, in the manner of group-consistency checks: two
        independent matches that imply one correction are unlikely to both be aliased)."""
        s, est, travel = self.settings, self.graph.estimate, self.graph.travel
        mine = se2.compose(est[closure.j], closure.relative_pose)
        for p in reversed(self._pending):
            if p.i == closure.i and p.j == closure.j:
                continue
            theirs = se2.compose(
                se2.compose(est[p.j], p.relative_pose), se2.relative(est[p.i], est[closure.i])
            )
            gap = se2.relative(mine, theirs)
            span = abs(travel[closure.i] - travel[p.i]) + abs(travel[closure.j] - travel[p.j])
            tol_xy = s.confirm_tolerance_xy + self.drift_rate * span
            if np.hypot(*gap[:2]) <= tol_xy and abs(gap[2]) <= s.confirm_tolerance_theta:
                return p
        return None

    def verify(self, closures: list[LoopClosure]) -> bool:
        """Keep ``closures`` (as one group) if they agree with the graph: at once if they already
        agree with the estimate within agree_xy / agree_theta (re-optimising would move
        nothing; the next optimisation includes them), else if every residual after optimising
        with them is at most max_residual_xy / max_residual_theta; then the estimate moves and
        ``changed`` is set. Returns whether they were kept."""
        s, graph = self.settings, self.graph
        edges = graph.loop_edges(closures)
        if all(residual_ok(c, graph.estimate, s.agree_xy, s.agree_theta) for c in closures):
            self.stats.agreed += len(closures)
            for e in edges:
                graph.keep(e)
            self._kept(closures)
            return True

        def small_residuals(poses: np.ndarray) -> bool:
            return all(
                residual_ok(c, poses, s.max_residual_xy, s.max_residual_theta) for c in closures
            )

        t0 = time.perf_counter()
        kept = graph.try_edges(edges, small_residuals)  # a rejected group is taken out again
        self.stats.optimisations += 1
        self.stats.optimise_seconds += time.perf_counter() - t0
        if not kept:
            self.stats.rejected_by_residual += len(closures)
            return False
        self._kept(closures)
        self.changed = True
        return True

    def _kept(self, closures) -> None:
        for c in closures:
            self.on_keep(c)
            self.closures.append(c)


class SlamBackend:
    """Pose graph with loop-closure detection, verification and robust optimisation.

    Settings come as the three dataclasses (``DetectionSettings``, ``VerificationSettings``,
    ``GraphSettings``) or as their fields by name (``SlamBackend(loop_radius=2.0)``, what
    ``make_backend`` passes); each field is also readable as an attribute of the back end."""

    def __init__(
        self,
        detection: DetectionSettings | None = None,
        verification: VerificationSettings | None = None,
        graph: GraphSettings | None = None,
        **options,
    ):
        d, v, g = backend_settings(options, detection, verification, graph)
        self.settings = {"detection": d, "verification": v, "graph": g}
        self.stats = BackendStats()
        self.graph = PoseGraph(g)
        self.detector = LoopDetector(d)
        self.verifier = ClosureVerifier(v, self.graph, self.stats, d.drift_rate)
        self.verifier.on_keep = self._closed
        self._stamps: list[float] = []
        self._points: list[np.ndarray] = []
        self._surfaces: list[np.ndarray] = []

    def follow_grid(self, cell_size: float) -> None:
        """Render submaps at the robot's grid cell ``cell_size`` (m, 1/r) unless the settings
        fix a resolution (called by the factory that builds the robot's SLAM)."""
        d = self.settings["detection"]
        if d.resolution is None:
            self.settings["detection"] = replace(d, resolution=cell_size)
            self.detector.follow_grid(self.settings["detection"])

    def __getattr__(self, name: str):
        # settings read as attributes (backend.loop_radius); only reached for missing names
        if name in OPTION_NAMES and "settings" in self.__dict__:
            for s in self.__dict__["settings"].values():
                if hasattr(s, name):
                    return getattr(s, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # ------------------------------------------------------------------ public
    def add_node(
        self,
        stamp: float,
        pose: np.ndarray,
        points: np.ndarray,
        information: np.ndarray,
        surface: np.ndarray | None = None,
    ) -> int:
        """Add a key scan: ``pose`` (x, y, theta) scan-matched in the map frame, ``points`` (N, 2)
        its returns in the robot frame (m), ``information`` 3x3 of the front-end match, and
        ``surface`` (M, 2, robot frame, m; default: ``points``) the points the submaps around
        it are rendered from (the returns with the surfaces between them filled in, so that a
        corridor's submap is as flat along the corridor as the corridor is). Returns the node
        index; may close loops and re-optimise (then sets ``changed``)."""
        pose = np.asarray(pose, float).reshape(3)
        pts = np.asarray(points, float).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        idx = len(self._stamps)
        self._stamps.append(float(stamp))
        self._points.append(pts)
        if surface is not None:  # float32: surfaces hold several times the returns' points
            surface = np.asarray(surface, np.float32).reshape(-1, 2)
            pts = surface[np.isfinite(surface).all(axis=1)]
        self._surfaces.append(pts)
        self.graph.add_node(pose, information)
        if idx > 0 and self.detector.due(self.graph.travel[-1]):
            self._detect_and_close(idx)
        return idx

    @property
    def changed(self) -> bool:
        """Set when closures moved the estimate; the caller clears it after re-rendering."""
        return self.verifier.changed

    @changed.setter
    def changed(self, value: bool) -> None:
        self.verifier.changed = value

    @property
    def loop_closures(self) -> list[LoopClosure]:
        """Accepted loop closures, in the order they were kept."""
        return self.verifier.closures

    @property
    def edges(self) -> list[tuple[int, int, str]]:
        """Graph edges (i, j, kind), kind 'odom' or 'loop'."""
        return self.graph.edges

    def poses(self) -> np.ndarray:
        """(N, 3) optimised node poses (x, y, theta) in the map frame."""
        return self.graph.estimate.copy()

    @property
    def stamps(self) -> np.ndarray:
        """(N,) node timestamps (s) as given to ``add_node``."""
        return np.asarray(self._stamps)

    def points(self, i: int) -> np.ndarray:
        """Scan points (N, 2) of node ``i`` in its robot frame (m)."""
        return self._points[i]

    def match_against(self, i: int, j: int, drift: float | None = None) -> LoopMatch:
        """Wide-window match of node i's scan against the submap around node j (current
        estimate), the window grown by ``drift`` m (default: the detector's drift for i);
        the returned pose is node i's in the map frame."""
        if drift is None:
            drift = self.detector.drift(self.graph.travel, i)
        g = self.graph
        return self.detector.match(g.estimate, g.travel, self._points, i, j, drift, self._surfaces)

    def add_loop_closure(self, closure: LoopClosure) -> bool:
        """Verify a closure against the graph and keep it if it agrees
        (``ClosureVerifier.verify``). Returns whether it was accepted."""
        return self.verifier.verify([closure])

    def add_loop_closures(self, closures: list[LoopClosure]) -> bool:
        """Verify closures as one group: all are kept only if every residual is small."""
        return self.verifier.verify(list(closures))

    def optimise(self, extra_closures: list[LoopClosure] = ()) -> np.ndarray:
        """Optimise the pose graph, with ``extra_closures`` added unverified, from the current
        estimate and return (N, 3) poses (map frame); the stored estimate is not changed."""
        self.stats.optimisations += 1
        return self.graph.optimise(self.graph.loop_edges(extra_closures))

    # ------------------------------------------------------------------ steps
    def _detect_and_close(self, i: int) -> None:
        g = self.graph
        travel_now = g.travel[i]
        path = None
        if self.detector.settings.drift_model == "graph":
            if not self.detector.any_near(g.estimate, g.travel, i):
                return  # the shortest paths are only worth computing for a candidate
            d = self.detector.settings
            loop_length = self.settings["verification"].loop_sigma_xy / d.drift_rate
            path = g.path_lengths(i, loop_length)
        # candidates from the estimate as it is now; each match sees closures kept before it
        for j, drift in self.detector.candidates(g.estimate, g.travel, i, path):
            self.stats.attempts += 1
            t0 = time.perf_counter()
            m = self.match_against(i, j, drift)
            self.stats.match_seconds += time.perf_counter() - t0
            if not m.passed:
                continue
            self.stats.matched += 1
            distinct = m.ambiguity < self.detector.rival_threshold
            self.verifier.offer(self.verifier.closure(i, j, m), travel_now, drift, distinct)

    def _closed(self, closure: LoopClosure) -> None:
        self.detector.last_closure_node = max(self.detector.last_closure_node, closure.i)


def backend_settings(
    options: Mapping,
    detection: DetectionSettings | None = None,
    verification: VerificationSettings | None = None,
    graph: GraphSettings | None = None,
) -> tuple[DetectionSettings, VerificationSettings, GraphSettings]:
    """The three settings objects from flat ``options`` (field names of any of them) laid over
    the given objects (or the defaults). Unknown names raise FleetslamError with a did-you-mean
    suggestion; a bad robust kernel raises it too."""
    for key in options:
        if key not in OPTION_NAMES:
            hint = difflib.get_close_matches(key, OPTION_NAMES, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise FleetslamError(f"unknown slam backend option {key!r}{extra}")
    out = []
    for cls, given in zip(_SETTINGS, (detection, verification, graph), strict=True):
        base = given if given is not None else cls()
        mine = {f.name: options[f.name] for f in fields(cls) if f.name in options}
        out.append(replace(base, **mine))
    return tuple(out)


def make_backend(config: Mapping | None = None, **overrides) -> SlamBackend:
    """Factory: a plain mapping of back-end settings by name (the fields of
    ``DetectionSettings``, ``VerificationSettings`` and ``GraphSettings``), plus keyword
    overrides, to a ``SlamBackend``. Unknown keys raise FleetslamError with a did-you-mean
    suggestion."""
    return SlamBackend(*backend_settings(dict(config or {}, **overrides)))


def resolve_backend(spec="graph", cell_size: float | None = None):
    """The back end a robot's SLAM is configured with: None or 'none' (no back end), 'graph'
    (the pose graph with its default settings), a mapping of settings (``make_backend``), or a
    ready object with the ``SlamBackend`` interface (returned as it is). A ``SlamBackend``
    without a submap resolution of its own follows ``cell_size`` (m, the robot's 1/r)."""
    if spec is None or (isinstance(spec, str) and spec == "none"):
        return None
    if isinstance(spec, str) and spec != "graph":
        raise FleetslamError(f"unknown slam back end {spec!r}: use 'graph' or 'none'")
    backend = spec
    if isinstance(spec, (str, Mapping)):  # 'graph' or settings
        backend = make_backend(spec if isinstance(spec, Mapping) else None)
    if isinstance(backend, SlamBackend) and cell_size is not None:
        backend.follow_grid(cell_size)
    return backend
