"""The registry of pairwise merge methods. A pair method is
``fn(a: OccupancyMap, b: OccupancyMap, name_a="a", name_b="b", rng=None, options=None, **given)
-> PairResult`` whose transform maps b's map frame into a's map frame (metric, see
merge.result). Its options are one dataclass (``options``, default: its defaults) with
``given`` keywords replacing fields; a keyword the method does not take is a FleetslamError
with "did you mean" (``options_of``), never silently ignored. Methods register themselves by
name with ``@register_pair_method("name", OptionsClass)``; ``pair_method(name)`` looks one up."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from slam.errors import FleetslamError
from slam.registry import Registry, did_you_mean


@dataclass(frozen=True)
class PairMethod:
    """A registered pair method: the function and the dataclass of the options it takes
    (None: it takes none)."""

    match: Callable
    options: type | None = None


PAIR_METHODS: Registry[PairMethod] = Registry("merge method")


def register_pair_method(name: str, options: type | None = None):
    """Decorator adding a pair method under ``name`` taking the ``options`` dataclass; a
    duplicate name is a programming error (ValueError)."""

    def add(fn: Callable) -> Callable:
        PAIR_METHODS.add(name, PairMethod(fn, options))
        return fn

    return add


def pair_method_kind(name: str) -> PairMethod:
    """The registered ``PairMethod`` ``name``; FleetslamError with the choices if unknown."""
    _load_builtin_methods()
    return PAIR_METHODS.lookup(name)


def pair_method(name: str) -> Callable:
    """The registered pair method function ``name``; FleetslamError listing the choices."""
    return pair_method_kind(name).match


def options_of(cls: type | None, options=None, given: Mapping | None = None, method: str = ""):
    """An instance of the options dataclass ``cls``: ``options`` (default ``cls()``) with the
    ``given`` keywords replacing its fields. FleetslamError for a keyword that is no field (with
    "did you mean") and for ``options`` of another type; None when ``cls`` is None and nothing
    is given (a method without options)."""
    given = dict(given or {})
    known = [f.name for f in dataclasses.fields(cls)] if cls is not None else []
    for key in given:
        if key not in known:
            choices = f"its options: {', '.join(known)}" if known else "it takes no options"
            raise FleetslamError(
                f"the {method} method takes no option {key!r}; {did_you_mean(key, known)}{choices}"
            )
    if cls is None:
        return None
    base = cls() if options is None else options
    if not isinstance(base, cls):
        raise FleetslamError(f"the {method} method takes {cls.__name__}, not {type(base).__name__}")
    return dataclasses.replace(base, **given) if given else base


def _load_builtin_methods() -> None:
    # Importing the modules runs their decorators; modules that do not exist yet are skipped.
    import importlib

    for module in ("merge.feature", "merge.histogram", "merge.baseline"):
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name != module:
                raise
