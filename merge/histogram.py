"""Histogram map fusion: the window of interest (WOI) from occupied-pixel histograms, translation
by the minimum Manhattan distance of histograms and rotation by line regression over the WOI,
iterated (histogram map fusion paper, "Heterogeneous Map Fusion from Occupancy Grid Histograms
for Mobile Robots", section III, eqs. 1-12 and Algorithm 1).

The paper's assumptions (its sections III and V), which this method inherits:

- "the recording pixel size is equal across multiple SLAM tasks" (same scale). We meet it by
  resampling both maps from their metadata to one pixel size, the coarser of the two
  resolutions, before anything else; the transform found is metric, with scale 1.
- "the recorded maps represent the same environment and [...] their mapping is complete",
  i.e. both maps cover the whole area; for partial maps "it might be possible that only a part
  of the map is available for some sources, making it difficult to obtain a proper WOI".
- the base map M_b should exclude elements beyond the area (window and mirror artefacts).

The paper does not state it, but its steps imply a small rotation: histograms along the map axes
only match when the maps are nearly axis-aligned to each other, and a regression line's slope
angle is defined modulo 180 degrees. We test the method within a few degrees.

Where the text leaves room, our reading (each choice is a parameter):

- Step 2 shifts the source histograms over the base WOI one pixel at a time (the bins of eq. 1
  start at any pixel), so the translation has the resolution of one pixel, not of one bin;
  ``subpixel=True`` (default) then fits a V to the distance around its minimum.
- Algorithm 1 line 8 translates "by d_x and d_y"; the Manhattan distances themselves never reach
  zero for real maps, so the stopping rule (11) compares the step just taken (the translation
  found in Step 2 and the rotation of Step 3) with epsilon: the iteration stops when it moved the
  source less than eps_xy metres and eps_theta radians.
- The bin width p defaults to 1 pixel: with wider bins the distance is flat over up to p shifts
  and the translation error grows (benchmarks/merge_graph.py, synthetic complete maps: the
  median error at b's centre 0.3-0.4 cells with p = 1, 0.7-0.95 cells with p = 2).
- delta_hist is given as a fraction of the largest bin of each histogram (the paper gives no
  value; a fraction does not depend on map size).
- Eq. 8 regresses y on x. Its slope angle follows a rotation of the occupied pixels only partly
  (by the factor 1 - var_y / var_x), and in the wrong direction when they spread more along y
  than along x, so we regress along the axis of larger spread (x on y when var_y > var_x); the
  iteration then converges, the slower the closer the two spreads (equal spreads: the rotation
  is unobservable by regression). ``regression="tls"`` (orthogonal regression, which follows
  rotations exactly) is offered as a variant.
- Eqs. 5-6 compare raw counts. Two maps of one place rarely hold the same number of occupied
  pixels (walls one cell thick in one map, two in another after resampling), and raw counts then
  prefer a shift that moves the source off the window; ``normalize=True`` (default) divides each
  histogram by its total, so the distance compares shapes. ``normalize=False`` is the paper's.
- The rotation is about the centre of the base WOI.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from fleetslam.merge.methods import options_of, register_pair_method
from fleetslam.merge.result import PairResult, Similarity2D, confidence
from fleetslam.merge.verification import MIN_ACCEPTANCE, MIN_INLIERS, verify
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.registry import one_of

# ---- pure mathematics on occupied pixels ----------------------------------------------------


def occupied_pixels(points: np.ndarray, pixel_size: float) -> np.ndarray:
    """Unique integer pixels (N, 2) as (u, v) = floor((x, y) / pixel_size) holding the metric
    points (N, 2): resampling to one pixel size, so every map counts one per occupied pixel."""
    if len(points) == 0:
        return np.zeros((0, 2), np.int64)
    return np.unique(np.floor(np.asarray(points) / pixel_size).astype(np.int64), axis=0)


def pixel_histogram(coords: np.ndarray, lo: int, n: int) -> np.ndarray:
    """Counts (n,) of integer coordinates in [lo, lo + n): x_v (or y_v) of eqs. 1-2 summed per
    pixel column (row)."""
    c = np.asarray(coords, np.int64) - lo
    c = c[(c >= 0) & (c < n)]
    return np.bincount(c, minlength=n).astype(np.int64)


def bins(hist: np.ndarray, p: int, start: int = 0) -> np.ndarray:
    """Eqs. 1-2: bin(i) = sum of the pixel histogram over [start + i p, start + i p + p)."""
    h = np.asarray(hist)[start:]
    n = len(h) // p
    return h[: n * p].reshape(n, p).sum(1)


def window_of_interest(binned: np.ndarray, p: int, delta: float) -> tuple[int, int] | None:
    """Eqs. 3-4: [p i_min, p i_max + p) in pixels (relative to the first bin), where i_min and
    i_max are the first and last bins above ``delta`` times the largest bin; None if empty."""
    if binned.size == 0 or binned.max() <= 0:
        return None
    above = np.nonzero(binned > delta * binned.max())[0]
    if above.size == 0:
        above = np.nonzero(binned > 0)[0]
    return int(p * above[0]), int(p * above[-1] + p)


def best_shift(
    hist_base: np.ndarray,
    hist_source: np.ndarray,
    woi: tuple[int, int],
    p: int,
    subpixel: bool = False,
) -> tuple[float, float]:
    """Eqs. 5-6: the shift s (pixels) minimising the Manhattan distance
    d(s) = sum_i |bin_b(i) - bin_s(i; s)| over the base WOI's bins, where bin_s(i; s) is the source
    histogram binned from pixel woi_start + i p - s, i.e. after moving the source by +s pixels.
    Both histograms share one pixel axis. Ties go to the smallest |s|. ``subpixel`` refines the
    integer minimum by fitting a V (d is piecewise linear in s) to it and its two neighbours.
    Returns (s, d(s) at the integer minimum)."""
    w0, w1 = woi
    nb = (w1 - w0) // p
    n = len(hist_source)

    def binned(hist, starts):
        cum = np.concatenate([[0], np.cumsum(hist)])
        return cum[np.clip(starts + p, 0, len(hist))] - cum[np.clip(starts, 0, len(hist))]

    base_bins = binned(hist_base, w0 + p * np.arange(nb))
    # every shift that leaves some source pixel inside the window
    shifts = np.arange(w0 - n + 1, w1, dtype=np.int64)
    starts = w0 + p * np.arange(nb)[None, :] - shifts[:, None]
    d = np.abs(base_bins[None, :] - binned(hist_source, starts)).sum(1)
    best = np.nonzero(d == d.min())[0]
    k = best[np.argmin(np.abs(shifts[best]))]
    s = float(shifts[k])
    if subpixel and 0 < k < len(d) - 1:
        left, mid, right = float(d[k - 1]), float(d[k]), float(d[k + 1])
        rise = max(left, right) - mid
        if rise > 0:
            s += float(np.clip((left - right) / (2.0 * rise), -0.5, 0.5))
    return s, float(d[k])


def regression_angle(points: np.ndarray, along_y: bool = False, method: str = "ols") -> float:
    """Angle (radians) of the regression line of the points (N, 2): eq. 8 least squares y = a x + b
    gives atan(a) (``along_y``: x = a y + b, angle pi/2 - atan(a)); ``method="tls"`` gives the
    principal axis angle instead, folded to within 90 degrees of the regression axis."""
    x, y = points[:, 0] - points[:, 0].mean(), points[:, 1] - points[:, 1].mean()
    if along_y:
        x, y = y, x
    if method == "ols":
        sxx = float(x @ x)
        angle = np.arctan(float(x @ y) / sxx) if sxx > 0 else 0.0
    elif method == "tls":
        angle = 0.5 * np.arctan2(2.0 * float(x @ y), float(x @ x - y @ y))
    else:
        raise FleetslamError(f"unknown regression {method!r}; choose 'ols' or 'tls'")
    return float(np.pi / 2 - angle) if along_y else float(angle)


def axis_window(coords: np.ndarray, p: int, delta: float) -> tuple[int, int]:
    """Eqs. 1-4 along one axis: the WOI [start, end) in absolute pixel coordinates of integer
    pixel coordinates ``coords``, with bins of ``p`` pixels aligned to pixel 0 of the frame."""
    lo = (int(coords.min()) // p) * p
    n = -(-(int(coords.max()) + 1 - lo) // p) * p
    w0, w1 = window_of_interest(bins(pixel_histogram(coords, lo, n), p), p, delta)
    return lo + w0, lo + w1


def in_window(pixels: np.ndarray, woi) -> np.ndarray:
    """Mask of the pixels (N, 2) inside the WOI ((u0, u1), (v0, v1))."""
    (u0, u1), (v0, v1) = woi
    u, v = pixels[:, 0], pixels[:, 1]
    return (u >= u0) & (u < u1) & (v >= v0) & (v < v1)


@dataclass
class HistogramAlignment:
    """The result of Algorithm 1: ``transform`` (source frame -> base frame, metres), the
    Manhattan distances d_x, d_y (pixel counts) of the last Step 2, the iterations run and
    whether the stopping rule (11) was met before iter_max (12)."""

    transform: Similarity2D
    d_x: float
    d_y: float
    iterations: int
    converged: bool


def _rotation_about(centre: np.ndarray, theta: float) -> Similarity2D:
    c, s = np.cos(theta), np.sin(theta)
    rc = np.array([c * centre[0] - s * centre[1], s * centre[0] + c * centre[1]])
    return Similarity2D(float(centre[0] - rc[0]), float(centre[1] - rc[1]), float(theta), 1.0)


def histogram_align(
    base_points: np.ndarray,
    source_points: np.ndarray,
    pixel_size: float,
    initial: Similarity2D | None = None,
    p: int = 1,
    delta: float = 0.05,
    eps_xy: float | None = None,
    eps_theta: float = np.radians(0.05),
    iter_max: int = 30,
    regression: str = "ols",
    normalize: bool = True,
    subpixel: bool = True,
) -> HistogramAlignment:
    """Algorithm 1 of the histogram map fusion paper on occupied-cell centres in metres: base
    points (N, 2) in the base frame, source points (M, 2) in the source frame, both counted on
    pixels of ``pixel_size`` metres. Bin width ``p`` pixels, WOI threshold ``delta`` (fraction
    of the largest bin), stopping thresholds ``eps_xy`` metres (default: under one pixel, i.e. a
    zero translation step) and ``eps_theta`` radians, at most ``iter_max`` iterations;
    ``regression`` "ols" (eq. 8) or "tls", ``normalize`` histograms to unit mass and
    ``subpixel`` translation (see the module notes). Returns the transform source -> base."""
    if p < 1 or iter_max < 1:
        raise FleetslamError("histogram method: p and iter_max must be >= 1")
    eps_xy = pixel_size if eps_xy is None else eps_xy
    base = occupied_pixels(base_points, pixel_size)
    if len(base) == 0 or len(source_points) == 0:
        raise FleetslamError("histogram method: a map has no occupied cells")
    # Step 1 on M_b, computed once (Algorithm 1 works "with pre-computed values for M_b")
    woi_b = [axis_window(base[:, k], p, delta) for k in (0, 1)]
    centre = np.array([(w0 + w1) / 2.0 * pixel_size for w0, w1 in woi_b])
    inside = (base[in_window(base, woi_b)] + 0.5) * pixel_size
    along_y = bool(np.var(inside[:, 1]) > np.var(inside[:, 0]))
    angle_b = regression_angle(inside, along_y, regression)

    transform = initial or Similarity2D()
    d = [0.0, 0.0]
    for iteration in range(1, iter_max + 1):
        # Steps 1-2 on M_s: histograms on the base's pixel axes, shift to the least distance
        src = occupied_pixels(transform.apply(source_points), pixel_size)
        step = np.zeros(2)
        for k in (0, 1):
            lo = min(int(src[:, k].min()), int(base[:, k].min()))
            n = max(int(src[:, k].max()), int(base[:, k].max())) - lo + 1
            hb = pixel_histogram(base[:, k], lo, n).astype(float)
            hs = pixel_histogram(src[:, k], lo, n).astype(float)
            if normalize:
                hb, hs = hb / hb.sum(), hs / hs.sum()
            s, d[k] = best_shift(hb, hs, (woi_b[k][0] - lo, woi_b[k][1] - lo), p, subpixel)
            step[k] = s * pixel_size
        transform = Similarity2D(step[0], step[1]).compose(transform)
        # Step 3: regression over the source's own WOI, rotate by the angle difference (eq. 10)
        src = occupied_pixels(transform.apply(source_points), pixel_size)
        keep = in_window(src, [axis_window(src[:, k], p, delta) for k in (0, 1)])
        theta = regression_angle((src[keep] + 0.5) * pixel_size, along_y, regression) - angle_b
        theta = float((theta + np.pi / 2) % np.pi - np.pi / 2)  # a line's angle is modulo pi
        transform = _rotation_about(centre, -theta).compose(transform)
        # Step 4: stopping rule (11) on the step just taken, else iterate up to iter_max (12)
        if abs(step[0]) < eps_xy and abs(step[1]) < eps_xy and abs(theta) < eps_theta:
            return HistogramAlignment(transform, d[0], d[1], iteration, True)
    return HistogramAlignment(transform, d[0], d[1], iter_max, False)


def occupied_centres(grid: OccupancyMap) -> np.ndarray:
    """Centres (N, 2) in the map frame (metres) of the occupied cells of ``grid``."""
    rows, cols = np.nonzero(grid.occupied)
    return grid.cell_to_world(rows, cols).reshape(-1, 2)


def overlap_counts(
    base_points: np.ndarray, source_points: np.ndarray, pixel_size: float, radius: int = 1
) -> tuple[int, int]:
    """(compared, coinciding): source occupied pixels, and those within ``radius`` pixels of a
    base occupied pixel; the histogram method's stand-in for matches and inliers."""
    base = occupied_pixels(base_points, pixel_size)
    src = occupied_pixels(source_points, pixel_size)
    if len(src) == 0 or len(base) == 0:
        return len(src), 0
    lo = base.min(0) - radius
    size = base.max(0) - lo + radius + 1
    near = np.zeros((size[1], size[0]), np.uint8)
    near[base[:, 1] - lo[1], base[:, 0] - lo[0]] = 1
    near = cv2.dilate(near, np.ones((2 * radius + 1, 2 * radius + 1), np.uint8))
    u, v = src[:, 0] - lo[0], src[:, 1] - lo[1]
    inside = (u >= 0) & (u < size[0]) & (v >= 0) & (v < size[1])
    return len(src), int(near[v[inside], u[inside]].sum())


