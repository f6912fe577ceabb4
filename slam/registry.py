"""Plug-ins by name: one small registry for detectors, descriptors, estimators, pair methods,
planners, state spaces and experiments (``sim`` keeps its own: it imports nothing of ours).

A ``Registry`` is a dict from name to entry. ``add`` and the ``register`` decorator refuse a
name given twice (a programming error, ValueError); ``lookup`` turns an unknown name (a user's
mistake) into one-line FleetslamError that lists the choices and suggests the closest one.
Plain item assignment still replaces an entry: tests patch one that way.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable
from typing import TypeVar

from slam.errors import FleetslamError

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
    """Entries of one ``kind`` (e.g. "detector") by name, in the order they were added."""

    def __init__(self, kind: str):
        super().__init__()
        self.kind = kind

    def add(self, name: str, entry: T) -> T:
        """Add ``entry`` under ``name`` and return it; ValueError if the name is taken."""
        if name in self:
            raise ValueError(f"{self.kind} {name!r} is already registered")
        self[name] = entry
        return entry

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator form of ``add``: ``@REGISTRY.register("name")``."""
        return lambda entry: self.add(name, entry)

    def lookup(self, name: object) -> T:
        """The entry ``name``; FleetslamError with the choices and a "did you mean" if unknown."""
        if isinstance(name, str) and name in self:
            return self[name]
        raise unknown(self.kind, name, self)

    def names(self) -> list[str]:
        """The registered names, in the order they were added."""
        return list(self)
