"""Wide-window scan-to-submap matching for loop closure: branch and bound over a max-grid pyramid.

The matcher finds the pose of a scan in a small likelihood grid (a submap rendered from the scans
of a few older nodes) from an initial guess that may be metres and up to 180 degrees wrong. It is
Cartographer's fast correlative scan matcher (Hess, Kohler, Rapp, Andor, "Real-Time Loop Closure
in 2D LIDAR SLAM", ICRA 2016, Sec. V): exhaustive search over a 3D window (x, y, theta) made fast
by branch and bound over precomputed grids whose cell h holds the maximum of the 2^h x 2^h block
above it (Sec. V-C, V-D), so a coarse node's score bounds every pose below it. The best discrete
pose is refined to sub-cell accuracy by Gauss-Newton on the bilinearly interpolated likelihood
field. A second, exclusion-masked search gives the best *distinct* alternative, whose score
ratio measures ambiguity (a featureless corridor fits equally well anywhere along itself).
The search, refinement and covariance are the shared ``slam.correlative`` core; this module
holds the submap grids, the window (up to the full circle, clipped to the grid) and the
two-pass ambiguity test.

Grid convention (internal to this module): ``values[iy, ix]`` covers
x in [ox + ix*res, ox + (ix+1)*res), y in [oy + iy*res, ...): row 0 is the *bottom* row, unlike
``OccupancyMap`` whose row 0 is the top.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fleetslam.slam import correlative, se2


@dataclass(frozen=True)
class LikelihoodGrid:
    """A likelihood field in [0, 1]: values (H, W) float32, resolution m/cell, origin (x, y) m of
    the lower-left corner of cell (0, 0) in the map frame; row 0 is the bottom row."""

    values: np.ndarray
    resolution: float
    origin: tuple[float, float]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) in metres, map frame."""
        h, w = self.values.shape
        ox, oy = self.origin
        return ox, ox + w * self.resolution, oy, oy + h * self.resolution


@dataclass(frozen=True)
class LoopMatch:
    """Result of a wide-window match: ``pose`` (x, y, theta) of the scan in the map frame,
    ``score`` mean likelihood of its points in [0, 1] after refinement, ``ambiguity`` the
    ratio of the score of the best pose distinct from ``pose`` to its own (near 1: another pose
    fits as well; NaN if not searched), ``passed`` whether it met the thresholds, and
    ``covariance`` the 3x3 (x m, y m, theta rad; map frame) of the pose (``match_covariance``;
    NaN when the match failed early)."""

    pose: np.ndarray
    score: float
    ambiguity: float
    passed: bool
    covariance: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))


def render_likelihood_grid(
    points_world: np.ndarray,
    resolution: float,
    sigma: float | None = None,
    margin: float = 1.0,
) -> LikelihoodGrid:
    """Likelihood field of scan endpoints (M, 2) given in the map frame (metres).

    Each cell holds exp(-d^2 / (2 sigma^2)) with d the distance (m) to the nearest endpoint cell
    (0 beyond four sigmas), so the field is smooth enough for sub-cell refinement and 1 on the
    walls. ``sigma`` defaults to one cell; ``margin`` (m) pads the bounding box of the points.
    """
    pts = np.asarray(points_world, float).reshape(-1, 2)
    sigma = resolution if sigma is None else sigma
    if len(pts) == 0:
        return LikelihoodGrid(np.zeros((1, 1), np.float32), resolution, (0.0, 0.0))
    lo = pts.min(axis=0) - margin
    hi = pts.max(axis=0) + margin
    w, h = (np.ceil((hi - lo) / resolution).astype(int) + 1).tolist()
    ix = np.clip(((pts[:, 0] - lo[0]) / resolution).astype(int), 0, w - 1)
    iy = np.clip(((pts[:, 1] - lo[1]) / resolution).astype(int), 0, h - 1)
    # out to 4 sigmas (exp(-8) = 3e-4, below the pyramid's 1/255 quantum)
    radius = int(np.ceil(4.0 * sigma / resolution))
    values = correlative.cell_likelihood(ix, iy, h, w, sigma / resolution, radius)
    return LikelihoodGrid(values, float(resolution), (float(lo[0]), float(lo[1])))


