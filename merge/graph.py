"""Matching topology graph over many maps (image-stitching map fusion paper, "Map Fusion Method
Based on Image Stitching for Multi-robot SLAM", sections 3.1-3.2).

Every pair of maps is matched with a pair method; a pair becomes an edge when the verification
accepted it and its confidence c = inliers / (8 + 0.3 matches) is at least ``min_confidence``
(the paper eliminates matches with c < 1). Only the largest connected component is fused; its
maximum spanning tree (networkx, weight c) links every map to the reference, and each map's
transform is the composition of the pair transforms along its tree path. Maps outside the
component are reported unmerged with the reason.

The reference (global frame). The paper fixes the frame of "one of the local maps" in the
largest component. We keep the requested reference map's frame whenever its component is among
the largest (ties go to the reference), so the global frame is the first map's frame as the
merge.json contract says. If a strictly larger component leaves the reference out, that
component is fused (as the paper does) in the frame of its best connected map (largest summed
confidence), which ``MergeResult.reference`` then names, and the requested reference is reported
unmerged; ``keep_reference=True`` always fuses the reference's component instead.

Matching. The paper matches descriptors by brute force (3.1, step 3); with the feature method
the graph does the same by default (``merge.feature.BRUTE_FORCE``: mutual nearest neighbours,
no ratio test). On our synthetic maps it gives more matches and inliers than the ratio test; a
``ratio`` or ``cross_check`` given overrides it.

Robots joining late and leaving (the paper's section 3.1 incremental updates, "allows dynamic
addition or removal of robots"): ``TopologyGraph`` keeps pair results cached by map version, so a
merge every few seconds matches only the pairs in which a map changed.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, replace

import networkx as nx
import numpy as np

from fleetslam.merge.feature import FeatureOptions, brute_force
from fleetslam.merge.fusion import fuse_maps
from fleetslam.merge.methods import options_of
from fleetslam.merge.methods import pair_method as lookup_pair_method
from fleetslam.merge.result import MapPlacement, MergeResult, PairResult, Similarity2D
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import OccupancyMap


def matching_options(pair_method, options: dict) -> dict:
    """The keyword ``options`` for the pair method; for "feature", one ``options`` dataclass
    with brute-force matching (``merge.feature.BRUTE_FORCE``) unless ``ratio`` or
    ``cross_check`` is chosen (image-stitching paper 3.1, step 3)."""
    if pair_method != "feature":
        return dict(options)
    given = dict(options)
    base = given.pop("options", None)
    return {"options": brute_force(options_of(FeatureOptions, base, given, "feature"))}


def map_version(grid: OccupancyMap) -> str:
    """A digest of a map's content (cells, resolution, origin): equal digests, equal maps."""
    h = hashlib.blake2b(digest_size=16)
    h.update(np.ascontiguousarray(grid.probability).tobytes())
    h.update(np.asarray([*grid.shape, grid.resolution, *grid.origin], float).tobytes())
    return h.hexdigest()


def is_edge(pair: PairResult, min_confidence: float) -> bool:
    """Whether a pair result joins the matching topology graph: accepted by the verification,
    with a transform, and with confidence c >= ``min_confidence``."""
    return pair.accepted and pair.transform is not None and pair.confidence >= min_confidence


def topology_graph(names: Sequence[str], pairs: Sequence[PairResult], min_confidence: float):
    """The matching topology graph G (networkx): the maps as nodes, the pairs that pass
    ``is_edge`` as edges with attributes ``confidence`` and ``pair``."""
    g = nx.Graph()
    g.add_nodes_from(names)
    for p in pairs:
        if is_edge(p, min_confidence):
            g.add_edge(p.a, p.b, confidence=float(p.confidence), pair=p)
    return g


def choose_component(g, names: Sequence[str], reference: str, keep_reference: bool = False):
    """(component nodes, reference of that component): the reference's component when it is
    among the largest (or ``keep_reference``), else the largest component (ties by summed
    confidence, then by input order) in the frame of its map with the largest summed
    confidence."""
    order = {n: i for i, n in enumerate(names)}
    own = nx.node_connected_component(g, reference)
    components = list(nx.connected_components(g))
    largest = max(len(c) for c in components)
    if keep_reference or len(own) == largest:
        return own, reference

    def weight(c):
        return sum(d["confidence"] for _, _, d in g.subgraph(c).edges(data=True))

    best = max(
        (c for c in components if len(c) == largest),
        key=lambda c: (weight(c), -min(order[n] for n in c)),
    )
    degree = dict(g.subgraph(best).degree(weight="confidence"))
    return best, max(best, key=lambda n: (degree[n], -order[n]))


