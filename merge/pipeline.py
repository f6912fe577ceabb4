"""Merging many maps into one (feature-based merging paper, Algorithm 2 and section 5): pairwise
registration with a registered pair method, placement of every map in the reference (first)
map's frame, and Bayesian certainty grid fusion of the accepted maps; reading and writing the
map_server files and ``merge.json`` for ``fleetslam merge``."""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from fleetslam.merge.fusion import fuse_maps, global_frame
from fleetslam.merge.graph import (
    REUSE,
    MapEntry,
    PairCache,
    TopologyGraph,
    map_version,
    matching_options,
)
from fleetslam.merge.methods import pair_method, pair_method_kind
from fleetslam.merge.options import MergeOptions
from fleetslam.merge.prior import (
    MapPrior,
    check_priors,
    checked_pair,
    pair_priors,
    placement_checks,
    takes_prior,
)
from fleetslam.merge.result import MapPlacement, MergeResult, PairResult, Similarity2D
from fleetslam.slam.errors import FleetslamError, PluginError
from fleetslam.slam.map_server import read_map, write_map
from fleetslam.slam.occupancy_map import OccupancyMap, check_grid_size
from fleetslam.slam.output import OutputFolder, prepare_out_dir

# Maps narrower than this (cells) give no features to match, and OpenCV's detectors can fail
# on them (AKAZE on a one-row image corrupts memory): such a pair is rejected with a reason.
MIN_MATCH_CELLS = 4


def place_maps(
    maps: Sequence[OccupancyMap],
    names: Sequence[str],
    match,
) -> tuple[dict[int, Similarity2D], list[PairResult], dict[int, str]]:
    """Greedy placement around the reference (index 0): every unplaced map is matched against
    the reference first, then against the maps placed since, until no placement changes.
    ``match(i, j) -> PairResult`` registers map j into map i's frame. Returns the transforms
    (map -> reference frame) of the placed maps, every pair tried, and why the others failed."""
    placed: dict[int, Similarity2D] = {0: Similarity2D()}
    order = [0]
    tried: set[tuple[int, int]] = set()
    pairs: list[PairResult] = []
    last_reason: dict[int, str] = {}
    progress = True
    while progress:
        progress = False
        for j in range(1, len(maps)):
            if j in placed:
                continue
            for i in order:
                if (i, j) in tried:
                    continue
                tried.add((i, j))
                pair = match(i, j)
                pairs.append(pair)
                if pair.accepted and pair.transform is not None:
                    placed[j] = placed[i].compose(pair.transform)
                    order.append(j)
                    progress = True
                    break
                last_reason[j] = f"against {names[i]}: {pair.reason}"
    reasons = {j: last_reason.get(j, "not matched") for j in range(len(maps)) if j not in placed}
    return placed, pairs, reasons


def check_global_size(grid: OccupancyMap, resolution: float, what: str = "--resolution") -> None:
    """Refuse a global map resolution at which ``grid`` (the reference map: the global map
    holds it) alone would exceed the grid size limit."""
    xmin, xmax, ymin, ymax = grid.extent()
    check_grid_size(
        (ymax - ymin) / resolution, (xmax - xmin) / resolution, f"{what} {resolution:g}"
    )


def checked_fuse(maps, transforms, resolution: float | None, mode: str = "bayes") -> OccupancyMap:
    """``fuse_maps`` after checking that the global grid (default resolution: the finest merged
    map's) is within the grid size limit, so a far-off transform cannot allocate a huge grid."""
    if resolution is None:
        resolution = min(m.resolution * t.scale for m, t in zip(maps, transforms, strict=True))
    _, shape = global_frame(maps, transforms, resolution)
    check_grid_size(*shape, f"the global map at {resolution:g} metres per cell")
    return fuse_maps(maps, transforms, resolution, mode)


def refuse_small_maps(fn: Callable, method: str) -> Callable:
    """The pair method ``fn``, returning a rejected PairResult with a reason (not calling ``fn``)
    when either map is narrower than MIN_MATCH_CELLS cells: too small for any feature. Its
    signature is ``fn``'s (functools.wraps), so whether it takes a ``prior`` shows through."""

    @functools.wraps(fn)
    def match(a: OccupancyMap, b: OccupancyMap, name_a="a", name_b="b", **options) -> PairResult:
        for name, grid in ((name_a, a), (name_b, b)):
            if min(grid.shape) < MIN_MATCH_CELLS:
                h, w = grid.shape
                reason = (
                    f"{name} is too small to match ({h} x {w} cells; "
                    f"at least {MIN_MATCH_CELLS} a side)"
                )
                return PairResult(name_a, name_b, None, reason=reason, method=method)
        return fn(a, b, name_a=name_a, name_b=name_b, **options)

    return match


