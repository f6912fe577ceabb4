"""The registry of pairwise merge methods. A pair method is
``fn(a: OccupancyMap, b: OccupancyMap, name_a="a", name_b="b", rng=None, options=None, **given)
-> PairResult`` whose transform maps b's map frame into a's map frame (metric, see
merge.result). Its options are one dataclass (``options``, default: its defaults) with
``given`` keywords replacing fields; a keyword the method does not take is a FleetslamError
with "did you mean" (``options_of``), never silently ignored. Methods register themselves by
name with ``@register_pair_method("name", OptionsClass)``; ``pair_method(name)`` looks one up."""

from __future__ import annotations

import dataclasses
import math
import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fleetslam.merge.result import PairEstimate, PairResult, Similarity2D
from fleetslam.slam.errors import FleetslamError, PluginError
from fleetslam.slam.registry import (
    Registry,
    check_signature,
    options_of,
    plugin_options,
    positional_names,
)
from fleetslam.slam.watchdog import DEFAULT_TIMEOUT_S, CallFailed, guarded_call, one_line


@dataclass(frozen=True)
class PairMethod:
    """A registered pair method: the function, the dataclass of the options it takes (None:
    it takes none) and whether it is a user's plug-in (run under the watchdog, its results
    checked)."""

    match: Callable
    options: type | None = None
    plugin: bool = False


MAX_TRANSLATION_M = 1e6  # a plug-in's transform farther than this is no placement of a map
SCALE_RANGE = (1e-6, 1e6)  # and a scale outside this range neither
PROTOCOL = "fn(a, b, *, rng, **options)"

# seconds a merge plug-in's call may take (merge.timeout_s: the merger's process sets it)
_timeout_s = DEFAULT_TIMEOUT_S


def set_plugin_timeout(seconds: float) -> None:
    """Every later call of a merge plug-in in this process may take ``seconds`` s at most
    (the merger's process sets the scenario's ``merge.timeout_s``)."""
    global _timeout_s
    _timeout_s = float(seconds)


def plugin_timeout() -> float:
    """Seconds a merge plug-in's call may take in this process (default DEFAULT_TIMEOUT_S)."""
    return _timeout_s


def check_protocol(name: str, fn) -> list[str]:
    """FleetslamError (exit 2) unless ``fn`` can be called as ``fn(a, b, *, rng, **options)``
    (the maps as its first two positional parameters, whatever their names, and ``rng`` as a
    keyword); returns the two maps' parameter names."""
    what = f"merge method {name!r}"
    if not callable(fn):
        raise FleetslamError(f"{what}: {fn!r} is not callable; give a function {PROTOCOL}")
    check_signature(fn, what, PROTOCOL, 2, keywords=("rng",))
    return positional_names(fn, 2) or ["a", "b"]


def _number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def checked_estimate(name: str, estimate, name_a: str, name_b: str) -> PairEstimate:
    """A plug-in's ``estimate`` for maps (a, b) after checking every value: a PairEstimate
    whose transform is None or a Similarity2D of finite numbers (translation within
    MAX_TRANSLATION_M m, scale within SCALE_RANGE), whose confidence is a finite number >= 0 and
    whose reason is a string; returned with plain floats. PluginError (one line) otherwise."""
    what = f"merge method {name!r} returned"
    pair = f"for maps {name_a!r} and {name_b!r}"
    if not isinstance(estimate, PairEstimate):
        raise PluginError(
            f"{what} {type(estimate).__name__}, not a PairEstimate ({pair}); return "
            "fleetslam.PairEstimate(transform, confidence, reason)"
        )
    t = estimate.transform
    if t is not None and not isinstance(t, Similarity2D):
        raise PluginError(
            f"{what} a transform of type {type(t).__name__} {pair}; give a "
            "fleetslam.Similarity2D(x, y, theta, scale) or None with a reason"
        )
    if t is not None:
        fields = {"x": t.x, "y": t.y, "theta": t.theta, "scale": t.scale}
        for field, v in fields.items():
            if not _number(v):
                raise PluginError(
                    f"{what} a transform whose {field} is {type(v).__name__} {v!r:.40} {pair}; "
                    "give numbers (metres, radians)"
                )
            if not math.isfinite(v):
                raise PluginError(
                    f"{what} a transform with a non-finite value ({field}={v!r}) {pair}; "
                    "give finite metres and radians, or transform=None with a reason"
                )
        if math.hypot(t.x, t.y) > MAX_TRANSLATION_M:
            raise PluginError(
                f"{what} a transform {math.hypot(t.x, t.y):.3g} m away {pair} (more than "
                f"{MAX_TRANSLATION_M:g} m); give the offset in metres, or transform=None"
            )
        if not SCALE_RANGE[0] <= t.scale <= SCALE_RANGE[1]:
            raise PluginError(
                f"{what} a transform of scale {t.scale!r} {pair}; give a scale from "
                f"{SCALE_RANGE[0]:g} to {SCALE_RANGE[1]:g} (1: the maps' metres agree)"
            )
        t = Similarity2D(*(float(v) for v in fields.values()))
    c = estimate.confidence
    if not _number(c) or not math.isfinite(c) or c < 0:
        raise PluginError(
            f"{what} a confidence of {c!r:.40} ({type(c).__name__}) {pair}; give a finite "
            "number >= 0"
        )
    reason = estimate.reason
    if reason is not None and not isinstance(reason, str):
        raise PluginError(f"{what} a reason of type {type(reason).__name__} {pair}; give a string")
    return PairEstimate(t, float(c), one_line(reason or ""))


def adopt_plugin(name: str, fn) -> PairMethod:
    """A merge plug-in ``fn(a, b, *, rng, **options) -> PairEstimate`` as a pair method, after
    checking its signature (``check_protocol``, exit 2 at load): its options come from its
    signature (or its declared ``fn.options`` dataclass); each call runs under the watchdog
    (``plugin_timeout()`` s; slam.watchdog) and its estimate is checked (``checked_estimate``)
    and becomes a PairResult. Whatever it raises (SystemExit and KeyboardInterrupt too), a
    call that does not return and a value the protocol does not allow are a PluginError
    naming it, on one line."""
    maps = check_protocol(name, fn)
    options_type = plugin_options(fn, (*maps, "rng"), f"merge method {name!r}")

    def match(a, b, name_a="a", name_b="b", rng=None, options=None, **given):
        opts = options_of(options_type, options, given, name)
        rng = np.random.default_rng(0) if rng is None else rng
        t0 = time.perf_counter()
        timeout = plugin_timeout()
        try:
            estimate = guarded_call(fn, (a, b), dict(rng=rng, **dataclasses.asdict(opts)), timeout)
        except CallFailed as e:
            hint = "; raise merge.timeout_s if it needs longer" if e.timed_out else ""
            raise PluginError(
                f"merge method {name!r} {e.why} (maps {name_a!r} and {name_b!r}){hint}"
            ) from None
        estimate = checked_estimate(name, estimate, name_a, name_b)
        accepted = estimate.transform is not None
        return PairResult(name_a, name_b, estimate.transform, accepted=accepted,
                          confidence=estimate.confidence, method=name,
                          reason=None if accepted else (estimate.reason or "no merge"),
                          seconds=time.perf_counter() - t0)  # fmt: skip

    return PairMethod(match, options_type, plugin=True)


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
