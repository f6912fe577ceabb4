"""The options of a merge (``MergeOptions``), checked when built: which pair method registers
two maps and with which of its options, how the maps are placed (topology), how they are fused
and at which resolution. Light to import (the scenario schema and the CLI build it): the pair
methods themselves are loaded only when a method name is checked."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

from fleetslam.merge.methods import options_of, pair_method_kind
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.inputs import number
from fleetslam.slam.registry import one_of

TOPOLOGIES = ("auto", "star", "graph")
FUSIONS = ("bayes", "max")
# The paper's edge rule c >= 1 assumes strict ratio-tested matches; our pair methods verify
# every merge on the maps themselves, so accepted pairs are edges of the graph by default.
GRAPH_MIN_CONFIDENCE = 0.0


@dataclass(frozen=True)
class RematchRule:
    """When the central merger of a run matches a pair of maps again (merge.graph.PairCache),
    measured between a map as it is now and as it was when the pair was last matched. A map's
    frame never moves (a car's map frame is its start pose), so a pair result stays true while
    its maps only grow; it is matched again when:

    * ``wall_change``: this share of a map's walls (occupied cells) at the last match are no
      longer walls, or the map was re-gridded (another resolution, an origin off the cell
      lattice). Growth keeps walls where they were; a SLAM loop closure that re-rendered the
      map from corrected poses moves them. Any pair, edge or not: its transform may be wrong
      now.
    * ``refresh_growth``: an edge (an accepted pair) when a map gained this share of new known
      cells (relative to its known cells at the last match), and at least ``min_new_cells``:
      more overlap, a better transform, or a rejection of a wrong one.
    * ``growth``: a pair that is no edge when a map gained this share of new known cells, and at
      least ``min_new_cells`` of them: the new part may overlap the other map. In the matching
      graph such a pair is not matched again while its two maps are connected through accepted
      edges anyway (placement does not need it).
    * ``settle_growth``: any pair, once, when a map that was still changing when the pair was
      matched has gone quiet (it gained less than this share since the previous merge) and
      gained at least this share since the match: the thresholds above let a result lag its
      maps by up to a quarter; when the maps stop changing, the result is caught up, so a run
      ends with pairs matched on the maps' final content, as merging from scratch would.
    * ``partners`` (None: no limit): a pair that is no edge, of two maps not linked through
      edges, is matched again only while each of its maps was matched again with fewer than
      this many maps in the merge, first the pairs whose maps gained the most area since they
      were matched (where a new overlap can be), the longest unmatched among equals; the rest
      wait for a later merge. New pairs and edges are never held back. It bounds a merge's
      work by the maps that changed instead of all pairs: in campus_12qcars (110 s) 2 cut the
      pair calls from 257 to 166 and the merger's CPU by about 30 %, 11 of 12 cars merged
      either way (10 of 11 placements identical, one 0.36 -> 0.50 m off); also skipping the
      non-edges of linked maps that must be matched again cut them to 123 but moved four
      placements by 0.03-0.15 m, so those are still matched (these figures are from before
      qcar9's route change in session 9). The price is at 24 cars: campus_24qcars (seed 29,
      110 s, session 9) merged 21 of 24 cars with 2, 23 without a budget, with 599 against
      990 pair calls, 84 against 131 merger CPU-s, 1.34x against 0.88x real time (single
      runs, no recording); ``merge: {partners: null}`` in a scenario switches it off.

    The defaults, from office_3qcars and warehouse_6qcars: between two merges (10-15 s) a car's
    known cells grow by 0-46 %, and 0-6 % of its walls move by more than a cell (cells
    flickering at the occupied threshold; 2-8 % summed over a run, loop closures included),
    so 20 % lost walls is a real re-render. A quarter more known cells finds new overlaps as
    early as matching every period does (half waited a merge longer for a car in
    warehouse_6qcars). Edges are refreshed as often: kept until the maps doubled, an edge
    matched early on small maps stayed 0.34 m off in office_3qcars (seed 8). Without the
    catch-up, office_3qcars (100 s) ended with qcar2 0.21 m off (a pair matched on a map 24 %
    smaller than its final one) where merging from scratch ended 0.01-0.07 m off."""

    growth: float = 0.25
    min_new_cells: int = 200
    refresh_growth: float = 0.25
    settle_growth: float = 0.02
    wall_change: float = 0.2
    partners: int | None = 2

    def __post_init__(self):
        for name in ("growth", "refresh_growth", "settle_growth", "wall_change"):
            object.__setattr__(self, name, number(getattr(self, name), name, 0))
        object.__setattr__(
            self, "min_new_cells", int(number(self.min_new_cells, "min_new_cells", 0))
        )
        if self.partners is not None:
            object.__setattr__(self, "partners", int(number(self.partners, "partners", 1)))


@dataclass(frozen=True)
class MergeOptions:
    """How ``merge_maps`` merges, checked when built (FleetslamError naming the bad entry).

    ``method``: the registered pair method that registers one map into another
    (merge.methods); ``pair``: its options dataclass (None: its defaults, e.g.
    ``merge.feature.FeatureOptions()``). ``topology``: "star" (each map against the
    reference, then against the maps placed since), "graph" (every pair, placement along the
    maximum spanning tree of the matching topology graph, merge.graph) or "auto" (the graph
    for three maps or more); ``min_confidence``: the graph's edge rule c >= it. ``fusion``:
    "bayes" (log-odds) or "max" (compositing); ``resolution``: metres per cell of the global
    map (None: the finest merged map's). ``rematch``: when a merger kept across merges
    (merge.pipeline.Merger) matches a pair again (``RematchRule``; None: whenever a map
    changed at all); a one-shot merge matches every pair it needs once."""

    method: str = "feature"
    pair: object | None = None
    topology: str = "auto"
    fusion: str = "bayes"
    resolution: float | None = None
    min_confidence: float = GRAPH_MIN_CONFIDENCE
    rematch: RematchRule | None = RematchRule()

    def __post_init__(self):
        kind = pair_method_kind(self.method)
        one_of(self.topology, TOPOLOGIES, "topology")
        one_of(self.fusion, FUSIONS, "fusion")
        # frozen: the checked values replace the given ones once, here
        object.__setattr__(self, "pair", options_of(kind.options, self.pair, None, self.method))
        if self.resolution is not None:
            res = number(self.resolution, "--resolution", 0, low_open=True, unit=" metres per cell")
            object.__setattr__(self, "resolution", res)
        confidence = number(self.min_confidence, "min_confidence", 0)
        object.__setattr__(self, "min_confidence", confidence)
        if self.rematch is not None and not isinstance(self.rematch, RematchRule):
            raise FleetslamError("rematch is a merge.options.RematchRule or None")

    @classmethod
    def of(cls, options: MergeOptions | None = None, **given) -> MergeOptions:
        """``options`` (default: the defaults) with the ``given`` keywords replacing fields;
        a keyword that is no field of MergeOptions is an option of the pair method (an unknown
        one is a FleetslamError with "did you mean")."""
        own = {f.name: given.pop(f.name) for f in fields(cls) if f.name in given}
        base = cls() if options is None else options
        if own.get("method", base.method) != base.method and "pair" not in own:
            own["pair"] = None  # another method: its own defaults
        merged = replace(base, **own) if own else base
        if not given:
            return merged
        kind = pair_method_kind(merged.method)
        return replace(merged, pair=options_of(kind.options, merged.pair, given, merged.method))

    def pair_keywords(self) -> dict:
        """The keyword arguments that hand ``pair`` to the pair method."""
        return {} if self.pair is None else {"options": self.pair}
