"""The feature-based pair method (feature-based merging paper, Algorithm 2): occupancy images at
a common pixel size (4.1), KAZE keypoints + SIFT descriptors (4.2-4.3), nearest-neighbour
matching with a ratio test (4.4), MSAC over a rigid or similarity model (4.6, Algorithm 1) and
verification by inlier cardinality and acceptance index (4.7.1). Registered as "feature".

Our additions, each measured in benchmarks/bench_merge.py: several hypotheses (MSAC again on the
outliers), each refined by ICP on the wall cells (merge.refinement), and verification beyond
omega (walls on walls, overlap share, self-similarity; merge.verification), because building
maps are self-similar (corridors, rooms alike, 180-degree near-symmetry) and omega, dominated
by agreeing free cells, stays near 0.9 for wrong transforms."""

from __future__ import annotations

import time
from collections import OrderedDict
from contextlib import contextmanager
from dataclasses import dataclass, replace

import cv2
import numpy as np

from fleetslam.merge.correlation import (
    SEARCHES,
    dense_hypotheses,
    far_free_space,
    hopeless_pair,
    icp_reach,
    refine_dense,
)
from fleetslam.merge.estimation import ESTIMATORS, MODELS, SampleConsensus
from fleetslam.merge.features import (
    DESCRIPTORS,
    FeatureExtractor,
    Features,
    check_combination,
    match_features,
)
from fleetslam.merge.methods import options_of, register_pair_method
from fleetslam.merge.occupancy_image import OccupancyImage, map_version, occupancy_image
from fleetslam.merge.prior import MapPrior, agrees_with, gate_correspondences
from fleetslam.merge.refinement import WallICP
from fleetslam.merge.result import PairResult, Similarity2D, confidence
from fleetslam.merge.verification import MIN_ACCEPTANCE, MIN_INLIERS, PairVerifier, Verdict
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.registry import one_of


def frontier_mask(oi: OccupancyImage, margin: int) -> np.ndarray | None:
    """Detection mask (uint8, 255 = allowed) excluding pixels within ``margin`` of a frontier
    (free next to unknown): there walls are cut by the limit of exploration or of a crop, and
    their ends are not features of the world."""
    if margin <= 0:
        return None
    m = np.pad(oi.matrix, oi.pad, constant_values=-1)
    unknown = (m == -1).astype(np.uint8)
    near_unknown = cv2.dilate(unknown, np.ones((3, 3), np.uint8)).astype(bool)
    frontier = (m == 0) & near_unknown
    size = 2 * margin + 1
    blocked = cv2.dilate(frontier.astype(np.uint8), np.ones((size, size), np.uint8))
    return np.where(blocked > 0, 0, 255).astype(np.uint8)


def extract(oi: OccupancyImage, extractor: FeatureExtractor, margin: int) -> Features:
    return extractor.extract(oi.image, frontier_mask(oi, margin))


