"""One robot's grid SLAM at resolution r (cells/m) and scan rate T (Hz): the front end.

``GridSlam.add_scan`` is the one step: gate by the scan rate T (Sunil et al., "Lidar-Based
Cooperative SLAM with Different Parameters", ICMERR 2022, sec. II: a scan is used when 1/T s
have passed since the last used one), predict the pose from odometry, match the scan against
the recent key scans (``slam.scan_matcher``), and, when the robot has moved enough, make it a
key scan: a node of the back end's pose graph and a scan in the log-odds grid. When the back end
moves the nodes (a loop closure), the grid is re-rendered from the optimised poses.

Frames: the map frame is the robot's odometry frame; the first used scan's pose is its odometry
pose. Poses are robot (base) poses; ``sensor_offset`` is the laser's pose in the robot frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from fleetslam.slam import se2
from fleetslam.slam.backend import resolve_backend
from fleetslam.slam.correlative import fuse_prior
from fleetslam.slam.grid import LogOddsGrid
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.scan_matcher import (
    CorrelativeScanMatcher,
    field_for_scan,
    surface_points,
    voxel_filter,
)


@dataclass
class KeyScan:
    """A key scan: ``endpoints`` (N, 2) of every beam and ``hit`` (N,) in the robot frame,
    ``points`` the voxel-filtered returns used for matching (robot frame), ``surface`` the
    returns with the surfaces between them filled in (robot frame; the matching reference,
    kept only while the key is among the recent ones, None after)."""

    stamp: float
    endpoints: np.ndarray
    hit: np.ndarray
    points: np.ndarray
    surface: np.ndarray | None = None


@dataclass
class UsedScan:
    """A used scan's pose as ``relative`` to key node ``anchor`` (or absolute if anchor < 0),
    so that it follows the node when the back end moves it."""

    stamp: float
    anchor: int
    relative: np.ndarray


@dataclass(frozen=True)
class _Prediction:
    """A step's prediction: robot ``pose`` (map frame), search window half widths
    ``search_xy`` (m) / ``search_theta`` (rad), the prior's diagonal ``prior_information``
    (1/m^2, 1/rad^2; None: no prior), and whether odometry ``jump``ed."""

    pose: np.ndarray
    search_xy: float
    search_theta: float
    prior_information: np.ndarray | None
    jump: bool


# information of the first node: the back end anchors node 0 and ignores it
_ANCHOR_INFORMATION = np.diag([1e6, 1e6, 1e6])

# A weak odometry error per step (sigma_xy m, k_xy m/m, sigma_theta rad, k_theta rad/rad) for
# ``odom_sigma``: a match that constrains the pose keeps it, the odometry decides only where the
# scan cannot (along a corridor). Opt-in with ``join_surfaces``: on the full Intel bag the two
# together raised the relations error from 0.027 to 0.49 m (issue 14 note).
ODOM_SIGMA = (0.05, 0.1, 0.02, 0.1)


@dataclass
class FrontEndStats:
    """Counters for reports: matches accepted/rejected, odometry jumps, scans without returns."""

    matched: int = 0
    rejected: int = 0
    forced: int = 0
    jumps: int = 0
    empty: int = 0
    still: int = 0
    match_seconds: list = field(default_factory=list)


class GridSlam:
    """Grid SLAM of one robot; see the module docstring. ``backend`` is an object with the
    ``SlamBackend`` interface (``add_node``, ``poses``, ``changed``, ``loop_closures``,
    ``edges``); without one the nodes form a sequential chain and are never optimised.

    Tracking constants (their defaults are the values the benchmarks were tuned with): an
    odometry step is a jump beyond ``max_speed`` (m/s) * dt + ``jump_margin_xy`` (m) or
    ``max_turn_rate`` (rad/s) * dt + ``jump_margin_theta`` (rad), dt taken as
    ``repeated_stamp_dt`` (s) when a log repeats a stamp; the search window grows by
    ``window_growth_xy`` m per m of travel, ``window_growth_theta`` rad per rad of turn and
    ``window_growth_theta_per_m`` rad per m; the likelihood field reaches
    ``field_margin_sigmas`` field sigmas beyond the window; ``odom_sigma`` (sigma_xy m,
    k_xy m/m, sigma_theta rad, k_theta rad/rad; None: matches alone) is the odometry's error
    per step, the heading sigma also growing by ``odom_theta_per_xy`` k_xy rad per m: each
    match is fused with the odometry's prediction by their informations (``fuse_prior``), so
    that along a corridor, where the scan says nothing, the pose and the key scan's edge follow
    the odometry; after ``max_rejections`` failed matches in a row the odometry is accepted
    with sigmas ``forced_sigma_xy`` (m) / ``forced_sigma_theta`` (rad). ``join_surfaces``
    matches against the recent key scans with the surfaces between their returns filled in
    (``surface_points``) rather than against their bare returns."""

    def __init__(
        self,
        r: float,
        T: float,
        sensor_offset=(0.0, 0.0, 0.0),
        max_range: float = 12.0,
        min_range: float = 0.05,
        backend=None,
        matcher: CorrelativeScanMatcher | None = None,
        match_resolution: float | None = None,
        field_sigma: float | None = None,
        local_scans: int = 15,
        min_travel: float = 0.1,
        min_rotation: float = np.deg2rad(5.0),
        min_score: float = 0.3,
        min_points: int = 20,
        max_rejections: int = 5,
        max_speed: float = 2.0,
        max_turn_rate: float = np.pi,
        jump_search_xy: float = 1.0,
        jump_search_theta: float = np.deg2rad(45.0),
        no_return_range: float | None = None,
        odom_sigma: tuple[float, float, float, float] | None = None,
        odom_theta_per_xy: float = 0.5,
        jump_margin_xy: float = 0.5,
        jump_margin_theta: float = 0.5,
        repeated_stamp_dt: float = 1.0,
        window_growth_xy: float = 0.2,
        window_growth_theta: float = 0.2,
        window_growth_theta_per_m: float = 0.05,
        field_margin_sigmas: float = 3.0,
        forced_sigma_xy: float = 0.1,
        forced_sigma_theta: float = np.deg2rad(5.0),
        join_surfaces: bool = False,
    ):
        if not r > 0:
            raise ValueError("r (cells per metre) must be > 0")
        if not T > 0:
            raise ValueError("T (scans per second) must be > 0")
        self.r, self.T = float(r), float(T)
        self.sensor_offset = np.asarray(sensor_offset, float)
        self.max_range, self.min_range = float(max_range), float(min_range)
        self.backend = backend
        self.matcher = matcher or CorrelativeScanMatcher()
        self.match_resolution = match_resolution or 1.0 / self.r
        self.field_sigma = field_sigma or self.match_resolution
        self.local_scans = local_scans
        self.min_travel, self.min_rotation = min_travel, min_rotation
        self.min_score, self.min_points = min_score, min_points
        self.max_rejections = max_rejections
        self.max_speed, self.max_turn_rate = max_speed, max_turn_rate
        self.jump_search_xy, self.jump_search_theta = jump_search_xy, jump_search_theta
        self.no_return_range = self.max_range if no_return_range is None else no_return_range
        self.odom_sigma = odom_sigma
        self.odom_theta_per_xy = odom_theta_per_xy
        self.jump_margin_xy, self.jump_margin_theta = jump_margin_xy, jump_margin_theta
        self.repeated_stamp_dt = repeated_stamp_dt
        self.window_growth_xy = window_growth_xy
        self.window_growth_theta = window_growth_theta
        self.window_growth_theta_per_m = window_growth_theta_per_m
        self.field_margin_sigmas = field_margin_sigmas
        self.forced_sigma_xy, self.forced_sigma_theta = forced_sigma_xy, forced_sigma_theta
        self.join_surfaces = join_surfaces
        self.grid = LogOddsGrid(1.0 / self.r)
        self.keys: list[KeyScan] = []
        self.node_poses = np.zeros((0, 3))
        self.used: list[UsedScan] = []
        self.stats = FrontEndStats()
        self.seconds = 0.0
        self._pose = None
        self._last_stamp = None
        self._last_odom = None
        self._rejections = 0
        self._reference = None
        self._grid_stale = False

    # --- the step -----------------------------------------------------------------------------
    def add_scan(
        self, stamp: float, ranges: np.ndarray, angles: np.ndarray, odom_pose: np.ndarray
    ) -> bool:
        """Offer one scan: ``ranges`` (N,) m (inf/nan = no return) at ``angles`` (N,) rad in the
        sensor frame, ``odom_pose`` (x, y, theta) the odometry pose at ``stamp`` s. Returns True
        when the scan is used (1/T s after the previous used one)."""
        # 1% slack: the papers' rates are rounded (T = 1.66 means every 6th scan of 10 Hz)
        if self._last_stamp is not None and stamp - self._last_stamp < 0.99 / self.T:
            return False
        t0 = time.perf_counter()
        odom = np.asarray(odom_pose, float)
        endpoints, hit = self._beams(np.asarray(ranges, float), np.asarray(angles, float))
        points = voxel_filter(endpoints[hit], self.match_resolution)
        dt = 0.0 if self._last_stamp is None else stamp - self._last_stamp
        self._last_stamp = stamp
        if self._pose is None:
            self._start(stamp, odom, endpoints, hit, points)
        else:
            self._track(stamp, odom, dt, endpoints, hit, points)
        self._last_odom = odom
        self.seconds += time.perf_counter() - t0
        return True

    def _start(self, stamp, odom, endpoints, hit, points) -> None:
        self._pose = odom.copy()
        if len(points) >= self.min_points:
            self._add_key(stamp, self._pose, endpoints, hit, points, _ANCHOR_INFORMATION.copy())
        else:
            self.stats.empty += 1
            self.used.append(UsedScan(stamp, -1, self._pose.copy()))

    def _track(self, stamp, odom, dt, endpoints, hit, points) -> None:
        """Predict, match, accept, and make a key scan when the robot has moved enough; a scan
        that does not become a key scan is recorded relative to the last node."""
        pred = self._predict(odom, dt)
        if len(points) < self.min_points:
            self.stats.empty += 1
            self._pose = pred.pose
            self._record(stamp)
            return
        if not self.keys:  # nothing seen yet: this scan starts the map where odometry says
            self._pose = pred.pose
            self._add_key(stamp, self._pose, endpoints, hit, points, _ANCHOR_INFORMATION.copy())
            return
        information = self._accept(self._match(pred, points), pred)
        if information is None or not self._moved_enough():
            self._record(stamp)
            return
        self._add_key(stamp, self._pose, endpoints, hit, points, information)

    def _predict(self, odom, dt) -> _Prediction:
        """The pose predicted from odometry, the search window around it (grown with the motion)
        and, with ``odom_sigma``, the prior's information. An odometry jump (faster than
        ``max_speed`` / ``max_turn_rate`` allow, plus the jump margins) is not motion: the
        prediction stays at the last estimate and the window is the wide jump window."""
        delta = se2.relative(self._last_odom, odom)
        dt = dt if dt > 0 else self.repeated_stamp_dt  # coarse stamps (CSAIL) repeat
        travel = np.hypot(delta[0], delta[1])
        if (
            travel > self.max_speed * dt + self.jump_margin_xy
            or abs(delta[2]) > self.max_turn_rate * dt + self.jump_margin_theta
        ):
            self.stats.jumps += 1
            return _Prediction(
                self._pose.copy(), self.jump_search_xy, self.jump_search_theta, None, True
            )
        sxy = self.matcher.search_xy + self.window_growth_xy * travel
        sth = (
            self.matcher.search_theta
            + self.window_growth_theta * abs(delta[2])
            + self.window_growth_theta_per_m * travel
        )
        prior_info = None
        if self.odom_sigma is not None:
            sxy0, kxy, sth0, kth = self.odom_sigma
            s_xy = sxy0 + kxy * travel
            s_th = sth0 + kth * abs(delta[2]) + self.odom_theta_per_xy * kxy * travel
            prior_info = np.array([s_xy**-2, s_xy**-2, s_th**-2])
        return _Prediction(se2.compose(self._pose, delta), sxy, sth, prior_info, False)

    def _match(self, pred: _Prediction, points):
        """Scan match against the recent key scans' likelihood field around the prediction."""
        t0 = time.perf_counter()
        field_ = field_for_scan(
            self._reference_points(),
            pred.pose,
            points,
            self.match_resolution,
            self.field_sigma,
            pred.search_xy + self.field_margin_sigmas * self.field_sigma,
        )
        result = self.matcher.match(field_, points, pred.pose, pred.search_xy, pred.search_theta)
        self.stats.match_seconds.append(time.perf_counter() - t0)
        return result

    def _accept(self, result, pred: _Prediction) -> np.ndarray | None:
        """Take a match scoring at least ``min_score``, fused with the odometry's prediction
        (the fused information returned); else never write it into the map: dead-reckon, and
        only after ``max_rejections`` failures in a row (a new area, not after a jump) accept
        the odometry with the weak ``forced_sigma_*`` information. None: not a key-scan
        candidate."""
        if result.score >= self.min_score:
            self.stats.matched += 1
            self._rejections = 0
            if pred.prior_information is None:
                self._pose = result.pose
                return result.information
            self._pose, information = fuse_prior(
                result.pose, result.information, pred.pose, np.diag(pred.prior_information)
            )
            return information
        self.stats.rejected += 1
        self._rejections += 1
        self._pose = pred.pose
        if self._rejections < self.max_rejections or pred.jump:
            return None
        self.stats.forced += 1
        self._rejections = 0
        sxy, sth = self.forced_sigma_xy, self.forced_sigma_theta
        return np.diag([1.0 / sxy**2, 1.0 / sxy**2, 1.0 / sth**2])

    def _moved_enough(self) -> bool:
        """A key scan needs ``min_travel`` m or ``min_rotation`` rad from the last node."""
        moved = se2.relative(self.node_poses[-1], self._pose)
        if np.hypot(moved[0], moved[1]) < self.min_travel and abs(moved[2]) < self.min_rotation:
            self.stats.still += 1
            return False
        return True

    # --- key scans, back end, map -------------------------------------------------------------
    def _add_key(self, stamp, pose, endpoints, hit, points, information) -> None:
        surface = points
        if self.join_surfaces:
            cell = 0.5 * self.match_resolution
            joined = surface_points(endpoints, hit, self.sensor_offset[:2], cell)
            surface = voxel_filter(joined, cell)
        self.keys.append(KeyScan(stamp, endpoints, hit, points, surface))
        if len(self.keys) > self.local_scans:  # only the recent keys make the reference
            self.keys[-1 - self.local_scans].surface = None
        if self.backend is not None:
            # the back end keeps every node's surface for its submaps: one point a cell
            outline = voxel_filter(surface, self.match_resolution) if self.join_surfaces else None
            self.backend.add_node(stamp, pose.copy(), points, information, surface=outline)
        self.node_poses = np.vstack([self.node_poses, pose[None]])
        self.used.append(UsedScan(stamp, len(self.keys) - 1, np.zeros(3)))
        self._reference = None
        if self.backend is not None and self.backend.changed:
            self.backend.changed = False
            self._apply_optimised(np.asarray(self.backend.poses(), float))
        elif not self._grid_stale:
            self._integrate(len(self.keys) - 1)

    def _apply_optimised(self, poses: np.ndarray) -> None:
        """Move every node to its optimised pose, carry the current estimate along with the
        last node, and re-render the grid."""
        last = se2.relative(self.node_poses[-1], self._pose)
        self.node_poses = poses.reshape(-1, 3).copy()
        self._pose = se2.compose(self.node_poses[-1], last)
        self._reference = None
        # matching uses the key scans' points, not the grid, so the re-render can wait until
        # someone asks for the map (several closures in a row then cost one re-render)
        self._grid_stale = True

    def _render(self) -> None:
        if self._grid_stale:
            self.grid.reset()
            for i in range(len(self.keys)):
                self._integrate(i)
            self._grid_stale = False

    def _integrate(self, i: int) -> None:
        key, pose = self.keys[i], self.node_poses[i]
        sensor = se2.compose(pose, self.sensor_offset)
        self.grid.integrate(sensor[:2], se2.transform_points(pose, key.endpoints), key.hit)

    def _record(self, stamp) -> None:
        anchor = len(self.keys) - 1
        rel = se2.relative(self.node_poses[anchor], self._pose) if anchor >= 0 else self._pose
        self.used.append(UsedScan(stamp, anchor, rel))

    def _reference_points(self) -> np.ndarray:
        """Surfaces (``KeyScan.surface``) of the last ``local_scans`` key scans in the map
        frame (Karto's running buffer), thinned to half a matching cell."""
        if self._reference is None:
            lo = max(0, len(self.keys) - self.local_scans)
            pts = [
                se2.transform_points(self.node_poses[i], self.keys[i].surface)
                for i in range(lo, len(self.keys))
            ]
            self._reference = voxel_filter(np.vstack(pts), 0.5 * self.match_resolution)
        return self._reference

    def _beams(self, ranges, angles) -> tuple[np.ndarray, np.ndarray]:
        """Beam endpoints (N, 2) in the robot frame and hit mask. A beam with no return (+inf, or
        at least max_range) ends at ``no_return_range`` and only clears space; NaN (a dropped
        beam), -inf (closer than the sensor's minimum) and returns under min_range say
        nothing and are dropped."""
        if ranges.shape != angles.shape:
            raise ValueError("ranges and angles must have the same shape")
        finite = np.isfinite(ranges)
        hit = finite & (ranges >= self.min_range) & (ranges < self.max_range)
        miss = (ranges == np.inf) | (finite & (ranges >= self.max_range))
        keep = hit | (miss & (self.no_return_range > 0))
        rr = np.where(hit, ranges, self.no_return_range)[keep]
        a = angles[keep] + self.sensor_offset[2]
        ox, oy = self.sensor_offset[0], self.sensor_offset[1]
        endpoints = np.stack([ox + rr * np.cos(a), oy + rr * np.sin(a)], -1)
        return endpoints, hit[keep]

    # --- outputs -----------------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        """Current robot pose estimate (x, y, theta) in the map frame (zeros before any scan)."""
        return np.zeros(3) if self._pose is None else self._pose.copy()

    @property
    def scans_used(self) -> int:
        """Ns: scans used (passed the scan-rate gate)."""
        return len(self.used)

    @property
    def key_scans(self) -> int:
        return len(self.keys)

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """(stamps (N,), poses (N, 3)) of the used scans, map frame, following optimised
        nodes."""
        stamps = np.array([u.stamp for u in self.used], float)
        anchors = np.array([u.anchor for u in self.used], int)
        poses = np.array([u.relative for u in self.used], float).reshape(-1, 3)
        anchored = anchors >= 0  # one vectorised compose: this runs for every recorded path
        poses[anchored] = se2.compose(self.node_poses[anchors[anchored]], poses[anchored])
        return stamps, poses

    def map(self) -> OccupancyMap:
        """The grid as an OccupancyMap at resolution 1/r, cropped to the observed cells
        (re-rendered from the optimised node poses if the back end moved them)."""
        t0 = time.perf_counter()
        self._render()
        self.seconds += time.perf_counter() - t0
        return self.grid.to_occupancy_map()

    def occupancy_matrix(self) -> np.ndarray:
        """The papers' M{r,T}: occupied 1, free 0, unknown -1 (row 0 = top)."""
        return self.map().occupancy_matrix()

    @property
    def loop_closures(self) -> list:
        """Accepted loop closures of the back end (empty without one)."""
        return list(getattr(self.backend, "loop_closures", []) or [])

    def pose_graph(self) -> tuple[np.ndarray, list]:
        """(node poses (N, 3) map frame, edges [(i, j, kind)]) with kind 'odom' or 'loop'."""
        if self.backend is not None:
            return self.node_poses.copy(), [tuple(e) for e in self.backend.edges]
        return self.node_poses.copy(), [(i - 1, i, "odom") for i in range(1, len(self.keys))]


def make_grid_slam(r: float, T: float, backend="graph", **opts) -> GridSlam:
    """GridSlam from plain configuration: r cells/m, T Hz, keyword options of GridSlam
    (``sensor_offset``, ``max_range``, ...), matcher options in ``matcher: {...}``. ``backend``
    is what ``slam.backend.resolve_backend`` takes: 'graph' (default settings), a dict of its
    settings, None / 'none' (front end alone), or a ready back-end object; the pose graph's
    submaps follow the robot's cell size 1/r unless its settings fix one."""
    matcher = CorrelativeScanMatcher(**(opts.pop("matcher", None) or {}))
    return GridSlam(r, T, backend=resolve_backend(backend, 1.0 / r), matcher=matcher, **opts)