def render_submap(
    poses: np.ndarray, scans: list[np.ndarray], resolution: float, sigma: float | None = None
) -> LikelihoodGrid:
    """Likelihood grid of several scans: poses (K, 3) map frame, scans K arrays (N_k, 2) of
    points in each robot frame (metres)."""
    world = [se2.transform_points(p, s) for p, s in zip(poses, scans, strict=True) if len(s)]
    pts = np.concatenate(world) if world else np.zeros((0, 2))
    return render_likelihood_grid(pts, resolution, sigma)


@dataclass(frozen=True)
class PreparedGrid:
    """A likelihood grid with its max-grid pyramid (``max_pyramid``), built once so that several
    matches against one submap share it."""

    grid: LikelihoodGrid
    pyramid: np.ndarray  # (levels, H', W') uint8
    pad: int  # cells of padding on every side of the pyramid

    @property
    def nbytes(self) -> int:
        return self.grid.values.nbytes + self.pyramid.nbytes


def prepare_grid(grid: LikelihoodGrid, levels: int) -> PreparedGrid:
    """``grid`` with a max-grid pyramid of ``levels`` levels."""
    pyramid, pad = max_pyramid(grid.values, levels)
    return PreparedGrid(grid, pyramid, pad)


def top_level(wx: int, wy: int, levels: int) -> int:
    """The pyramid level the search starts on for a window of +-wx, +-wy cells: the finest whose
    blocks split the wider side into at most 4, so that the first bounds already tell rotations
    apart (a block much wider than the window bounds every rotation by about the same score
    and the search must descend all of them), and never above the pyramid's top."""
    span = 2 * max(wx, wy) + 1
    return int(min(levels - 1, max(0, np.ceil(np.log2(span / 4.0)))))


def max_pyramid(values: np.ndarray, levels: int) -> tuple[np.ndarray, int]:
    """Precomputed grids of Hess et al. 2016 Sec. V-C (``correlative.sliding_max_pyramid``):
    level h cell (y, x) holds the maximum of the 2^h x 2^h block of the (padded) base grid
    starting at (y, x). Values in [0, 1] are stored as uint8 (x 255; Cartographer quantises to
    uint16 the same way) to halve memory traffic. Returns (levels, H', W') uint8 and the
    padding (cells) added on every side so windows may start off the map."""
    pad = 1 << (levels - 1)
    h, w = values.shape
    base = np.zeros((h + 2 * pad, w + 2 * pad), np.uint8)
    scaled = np.clip(values, 0.0, 1.0, dtype=np.float32) * np.float32(255.0)
    base[pad : pad + h, pad : pad + w] = np.rint(scaled, out=scaled)
    return correlative.sliding_max_pyramid(base, levels), pad


def refine_pose(
    grid: LikelihoodGrid, points: np.ndarray, pose: np.ndarray, iterations: int = 10
) -> tuple[np.ndarray, float]:
    """Sub-cell refinement (``correlative.refine_bilinear``): Levenberg-damped Gauss-Newton on
    sum (1 - L(T p))^2 over the bilinear likelihood field. points (N, 2) robot frame, pose (3,)
    map frame. Returns (pose, mean likelihood); never worse than the input."""
    pts = np.asarray(points, float)
    return correlative.refine_bilinear(
        grid.values, grid.origin, grid.resolution, pts, pose, iterations
    )


def match_covariance(
    grid: LikelihoodGrid, points: np.ndarray, pose: np.ndarray, inflation: float = 10.0
) -> np.ndarray:
    """3x3 covariance (x m, y m, theta rad; map frame) of a refined match: the Gauss-Newton
    estimate sigma^2 (J'J)^-1 of the residuals 1 - L(T p) at ``pose``, sigma^2 their variance,
    times ``inflation`` because neighbouring beams' errors are correlated
    (``correlative.normal_covariance``). Directions the scene does not constrain (along a
    corridor) come out large. Not floored here: the back end floors it in the closure edge's
    frame."""
    pts = np.asarray(points, float)
    val, jac = correlative.bilinear_residuals(
        grid.values, grid.origin, grid.resolution, pts, np.asarray(pose, float)
    )
    ssr = float(np.sum((1.0 - val) ** 2))
    return correlative.normal_covariance(
        jac.T @ jac, ssr, len(pts), inflation, ridge=1e-12, pseudo_inverse=True
    )