class FeatureCache:
    """Occupancy images and their features, computed once per map content and rendering: the
    central merger matches every map against every other one, merge after merge, and a map
    that did not change renders and extracts to the same bytes every time (KAZE, SIFT and the
    other detectors here are deterministic functions of the image; none draws from OpenCV's
    RNG, so skipping them leaves the RNG stream of a pair untouched and results bit-identical).

    The key is the map's content digest (``merge.occupancy_image.map_version``), the pixel size
    (metres) and every option that changes the image or its features (unknown grey, blur, wall
    radius, detector, descriptor, frontier margin). Least recently used entries go beyond
    ``max_entries`` or ``max_bytes`` (images, matrices and descriptors counted), so old versions
    of a growing map fall out on their own. An entry keeps no reference to its map: a hit is
    handed back with the caller's (equal) map as its ``grid``."""

    def __init__(self, max_entries: int = 192, max_bytes: int = 128 * 2**20):
        self.max_entries, self.max_bytes = max_entries, max_bytes
        self._entries: OrderedDict[tuple, tuple[OccupancyImage, Features, int]] = OrderedDict()
        self._bytes = 0
        self._off = False
        self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def clear(self) -> None:
        self._entries.clear()
        self._bytes = 0

    @contextmanager
    def disabled(self):
        """Within: every image and its features are computed afresh, nothing is kept (the
        merger's "before issue 13" mode, for the benchmark's before/after)."""
        was, self._off = self._off, True
        try:
            yield self
        finally:
            self._off = was

    def image_features(
        self, grid: OccupancyMap, pixel_size: float, o: FeatureOptions
    ) -> tuple[OccupancyImage, Features]:
        """The occupancy image of ``grid`` at ``pixel_size`` metres per pixel rendered as ``o``
        says, and its features kept ``o.frontier_margin`` pixels from frontiers. On a hit the
        features' timings are 0 (nothing was detected or described this time). The arrays are
        read-only: they are shared with later calls."""
        key = (
            map_version(grid),
            float(pixel_size),
            o.unknown_value,
            o.blur,
            o.wall_radius,
            o.detector,
            o.descriptor,
            o.frontier_margin,
        )
        hit = None if self._off else self._entries.get(key)
        if hit is not None:
            self._entries.move_to_end(key)
            self.hits += 1
            oi, f, _ = hit
            return replace(oi, grid=grid), replace(f, t_detection=0.0, t_description=0.0)
        self.misses += 1
        render = dict(unknown_value=o.unknown_value, blur=o.blur, wall_radius=o.wall_radius)
        oi = occupancy_image(grid, pixel_size, **render)
        f = extract(oi, FeatureExtractor(o.detector, o.descriptor), o.frontier_margin)
        if self._off:
            return oi, f
        arrays = [a for a in (oi.image, oi.matrix, f.points, f.descriptors) if a is not None]
        for a in arrays:
            a.flags.writeable = False
        size = sum(a.nbytes for a in arrays)
        self._entries[key] = (replace(oi, grid=None), f, size)
        self._bytes += size
        while len(self._entries) > self.max_entries or self._bytes > self.max_bytes:
            self._bytes -= self._entries.popitem(last=False)[1][2]
        return oi, f


# One per process, like functools.lru_cache: the pair method's signature (merge.methods) has no
# room for a cache argument, and entries are keyed by content, so sharing them is always safe.
FEATURE_CACHE = FeatureCache()


def _distinct(t: Similarity2D, u: Similarity2D, at: np.ndarray, distance: float) -> bool:
    """Whether two transforms place the points ``at`` (N >= 1, 2) more than ``distance`` apart."""
    return bool(np.max(np.linalg.norm(t.apply(at) - u.apply(at), axis=1)) > distance)


def probe_points(b: OccupancyMap, matched: np.ndarray) -> np.ndarray:
    """Points (N >= 1, 2) of map b's frame (metres) at which two transforms are compared: the
    matched keypoints, or, when there are none (a map too small or too plain for features, whose
    hypotheses all come from the dense fallback), the corners of b's extent."""
    if len(matched):
        return matched
    xmin, xmax, ymin, ymax = b.extent()
    return np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]], float)


@dataclass
class Hypothesis:
    """A transform b -> a, the indices of its feature inliers among the matches, its verdict."""

    inliers: np.ndarray
    transform: Similarity2D
    verdict: Verdict
    dense: bool = False  # from merge.correlation, not from feature matches


def find_hypotheses(
    pa: np.ndarray,
    pb: np.ndarray,
    consensus: SampleConsensus,
    icp: WallICP | None,
    verifier: PairVerifier,
    rng: np.random.Generator,
    max_hypotheses: int,
    min_inliers: int,
    refine_radius: float,
    with_scale: bool,
) -> list[Hypothesis]:
    """Up to ``max_hypotheses`` transforms for the correspondences pa[i] <-> pb[i] (metres):
    each from MSAC/RANSAC on the matches the earlier ones left out (sequential consensus),
    refined by ICP within ``refine_radius`` metres and verified (without the costly
    self-similarity check)."""
    out: list[Hypothesis] = []
    rest = np.arange(len(pa))
    while len(out) < max_hypotheses and len(rest) >= 2:
        found = consensus.estimate(pa[rest], pb[rest], rng)
        if found.transform is None or (out and found.inlier_count < min_inliers):
            break
        transform = found.transform
        if icp is not None:
            transform = icp.refine(transform, refine_radius, with_scale)
        verdict = verifier.verify(transform, found.inlier_count, check_self_similarity=False)
        out.append(Hypothesis(rest[found.inliers], transform, verdict))
        rest = rest[~found.inliers]
    return out