class Merger:
    """``merge_maps`` as one step method, ``merge()``, whose caches live as long as the object:
    the central merger of a run keeps one for the whole run (scenarios.merging), so a merge
    every few seconds matches only the pairs whose maps changed enough to matter
    (``options.rematch``, merge.options.RematchRule) and an unchanged merge returns at once.

    Both topologies go through it, each with its own PairCache (the graph matches with the
    method's graph options, brute force for "feature", the star with its own): the matching
    graph keeps every pair's result; the star's greedy placement asks the cache before each
    pair it tries, so a placed map whose edge to the reference still holds is placed again
    without a match. The fused global map is kept too, keyed by the merged maps' versions and
    transforms: when none of them changed it is not fused again.

    Deterministic: what is matched again depends only on the maps' contents (and priors), and
    each merge draws from its own ``rng``. A fresh Merger's first merge matches exactly what
    ``merge_maps`` always did (caches empty); ``merge_maps`` is that one-shot merge.

    Counters over all merges: ``pairs_matched`` (pair-method calls), ``pairs_reused`` (pair
    results taken from the caches instead), ``pair_seconds`` (the matched pairs' own
    seconds)."""

    def __init__(self, options: MergeOptions | None = None):
        self.options = MergeOptions() if options is None else options
        self.match = refuse_small_maps(pair_method(self.options.method), self.options.method)
        self.pair = self.options.pair_keywords()
        self.graph_cache = PairCache(self.options.rematch)
        self.star_cache = PairCache(self.options.rematch)
        self._fused: tuple | None = None  # (key, global map) of the latest fusion
        self.pairs_matched = self.pairs_reused = 0
        self.pair_seconds = 0.0

    def merge(
        self,
        maps: Sequence[OccupancyMap],
        names: Sequence[str],
        rng: np.random.Generator | None = None,
        files: Sequence[str | None] | None = None,
        priors: Mapping[str, MapPrior] | None = None,
    ) -> MergeResult:
        """Merge ``maps`` (each in its own metric frame) into the frame of the first one, as
        ``merge_maps`` says; ``rng`` seeds the pair methods of this merge; ``priors`` (map
        name -> merge.prior.MapPrior) narrow the search of the pairs that have one."""
        if len(maps) == 0:
            raise FleetslamError("give at least one map to merge")
        if len(names) != len(maps) or len(set(names)) != len(names):
            raise FleetslamError("give every map one distinct name")
        priors = check_priors(priors, list(names))
        o = self.options
        if o.resolution is not None:
            check_global_size(maps[0], o.resolution)
        rng = np.random.default_rng() if rng is None else rng
        files = list(files) if files is not None else [None] * len(maps)
        entries = [MapEntry(m, map_version(m), f) for m, f in zip(maps, files, strict=True)]
        if o.topology == "graph" or (o.topology == "auto" and len(maps) >= 3):
            result = self._graph(entries, list(names), rng, priors)
        else:
            result = self._star(entries, list(names), rng, priors)
        result.global_map = self._fuse(result, dict(zip(names, entries, strict=True)))
        return result

    def _graph(self, entries: list[MapEntry], names: list[str], rng, priors) -> MergeResult:
        # the graph is given the guarded callable, so the method's own matching options
        # (brute force for "feature") are applied here, by name
        graph = TopologyGraph(
            self.match,
            self.options.min_confidence,
            reference=names[0],
            fuse=None,
            rng=rng,
            cache=self.graph_cache,
            priors=priors,
            **matching_options(self.options.method, self.pair),
        )
        for n, e in zip(names, entries, strict=True):
            graph.add(n, e.grid, e.version, e.file)
        result = graph.merge()
        self.pairs_matched += graph.matched_last
        self.pairs_reused += graph.reused_last
        self.pair_seconds += sum(p.seconds for p in graph.matched_pairs)
        return result

    def _star(self, entries: list[MapEntry], names: list[str], rng, priors) -> MergeResult:
        order = [(a, b) for a in names for b in names if a != b]
        pair_prior = pair_priors(priors, names[0], order)
        with_prior = takes_prior(self.match)

        def match(i: int, j: int) -> PairResult:
            prior = pair_prior.get((names[i], names[j]))
            old, action = self.star_cache.lookup(
                names[i], entries[i], names[j], entries[j], prior=prior
            )
            if action == REUSE:
                self.pairs_reused += 1
                return old
            # STALE too: j is unplaced when tried, so nothing links it yet
            a, b = entries[i].grid, entries[j].grid
            given = {"prior": prior} if prior is not None and with_prior else {}
            pair = self.match(a, b, name_a=names[i], name_b=names[j], rng=rng, **self.pair, **given)
            pair = checked_pair(pair, prior)
            self.star_cache.store(names[i], entries[i], names[j], entries[j], pair, prior)
            self.pairs_matched += 1
            self.pair_seconds += pair.seconds
            return pair

        self.star_cache.begin(dict(zip(names, entries, strict=True)))
        placed, pairs, reasons = place_maps([e.grid for e in entries], names, match)
        self.star_cache.prune()
        placements = [
            MapPlacement(n, e.file, k in placed, placed.get(k), reasons.get(k))
            for k, (n, e) in enumerate(zip(names, entries, strict=True))
        ]
        placements = placement_checks(placements, names[0], priors, names[0])
        return MergeResult(names[0], placements, pairs, None, priors)

    def _fuse(self, result: MergeResult, entries: dict[str, MapEntry]) -> OccupancyMap:
        """The global map of ``result``'s merged maps, fused again only when a merged map's
        version or transform changed."""
        o = self.options
        merged = [m for m in result.maps if m.merged]
        key = (
            tuple((m.name, entries[m.name].version, m.transform) for m in merged),
            o.resolution,
            o.fusion,
        )
        if self._fused is None or self._fused[0] != key:
            grids = [entries[m.name].grid for m in merged]
            try:
                fused = checked_fuse(grids, [m.transform for m in merged], o.resolution, o.fusion)
            except FleetslamError as e:
                if not pair_method_kind(o.method).plugin:
                    raise
                # the plug-in's transforms spread the maps over a grid too large to allocate
                raise PluginError(
                    f"merge method {o.method!r} placed the maps too far apart to fuse ({e}): "
                    "check the transforms it returns (metres, b's map frame into a's)"
                ) from None
            self._fused = (key, fused)
        return self._fused[1]


