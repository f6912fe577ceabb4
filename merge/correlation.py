"""Dense hypotheses for a pair of maps when features find none: rotation candidates from the
cross-correlation of the maps' wall-orientation histograms (a Hough-spectrum idea, Carpin 2008,
"Fast and accurate map merging for multi-robot systems"), and for each the translation that
lays the most walls of b on walls of a. Not in the feature-based merging paper: a fallback for
sparse, self-similar buildings where keypoints are few; every hypothesis is refined and
verified like the feature ones.

Two searches for the translation (``SEARCHES``, FeatureOptions.dense_search, issue 13):

* "full": one FFT cross-correlation per rotation at full resolution, every shift scored (the
  search before issue 13);
* "coarse-to-fine": the correlation on blocks of 2^k cells (about ``COARSE_BLOCK`` metres),
  whose few best peaks are followed down a pyramid, each level scoring a small window of
  shifts only (``best_shifts``; the multi-resolution idea of Olson 2009, "Real-time
  correlative scan matching", without its exhaustive bound). On bench_merge's pairs it found
  the transforms "full" finds at a quarter of its cost.

The screens of "coarse-to-fine" (``hopeless_pair``, ``worth_refining``, ``settling``) spare the
ICP of hypotheses verification could not accept: a pair without walls or known cells enough,
too little overlap of known cells, b's walls on a's free space, and after the ICP's wide pass
too few walls on walls.

With a prior (merge.prior, issue 14) the search is windowed around it: rotations within
``PRIOR_SIGMAS`` sigmas of the prior's heading (the orientation-spectrum candidates there and a
sweep every ``PRIOR_STEP``), and for each the best translation within ``PRIOR_SIGMAS`` sigmas of
the prior's (``windowed_shifts``, coarse to fine within the window): a stronger peak elsewhere,
such as the symmetric twin of a corridor, is not looked at."""

from __future__ import annotations

import cv2
import numpy as np

from fleetslam.merge.estimation import fit_similarity
from fleetslam.merge.occupancy_image import resample_matrix
from fleetslam.merge.prior import PRIOR_SIGMAS, MapPrior
from fleetslam.merge.refinement import WallICP
from fleetslam.merge.result import Similarity2D
from fleetslam.merge.verification import PairVerifier, Verdict, pixel_affine
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.se2 import wrap_angle

BINS = 180  # orientation histogram over [0, pi): 1 degree per bin
SEARCHES = ("coarse-to-fine", "full")
COARSE_BLOCK = 0.3  # metres: the coarse grid of "coarse-to-fine", a wall's length a few blocks
# Coarse peaks followed per rotation and the window (+-REACH shifts a level) around each: on
# bench_merge's dense fallback pairs 2 peaks or a reach of 2 found every transform "full" found;
# 3 and 3 keep a margin (1 peak missed 6 of 96: self-similar offices have near-equal peaks).
PEAKS, REACH = 3, 3
MIN_WALLS = 10  # wall cells (at the correlation's pixel size) each map needs for a hypothesis
# The rotation sweep of a windowed search: the ICP of a dense hypothesis walks from a few degrees
# off (refine_dense), so a step of 3 degrees leaves it at most 1.5; at most PRIOR_TURNS turns.
PRIOR_STEP, PRIOR_TURNS = np.radians(3.0), 41


def orientation_histogram(walls: np.ndarray) -> np.ndarray:
    """Gradient-magnitude weighted histogram (BINS,) of wall directions mod pi, image frame."""
    f = cv2.GaussianBlur(walls.astype(np.float32), (0, 0), 1.0)
    gx, gy = cv2.Sobel(f, cv2.CV_32F, 1, 0), cv2.Sobel(f, cv2.CV_32F, 0, 1)
    mag, ang = cv2.cartToPolar(gx, gy)
    idx = (np.floor((ang % np.pi) / np.pi * BINS).astype(np.int64)) % BINS
    return np.bincount(idx.ravel(), mag.ravel(), BINS)