def choose(
    hypotheses: list[Hypothesis], ambiguity_ratio: float, at: np.ndarray, distance: float
) -> tuple[Hypothesis, Hypothesis | None]:
    """The accepted hypothesis with the most walls on walls (else the first one), and a rival:
    another accepted one at least ``distance`` metres away at the points ``at`` with at least
    ``ambiguity_ratio`` of that support (None when the winner stands alone)."""
    accepted = [h for h in hypotheses if h.verdict.accepted]
    if not accepted:
        return hypotheses[0], None
    best = max(accepted, key=lambda h: h.verdict.wall_matches)
    for other in accepted:
        close = other.verdict.wall_matches >= ambiguity_ratio * best.verdict.wall_matches
        if other is not best and close and _distinct(other.transform, best.transform, at, distance):
            return best, other
    return best, None


def dense_fallback_hypotheses(
    a: OccupancyMap,
    b: OccupancyMap,
    pixel_size: float,
    icp: WallICP | None,
    verifier: PairVerifier,
    pa: np.ndarray,
    pb: np.ndarray,
    threshold: float,
    candidates: int,
    dense_search: str = "coarse-to-fine",
    prior: MapPrior | None = None,
) -> list[Hypothesis]:
    """Hypotheses from merge.correlation (orientation spectrum + wall cross-correlation) when the
    features gave none that passes: the ``candidates`` best, refined by ICP from up to half a
    metre and verified on the maps alone; their inliers are the feature matches they explain.
    With a ``prior`` (b's frame in a's), the correlation searches only the window around it
    (merge.correlation.dense_hypotheses).

    ``dense_search`` (merge.correlation.SEARCHES): "full" is the search and the refinement of
    every candidate as before issue 13; "coarse-to-fine" searches coarse to fine, gives up at
    once on a pair no transform can pass, and spares the ICP of hypotheses that cannot pass
    (see merge.correlation.refine_dense) or that start within two pixels of a better one."""
    screen = dense_search != "full"
    if screen and hopeless_pair(verifier):
        return []
    far_free = far_free_space(verifier.ma, icp_reach(verifier, pixel_size)) if screen else None
    corners = probe_points(b, np.zeros((0, 2)))
    out, starts = [], []
    found = dense_hypotheses(a, b, pixel_size, search=dense_search, prior=prior)
    for start, _score in found[:candidates]:
        if screen and any(not _distinct(start, s, corners, 2 * pixel_size) for s in starts):
            continue  # its ICP would retrace that of the better one
        starts.append(start)
        transform, verdict = refine_dense(start, icp, verifier, pixel_size, far_free)
        near = np.linalg.norm(transform.apply(pb) - pa, axis=1) < threshold if len(pa) else []
        out.append(Hypothesis(np.nonzero(near)[0], transform, verdict, dense=True))
    return out


