"""The registry of pairwise merge methods. A pair method is
``fn(a: OccupancyMap, b: OccupancyMap, name_a="a", name_b="b", rng=None, options=None, **given)
-> PairResult`` whose transform maps b's map frame into a's map frame (metric, see
merge.result). Its options are one dataclass (``options``, default: its defaults) with
``given`` keywords replacing fields; a keyword the method does not take is a FleetslamError
with "did you mean" (``options_of``), never silently ignored. Methods register themselves by
name with ``@register_pair_method("name", OptionsClass)``; ``pair_method(name)`` looks one up."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fleetslam.merge.result import PairEstimate, PairResult
from fleetslam.slam.errors import PluginError
from fleetslam.slam.registry import Registry, options_of, plugin_options


@dataclass(frozen=True)
class PairMethod:
    """A registered pair method: the function and the dataclass of the options it takes
    (None: it takes none)."""

    match: Callable
    options: type | None = None


def adopt_plugin(name: str, fn) -> PairMethod:
    """A merge plug-in ``fn(a, b, *, rng, **options) -> PairEstimate`` as a pair method: its
    options come from its signature (or its declared ``fn.options`` dataclass), its estimate
    becomes a PairResult, and an exception inside it is a PluginError naming it."""
    options_type = plugin_options(fn, ("a", "b", "rng"), f"merge method {name!r}")

    def match(a, b, name_a="a", name_b="b", rng=None, options=None, **given):
        opts = options_of(options_type, options, given, name)
        rng = np.random.default_rng(0) if rng is None else rng
        t0 = time.perf_counter()
        try:
            estimate = fn(a, b, rng=rng, **dataclasses.asdict(opts))
        except Exception as e:  # noqa: BLE001 - the user's code: named, not a traceback
            raise PluginError(f"merge method {name!r} raised {type(e).__name__}: {e}") from e
        if not isinstance(estimate, PairEstimate):
            raise PluginError(
                f"merge method {name!r} returned {type(estimate).__name__}, not a PairEstimate"
            )
        accepted = estimate.transform is not None
        return PairResult(name_a, name_b, estimate.transform, accepted=accepted,
                          confidence=float(estimate.confidence), method=name,
                          reason=None if accepted else (estimate.reason or "no merge"),
                          seconds=time.perf_counter() - t0)  # fmt: skip

    return PairMethod(match, options_type)


PAIR_METHODS: Registry[PairMethod] = Registry("merge method", "fleetslam.merge", adopt_plugin)


def register_merge(name: str, fn: Callable) -> None:
    """Register a merge plug-in ``fn(a, b, *, rng, **options) -> PairEstimate`` under ``name``
    for use in this process (scenario ``merge.method``, ``merge_maps(method=...)``)."""
    PAIR_METHODS.add(name, adopt_plugin(name, fn), f"register_merge in {fn.__module__}")


def register_pair_method(name: str, options: type | None = None):
    """Decorator adding a pair method under ``name`` taking the ``options`` dataclass; a
    duplicate name is a programming error (ValueError)."""

    def add(fn: Callable) -> Callable:
        PAIR_METHODS.add(name, PairMethod(fn, options))
        return fn

    return add


def pair_method_kind(name: str) -> PairMethod:
    """The registered ``PairMethod`` ``name``; FleetslamError with the choices if unknown."""
    load_builtin_methods()
    return PAIR_METHODS.lookup(name)


def pair_method(name: str) -> Callable:
    """The registered pair method function ``name``; FleetslamError listing the choices."""
    return pair_method_kind(name).match


def load_builtin_methods() -> None:
    # Importing the modules runs their decorators; modules that do not exist yet are skipped.
    import importlib

    for name in ("feature", "histogram", "baseline"):
        module = f"fleetslam.merge.{name}"
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name != module:
                raise
