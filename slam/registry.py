"""Plug-ins by name: one small registry for detectors, descriptors, estimators, pair methods,
planners, state spaces and experiments (``sim`` keeps its own: it imports nothing of ours).

A registry may also take plug-ins from outside (SLAM and merge methods): a ``module:attribute``
name is imported from the current environment, and a plain name is looked up among the entry
points of the registry's group (``fleetslam.slam``, ``fleetslam.merge``); ``adopt`` turns the
loaded object into an entry (checking it follows the protocol) and it is registered under the
name it was asked by.

A ``Registry`` is a dict from name to entry. ``add`` and the ``register`` decorator refuse a
name given twice (a programming error, ValueError); ``lookup`` turns an unknown name (a user's
mistake) into one-line FleetslamError that lists the choices and suggests the closest one.
Plain item assignment still replaces an entry: tests patch one that way.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import inspect
import itertools
import os
import sys
from collections.abc import Callable, Iterable, Mapping
from importlib.metadata import entry_points
from typing import TypeVar

from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.watchdog import CallFailed, guarded_call, one_line

T = TypeVar("T")


def did_you_mean(name: object, known: Iterable[str]) -> str:
    """ "did you mean 'x'? " for the known name closest to ``name``, else ""."""
    if not isinstance(name, str):
        return ""
    close = difflib.get_close_matches(name, list(known), n=1)
    return f"did you mean {close[0]!r}? " if close else ""


def unknown(what: str, name: object, known: Iterable[str]) -> FleetslamError:
    """The one-line error for a ``name`` that is none of ``known``."""
    known = sorted(known)
    return FleetslamError(
        f"unknown {what} {name!r}; {did_you_mean(name, known)}choose one of: {', '.join(known)}"
    )


def one_of(value: object, known: Iterable[str], what: str):
    """``value`` if it is one of the fixed choices ``known``, else the ``unknown`` error."""
    known = list(known)
    if not isinstance(value, str) or value not in known:
        raise unknown(what, value, known)
    return value


class Registry(dict[str, T]):
    """Entries of one ``kind`` (e.g. "detector") by name, in the order they were added; with a
    ``group``, also plug-ins by ``module:attribute`` or entry point, each passed through
    ``adopt(name, obj) -> entry`` (which raises FleetslamError for an object that does not
    follow the protocol)."""

    def __init__(self, kind: str, group: str | None = None,
                 adopt: Callable[[str, object], T] | None = None):  # fmt: skip
        super().__init__()
        self.kind, self.group, self.adopt = kind, group, adopt
        self.origins: dict[str, str] = {}  # name -> where a plug-in came from

    def add(self, name: str, entry: T, origin: str = "built-in") -> T:
        """Add ``entry`` under ``name`` and return it; ValueError if the name is taken."""
        if name in self:
            raise ValueError(f"{self.kind} {name!r} is already registered")
        self[name] = entry
        self.origins[name] = origin
        return entry

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator form of ``add``: ``@REGISTRY.register("name")``."""
        return lambda entry: self.add(name, entry)

    def lookup(self, name: object) -> T:
        """The entry ``name`` (a plug-in is loaded on first use); FleetslamError with the
        choices and a "did you mean" if it is unknown or cannot be loaded."""
        if isinstance(name, str) and name in self:
            return self[name]
        if self.group is not None and isinstance(name, str):
            if ":" in name:
                return self.add(name, self.adopt(name, import_object(name, self.kind)), name)
            point = self.entry_points().get(name)
            if point is not None:
                origin = f"entry point {point.value} ({self.group})"
                return self.add(name, self.adopt(name, _load(point, self.kind)), origin)
        raise unknown(self.kind, name, [*self, *self.entry_points()])

    def names(self) -> list[str]:
        """The registered names, in the order they were added."""
        return list(self)

    def entry_points(self) -> dict:
        """The installed entry points of the group, by name (none without a group)."""
        if self.group is None:
            return {}
        return {p.name: p for p in entry_points(group=self.group)}