# ---- the pair method ---------------------------------------------------------------------------


@dataclass(frozen=True)
class HistogramOptions:
    """The options of the histogram pair method: Algorithm 1's bin width ``p`` (pixels), WOI
    threshold ``delta`` (fraction of the largest bin), rotation stopping threshold
    ``eps_theta_deg`` (degrees), ``iter_max``, ``regression`` ("ols" or "tls"), ``normalize``
    and ``subpixel`` (see ``histogram_align``), and the shared verification's thresholds.
    The maps are complete maps of one place (the paper's assumption), so nearly all walls must
    coincide: ``min_wall_agreement`` 0.95 (on real maps turned and resampled, agreement >= 0.95
    went with errors <= 2 cells, <= 0.90 with >= 4 cells; the acceptance index alone, dominated
    by agreeing free cells, stayed >= 0.94 for transforms tens of cells off)."""

    p: int = 1
    delta: float = 0.05
    eps_theta_deg: float = 0.05
    iter_max: int = 30
    regression: str = "ols"
    normalize: bool = True
    subpixel: bool = True
    min_inliers: int = MIN_INLIERS
    min_acceptance: float = MIN_ACCEPTANCE
    min_wall_agreement: float = 0.95

    def __post_init__(self):
        one_of(self.regression, ("ols", "tls"), "regression")


