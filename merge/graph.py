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
addition or removal of robots"): ``TopologyGraph`` keeps pair results in a ``PairCache``, so a
merge every few seconds matches only the pairs in which a map changed. By default a pair is
matched again whenever one of its maps changed at all; with a ``RematchRule`` (the central
merger of a run, merge.pipeline.Merger) only when a map changed enough to matter, so the
merger's CPU per period grows with the maps that changed, not with all pairs.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field, replace

import cv2
import networkx as nx
import numpy as np

from fleetslam.merge.feature import FeatureOptions, brute_force
from fleetslam.merge.fusion import fuse_maps
from fleetslam.merge.methods import options_of
from fleetslam.merge.methods import pair_method as lookup_pair_method
from fleetslam.merge.occupancy_image import map_version
from fleetslam.merge.options import RematchRule
from fleetslam.merge.prior import (
    MapPrior,
    checked_pair,
    pair_priors,
    placement_checks,
    takes_prior,
)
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
class MapEntry:
    """A map as a merge sees it: the grid, its version (equal versions, equal content) and the
    file it came from (None in a run)."""

    grid: OccupancyMap
    version: Hashable
    file: str | None = None


@dataclass(frozen=True, eq=False)
class MapSnapshot:
    """A map's cells as a pair result saw them: ``matrix`` int8 (-1 unknown, 0 known and no
    wall, 1 wall: probability above the occupied threshold) and ``corner`` = (row, col) of its
    top-left cell on the lattice of cells of ``resolution`` metres anchored at the map frame's
    origin (rows down), or None when the grid is turned or off that lattice."""

    matrix: np.ndarray
    resolution: float
    corner: tuple[int, int] | None
    known: int
    walls: int


def snapshot(grid: OccupancyMap) -> MapSnapshot:
    """The MapSnapshot of ``grid`` (a SLAM grid grows by whole cells: its corner moves on the
    lattice, which lets two versions be compared cell by cell)."""
    m = np.where(grid.known, np.where(grid.occupied, 1, 0), -1).astype(np.int8)
    x0, y0, yaw = grid.origin
    col, row = x0 / grid.resolution, -(y0 / grid.resolution + grid.shape[0])
    on_lattice = yaw == 0.0 and abs(col - round(col)) < 1e-6 and abs(row - round(row)) < 1e-6
    corner = (round(row), round(col)) if on_lattice else None
    return MapSnapshot(m, grid.resolution, corner, int((m >= 0).sum()), int((m == 1).sum()))


@dataclass(frozen=True)
class MapChange:
    """How a map changed between two snapshots: ``known`` and ``walls`` cells before,
    ``new_known`` cells known now and unknown (or outside the grid) before, ``walls_lost``
    walls before with no wall within one cell now. None where the two cannot be compared cell
    by cell (``map_change``)."""

    known: int
    walls: int
    new_known: int
    walls_lost: int

    @property
    def growth(self) -> float:
        """New known cells as a share of the known cells before."""
        return self.new_known / max(self.known, 1)

    @property
    def wall_change(self) -> float:
        """Lost walls as a share of the walls before."""
        return self.walls_lost / max(self.walls, 1)


def map_change(old: MapSnapshot, new: MapSnapshot) -> MapChange | None:
    """The change from ``old`` to ``new`` (two versions of one map, its frame fixed), or None
    when they are on different cell lattices (another resolution, a turned or shifted grid)."""
    if old.corner is None or new.corner is None or new.resolution != old.resolution:
        return None
    (ro, co), (rn, cn) = old.corner, new.corner
    r0, c0 = max(ro, rn), max(co, cn)
    r1 = min(ro + old.matrix.shape[0], rn + new.matrix.shape[0])
    c1 = min(co + old.matrix.shape[1], cn + new.matrix.shape[1])
    if r1 <= r0 or c1 <= c0:
        return MapChange(old.known, old.walls, new.known, old.walls)
    a = old.matrix[r0 - ro : r1 - ro, c0 - co : c1 - co]
    b = new.matrix[r0 - rn : r1 - rn, c0 - cn : c1 - cn]
    both_known = int(((a >= 0) & (b >= 0)).sum())
    # a wall cell flickers across the occupied threshold as evidence comes in (measured: up to
    # 18 % of a car's walls between two merges); within one cell of a wall it is still there
    near = cv2.dilate((new.matrix == 1).astype(np.uint8), np.ones((3, 3), np.uint8))
    near = near[r0 - rn : r1 - rn, c0 - cn : c1 - cn]
    walls_kept = int(((a == 1) & (near > 0)).sum())
    return MapChange(old.known, old.walls, new.known - both_known, old.walls - walls_kept)


REUSE, STALE, MATCH = "reuse", "stale", "match"


