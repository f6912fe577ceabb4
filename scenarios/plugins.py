"""The SLAM and merge methods this environment offers: the built-ins, those registered in this
process (``register_slam``, ``register_merge``) and the installed entry points of the groups
``fleetslam.slam`` and ``fleetslam.merge`` (loaded only when used)."""

from __future__ import annotations

from dataclasses import dataclass

from fleetslam.merge.methods import PAIR_METHODS, load_builtin_methods
from fleetslam.slam.methods import SLAM_METHODS


@dataclass(frozen=True)
class Plugin:
    """A method by ``kind`` ("slam" or "merge"), its ``name`` and where it comes from."""

    kind: str
    name: str
    origin: str


def available_methods() -> list[Plugin]:
    """Every SLAM and merge method that can be named in a scenario or on the command line."""
    load_builtin_methods()
    found = []
    for kind, registry in (("slam", SLAM_METHODS), ("merge", PAIR_METHODS)):
        found += [Plugin(kind, n, registry.origins.get(n, "built-in")) for n in registry]
        for name, point in registry.entry_points().items():
            if name not in registry:
                found.append(Plugin(kind, name, f"entry point {point.value} ({registry.group})"))
    return found