@register_pair_method("histogram", HistogramOptions)
def histogram_pair(
    a: OccupancyMap,
    b: OccupancyMap,
    name_a: str = "a",
    name_b: str = "b",
    rng: np.random.Generator | None = None,
    options: HistogramOptions | None = None,
    **given: object,
) -> PairResult:
    """Pair method "histogram": b's frame -> a's frame by Algorithm 1 of the histogram map
    fusion paper with a as the base map M_b, on both maps resampled to the coarser resolution
    (the paper's same-scale assumption), then the shared verification (acceptance index,
    feature-based merging paper 4.7.1). ``options`` (default ``HistogramOptions()``) with the
    ``given`` keywords replacing fields; ``rng`` is not used (the method is deterministic).
    ``matches`` counts b's occupied pixels and ``inliers`` those within one pixel of an
    occupied pixel of a after the transform, so the confidence c = inliers / (8 + 0.3 matches)
    is >= 1 when about a third of b's walls land on a's walls."""
    o = options_of(HistogramOptions, options, given, "histogram")
    t0 = time.perf_counter()
    pixel_size = max(a.resolution, b.resolution)
    pa, pb = occupied_centres(a), occupied_centres(b)
    if len(pa) == 0 or len(pb) == 0:
        return PairResult(
            name_a,
            name_b,
            None,
            reason="a map has no occupied cells",
            method="histogram",
            seconds=time.perf_counter() - t0,
        )
    found = histogram_align(
        pa,
        pb,
        pixel_size,
        p=o.p,
        delta=o.delta,
        eps_theta=np.radians(o.eps_theta_deg),
        iter_max=o.iter_max,
        regression=o.regression,
        normalize=o.normalize,
        subpixel=o.subpixel,
    )
    t1 = time.perf_counter()
    matches, inliers = overlap_counts(pa, found.transform.apply(pb), pixel_size)
    verdict = verify(
        a,
        b,
        found.transform,
        inliers,
        min_inliers=o.min_inliers,
        min_acceptance=o.min_acceptance,
        min_wall_agreement=o.min_wall_agreement,
    )
    return PairResult(
        name_a,
        name_b,
        found.transform,
        matches=matches,
        inliers=inliers,
        acceptance_index=verdict.acceptance_index,
        confidence=confidence(inliers, matches),
        accepted=verdict.accepted,
        reason=verdict.reason,
        seconds=time.perf_counter() - t0,
        t_estimation=t1 - t0,
        method="histogram",
    )