def tree_transforms(tree, reference: str) -> dict[str, Similarity2D]:
    """Each node's transform into the reference frame, composed along its path in ``tree``
    (edges carry ``pair``: a PairResult mapping pair.b's frame into pair.a's)."""
    out = {reference: Similarity2D()}
    for parent, child in nx.bfs_edges(tree, reference):
        pair = tree.edges[parent, child]["pair"]
        step = pair.transform if pair.a == parent else pair.transform.inverse()
        out[child] = out[parent].compose(step)
    return out


def _unmerged_reason(name: str, g, pairs: Sequence[PairResult], min_confidence: float) -> str:
    if g.degree(name) > 0:
        others = sorted(nx.node_connected_component(g, name))
        return f"in a smaller connected component ({', '.join(others)}) not linked to the reference"
    own = [p for p in pairs if name in (p.a, p.b)]
    if not own:
        return "no other map to match"
    best = max(own, key=lambda p: (p.accepted, p.confidence))
    other = best.b if best.a == name else best.a
    why = best.reason or f"confidence {best.confidence:.2f} < {min_confidence:g}"
    return f"no match accepted with confidence >= {min_confidence:g} (best, with {other}: {why})"


def place_maps(
    names: Sequence[str],
    pairs: Sequence[PairResult],
    min_confidence: float = 1.0,
    reference: str | None = None,
    keep_reference: bool = False,
) -> tuple[str, dict[str, Similarity2D], dict[str, str]]:
    """Sections 3.1-3.2 on given pair results: (reference, transform into the reference frame of
    every merged map, reason of every unmerged map)."""
    if not names:
        raise FleetslamError("merging needs at least one map")
    reference = names[0] if reference is None else reference
    g = topology_graph(names, pairs, min_confidence)
    component, ref = choose_component(g, names, reference, keep_reference)
    tree = nx.maximum_spanning_tree(g.subgraph(component), weight="confidence")
    placed = tree_transforms(tree, ref)
    reasons = {}
    for n in names:
        if n in placed:
            continue
        if n == reference:
            reasons[n] = f"not in the largest connected component (fused in {ref}'s frame)"
        else:
            reasons[n] = _unmerged_reason(n, g, pairs, min_confidence)
    return ref, placed, reasons


@dataclass
class _Entry:
    grid: OccupancyMap
    version: Hashable
    file: str | None


def default_fuse(maps: Sequence[OccupancyMap], transforms: Sequence[Similarity2D], resolution):
    """The global map by the shared certainty-grid fusion (log-odds, merge.fusion) at
    ``resolution`` metres per cell (None: the finest map's)."""
    return fuse_maps(list(maps), list(transforms), resolution=resolution)