def import_object(spec: str, kind: str):
    """The object named by ``"package.module:attribute"``; FleetslamError if it cannot be
    imported (the message names the module and the import error, on one line), also when the
    module calls ``sys.exit`` or raises KeyboardInterrupt at import (a real Ctrl-C or SIGTERM
    is not caught)."""
    module, _, attribute = spec.partition(":")
    if not module or not attribute:
        raise FleetslamError(f"{kind} {spec!r}: write a plug-in as 'package.module:attribute'")
    if os.getcwd() not in sys.path:  # as ``python -m`` does: the user's folder comes first
        sys.path.insert(0, os.getcwd())
    try:
        obj = guarded_call(importlib.import_module, (module,))
    except CallFailed as e:  # any failure of the user's module is reported, SystemExit too
        raise FleetslamError(f"{kind} {spec!r}: cannot import {module} ({e.what()})") from None
    for part in attribute.split("."):
        try:
            found = guarded_call(getattr, (obj, part, _MISSING))
        except CallFailed as e:  # a module-level __getattr__ that raised
            raise FleetslamError(f"{kind} {spec!r}: {module}.{part}: {e.what()}") from None
        if found is _MISSING:
            raise FleetslamError(f"{kind} {spec!r}: {module} has no attribute {attribute!r}")
        obj = found
    return obj


_MISSING = object()


def _load(point, kind: str):
    try:
        return guarded_call(point.load)
    except CallFailed as e:
        raise FleetslamError(
            f"{kind} {point.name!r}: cannot load entry point {point.value} ({e.what()})"
        ) from None


def signature_of(fn: Callable) -> inspect.Signature | None:
    """``fn``'s signature, or None where Python cannot tell (a function written in C)."""
    try:
        return inspect.signature(fn)
    except (TypeError, ValueError):
        return None


def positional_names(fn: Callable, n: int) -> list[str]:
    """The names of ``fn``'s first ``n`` positional parameters (fewer if it has fewer)."""
    sig = signature_of(fn)
    if sig is None:
        return []
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    return [p.name for p in sig.parameters.values() if p.kind in kinds][:n]


def check_signature(fn: Callable, what: str, protocol: str, positional: int,
                    keywords: Iterable[str] = (), exact: bool = False) -> None:  # fmt: skip
    """FleetslamError (one line, exit 2) unless ``fn`` takes ``positional`` positional
    arguments and the ``keywords``, as the plug-in ``protocol`` (e.g. "fn(a, b, *, rng,
    **options)") calls it; ``exact``: and nothing else is required. Unchecked where Python
    cannot tell the signature."""
    sig = signature_of(fn)
    if sig is None:
        return
    bind = sig.bind if exact else sig.bind_partial
    try:
        bind(*[None] * positional, **{k: None for k in keywords})
    except TypeError as e:
        raise FleetslamError(
            f"{what}: {getattr(fn, '__name__', 'it')}{sig} cannot be called as {protocol} "
            f"({one_line(e)}); change its parameters to follow the protocol"
        ) from None


def plugin_options(fn: Callable, skip: Iterable[str], kind: str) -> type:
    """The options dataclass of a plug-in: the one it declares as ``fn.options``, else one made
    from its signature (every parameter after the protocol's own ``skip``, with its default).
    FleetslamError if ``fn`` is not callable."""
    declared = getattr(fn, "options", None)
    if isinstance(declared, type) and dataclasses.is_dataclass(declared):
        return declared
    if not callable(fn):
        raise FleetslamError(f"{kind}: {fn!r} is not callable")
    skip = set(skip) | {"self"}
    required, optional = [], []
    sig = signature_of(fn)
    for p in sig.parameters.values() if sig is not None else ():
        if p.name in skip or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        if p.default is p.empty:
            required.append((p.name, object))
        else:  # a factory: a plug-in's default may be a list or dict, which a dataclass refuses
            default = dataclasses.field(default_factory=lambda d=p.default: d)
            optional.append((p.name, object, default))
    # a module-level name, so that options reach the merger's (forked) process by pickle
    name = f"_PluginOptions{next(_MADE)}"
    cls = dataclasses.make_dataclass(name, required + optional)
    cls.__module__ = __name__
    globals()[name] = cls
    return cls


_MADE = itertools.count()  # numbers the options classes made from plug-in signatures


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
    if options is None:
        try:
            return cls(**given)
        except TypeError as e:  # a plug-in option without a default was not given
            raise FleetslamError(f"the {method} method: {e}") from None
    base = options
    if not isinstance(base, cls):
        raise FleetslamError(f"the {method} method takes {cls.__name__}, not {type(base).__name__}")
    return dataclasses.replace(base, **given) if given else base