class WideWindowMatcher:
    """Finds a scan's pose in a submap likelihood grid from a poor initial guess.

    Search window: +-search_xy metres in x and y around the guess (clipped to the grid), and
    +-search_theta radians (pi or more: the full circle). The angular step follows Hess et al.
    2016 Sec. V-A: the step that moves the farthest point (capped at ``max_step_range`` m) by
    one cell. ``min_score`` is the mean likelihood a match needs. A second branch and bound
    finds the best pose at least ``distinct_xy`` m or ``distinct_theta`` rad from the first;
    both are refined, the better one is returned, and ``max_ambiguity`` is the largest allowed
    ratio of the other's score to it. ``levels`` is the depth of the max-grid pyramid and
    ``max_points`` caps the points searched (uniform decimation; refinement uses all).
    ``covariance_inflation`` scales the Gauss-Newton covariance of the result (calibrated on
    revisits of the Intel log and the sim office: with 15, the squared Mahalanobis error of
    accepted matches has about the 3-dof chi-square median).
    """

    def __init__(
        self,
        search_xy: float = 3.0,
        search_theta: float = np.pi,
        min_score: float = 0.55,
        max_ambiguity: float = 0.9,
        distinct_xy: float = 0.5,
        distinct_theta: float = 0.35,
        levels: int = 7,
        max_points: int = 400,
        max_step_range: float = 10.0,
        covariance_inflation: float = 15.0,
        score_floor: float = 0.0,
        runner_up_fraction: float = 0.5,
    ):
        self.search_xy = search_xy
        self.search_theta = search_theta
        self.min_score = min_score
        self.max_ambiguity = max_ambiguity
        self.distinct_xy = distinct_xy
        self.distinct_theta = distinct_theta
        self.levels = levels
        self.max_points = max_points
        self.max_step_range = max_step_range
        self.covariance_inflation = covariance_inflation
        self.score_floor = score_floor
        self.runner_up_fraction = runner_up_fraction

    def prepare(self, grid: LikelihoodGrid) -> PreparedGrid:
        """``grid`` with this matcher's pyramid, for several matches against it."""
        return prepare_grid(grid, self.levels)

    def match(
        self,
        grid: LikelihoodGrid | PreparedGrid,
        points: np.ndarray,
        initial: np.ndarray,
        search_xy: float | None = None,
        search_theta: float | None = None,
    ) -> LoopMatch:
        """Match points (N, 2) in the robot frame (metres) against ``grid`` (or a prepared grid
        with its pyramid, ``prepare``) starting from ``initial`` (x, y, theta) in the grid's
        frame; returns the best pose found. ``search_xy`` (m) and ``search_theta`` (rad)
        override the window for this match."""
        prepared = grid if isinstance(grid, PreparedGrid) else self.prepare(grid)
        grid = prepared.grid
        search_xy = self.search_xy if search_xy is None else search_xy
        search_theta = self.search_theta if search_theta is None else search_theta
        pts = np.asarray(points, float).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        initial = np.asarray(initial, float)
        nan = float("nan")
        if len(pts) < 10:
            return LoopMatch(initial.copy(), 0.0, nan, False)
        search_pts = pts
        if len(pts) > self.max_points:  # uniform decimation keeps the scan's shape
            search_pts = pts[np.linspace(0, len(pts) - 1, self.max_points).astype(int)]
        res = grid.resolution
        # Farther points than max_step_range may move more than a cell per angular step; the
        # refinement recovers that, and the search stays affordable for 30 m lidars.
        d_max = float(np.percentile(np.hypot(*search_pts.T), 95))
        d_max = min(max(d_max, 3 * res), self.max_step_range)
        d_theta = correlative.rotation_step(res, d_max**2)
        wrap = search_theta >= np.pi - 1e-9
        if wrap:
            n_ang = int(np.ceil(2 * np.pi / d_theta))
            angles = initial[2] + np.arange(n_ang) * (2 * np.pi / n_ang)
        else:
            n_half = int(np.ceil(search_theta / d_theta))
            angles = initial[2] + np.arange(-n_half, n_half + 1) * d_theta
        # Window centre and half widths in cells, clipped to the poses from which a point can
        # land on the grid. Not to the grid itself: a scanner with a forward field of view
        # (180 degrees, like the SICKs of the real logs) sees only what lies ahead, so a robot
        # driving into a submap from behind is outside its points' box; clipped there, the
        # window left its true pose out and kept an alias along the corridor.
        reach = float(np.hypot(*pts.T).max())
        xmin, xmax, ymin, ymax = grid.extent
        lo = np.maximum(initial[:2] - search_xy, [xmin - reach, ymin - reach])
        hi = np.minimum(initial[:2] + search_xy, [xmax + reach, ymax + reach])
        if np.any(hi < lo):
            return LoopMatch(initial.copy(), 0.0, nan, False)
        centre = 0.5 * (lo + hi)
        wx, wy = np.ceil(0.5 * (hi - lo) / res).astype(int).tolist()
        pyr, pad = prepared.pyramid, prepared.pad
        pts_c = np.ascontiguousarray(search_pts)
        cx, cy = correlative.rotated_cells(
            pts_c, angles, centre[0], centre[1], grid.origin[0], grid.origin[1], res, pad
        )
        top = top_level(wx, wy, pyr.shape[0])
        scale, no_prior = 255.0 * len(search_pts), np.ones(len(angles))

        def search(min_score, exclude=(0, 0, 0, -1, 0)):
            # no prior weight (sig_t = 0): the whole window is equally likely; ``exclude``
            # (rotation, x, y, rotations, cells) masks a neighbourhood of leaves when dk >= 0
            return correlative.branch_and_bound(
                pyr, cx, cy, top, wx, wy, scale, no_prior, res, 0.0, min_score, wrap, *exclude
            )

        score, k, bx, by = search(self.score_floor * self.min_score)
        if k < 0:
            return LoopMatch(initial.copy(), 0.0, nan, False)
        pose = np.array([centre[0] + bx * res, centre[1] + by * res, se2.wrap_angle(angles[k])])
        discrete = float(score)
        pose, score = refine_pose(grid, pts, pose)
        # The best distinct alternative (Hess et al. 2016 do not need one; we use it twice):
        # refined too, it replaces the first if it fits better after refinement (discretisation
        # can rank two basins wrongly), and the ratio of the two measures ambiguity.
        dk = int(np.ceil(self.distinct_theta / d_theta))
        dxy = int(np.ceil(self.distinct_xy / res))
        runner_up_min = score
        if self.max_ambiguity < 1.0:
            runner_up_min = self.runner_up_fraction * self.max_ambiguity * score
        r_score, rk, rx, ry = 0.0, -1, 0, 0
        if score >= 0.8 * self.min_score:  # a clear failure needs no second opinion
            r_score, rk, rx, ry = search(runner_up_min, (k, bx, by, dk, dxy))
        ambiguity = 0.0
        if rk >= 0:
            alt = np.array([centre[0] + rx * res, centre[1] + ry * res, se2.wrap_angle(angles[rk])])
            alt, alt_score = refine_pose(grid, pts, alt)
            gap = se2.relative(pose, alt)
            if (
                np.hypot(*gap[:2]) < 0.5 * self.distinct_xy
                and abs(gap[2]) < 0.5 * self.distinct_theta
            ):
                # refinement slid back into the best basin: the discrete scores tell the ratio
                ambiguity = float(r_score) / discrete if discrete > 0 else 1.0
            else:
                if alt_score > score:
                    pose, score, alt_score = alt, alt_score, score
                ambiguity = alt_score / score if score > 0 else 1.0
        passed = score >= self.min_score and ambiguity <= self.max_ambiguity
        cov = match_covariance(grid, pts, pose, self.covariance_inflation)
        return LoopMatch(pose, float(score), ambiguity, bool(passed), cov)
