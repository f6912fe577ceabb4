"""The package from the source tree (issue 25): run from the repository root, ./fleetslam holds
only __init__, __main__ and testing and shadows any installed copy; its subpackages are the
root's folders (pyproject's package-dir). ``import fleetslam; fleetslam.OccupancyMap`` must work
there without the editable install's finder (a non-editable ``pip install .``), as it does
installed editable and installed normally."""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

from tests.conftest import REPO

CHECK = """
import sys
import fleetslam
finders = [repr(f) for f in sys.meta_path if "editable" in repr(f).lower()]
assert not finders, finders  # no editable finder: only the source tree can answer
from fleetslam import OccupancyMap, load_scenario
import fleetslam.slam, fleetslam.scenarios.experiments
spec, path = load_scenario("loop_qcar")  # a built-in scenario file of the source tree
print(fleetslam.slam.__file__, path, OccupancyMap.__name__)
"""


def without_site(code: str, cwd: Path, pythonpath: list[str]) -> subprocess.CompletedProcess:
    """``python -S -c code`` in ``cwd``: no site-packages processing (so no .pth file installs
    the editable finder), the packages found only on ``pythonpath``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PYTHONPATH"] = os.pathsep.join(pythonpath)
    return subprocess.run(
        [sys.executable, "-S", "-c", code],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_the_source_tree_imports_without_the_editable_finder():
    done = without_site(CHECK, REPO, site.getsitepackages())  # numpy & co. from the venv
    assert done.returncode == 0, done.stderr
    slam_init, scenario, name = done.stdout.split()
    assert Path(slam_init) == REPO / "slam" / "__init__.py"
    assert Path(scenario).parent == REPO / "scenarios" / "builtin" and name == "OccupancyMap"


def test_an_installed_copy_keeps_its_own_subpackages(tmp_path):
    # installed, fleetslam/ holds its subpackages; folders named like them next to it (other
    # distributions' sim or slam in site-packages) must not join its path
    site_dir = tmp_path / "site-packages"
    package = site_dir / "fleetslam"
    package.mkdir(parents=True)
    shutil.copy(REPO / "fleetslam" / "__init__.py", package / "__init__.py")
    for name in ("sim", "slam", "merge", "planning", "scenarios"):
        for where in (package / name, site_dir / name):
            where.mkdir()
            (where / "__init__.py").write_text(f"WHERE = {str(where)!r}\n")
    code = "import fleetslam, fleetslam.slam as s; print(len(fleetslam.__path__), s.WHERE)"
    done = without_site(code, tmp_path, [str(site_dir)])
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", str(package / "slam")]


def test_installed_editable_the_subpackages_are_the_root_folders():
    import fleetslam
    import fleetslam.planning
    import fleetslam.scenarios

    assert Path(fleetslam.planning.__file__).parent == REPO / "planning"
    assert Path(fleetslam.scenarios.__file__).parent == REPO / "scenarios"
    assert fleetslam.__path__.count(str(REPO)) <= 1