def rematch_action(
    rule: RematchRule, edge: bool, changes: Sequence[MapChange | None], settled: Sequence[bool]
) -> str:
    """What ``rule`` says of a cached pair result whose two maps changed by ``changes`` since
    it was matched, ``settled`` telling whether each map went quiet since (it was changing
    when the pair was matched and hardly changed since the previous merge): MATCH it again,
    REUSE it, or STALE (no edge, and its maps grew: matched again unless its maps are linked
    through edges anyway). See RematchRule."""
    if any(c is None or c.wall_change >= rule.wall_change for c in changes):
        return MATCH
    grew = [c.growth if c.new_known >= rule.min_new_cells else 0.0 for c in changes]
    if any(q and g >= rule.settle_growth for q, g in zip(settled, grew, strict=True)):
        return MATCH  # the map settled after growing: matched once on its latest content
    if edge:
        return MATCH if max(grew) >= rule.refresh_growth else REUSE
    return STALE if max(grew) >= rule.growth else REUSE


@dataclass
class _Cached:
    result: PairResult
    version_a: Hashable
    version_b: Hashable
    merge: int  # the merge it was matched in (PairCache.begin counts them)
    prior: MapPrior | None = None  # the pair's prior it was matched with


@dataclass
class PairCache:
    """Pair results of one pair method with one set of options, kept across merges by the
    two maps' names (a before b), with the versions they were matched on. ``rule`` (a
    merge.options.RematchRule): when a result is matched again after its maps changed; None:
    whenever a version differs (a result is reused for unchanged maps only). Call ``begin``
    with the maps of each merge before looking pairs up."""

    rule: RematchRule | None = None
    _pairs: dict = field(default_factory=dict)  # (name a, name b) -> _Cached
    _snapshots: dict = field(default_factory=dict)  # (name, version) -> MapSnapshot
    _previous: dict = field(default_factory=dict)  # name -> its version at the previous merge
    _quiet: dict = field(default_factory=dict)  # name -> hardly changed since the previous merge
    _busy: dict = field(default_factory=dict)  # name -> the last merge in which it was not quiet
    _merges: int = 0
    _changes: dict = field(default_factory=dict)  # (name, old, new version) -> MapChange | None

    def begin(self, maps: dict[str, MapEntry]) -> None:
        """A merge of ``maps`` (by name) starts: note which maps are quiet (new known cells
        since the previous merge below ``rule.settle_growth``, walls in place)."""
        self._merges += 1
        if self.rule is None:
            return
        for name, entry in maps.items():
            previous = self._previous.get(name)
            change = None if previous is None else self._change(name, previous, entry)
            self._quiet[name] = change is not None and (
                change.growth < self.rule.settle_growth
                and change.wall_change < self.rule.wall_change
            )
            if not self._quiet[name]:
                self._busy[name] = self._merges
            self._snapshot(name, entry)
            self._previous[name] = entry.version

    def _settled(self, name: str, matched_in: int) -> bool:
        """Whether map ``name`` is quiet now and was still changing when (or after) a pair was
        matched in merge ``matched_in``: that pair is matched once more on its latest content."""
        return self._quiet.get(name, False) and self._busy.get(name, 0) >= matched_in

    def lookup(
        self,
        na: str,
        ea: MapEntry,
        nb: str,
        eb: MapEntry,
        min_confidence: float = 0.0,
        prior: MapPrior | None = None,
    ) -> tuple[PairResult | None, str]:
        """(cached result or None, REUSE, STALE or MATCH) for the pair (na, nb) at the maps'
        current entries and with the pair's ``prior`` (merge.prior; a result matched with
        another prior, or none, is matched again); an edge is a cached result passing
        ``is_edge(min_confidence)``."""
        cached = self._pairs.get((na, nb))
        if cached is None or cached.prior != prior:
            return None, MATCH
        if (cached.version_a, cached.version_b) == (ea.version, eb.version):
            return cached.result, REUSE
        if self.rule is None:
            return cached.result, MATCH
        changes = [self._change(na, cached.version_a, ea), self._change(nb, cached.version_b, eb)]
        settled = [self._settled(na, cached.merge), self._settled(nb, cached.merge)]
        edge = is_edge(cached.result, min_confidence)
        return cached.result, rematch_action(self.rule, edge, changes, settled)

    def store(
        self,
        na: str,
        ea: MapEntry,
        nb: str,
        eb: MapEntry,
        result: PairResult,
        prior: MapPrior | None = None,
    ) -> None:
        """Keep ``result``, matched on the maps' current entries with the pair's ``prior``."""
        self._pairs[(na, nb)] = _Cached(result, ea.version, eb.version, self._merges, prior)
        if self.rule is not None:
            self._snapshot(na, ea)
            self._snapshot(nb, eb)

    def new_area(self, na: str, ea: MapEntry, nb: str, eb: MapEntry) -> float:
        """Square metres of cells the two maps came to know since their pair was last matched
        (infinity where a map cannot be compared cell by cell): where a new overlap can be."""
        cached = self._pairs[(na, nb)]
        area = 0.0
        for name, version, entry in ((na, cached.version_a, ea), (nb, cached.version_b, eb)):
            change = self._change(name, version, entry)
            if change is None:
                return float("inf")
            area += change.new_known * entry.grid.resolution**2
        return area

    def matched_in(self, na: str, nb: str) -> int:
        """The merge (counted by ``begin``) in which the pair's kept result was matched."""
        return self._pairs[(na, nb)].merge

    def remove(self, name: str) -> None:
        """Forget every result with map ``name``."""
        self._pairs = {k: v for k, v in self._pairs.items() if name not in k}
        for kept in (self._previous, self._quiet, self._busy):
            kept.pop(name, None)
        self.prune()

    def prune(self) -> None:
        """Drop the snapshots no cached result and no previous version refers to (call after
        a merge: memory stays at a few snapshots per map)."""
        keep = set(self._previous.items())
        for (na, nb), c in self._pairs.items():
            keep.update([(na, c.version_a), (nb, c.version_b)])
        self._snapshots = {k: v for k, v in self._snapshots.items() if k in keep}
        self._changes.clear()

    def _snapshot(self, name: str, entry: MapEntry) -> MapSnapshot:
        key = (name, entry.version)
        if key not in self._snapshots:
            self._snapshots[key] = snapshot(entry.grid)
        return self._snapshots[key]

    def _change(self, name: str, version: Hashable, entry: MapEntry) -> MapChange | None:
        if version == entry.version:
            return MapChange(0, 0, 0, 0)
        key = (name, version, entry.version)  # a map takes part in many pairs: compare once
        if key not in self._changes:
            old = self._snapshots.get((name, version))
            new = self._snapshot(name, entry)
            self._changes[key] = None if old is None else map_change(old, new)
        return self._changes[key]


