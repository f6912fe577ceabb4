"""Merging many maps into one (feature-based merging paper, Algorithm 2 and section 5): pairwise
registration with a registered pair method, placement of every map in the reference (first)
map's frame, and Bayesian certainty grid fusion of the accepted maps; reading and writing the
map_server files and ``merge.json`` for ``fleetslam merge``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from fleetslam.merge.fusion import fuse_maps, global_frame
from fleetslam.merge.graph import matching_options
from fleetslam.merge.methods import pair_method
from fleetslam.merge.options import MergeOptions
from fleetslam.merge.result import MapPlacement, MergeResult, PairResult, Similarity2D
from fleetslam.slam.errors import FleetslamError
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
    when either map is narrower than MIN_MATCH_CELLS cells: too small for any feature."""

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


def merge_maps(
    maps: Sequence[OccupancyMap],
    names: Sequence[str],
    options: MergeOptions | None = None,
    rng: np.random.Generator | None = None,
    files: Sequence[str | None] | None = None,
    **given,
) -> MergeResult:
    """Merge ``maps`` into the frame of the first one as ``options`` say (``MergeOptions``; the
    ``given`` keywords replace its fields or, if none, the pair method's options). Topology
    "star": each map is matched by the pair method against the reference, and failing that
    against maps already placed (transforms compose along the chain). "graph": every pair is
    matched and maps are placed along the maximum spanning tree of the matching topology graph
    (merge.graph), an edge when c = inliers / (8 + 0.3 matches) >= ``min_confidence``.
    Accepted maps are fused (log-odds, order independent; fusion "max" composites) into a
    global grid. Transforms are metric, map frame -> global frame."""
    if len(maps) == 0:
        raise FleetslamError("give at least one map to merge")
    if len(names) != len(maps) or len(set(names)) != len(names):
        raise FleetslamError("give every map one distinct name")
    options = MergeOptions.of(options, **given)
    resolution, fusion = options.resolution, options.fusion
    if resolution is not None:
        check_global_size(maps[0], resolution)
    rng = np.random.default_rng() if rng is None else rng
    files = list(files) if files is not None else [None] * len(maps)
    fn = refuse_small_maps(pair_method(options.method), options.method)
    pair = options.pair_keywords()

    def match(i: int, j: int) -> PairResult:
        return fn(maps[i], maps[j], name_a=names[i], name_b=names[j], rng=rng, **pair)

    if options.topology == "graph" or (options.topology == "auto" and len(maps) >= 3):
        from fleetslam.merge.graph import merge_by_graph

        def fuse(ms, ts, res):
            return checked_fuse(ms, ts, res, fusion)

        # the graph is given the guarded callable, so the method's own matching options
        # (brute force for "feature") are applied here, by name
        return merge_by_graph(
            maps,
            names,
            pair_method=fn,
            min_confidence=options.min_confidence,
            files=files,
            rng=rng,
            resolution=resolution,
            fuse=fuse,
            **matching_options(options.method, pair),
        )
    placed, pairs, reasons = place_maps(maps, names, match)
    placements = [
        MapPlacement(names[k], files[k], k in placed, placed.get(k), reasons.get(k))
        for k in range(len(maps))
    ]
    idx = sorted(placed)
    global_map = checked_fuse([maps[k] for k in idx], [placed[k] for k in idx], resolution, fusion)
    return MergeResult(names[0], placements, pairs, global_map)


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
    **given,
) -> MergeResult:
    """Read map_server maps, merge them (``merge_maps`` with ``options`` and the ``given``
    keywords; the first map is the reference) and write ``out_dir/global.yaml`` +
    ``global.pgm`` and ``out_dir/merge.json`` (strict JSON). FleetslamError, before any
    matching, for unknown names or options, a bad ``resolution``, an ``out_dir`` that cannot be
    used, and an unreadable or invalid map file."""
    if len(paths) < 2:
        raise FleetslamError("give at least two map YAML files to merge")
    options = MergeOptions.of(options, **given)
    out = OutputFolder(prepare_out_dir(out_dir))
    maps = [read_map(p) for p in paths]
    result = merge_maps(
        maps,
        map_names(paths),
        options,
        rng=np.random.default_rng(seed),
        files=[str(p) for p in paths],
    )
    write_map(result.global_map, out.path("global.yaml"))
    out.write_json(result.to_json(), "merge.json", indent=1)
    return result
