"""Scan-to-map matching: correlative multi-resolution search refined to sub-cell accuracy.

The reference is a likelihood field built from the points of recent key scans (map frame):
each cell holds exp(-d^2 / 2 sigma^2), d the distance from the cell centre to the nearest
reference point (exact point positions, not cell-quantised). A scan's score at a pose is the
mean field value at its points, in [0, 1].

1. Correlative search (Olson, "Real-time correlative scan matching", ICRA 2009, sec. III-IV):
   every rotation of a window around the prior, every translation on the cell lattice, with
   the multi-resolution branch and bound of sec. IV-B, with the full pyramid of Hess et al.
   2016 sec. V-C/D: C_h[x] = max_{0<=e<2^h} F[x+e] bounds the score of a 2^h x 2^h block of
   translations, and blocks are split depth first, best child first, until no block can beat
   the best leaf.
2. Gauss-Newton on the bicubically interpolated field, as the Hector SLAM / Cartographer
   "Ceres" scan matchers do (Kohlbrecher et al. 2011 sec. IV; Hess et al. 2016 sec. IV-C),
   with a weak quadratic prior tying the result to the search optimum's neighbourhood.
3. Covariance from the Gauss-Newton normal matrix (residual variance times its inverse,
   inflated for correlated beams and floored), returned with its inverse as information.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from fleetslam.slam import correlative, se2


@dataclass
class LikelihoodField:
    """Field (H, W) float32 indexed [iy, ix]; cell (0, 0) has its lower-left corner at
    ``origin`` (x, y) in the map frame. ``pyramid`` (L+1, H, W): level h holds the forward
    sliding max over 2^h x 2^h cells, C_h[y, x] = max F[y..y+2^h-1, x..x+2^h-1] (level 0 = F)."""

    field: np.ndarray
    pyramid: np.ndarray
    origin: tuple[float, float]
    resolution: float


@dataclass
class MatchResult:
    """A scan match: robot ``pose`` (map frame), ``score`` (mean field value in [0, 1]),
    ``covariance`` / ``information`` 3x3 over (x m, y m, theta rad), and the search score."""

    pose: np.ndarray
    score: float
    covariance: np.ndarray
    information: np.ndarray
    search_score: float


@numba.njit(cache=True, nogil=True)
def _splat(field, px, py, res, x0, y0, sigma, radius):  # pragma: no cover - compiled
    """field = max(field, exp(-d^2 / 2 sigma^2)) around each point; the Gaussian is separable,
    so each point costs 2 (2 radius + 1) exponentials instead of (2 radius + 1)^2."""
    h, w = field.shape
    inv2s2 = 0.5 / (sigma * sigma)
    n = 2 * radius + 1
    gx = np.empty(n)
    gy = np.empty(n)
    for k in range(px.shape[0]):
        fx = (px[k] - x0) / res - 0.5
        fy = (py[k] - y0) / res - 0.5
        cx = int(np.floor(fx + 0.5))
        cy = int(np.floor(fy + 0.5))
        for a in range(n):
            dx = (cx - radius + a - fx) * res
            dy = (cy - radius + a - fy) * res
            gx[a] = np.exp(-dx * dx * inv2s2)
            gy[a] = np.exp(-dy * dy * inv2s2)
        for b in range(n):
            yy = cy - radius + b
            if yy < 0 or yy >= h:
                continue
            for a in range(n):
                xx = cx - radius + a
                if xx < 0 or xx >= w:
                    continue
                v = gx[a] * gy[b]
                if v > field[yy, xx]:
                    field[yy, xx] = v


def build_field(
    points, resolution: float, sigma: float, bounds, levels: int = 4
) -> LikelihoodField:
    """Likelihood field of reference ``points`` (N, 2, map frame, m) over ``bounds``
    (xmin, xmax, ymin, ymax) at ``resolution`` m/cell, Gaussian width ``sigma`` m, with the
    branch-and-bound pyramid of ``levels`` coarser levels (blocks of 2, 4, .. 2^levels cells)."""
    xmin, xmax, ymin, ymax = bounds
    x0 = np.floor(xmin / resolution) * resolution
    y0 = np.floor(ymin / resolution) * resolution
    w = int(np.ceil((xmax - x0) / resolution)) + 1
    h = int(np.ceil((ymax - y0) / resolution)) + 1
    field = np.zeros((h, w), np.float32)
    pts = np.asarray(points, float).reshape(-1, 2)
    radius = int(np.ceil(3.0 * sigma / resolution - 1e-9))
    _splat(field, pts[:, 0].copy(), pts[:, 1].copy(), resolution, x0, y0, sigma, radius)
    pyramid = correlative.sliding_max_pyramid(field, levels + 1)
    return LikelihoodField(field, pyramid, (float(x0), float(y0)), float(resolution))


def rotation_step(resolution: float, max_point_range: float) -> float:
    """Angular step (rad) that moves the furthest point by about one cell (Olson sec. IV-A;
    Hess et al. 2016 eq. 7); ranges under two cells are taken as two cells."""
    d = max(max_point_range, 2.0 * resolution)
    return correlative.rotation_step(resolution, d * d)


class CorrelativeScanMatcher:
    """Matches a scan (robot-frame points) against a ``LikelihoodField`` around a prior pose.

    ``search_xy`` (m, half width) and ``search_theta`` (rad, half width) bound the window;
    the search scores at most ``max_search_points`` of the scan's points (an even subset);
    the refinement ignores points whose field value is below ``min_field`` (unexplained by the
    reference; off by default: on the simulated office and loop drives a cut at 0.3 raised ATE
    from 0.042 to 0.064 m); ``residual_variance`` scales an optional prior;
    ``prior_sigma_xy`` / ``prior_sigma_theta`` weight candidates by their distance from the
    prior (Karto's distance penalty in Gaussian form) so that flat responses, e.g. along a
    corridor, stay at the prior instead of wandering.
    """

    def __init__(
        self,
        search_xy: float = 0.3,
        search_theta: float = np.deg2rad(15.0),
        prior_sigma_xy: float = 1.0,
        prior_sigma_theta: float = np.deg2rad(30.0),
        max_search_points: int = 250,
        refine_iterations: int = 15,
        residual_variance: float = 0.05,
        min_field: float = 0.0,
        refine_prior_weight: tuple[float, float, float] = (5.0, 5.0, 5.0),
        covariance_inflation: float = 10.0,
        min_sigma: tuple[float, float, float] = (0.005, 0.005, np.deg2rad(0.1)),
    ):
        self.search_xy = search_xy
        self.search_theta = search_theta
        self.prior_sigma_xy = prior_sigma_xy
        self.prior_sigma_theta = prior_sigma_theta
        self.max_search_points = max_search_points
        self.refine_iterations = refine_iterations
        self.residual_variance = residual_variance
        self.min_field = min_field
        self.refine_prior_weight = np.asarray(refine_prior_weight, float)
        self.covariance_inflation = covariance_inflation
        self.min_sigma = np.asarray(min_sigma, float)

    def match(
        self,
        field: LikelihoodField,
        points: np.ndarray,
        prior: np.ndarray,
        search_xy: float | None = None,
        search_theta: float | None = None,
        prior_information: np.ndarray | None = None,
    ) -> MatchResult:
        """Best robot pose (map frame) for ``points`` (N, 2, robot frame, m) near ``prior``
        (x, y, theta); optional per-call window half widths override the defaults. With
        ``prior_information`` (3,) diagonal information of the prior (1/m^2, 1/rad^2), the
        refinement fuses the prior with the scan (each residual taken with variance
        ``residual_variance``), so directions the scan cannot see (a corridor's axis) follow the
        prior instead of drifting."""
        pts = np.ascontiguousarray(np.asarray(points, float).reshape(-1, 2))
        prior = np.asarray(prior, float).copy()
        sxy = self.search_xy if search_xy is None else search_xy
        sth = self.search_theta if search_theta is None else search_theta
        if len(pts) < 3:
            cov = correlative.UNKNOWN_COVARIANCE.copy()
            return MatchResult(prior, 0.0, cov, np.linalg.inv(cov), 0.0)
        res = field.resolution
        ranges = np.hypot(pts[:, 0], pts[:, 1])
        dth = rotation_step(res, float(np.quantile(ranges, 0.95)))
        nth = max(int(np.ceil(sth / dth)), 0)
        thetas = prior[2] + dth * np.arange(-nth, nth + 1)
        nt = int(np.ceil(sxy / res))
        # the search only has to find the basin: an even subset of the points is enough, the
        # refinement then uses them all
        sub = pts
        if len(pts) > self.max_search_points:
            sub = pts[np.linspace(0, len(pts) - 1, self.max_search_points).astype(np.int64)]
        # blocks wider than the window would only add empty levels to descend
        top = field.pyramid.shape[0] - 1
        while top > 0 and (1 << (top - 1)) >= 2 * nt + 1:
            top -= 1
        ix, iy = correlative.rotated_cells(
            sub, thetas, prior[0], prior[1], field.origin[0], field.origin[1], res, 0
        )
        wr = correlative.gaussian_weights(thetas - prior[2], self.prior_sigma_theta)
        # min_score -1: every pose counts, so the search always returns one; no exclusion
        best, r, dx, dy = correlative.branch_and_bound(
            field.pyramid, ix, iy, top, nt, nt, float(len(sub)), wr, res,
            self.prior_sigma_xy, -1.0, False, 0, 0, 0, -1, 0,
        )  # fmt: skip
        start = np.array([prior[0] + dx * res, prior[1] + dy * res, thetas[r]])
        if prior_information is None:
            # the search fixed the basin; a weak pull to its optimum keeps Gauss-Newton inside
            anchor = start
            w = self.refine_prior_weight * len(pts) / np.array([res, res, dth]) ** 2 * 1e-3
        else:
            anchor = prior
            w = np.asarray(prior_information, float).reshape(3) * self.residual_variance

        def refine(anchor_pose, iterations):
            return correlative.refine_bicubic(
                field.field, pts, start, *field.origin, res, anchor_pose, w, iterations,
                self.min_field,
            )  # fmt: skip

        pose, jtj, ssr, score = refine(anchor, self.refine_iterations)
        if not np.all(np.isfinite(pose)) or np.hypot(*(pose[:2] - start[:2])) > 2 * res:
            # diverged or left the basin: keep the search optimum (its J'J for the covariance)
            pose, jtj, ssr, score = refine(start, 0)
        pose[2] = float(se2.wrap_angle(pose[2]))
        cov = self._covariance(jtj, ssr, len(pts))
        return MatchResult(pose, float(score), cov, np.linalg.inv(cov), float(best))

    def _covariance(self, jtj: np.ndarray, ssr: float, n: int) -> np.ndarray:
        """sigma^2 (J'J)^-1 with sigma^2 the residual variance, inflated because neighbouring
        beams' errors are correlated, and floored so no direction is claimed perfect."""
        cov = correlative.normal_covariance(jtj, ssr, n, self.covariance_inflation)
        return correlative.floor_covariance(cov, self.min_sigma, np.min(self.min_sigma) ** 2)


def surface_points(
    endpoints: np.ndarray,
    hit: np.ndarray,
    origin,
    spacing: float,
    join_gap: float = 0.2,
    max_gap_ratio: float = 0.5,
    max_bend: float = np.deg2rad(8.0),
) -> np.ndarray:
    """The returns of one scan with the surfaces between them filled in, every ``spacing`` m:
    (M, 2) in the frame of ``endpoints`` (N, 2, beam order; ``hit`` (N,) marks returns) and
    ``origin`` (2,), the sensor position in that frame (m).

    A likelihood field of bare returns is a chain of bumps along a wall seen at a grazing
    angle (1 degree beams hit a corridor wall 1.25 m away every 1.4 m at 10 m range), and a
    scan matched against it is pulled to where its returns coincide with the reference's,
    i.e. back to the reference's pose along the corridor: a corridor then seems to constrain
    motion along it. With the wall filled in, the field is flat along it, as the world is.
    Two consecutive returns are joined when they are closer than ``join_gap`` m, or when the
    gap is at most ``max_gap_ratio`` times the nearer range and both neighbouring gaps run
    the same way (within ``max_bend`` rad): a straight run of returns is one surface, and a
    depth step (a door frame in front of a room) bends the run and is left open (the
    collinearity form of the adaptive breakpoint test, Borges & Aldon, J. Intell. Robot.
    Syst. 2004)."""
    p = np.asarray(endpoints, float).reshape(-1, 2)
    hit = np.asarray(hit, bool).reshape(-1)
    if len(p) < 2:
        return p[hit]
    d = p[1:] - p[:-1]
    gap = np.hypot(d[:, 0], d[:, 1])
    pair = hit[1:] & hit[:-1]
    u = d / np.maximum(gap, 1e-12)[:, None]
    straight = pair[1:] & pair[:-1] & (np.sum(u[1:] * u[:-1], axis=1) >= np.cos(max_bend))
    before = np.r_[False, straight]  # pair k runs the way of pair k - 1
    after = np.r_[straight, False]  # and of pair k + 1
    rng = np.hypot(*(p - np.asarray(origin, float)[:2]).T)
    near = np.minimum(rng[1:], rng[:-1])
    join = pair & ((gap <= join_gap) | (before & after & (gap <= max_gap_ratio * near)))
    k = np.flatnonzero(join)
    n = np.floor(gap[k] / spacing).astype(np.int64)  # points inside each joined gap
    idx = np.repeat(k, n)
    step = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + 1
    fill = p[idx] + (step / np.repeat(n + 1, n))[:, None] * d[idx]
    return np.vstack([p[hit], fill])


def voxel_filter(points: np.ndarray, size: float) -> np.ndarray:
    """One point per ``size`` x ``size`` m cell (the first), order kept; (N, 2) -> (M, 2)."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) == 0:
        return pts
    keys = np.floor(pts / size).astype(np.int64)
    _, first = np.unique(keys[:, 0] * 2_000_003 + keys[:, 1], return_index=True)
    return pts[np.sort(first)]


def field_for_scan(
    reference: np.ndarray,
    pose: np.ndarray,
    points: np.ndarray,
    resolution: float,
    sigma: float,
    margin: float,
    levels: int = 4,
) -> LikelihoodField:
    """Likelihood field over the box the scan ``points`` (robot frame) cover at ``pose`` plus
    ``margin`` m, from ``reference`` points (map frame); only reference points inside count."""
    world = se2.transform_points(pose, points) if len(points) else np.asarray(pose)[None, :2]
    lo = np.minimum(world.min(0), pose[:2]) - margin
    hi = np.maximum(world.max(0), pose[:2]) + margin
    ref = np.asarray(reference, float).reshape(-1, 2)
    pad = 3 * sigma
    inside = np.all((ref >= lo - pad) & (ref <= hi + pad), axis=1)
    return build_field(ref[inside], resolution, sigma, (lo[0], hi[0], lo[1], hi[1]), levels)