def rotation_candidates(wa: np.ndarray, wb: np.ndarray, peaks: int = 4) -> list[float]:
    """Rotations (radians, b's image -> a's image, counter-clockwise in image coordinates with
    rows down) at the ``peaks`` best circular correlations of the orientation histograms, each
    also turned by pi."""
    ha, hb = orientation_histogram(wa), orientation_histogram(wb)
    corr = np.real(np.fft.ifft(np.fft.fft(ha) * np.conj(np.fft.fft(hb))))
    local = (corr >= np.roll(corr, 1)) & (corr >= np.roll(corr, -1))
    order = [i for i in np.argsort(-corr) if local[i]][:peaks]
    out = []
    for i in order:
        # parabolic refinement of the peak
        left, mid, right = corr[(i - 1) % BINS], corr[i], corr[(i + 1) % BINS]
        denom = left - 2 * mid + right
        shift = 0.5 * (left - right) / denom if denom != 0 else 0.0
        theta = (i + shift) * np.pi / BINS
        out += [theta, theta + np.pi]
    return out


def correlate_shift(target: np.ndarray, moving: np.ndarray) -> tuple[np.ndarray, float]:
    """The integer shift (drow, dcol) maximising sum target[x] * moving[x - shift] (FFT, zero
    padded), and that score."""
    h = target.shape[0] + moving.shape[0]
    w = target.shape[1] + moving.shape[1]
    ft = np.fft.rfft2(target, (h, w))
    fm = np.fft.rfft2(moving, (h, w))
    corr = np.fft.irfft2(ft * np.conj(fm), (h, w))
    k = int(np.argmax(corr))
    dr, dc = divmod(k, w)
    # indices past the middle are negative shifts
    dr = dr - h if dr > target.shape[0] else dr
    dc = dc - w if dc > target.shape[1] else dc
    return np.array([dr, dc]), float(corr.ravel()[k])