def default_fuse(maps: Sequence[OccupancyMap], transforms: Sequence[Similarity2D], resolution):
    """The global map by the shared certainty-grid fusion (log-odds, merge.fusion) at
    ``resolution`` metres per cell (None: the finest map's)."""
    return fuse_maps(list(maps), list(transforms), resolution=resolution)


class TopologyGraph:
    """The matching topology graph of the maps currently known, kept across merges: pair results
    are cached (``cache``) with the two maps' versions, so ``merge`` matches only pairs in which
    a map was added or changed. One step method: ``merge()``.

    ``pair_method``: a registered pair method name (``merge.methods``) or a callable
    ``fn(a, b, name_a=..., name_b=..., rng=..., **pair_options) -> PairResult`` (the graph
    also sets the result's a and b to the names). ``reference``: the name of the map whose
    frame is the global frame (default: the earliest added map still present).
    ``fuse(maps, transforms, resolution)`` returns the global map (``fuse=None``: none).
    ``rng`` seeds the pair methods, one child generator per pair matched, in pair order.
    ``cache``: the PairCache of the pair results (default: a new one that matches a pair again
    whenever one of its maps changed); a PairCache with a RematchRule, shared by graphs of
    successive merges, matches a pair again only when its maps changed enough to matter.
    ``priors``: map name -> merge.prior.MapPrior, the pose of the map's frame in the
    reference's (checked by the caller, merge.prior.check_priors): a pair whose two maps have
    one (the reference has its own frame) is matched with the pair's prior when the pair
    method takes one, and every result is checked against it; placements too.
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
        cache: PairCache | None = None,
        priors: dict[str, MapPrior] | None = None,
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
        self.priors = dict(priors or {})
        self.takes_prior = takes_prior(self.match)
        self._maps: dict[str, MapEntry] = {}
        self.cache = PairCache() if cache is None else cache
        self.matched_last = 0  # pair-method calls made by the last merge()
        self.reused_last = 0  # pair results the last merge() took from the cache
        self.matched_pairs: list[PairResult] = []  # the results the last merge() matched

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
        self._maps[name] = MapEntry(grid, map_version(grid) if version is None else version, file)

    def update(self, name: str, grid: OccupancyMap, version: Hashable | None = None, file=None):
        """A robot's map changed (or maybe not: an equal version keeps its cached pairs)."""
        if name not in self._maps:
            raise FleetslamError(f"no map {name!r} in the graph; use add()")
        old = self._maps[name]
        version = map_version(grid) if version is None else version
        self._maps[name] = MapEntry(grid, version, old.file if file is None else file)

    def put(self, name: str, grid: OccupancyMap, version: Hashable | None = None, file=None):
        """Add or update."""
        (self.update if name in self._maps else self.add)(name, grid, version, file)

    def remove(self, name: str) -> None:
        """A robot leaves: its map and every pair result with it are dropped."""
        if self._maps.pop(name, None) is None:
            raise FleetslamError(f"no map {name!r} in the graph")
        self.cache.remove(name)

    # --- the step ------------------------------------------------------------------------------
    def pairs(self) -> list[PairResult]:
        """The pair result of every pair of present maps (a added before b), matching only those
        the cache cannot answer. First the results the cache keeps are taken and their edges
        link the maps; then the new pairs and the edges to match again are matched, in pair
        order, and their edges link maps too; then the non-edges to match again, first those
        whose maps gained the most area since they were matched: a STALE one (its maps grew)
        is not matched while its maps are linked through edges anyway (placement along the
        spanning tree does not need it), and a non-edge of maps not linked to each other is
        held back once either map was matched again with ``rule.partners`` maps in this merge
        (RematchRule). Results not matched stand until a later merge."""
        names = self.names
        order = [(na, nb) for i, na in enumerate(names) for nb in names[i + 1 :]]
        priors = pair_priors(self.priors, self._reference(), order)
        out, todo = {}, []
        self.cache.begin(self._maps)
        linked = nx.utils.UnionFind(names)
        for na, nb in order:
            old, action = self.cache.lookup(
                na, self._maps[na], nb, self._maps[nb], self.min_confidence, priors.get((na, nb))
            )
            if action == REUSE:
                out[na, nb] = old
                if is_edge(old, self.min_confidence):
                    linked.union(na, nb)
            else:
                todo.append((na, nb, old, action))
        self.matched_last, self.reused_last, self.matched_pairs = 0, len(out), []
        # the pairs that must be matched go first: their edges may link a STALE pair's maps;
        # the non-edges to match again last, the most area gained first (the budget's order)
        todo.sort(key=lambda t: self._rematch_order(*t))
        budget = self.cache.rule.partners if self.cache.rule is not None else None
        spent = dict.fromkeys(names, 0)
        for na, nb, old, action in todo:
            again = old is not None and not is_edge(old, self.min_confidence)
            over = budget is not None and max(spent[na], spent[nb]) >= budget
            joined = linked[na] == linked[nb]
            if (action == STALE and joined) or (again and not joined and over):
                out[na, nb] = old  # placement does not need it now, or a later merge will
                self.reused_last += 1
                continue
            if again and not joined:
                spent[na] += 1
                spent[nb] += 1
            ea, eb = self._maps[na], self._maps[nb]
            child = np.random.default_rng(self.rng.integers(0, 2**63 - 1))
            prior = priors.get((na, nb))
            given = {"prior": prior} if prior is not None and self.takes_prior else {}
            pair = self.match(
                ea.grid, eb.grid, name_a=na, name_b=nb, rng=child, **self.pair_options, **given
            )
            pair = checked_pair(replace(pair, a=na, b=nb), prior)
            self.matched_last += 1
            self.matched_pairs.append(pair)
            self.cache.store(na, ea, nb, eb, pair, prior)
            out[na, nb] = pair
            if is_edge(pair, self.min_confidence):
                linked.union(na, nb)
        self.cache.prune()
        return [out[k] for k in order]

    def _rematch_order(self, na: str, nb: str, old: PairResult | None, action: str) -> tuple:
        """Sort key of a pair to match: new pairs and edges first, then the non-edges to match
        again (STALE ones last), each kind the pair whose maps gained the most area since it
        was matched first (where a new overlap can be), then the longest unmatched."""
        if old is None or is_edge(old, self.min_confidence):
            return (0, 0.0, 0)
        gained = self.cache.new_area(na, self._maps[na], nb, self._maps[nb])
        return (1 + (action == STALE), -gained, self.cache.matched_in(na, nb))

    def merge(self) -> MergeResult:
        """Match what changed, build the graph, place the maps of the chosen component along the
        maximum spanning tree and fuse them. Raises FleetslamError when there is no map."""
        names = self.names
        if not names:
            raise FleetslamError("the topology graph holds no map")
        reference = self._reference()
        pairs = self.pairs()
        ref, placed, reasons = place_maps(
            names, pairs, self.min_confidence, reference, self.keep_reference
        )
        maps = [
            MapPlacement(n, self._maps[n].file, n in placed, placed.get(n), reasons.get(n))
            for n in names
        ]
        maps = placement_checks(maps, ref, self.priors, reference)
        merged = [n for n in names if n in placed]
        global_map = None
        if self.fuse is not None:
            global_map = self.fuse(
                [self._maps[n].grid for n in merged], [placed[n] for n in merged], self.resolution
            )
        used = {n: p for n, p in self.priors.items() if n in self._maps}
        return MergeResult(ref, maps, pairs, global_map, used)

    def _reference(self) -> str:
        """The requested reference while present, else the earliest added map."""
        return self.reference if self.reference in self._maps else self.names[0]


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
