"""fleetslam: a simulation-backed testbed for multi-robot collaborative 2D lidar SLAM.

The public API, stable across releases (everything else is internal and may change):

- the common currency: ``OccupancyMap`` (probability grid, NaN unknown, metres per cell, origin
  of the lower-left corner), ``read_map`` / ``write_map`` (ROS map_server YAML + PGM),
  ``LaserScan`` (one lidar turn, shaped like sensor_msgs/LaserScan), ``Similarity2D``
  (p_target = s R(theta) p_source + t) and ``PairEstimate`` (what a merge plug-in returns);
- running the testbed: ``load_scenario`` / ``parse_scenario``, ``run_scenario``, ``merge_maps``,
  ``plan_path``;
- plug-ins: ``register_slam(name, cls)``, ``register_merge(name, fn)`` (see the README,
  "Test your own algorithm"), and ``FleetslamError`` / ``PluginError``, the errors they raise.
"""

import os as _os
from importlib import import_module


def _source_tree_root() -> str | None:
    """The repository root when this is the source tree's fleetslam/ (only this file,
    __main__ and testing: the subpackages are the root's folders, pyproject's package-dir),
    else None (installed, the subpackages sit in this folder)."""
    here = _os.path.dirname(_os.path.abspath(__file__))
    root = _os.path.dirname(here)
    folders = ("sim", "slam", "merge", "planning", "scenarios")
    if _os.path.isdir(_os.path.join(here, "slam")):
        return None
    if all(_os.path.isfile(_os.path.join(root, f, "__init__.py")) for f in folders):
        return root
    return None


# run from the repository root, ./fleetslam shadows any installed copy, and a checkout without
# the editable install's finder has no other way to its subpackages: look in the root too
if (_root := _source_tree_root()) is not None and _root not in __path__:
    __path__.append(_root)

# name -> module; imported on first use (PEP 562), so that ``fleetslam --help`` and a plug-in's
# ``from fleetslam import OccupancyMap`` do not load the simulator, rerun and OMPL
_PUBLIC = {
    "FleetslamError": "fleetslam.slam.errors",
    "LaserScan": "fleetslam.sim.lidar",
    "OccupancyMap": "fleetslam.slam.occupancy_map",
    "PairEstimate": "fleetslam.merge.result",
    "PluginError": "fleetslam.slam.errors",
    "RunResult": "fleetslam.scenarios.runner",
    "Similarity2D": "fleetslam.merge.result",
    "load_scenario": "fleetslam.scenarios.schema",
    "merge_maps": "fleetslam.merge.pipeline",
    "parse_scenario": "fleetslam.scenarios.schema",
    "plan_path": "fleetslam.planning.plan",
    "read_map": "fleetslam.slam.map_server",
    "register_merge": "fleetslam.merge.methods",
    "register_slam": "fleetslam.slam.methods",
    "run_scenario": "fleetslam.scenarios.runner",
    "write_map": "fleetslam.slam.map_server",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'fleetslam' has no attribute {name!r}")
    value = getattr(import_module(_PUBLIC[name]), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_PUBLIC])