def merge_maps(
    maps: Sequence[OccupancyMap],
    names: Sequence[str],
    options: MergeOptions | None = None,
    rng: np.random.Generator | None = None,
    files: Sequence[str | None] | None = None,
    priors: Mapping[str, MapPrior] | None = None,
    **given,
) -> MergeResult:
    """Merge ``maps`` into the frame of the first one as ``options`` say (``MergeOptions``; the
    ``given`` keywords replace its fields or, if none, the pair method's options).

    ``priors`` (map name -> merge.prior.MapPrior: the pose of that map's frame in the first
    map's frame, metres and radians, with 1-sigma uncertainties; the first map's own prior, if
    given, defines the frame the others are in): a pair whose two maps have one is searched
    near it first (merge.feature) but accepted only by the same verification; a verified
    transform that disagrees wins and the prior is reported refused (``prior`` of the pair and
    of the map in merge.json); a map nothing verifies is not placed at its prior. Topology
    "star": each map is matched by the pair method against the reference, and failing that
    against maps already placed (transforms compose along the chain). "graph": every pair is
    matched and maps are placed along the maximum spanning tree of the matching topology graph
    (merge.graph), an edge when c = inliers / (8 + 0.3 matches) >= ``min_confidence``.
    Accepted maps are fused (log-odds, order independent; fusion "max" composites) into a
    global grid. Transforms are metric, map frame -> global frame. One-shot: every pair needed
    is matched (a ``Merger`` kept across merges reuses what did not change)."""
    if len(maps) == 0:
        raise FleetslamError("give at least one map to merge")
    if len(names) != len(maps) or len(set(names)) != len(names):
        raise FleetslamError("give every map one distinct name")
    return Merger(MergeOptions.of(options, **given)).merge(maps, names, rng, files, priors)


def map_names(paths: Sequence[str | Path]) -> list[str]:
    """File stems, made distinct by the parent folder name and then a counter."""
    stems = [Path(p).stem for p in paths]
    names = []
    for p, s in zip(paths, stems, strict=True):
        name = s if stems.count(s) == 1 else f"{Path(p).resolve().parent.name}_{s}"
        base, k = name, 2
        while name in names:
            name, k = f"{base}_{k}", k + 1
        names.append(name)
    return names


def merge_files(
    paths: Sequence[str | Path],
    out_dir: str | Path,
    seed: int | None = 0,
    options: MergeOptions | None = None,
    priors: dict[str, MapPrior] | None = None,
    **given,
) -> MergeResult:
    """Read map_server maps, merge them (``merge_maps`` with ``options``, the ``given``
    keywords and the ``priors``, keyed by the maps' names, ``map_names``, e.g. from
    merge.prior.read_priors; the first map is the reference) and write
    ``out_dir/global.yaml`` + ``global.pgm`` and ``out_dir/merge.json`` (strict JSON).
    FleetslamError, before any matching, for unknown names or options, a prior for a map that
    is not merged (listing the maps' names), a bad ``resolution``, an ``out_dir`` that cannot
    be used, and an unreadable or invalid map file."""
    if len(paths) < 2:
        raise FleetslamError("give at least two map YAML files to merge")
    options = MergeOptions.of(options, **given)
    names = map_names(paths)
    priors = check_priors(priors, names)
    out = OutputFolder(prepare_out_dir(out_dir))
    maps = [read_map(p) for p in paths]
    result = merge_maps(
        maps,
        names,
        options,
        rng=np.random.default_rng(seed),
        files=[str(p) for p in paths],
        priors=priors,
    )
    write_map(result.global_map, out.path("global.yaml"))
    out.write_json(result.to_json(), "merge.json", indent=1)
    return result