def prior_hypotheses(
    a: OccupancyMap,
    b: OccupancyMap,
    pixel_size: float,
    pa: np.ndarray,
    pb: np.ndarray,
    prior: MapPrior,
    consensus: SampleConsensus,
    icp: WallICP | None,
    verifier: PairVerifier,
    rng: np.random.Generator,
    o: FeatureOptions,
    threshold: float,
) -> list[Hypothesis]:
    """Hypotheses (b -> a) consistent with ``prior`` (b's frame in a's, merge.prior): MSAC or
    RANSAC on the tentative correspondences pa[i] <-> pb[i] (metres) that the prior's
    prediction gates (``gate_correspondences``, within ``threshold`` metres beyond its
    sigmas), then, if none passes and ``o.dense_fallback``, the dense search in the prior's
    window on the maps at ``pixel_size`` metres. Only hypotheses that still agree with the
    prior after their ICP are kept: the others are the unrestricted search's to find."""
    idx = np.nonzero(gate_correspondences(prior, pa, pb, threshold))[0]
    out = find_hypotheses(
        pa[idx],
        pb[idx],
        consensus,
        icp,
        verifier,
        rng,
        o.max_hypotheses,
        o.min_inliers,
        2 * threshold,
        o.model == "similarity",
    )
    for h in out:
        h.inliers = idx[h.inliers]
    out = [h for h in out if agrees_with(h.transform, prior)]
    if o.dense_fallback and not any(h.verdict.accepted for h in out):
        # the window holds few distinct peaks: half the candidates spare ICPs on pairs the
        # prior puts where the maps do not fit
        candidates = max(2, o.dense_candidates // 2)
        found = dense_fallback_hypotheses(
            a, b, pixel_size, icp, verifier, pa, pb, threshold, candidates, o.dense_search, prior
        )
        out += [h for h in found if agrees_with(h.transform, prior)]
    return out


def decide(
    hypotheses: list[Hypothesis],
    verifier: PairVerifier,
    o: FeatureOptions,
    at: np.ndarray,
    distance: float,
) -> tuple[Hypothesis, Hypothesis | None, Verdict] | None:
    """The winner of ``hypotheses`` (``choose``), its rival and its final verdict (with the
    costly self-similarity check when it passed the others); None without hypotheses."""
    if not hypotheses:
        return None
    best, rival = choose(hypotheses, o.ambiguity_ratio, at, distance)
    verdict = best.verdict
    if verdict.accepted:  # the costly self-similarity check, for the winner only
        verdict = verifier.verify(best.transform, None if best.dense else len(best.inliers))
    return best, rival, verdict


def passed(decision: tuple[Hypothesis, Hypothesis | None, Verdict] | None) -> bool:
    """Whether ``decide`` accepted its winner with no rival."""
    return decision is not None and decision[2].accepted and decision[1] is None


RATIO = 0.95  # Lowe's ratio test of the matches (feature-based merging paper 4.4)
# The image-stitching paper matches by brute force (3.1, step 3): mutual nearest neighbours, no
# ratio test; the matching graph and relocalization match so unless told otherwise.
BRUTE_FORCE = {"cross_check": True, "ratio": 1.0}


@dataclass(frozen=True)
class FeatureOptions:
    """The options of the feature pair method (see ``feature_pair``), checked when built.

    Images: rendered at ``pixel_size`` metres per pixel (None or "coarse": the coarser map
    resolution, at least ``min_pixel_size``; "fine": the finer one), unknown cells at grey
    ``unknown_value``, walls thickened by ``wall_radius`` pixels and blurred by ``blur``
    pixels; keypoints kept ``frontier_margin`` pixels from exploration frontiers. Matching: the
    ``ratio`` test (None: RATIO, or 1.0 in the matching graph) and, with ``cross_check``
    (None: off, or on in the matching graph), mutual nearest neighbours only. Estimation:
    ``estimator`` with ``model`` at an inlier threshold of ``threshold_px`` pixels, at most
    ``max_trials`` trials for ``confidence_level``, up to ``max_hypotheses`` hypotheses, each
    refined by ICP on the walls (``refine``); ``dense_fallback`` tries ``dense_candidates``
    correlation hypotheses when none passes. Verification (merge.verification): at least
    ``min_inliers`` inliers, omega >= ``min_acceptance``, walls on walls >= ``min_wall_agreement``
    (``distinct_wall_agreement`` for an overlap that fits nowhere else) within
    ``wall_tolerance`` metres, overlap >= ``min_overlap_fraction`` of the smaller map,
    self-similarity < ``max_self_similarity``; a rival hypothesis with ``ambiguity_ratio`` of the
    winner's support rejects the pair. ``fallback_pixel_sizes`` (metres): pixel sizes tried
    again, in order, when nothing is accepted at the first one."""

    detector: str = "kaze"
    descriptor: str = "sift"
    estimator: str = "msac"
    model: str = "rigid"
    pixel_size: float | str | None = None
    min_pixel_size: float = 0.08
    ratio: float | None = None
    cross_check: bool | None = None
    threshold_px: float = 2.0
    max_trials: int = 1000
    confidence_level: float = 0.99
    min_inliers: int = MIN_INLIERS
    min_acceptance: float = MIN_ACCEPTANCE
    min_wall_agreement: float = 0.97
    distinct_wall_agreement: float = 0.9
    min_overlap_fraction: float = 0.3
    max_self_similarity: float = 0.97
    ambiguity_ratio: float = 0.8
    max_hypotheses: int = 3
    refine: bool = True
    dense_fallback: bool = True
    wall_tolerance: float = 0.1
    dense_candidates: int = 6
    frontier_margin: int = 3
    unknown_value: int = 128
    blur: float = 1.0
    wall_radius: int = 1
    fallback_pixel_sizes: tuple[float, ...] = ()
    # how the dense fallback searches and screens (merge.correlation.SEARCHES; "full": as
    # before issue 13, for before/after benchmarks)
    dense_search: str = "coarse-to-fine"

    def __post_init__(self):
        check_combination(self.detector, self.descriptor)
        ESTIMATORS.lookup(self.estimator)
        one_of(self.model, MODELS, "model")
        one_of(self.dense_search, SEARCHES, "dense_search")
        if isinstance(self.pixel_size, str) and self.pixel_size not in ("coarse", "fine"):
            raise FleetslamError(
                f"pixel_size is metres, 'coarse' or 'fine', not {self.pixel_size!r}"
            )


def pair_verifier(a: OccupancyMap, b: OccupancyMap, cell: float, o: FeatureOptions) -> PairVerifier:
    """The verification (merge.verification) of b -> a transforms with the thresholds of
    ``o``, on the maps at ``cell`` metres (the coarser map resolution)."""
    return PairVerifier(
        a,
        b,
        cell,
        min_inliers=o.min_inliers,
        min_acceptance=o.min_acceptance,
        min_wall_agreement=o.min_wall_agreement,
        min_overlap_fraction=o.min_overlap_fraction,
        max_self_similarity=o.max_self_similarity,
        tolerance_m=o.wall_tolerance,
        distinct_wall_agreement=o.distinct_wall_agreement,
    )


def brute_force(options: FeatureOptions) -> FeatureOptions:
    """``options`` with brute-force matching (``BRUTE_FORCE``) where ratio and cross_check were
    left to the caller (None): the matching graph's and relocalization's default."""
    chosen = {k: v for k, v in BRUTE_FORCE.items() if getattr(options, k) is None}
    return replace(options, **chosen) if chosen else options


def _feature_pair_at(
    a: OccupancyMap,
    b: OccupancyMap,
    name_a: str,
    name_b: str,
    rng: np.random.Generator | None,
    o: FeatureOptions,
    prior: MapPrior | None = None,
) -> PairResult:
    """Match map ``b`` against map ``a`` once, at the pixel size ``o.pixel_size``: the
    PairResult's transform maps b's metric frame into a's (p_a = s R p_b + t). Both maps are
    rendered at one pixel size so features share one scale; verification and ICP work at the
    maps' own (coarser) resolution.

    With a ``prior`` (b's frame in a's, merge.prior) the hypotheses consistent with it are
    searched first (``prior_hypotheses``) and decided on alone, by the same verification;
    when none passes, the search below runs as without a prior and ``prior_search`` says so.

    Steps: occupancy images, keypoints away from exploration frontiers, nearest-neighbour
    matches, then up to ``o.max_hypotheses`` MSAC/RANSAC hypotheses, each from the outliers of
    the previous ones, each refined by ICP on the walls and verified. The accepted hypothesis
    with the most walls on walls wins; a distinct accepted one with at least
    ``o.ambiguity_ratio`` of that support means the maps fit two ways (symmetric or repeated
    structure): rejected."""
    t0 = time.perf_counter()
    rng = np.random.default_rng() if rng is None else rng
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    coarse = max(a.resolution, b.resolution)
    pixel_size = o.pixel_size
    if pixel_size is None or pixel_size == "coarse":
        pixel_size = max(coarse, o.min_pixel_size)
    elif pixel_size == "fine":
        pixel_size = min(a.resolution, b.resolution)
    pixel_size = float(pixel_size)
    # images and features come from the cache when the same map content was seen before
    ia, fa = FEATURE_CACHE.image_features(a, pixel_size, o)
    ib, fb = FEATURE_CACHE.image_features(b, pixel_size, o)
    norm = DESCRIPTORS.lookup(o.descriptor).norm
    result = PairResult(name_a, name_b, None, method="feature")
    result.keypoints_a, result.keypoints_b = len(fa), len(fb)
    result.t_detection = fa.t_detection + fb.t_detection
    result.t_description = fa.t_description + fb.t_description

    t1 = time.perf_counter()
    ratio = RATIO if o.ratio is None else o.ratio
    pairs = match_features(fa, fb, norm, ratio, bool(o.cross_check))
    result.t_matching = time.perf_counter() - t1
    result.matches = len(pairs)
    pa = ia.pixel_to_world(fa.points[pairs[:, 0]]) if len(pairs) else np.zeros((0, 2))
    pb = ib.pixel_to_world(fb.points[pairs[:, 1]]) if len(pairs) else np.zeros((0, 2))

    t2 = time.perf_counter()
    threshold = o.threshold_px * pixel_size  # metres
    consensus = SampleConsensus(o.estimator, o.model, threshold, o.max_trials, o.confidence_level)
    verifier = pair_verifier(a, b, coarse, o)
    icp = WallICP(a, b) if o.refine else None
    at, distance = probe_points(b, pb), 4 * pixel_size  # where rivals are told apart
    decision = None
    if prior is not None:
        hypotheses = prior_hypotheses(
            a, b, coarse, pa, pb, prior, consensus, icp, verifier, rng, o, threshold
        )
        decision = decide(hypotheses, verifier, o, at, distance)
        if passed(decision):
            result.prior_search = "found near the prior"
        else:
            why = "none near it" if decision is None else decision[2].reason or "ambiguous"
            result.prior_search = (
                f"nothing consistent with the prior verified ({why}): searched without it"
            )
            decision = None
    if decision is None:
        hypotheses = find_hypotheses(
            pa,
            pb,
            consensus,
            icp,
            verifier,
            rng,
            o.max_hypotheses,
            o.min_inliers,
            2 * threshold,  # the ICP search radius
            o.model == "similarity",
        )
        if o.dense_fallback and not any(h.verdict.accepted for h in hypotheses):
            hypotheses += dense_fallback_hypotheses(
                a, b, coarse, icp, verifier, pa, pb, threshold, o.dense_candidates, o.dense_search
            )
        decision = decide(hypotheses, verifier, o, at, distance)
    result.t_estimation = time.perf_counter() - t2

    def finish(accepted: bool, reason: str | None) -> PairResult:
        result.accepted, result.reason = accepted, reason
        result.seconds = time.perf_counter() - t0
        return result

    if min(len(fa), len(fb)) < 2 and not any(h.verdict.accepted for h in hypotheses):
        return finish(False, f"too few keypoints ({len(fa)} in {name_a}, {len(fb)} in {name_b})")
    if decision is None:
        return finish(False, f"no consistent transform among {len(pairs)} matches")
    best, rival, verdict = decision
    result.transform, result.inliers = best.transform, len(best.inliers)
    if best.dense:
        result.method = "feature (dense fallback)"
    result.confidence = confidence(result.inliers, result.matches)
    result.inlier_points_a, result.inlier_points_b = pa[best.inliers], pb[best.inliers]
    result.acceptance_index = verdict.acceptance_index
    result.wall_agreement = verdict.wall_agreement
    result.overlap_fraction = verdict.overlap_fraction
    result.self_similarity = verdict.self_similarity
    if not verdict.accepted:
        return finish(False, verdict.reason)
    if rival is not None:
        return finish(
            False,
            f"ambiguous: two transforms fit (walls on walls: {rival.verdict.wall_matches} "
            f"and {verdict.wall_matches} cells, {len(rival.inliers)} and {len(best.inliers)} "
            "inliers; repeated or symmetric structure)",
        )
    return finish(True, None)


@register_pair_method("feature", FeatureOptions)
def feature_pair(
    a: OccupancyMap,
    b: OccupancyMap,
    name_a: str = "a",
    name_b: str = "b",
    rng: np.random.Generator | None = None,
    options: FeatureOptions | None = None,
    prior: MapPrior | None = None,
    **given: object,
) -> PairResult:
    """The feature pair method: b's frame -> a's frame (p_a = s R p_b + t, metres), with
    ``options`` (default ``FeatureOptions()``) and the ``given`` keywords replacing its fields
    (an unknown one is a FleetslamError with "did you mean"). ``prior``: b's frame in a's
    with its uncertainty (merge.prior), searched near first at every pixel size (see
    ``_feature_pair_at``); it never changes what verification accepts. When no transform is
    accepted at the first pixel size, features are detected again on images of each of
    ``fallback_pixel_sizes`` metres (unless equal to the first), which sees the walls at other
    scales; the first accepted result wins, else the first attempt's rejection is reported.
    ``seconds`` and the timings add up over the attempts."""
    o = options_of(FeatureOptions, options, given, "feature")
    first = _feature_pair_at(a, b, name_a, name_b, rng, o, prior)
    if first.accepted or o.pixel_size not in (None, "coarse"):
        return first
    used = max(a.resolution, b.resolution, o.min_pixel_size)
    spent = first.seconds
    for size in o.fallback_pixel_sizes:
        if abs(size - used) < 0.01 * used:
            continue
        again = _feature_pair_at(a, b, name_a, name_b, rng, replace(o, pixel_size=size), prior)
        spent += again.seconds
        if again.accepted:
            again.seconds = spent
            return again
    first.seconds = spent
    return first