class TopologyGraph:
    """The matching topology graph of the maps currently known, kept across merges: pair results
    are cached by the two maps' versions, so ``merge`` matches only pairs in which a map was
    added or changed. One step method: ``merge()``.

    ``pair_method``: a registered pair method name (``merge.methods``) or a callable
    ``fn(a, b, name_a=..., name_b=..., rng=..., **pair_options) -> PairResult`` (the graph
    also sets the result's a and b to the names). ``reference``: the name of the map whose
    frame is the global frame (default: the earliest added map still present).
    ``fuse(maps, transforms, resolution)`` returns the global map (``fuse=None``: none).
    ``rng`` seeds the pair methods, one child generator per new pair.
    """

    def __init__(
        self,
        pair_method: str | Callable = "feature",
        min_confidence: float = 1.0,
        reference: str | None = None,
        keep_reference: bool = False,
        fuse: Callable | None = default_fuse,
        resolution: float | None = None,
        rng: np.random.Generator | None = None,
        **pair_options,
    ):
        self.match = (
            lookup_pair_method(pair_method) if isinstance(pair_method, str) else pair_method
        )
        self.min_confidence = float(min_confidence)
        self.reference = reference
        self.keep_reference = keep_reference
        self.fuse = fuse
        self.resolution = resolution
        self.rng = np.random.default_rng() if rng is None else rng
        self.pair_options = matching_options(pair_method, pair_options)
        self._maps: dict[str, _Entry] = {}
        self._pairs: dict[tuple, PairResult] = {}
        self.matched_last = 0  # pair-method calls made by the last merge()

    # --- maps come, change and go ------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        """Names of the maps present, in the order they were added."""
        return list(self._maps)

    def add(self, name: str, grid: OccupancyMap, version: Hashable | None = None, file=None):
        """A robot joins: add its map. ``version`` (default: a digest of the content) tells
        later calls whether the map changed."""
        if name in self._maps:
            raise FleetslamError(f"map {name!r} is already in the graph; use update()")
        self._maps[name] = _Entry(grid, map_version(grid) if version is None else version, file)

    def update(self, name: str, grid: OccupancyMap, version: Hashable | None = None, file=None):
        """A robot's map changed (or maybe not: an equal version keeps its cached pairs)."""
        if name not in self._maps:
            raise FleetslamError(f"no map {name!r} in the graph; use add()")
        old = self._maps[name]
        version = map_version(grid) if version is None else version
        self._maps[name] = _Entry(grid, version, old.file if file is None else file)

    def put(self, name: str, grid: OccupancyMap, version: Hashable | None = None, file=None):
        """Add or update."""
        (self.update if name in self._maps else self.add)(name, grid, version, file)

    def remove(self, name: str) -> None:
        """A robot leaves: its map and every pair result with it are dropped."""
        if self._maps.pop(name, None) is None:
            raise FleetslamError(f"no map {name!r} in the graph")
        self._pairs = {k: v for k, v in self._pairs.items() if name not in (k[0], k[2])}

    # --- the step ------------------------------------------------------------------------------
    def pairs(self) -> list[PairResult]:
        """The pair result of every pair of present maps (a added before b), matching only those
        not cached for the maps' current versions."""
        names, out, fresh = self.names, [], {}
        self.matched_last = 0
        for i, na in enumerate(names):
            for nb in names[i + 1 :]:
                ea, eb = self._maps[na], self._maps[nb]
                key = (na, ea.version, nb, eb.version)
                pair = self._pairs.get(key)
                if pair is None:
                    child = np.random.default_rng(self.rng.integers(0, 2**63 - 1))
                    pair = self.match(
                        ea.grid, eb.grid, name_a=na, name_b=nb, rng=child, **self.pair_options
                    )
                    pair = replace(pair, a=na, b=nb)
                    self.matched_last += 1
                fresh[key] = pair
                out.append(pair)
        self._pairs = fresh  # stale versions go
        return out

    def merge(self) -> MergeResult:
        """Match what changed, build the graph, place the maps of the chosen component along the
        maximum spanning tree and fuse them. Raises FleetslamError when there is no map."""
        names = self.names
        if not names:
            raise FleetslamError("the topology graph holds no map")
        reference = self.reference if self.reference in self._maps else names[0]
        pairs = self.pairs()
        ref, placed, reasons = place_maps(
            names, pairs, self.min_confidence, reference, self.keep_reference
        )
        maps = [
            MapPlacement(n, self._maps[n].file, n in placed, placed.get(n), reasons.get(n))
            for n in names
        ]
        merged = [n for n in names if n in placed]
        global_map = None
        if self.fuse is not None:
            global_map = self.fuse(
                [self._maps[n].grid for n in merged], [placed[n] for n in merged], self.resolution
            )
        return MergeResult(ref, maps, pairs, global_map)


def merge_by_graph(
    maps: Sequence[OccupancyMap],
    names: Sequence[str] | None = None,
    pair_method: str | Callable = "feature",
    min_confidence: float = 1.0,
    reference: int | str = 0,
    files: Sequence[str | None] | None = None,
    **options,
) -> MergeResult:
    """Merge ``maps`` through the matching topology graph (image-stitching paper 3.2) in the
    frame of ``reference`` (index or name; default the first map). ``options`` go to
    ``TopologyGraph`` (keep_reference, fuse, resolution, rng) and on to the pair method."""
    names = [f"map{i}" for i in range(len(maps))] if names is None else list(names)
    if len(names) != len(maps) or len(set(names)) != len(names):
        raise FleetslamError("give one distinct name per map")
    if not maps:
        raise FleetslamError("merging needs at least one map")
    ref = names[reference] if isinstance(reference, int) else reference
    if ref not in names:
        raise FleetslamError(f"reference {ref!r} is not one of the maps: {', '.join(names)}")
    graph = TopologyGraph(pair_method, min_confidence, reference=ref, **options)
    for i, (n, m) in enumerate(zip(names, maps, strict=True)):
        graph.add(n, m, file=None if files is None else files[i])
    return graph.merge()
