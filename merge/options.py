"""The options of a merge (``MergeOptions``), checked when built: which pair method registers
two maps and with which of its options, how the maps are placed (topology), how they are fused
and at which resolution. Light to import (the scenario schema and the CLI build it): the pair
methods themselves are loaded only when a method name is checked."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

from fleetslam.merge.methods import options_of, pair_method_kind
from fleetslam.slam.inputs import number
from fleetslam.slam.registry import one_of

TOPOLOGIES = ("auto", "star", "graph")
FUSIONS = ("bayes", "max")
# The paper's edge rule c >= 1 assumes strict ratio-tested matches; our pair methods verify
# every merge on the maps themselves, so accepted pairs are edges of the graph by default.
GRAPH_MIN_CONFIDENCE = 0.0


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
    map (None: the finest merged map's)."""

    method: str = "feature"
    pair: object | None = None
    topology: str = "auto"
    fusion: str = "bayes"
    resolution: float | None = None
    min_confidence: float = GRAPH_MIN_CONFIDENCE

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