def block_sum(image: np.ndarray, f: int) -> np.ndarray:
    """The sums of the f x f blocks of ``image`` (rows, cols; zero padded at the end)."""
    h, w = image.shape
    padded = np.pad(image, ((0, -h % f), (0, -w % f)))
    return padded.reshape(padded.shape[0] // f, f, -1, f).sum(axis=(1, 3))


def blocks(cells: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray]:
    """The distinct blocks (K, 2) (row, col) of f x f cells holding ``cells`` (M, 2) (row, col
    >= 0) and how many of them each holds (K,)."""
    p = cells // f
    width = int(p[:, 1].max()) + 1
    keys, counts = np.unique(p[:, 0] * width + p[:, 1], return_counts=True)
    return np.stack([keys // width, keys % width], 1), counts.astype(np.float32)


def correlate_full(target: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """out[S + (kh - 1, kw - 1)] = sum_P kernel[P] * target[P + S] for every shift S at which
    the (kh, kw) kernel overlaps the target (zero outside it); float32 (OpenCV's DFT)."""
    kh, kw = kernel.shape
    grown = cv2.copyMakeBorder(target, kh - 1, kh - 1, kw - 1, kw - 1, cv2.BORDER_CONSTANT, 0)
    return cv2.matchTemplate(grown, kernel, cv2.TM_CCORR)


def local_peaks(score: np.ndarray, count: int) -> np.ndarray:
    """The ``count`` highest positive local maxima (3 x 3) of ``score``, as (K, 2) (row, col)."""
    grown = cv2.dilate(score, np.ones((3, 3), np.uint8))
    rows, cols = np.nonzero((score >= grown) & (score > 0.5))
    order = np.argsort(-score[rows, cols], kind="stable")[:count]
    return np.stack([rows[order], cols[order]], 1)


def window_best(
    framed: np.ndarray, cells: np.ndarray, counts: np.ndarray, centre: np.ndarray, reach: int
) -> tuple[np.ndarray, float]:
    """The best shift (row, col) within ``reach`` of ``centre`` of the ``cells`` (M, 2) weighted
    by ``counts`` (M,) over an image (H, W) given ``framed`` by one zero cell (H + 2, W + 2), so
    that a cell shifted off the image scores nothing, and its score sum counts * image."""
    d = np.arange(-reach, reach + 1)
    h, w = framed.shape[0] - 2, framed.shape[1] - 2
    rows = np.clip(cells[None, :, 0] + (centre[0] + d)[:, None], -1, h) + 1  # (K, M)
    cols = np.clip(cells[None, :, 1] + (centre[1] + d)[:, None], -1, w) + 1
    scores = framed[rows[:, None, :], cols[None, :, :]] @ counts  # (K, K) over the window
    i, j = np.unravel_index(int(np.argmax(scores)), scores.shape)
    return centre + np.array([d[i], d[j]]), float(scores[i, j])


def best_shifts(
    target: np.ndarray,
    movers: list[np.ndarray],
    levels: int = 2,
    peaks: int = 3,
    reach: int = 3,
) -> list[tuple[np.ndarray, float]]:
    """For each set of moving cells in ``movers`` ((M, 2) int (row, col) >= 0), an integer shift
    (drow, dcol) with a high score sum_m target[cell_m + shift] (zero outside ``target``, a
    non-negative (H, W) image) and that score: ``correlate_shift``'s best shift on the cells'
    canvas when one of the coarse peaks followed leads to it.

    Coarse to fine: a's image and b's cells summed over blocks of f = 2^``levels`` cells and
    cross-correlated by FFT there: at the block shift S, each cell of b in block P scores the
    sum of ``target`` over block P + S, which is the full-resolution score summed over the f x f
    shifts that carry that cell into that block. Summed, not subsampled, a thin wall still
    counts, with its length (max-pooled blocks lost 2 of 96 transforms on bench_merge's pairs
    with 2 peaks followed, summed ones none; with 3, neither). The ``peaks`` best local maxima
    of each mover are followed down the pyramid, f halving each level, scoring only the shifts
    within ``reach`` blocks of twice the shift above: (2 reach + 1)^2 shifts a level."""
    pyramid = [target] + [block_sum(target, 2**k) for k in range(1, levels + 1)]
    framed = [np.pad(t, 1) for t in pyramid]
    out = []
    for cells in movers:
        per_level = [blocks(cells, 2**k) for k in range(levels + 1)]
        p, counts = per_level[levels]
        weights = np.zeros(p.max(0) + 1, np.float32)
        weights[p[:, 0], p[:, 1]] = counts
        coarse = correlate_full(pyramid[levels], weights)
        best = (np.zeros(2, int), 0.0)
        for peak in local_peaks(coarse, peaks):
            shift = peak - np.array(weights.shape) + 1  # the block shift S of that peak
            for k in range(levels - 1, -1, -1):
                shift, score = window_best(framed[k], *per_level[k], 2 * shift, reach)
            if score > best[1]:
                best = (shift, score)
        out.append(best)
    return out


def pyramid_levels(pixel_size: float) -> int:
    """Levels for ``best_shifts``: top blocks of about ``COARSE_BLOCK`` metres, 1 to 4 levels."""
    return int(np.clip(np.round(np.log2(COARSE_BLOCK / pixel_size)), 1, 4))


def moved_cells(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points ``q`` (N, 2) as (col, row) in a's pixel coordinates, rounded to the cells (M, 2)
    (row, col) >= 0 of a canvas whose cell (0, 0) is at ``lo`` (col, row) in a's pixels."""
    lo = np.floor(q.min(0)).astype(int)
    idx = np.round(q - lo).astype(int)
    width = int(idx[:, 0].max()) + 1
    keys = np.unique(idx[:, 1] * width + idx[:, 0])  # several points may share a cell
    return np.stack([keys // width, keys % width], 1), lo


def prior_turns(candidates: list[float], prior: MapPrior) -> np.ndarray:
    """The rotations (radians, metric, b -> a) of a search windowed by ``prior``: those of
    ``candidates`` within ``PRIOR_SIGMAS`` sigma_theta of the prior's heading and a sweep of
    that window every ``PRIOR_STEP`` (coarser when it would take more than ``PRIOR_TURNS``),
    sorted by their offset from the prior's heading."""
    half = min(PRIOR_SIGMAS * prior.sigma_theta, np.pi)
    count = int(np.clip(np.ceil(2 * half / PRIOR_STEP) + 1, 1, PRIOR_TURNS))
    sweep = np.linspace(-half, half, count) if count > 1 else np.zeros(1)
    near = wrap_angle(np.asarray(candidates, float) - prior.theta)
    offsets = np.unique(np.concatenate([sweep, near[np.abs(near) <= half]]))
    return prior.theta + offsets


def window_scores(
    target: np.ndarray, cells: np.ndarray, weights: np.ndarray, centre: np.ndarray, reach: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """The scores sum_m weights_m target[cell_m + shift] of the ``cells`` (M, 2) (row, col) >= 0
    with ``weights`` (M,) over a non-negative (H, W) ``target`` (zero outside it), for every
    shift (drow, dcol) within ``reach`` (a disc) of ``centre``: (scores, lo), scores[i, j]
    being that of the shift lo + (i, j), -1 outside the disc; None when no shift of the window
    puts a cell on the target. Exact, by one template match over the window's crop of the
    target, whose cost is the window's and the cells' extent, not the target's."""
    canvas = np.zeros(cells.max(0) + 1, np.float32)
    canvas[cells[:, 0], cells[:, 1]] = weights
    size, shape = np.array(canvas.shape), np.array(target.shape)
    # the shifts of the window at which the canvas and the target overlap at all
    lo = np.maximum(centre - reach, 1 - size)
    hi = np.minimum(centre + reach, shape - 1)
    if np.any(hi < lo):
        return None
    crop = np.zeros(tuple(hi - lo + size), np.float32)
    src_lo, src_hi = np.maximum(lo, 0), np.minimum(hi + size, shape)
    inside = (
        slice(src_lo[0] - lo[0], src_hi[0] - lo[0]),
        slice(src_lo[1] - lo[1], src_hi[1] - lo[1]),
    )
    crop[inside] = target[src_lo[0] : src_hi[0], src_lo[1] : src_hi[1]]
    scores = cv2.matchTemplate(crop, canvas, cv2.TM_CCORR)
    rows, cols = np.ogrid[lo[0] : hi[0] + 1, lo[1] : hi[1] + 1]
    outside = (rows - centre[0]) ** 2 + (cols - centre[1]) ** 2 > reach**2
    scores[outside] = -1.0  # the prior's position error is isotropic: a disc, not a square
    return scores, lo


def windowed_shifts(
    target: np.ndarray,
    movers: list[np.ndarray],
    centres: list[np.ndarray],
    reach: int,
    levels: int,
    peaks: int = 2,
) -> list[tuple[np.ndarray, float] | None]:
    """For each set of moving cells in ``movers`` ((M, 2) int (row, col) >= 0), a shift (drow,
    dcol) near its ``centres`` entry, within about ``reach`` cells, with a high score
    sum_m target[cell_m + shift] (as ``best_shifts``), and that score; None when nothing of
    the window scores. Coarse to fine like ``best_shifts``, but the coarse level scores only
    the window's shifts (``window_scores`` on blocks of 2^``levels`` cells), whose ``peaks``
    best local maxima are followed down the pyramid (``window_best``, +-REACH a level)."""
    f = 2**levels
    pyramid = [target] + [block_sum(target, 2**k) for k in range(1, levels + 1)]
    framed = [np.pad(t, 1) for t in pyramid]
    out = []
    for cells, centre in zip(movers, centres, strict=True):
        per_level = [blocks(cells, 2**k) for k in range(levels + 1)]
        coarse = window_scores(
            pyramid[levels], *per_level[levels], np.floor_divide(centre, f), -(-reach // f) + 1
        )
        if coarse is None:
            out.append(None)
            continue
        scores, lo = coarse
        best = None
        for peak in local_peaks(scores, peaks):
            shift, score = lo + peak, float(scores[peak[0], peak[1]])
            for k in range(levels - 1, -1, -1):
                shift, score = window_best(framed[k], *per_level[k], 2 * shift, REACH)
            if best is None or score > best[1]:
                best = (shift, score)
        out.append(best)
    return out


def local_maxima(scores: list[float]) -> list[bool]:
    """Which entries of ``scores`` (in the order of a sweep) are at least their neighbours:
    the sweep's neighbouring rotations see one peak, and one start per peak is enough."""
    s = np.asarray(scores, float)
    left = np.concatenate([[-np.inf], s[:-1]])
    right = np.concatenate([s[1:], [-np.inf]])
    return list((s >= left) & (s >= right))


def dense_hypotheses(
    a: OccupancyMap,
    b: OccupancyMap,
    pixel_size: float,
    peaks: int = 4,
    tolerance: int = 1,
    search: str = "coarse-to-fine",
    prior: MapPrior | None = None,
) -> list[tuple[Similarity2D, float]]:
    """Candidate transforms b -> a (metric) with their wall-overlap scores (how many of b's wall
    cells land on a's walls dilated by ``tolerance`` pixels), best first: one per rotation
    candidate, its translation by cross-correlation on a's grid resampled to ``pixel_size``
    metres, searched by ``search`` (see ``SEARCHES``). With a ``prior`` (b's frame in a's,
    merge.prior), only rotations and translations within ``PRIOR_SIGMAS`` sigmas of it are
    searched (``prior_turns``, ``windowed_shifts``), one candidate per peak of the sweep."""
    ma, mb = resample_matrix(a, pixel_size), resample_matrix(b, pixel_size)
    wa, wb = ma == 1, mb == 1
    if wa.sum() < MIN_WALLS or wb.sum() < MIN_WALLS:
        return []
    kernel = np.ones((2 * tolerance + 1, 2 * tolerance + 1), np.uint8)
    target = cv2.dilate(wa.astype(np.uint8), kernel).astype(np.float32)
    to_a, to_b = pixel_affine(a, pixel_size), pixel_affine(b, pixel_size)
    rows, cols = np.nonzero(wb)
    pb_px = np.stack([cols, rows, np.ones_like(rows)], 0).astype(float)
    pb = (to_b @ pb_px)[:2].T  # b's wall centres, b's frame (metres)
    from_a = np.linalg.inv(to_a)
    # an image rotation with rows down is a metric rotation by -theta (up to the maps' yaw)
    turns = [sign * t for t in rotation_candidates(wa, wb, peaks) for sign in (1.0, -1.0)]
    if prior is not None:
        turns = list(prior_turns(turns, prior))
    placed = []  # per turn: b's walls turned, (col, row) in a's pixels; their cells; the offset
    for theta in turns:
        turned = Similarity2D(0.0, 0.0, theta).apply(pb)
        q = (from_a @ np.vstack([turned.T, np.ones(len(pb))]))[:2].T
        placed.append((q, *moved_cells(q)))
    if prior is not None:
        # the prior's translation in a's pixels (col, row), relative to no translation
        offset = from_a[:2, :2] @ np.array([prior.x, prior.y])
        reach = int(np.ceil(PRIOR_SIGMAS * prior.sigma_xy / pixel_size)) + 1
        centres = [np.round((lo + offset)[::-1]).astype(int) for _, _, lo in placed]
        movers = [cells for _, cells, _ in placed]
        found = windowed_shifts(target, movers, centres, reach, pyramid_levels(pixel_size))
        keep = local_maxima([-np.inf if f is None else f[1] for f in found])
        placed = [p for p, f, k in zip(placed, found, keep, strict=True) if f and k]
        shifts = [f for f, k in zip(found, keep, strict=True) if f and k]
    elif search == "full":
        shifts = []
        for _, cells, _ in placed:
            canvas = np.zeros(cells.max(0) + 1, np.float32)
            canvas[cells[:, 0], cells[:, 1]] = 1.0
            shifts.append(correlate_shift(target, canvas))
    else:
        movers = [cells for _, cells, _ in placed]
        shifts = best_shifts(target, movers, pyramid_levels(pixel_size), PEAKS, REACH)
    out = []
    for (q, _, lo), ((dr, dc), score) in zip(placed, shifts, strict=True):
        moved = q + np.array([dc, dr]) - lo  # b's walls in a's pixel coordinates
        pa = (to_a @ np.vstack([moved.T, np.ones(len(moved))]))[:2].T
        out.append((fit_similarity(pa, pb, with_scale=False), score))
    out.sort(key=lambda c: -c[1])
    return out


def hopeless_pair(verifier: PairVerifier) -> bool:
    """Whether no transform at all can pass ``verifier``: a map with fewer than ``MIN_WALLS``
    wall cells (nothing to correlate), or with fewer known cells than the overlap it needs."""
    walls = min(int((verifier.ma == 1).sum()), int((verifier.mb == 1).sum()))
    return walls < MIN_WALLS or min(verifier.known_a, verifier.known_b) < verifier.min_overlap_cells


def far_free_space(ma: np.ndarray, reach: int) -> np.ndarray:
    """a's known free cells (bool, on a's resampled grid ``ma``) farther than ``reach`` cells
    (Chebyshev) from all of a's walls."""
    size = 2 * reach + 1
    near = cv2.dilate((ma == 1).astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)
    return (ma == 0) & ~near


def overlap_evidence(ma: np.ndarray, mb: np.ndarray, far_free: np.ndarray) -> tuple[int, float]:
    """The cells known in both occupancy matrices (a's, and b's carried onto a's grid), and the
    share of b's walls on cells a knows that fall in ``far_free`` (0 when there are none)."""
    seen = (mb == 1) & (ma >= 0)
    walls = int(seen.sum())
    on_free = int((seen & far_free).sum())
    return int(((ma >= 0) & (mb >= 0)).sum()), on_free / walls if walls else 0.0


# Screens of a dense hypothesis before and during its ICP (issue 13). The ICP walks a hypothesis
# a long way: from rotation candidates up to 8 degrees off, by up to 4 m, and measured over the
# dense hypotheses of bench_merge's pairs (108 overlapping, 61 disjoint) the ones that ended
# accepted had before their ICP up to 56 % of b's walls on a's far free space yet at least 35 %
# overlap (need 30 %), and after the wide pass at least 83 % of their walls on a's walls.
OVERLAP_MARGIN = 0.75  # of the overlap verification needs, before the ICP
MAX_WALLS_ON_FREE = 2 / 3  # of b's walls on a's known free space, far from a's walls
WIDE_PASS_MARGIN = 2 / 3  # of the walls on walls verification needs, after the wide pass


def worth_refining(verifier: PairVerifier, transform: Similarity2D, far_free: np.ndarray) -> bool:
    """Whether a dense hypothesis (b -> a) may still pass ``verifier`` after its ICP, judged
    before it (a warp and two counts): the maps share at least ``OVERLAP_MARGIN`` of the known
    cells verification needs (an ICP moves maps by a few per cent of their area, not a
    quarter), and at most ``MAX_WALLS_ON_FREE`` of b's walls fall on ``far_free`` (see
    ``far_free_space``), a's free space where a does not see walls at all."""
    shared, on_free = overlap_evidence(verifier.ma, verifier.warp(transform), far_free)
    smaller = min(verifier.known_a, verifier.known_b)
    needed = max(verifier.min_overlap_cells, verifier.min_overlap_fraction * smaller)
    return shared >= OVERLAP_MARGIN * needed and on_free <= MAX_WALLS_ON_FREE


def settling(verifier: PairVerifier, verdict: Verdict) -> bool:
    """Whether a dense hypothesis, verified after the wide pass of its ICP, may pass
    ``verifier`` after the tight pass: at least ``WIDE_PASS_MARGIN`` of the wall agreement it
    will need. The tight pass only pairs walls within two pixels, starting where the wide one
    settled: it sharpens a fit, it does not find one."""
    need = verifier.wall_agreement_needed(None, checked=False)
    walls = verdict.wall_agreement
    return walls is not None and walls >= WIDE_PASS_MARGIN * need


def refine_dense(
    start: Similarity2D,
    icp: WallICP | None,
    verifier: PairVerifier,
    pixel_size: float,
    far_free: np.ndarray | None,
) -> tuple[Similarity2D, Verdict]:
    """A dense hypothesis (b -> a) refined by ``icp`` from up to half a metre, then from two
    pixels of ``pixel_size`` metres, and its verdict on the maps alone. With ``far_free`` (see
    ``far_free_space``), a hypothesis that ``worth_refining`` or ``settling`` gives no chance is
    verified where it stands instead of refined further: its verdict is a rejection."""
    check = dict(inliers=None, check_self_similarity=False)
    if icp is None or (far_free is not None and not worth_refining(verifier, start, far_free)):
        return start, verifier.verify(start, **check)
    # from a degree or so off: a wide pass, then a tight one from where it settled
    transform = icp.refine(start, max(0.5, 4 * pixel_size))
    if far_free is not None:
        verdict = verifier.verify(transform, **check)
        if not settling(verifier, verdict):
            return transform, verdict
    transform = icp.refine(transform, 2 * pixel_size)
    return transform, verifier.verify(transform, **check)


def icp_reach(verifier: PairVerifier, pixel_size: float) -> int:
    """The wide ICP radius of ``refine_dense`` in cells of the verifier's grid."""
    return int(np.ceil(max(0.5, 4 * pixel_size) / verifier.pixel_size - 1e-9))
