"""Writing into an output folder: the one place that turns names into file paths.

Every file the project writes goes through an ``OutputFolder``: a name given by a user (a robot
name, a log's stem) cannot make a path outside the folder, a JSON file is strict JSON (no NaN or
Infinity tokens), and files are replaced atomically so a run killed midway leaves either the old
or the new file, never half of one.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from fleetslam.slam.errors import FleetslamError


def prepare_out_dir(path: str | Path, what: str = "--out") -> Path:
    """Create the output folder ``path`` (parents too) or raise a FleetslamError saying why it
    cannot be used (it is a file, or cannot be created or written). Returns the path."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FleetslamError(f"{what} {path} is a file: give a folder to write into")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FleetslamError(f"{what} {path} cannot be created ({e.strerror or e})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise FleetslamError(f"{what} {path} is not writable: give a folder you can write to")
    return path


@contextmanager
def new_out_dir(path: Path, what: str = "--out") -> Iterator[Path]:
    """``prepare_out_dir(path)`` for a block; if the block then fails with a user error, a
    folder this call created is removed again when it is still empty (nothing ran)."""
    existed = path.exists()
    prepare_out_dir(path, what)
    try:
        yield path
    except FleetslamError:
        if not existed:
            try:
                path.rmdir()
            except OSError:
                pass
        raise


def strict_json(value, found: list[str] | None = None, where: str = ""):
    """``value`` with every non-finite float replaced by None, so ``json.dumps`` writes strict
    JSON (numpy scalars and arrays become plain numbers and lists). The dotted paths of the
    replaced values are appended to ``found``."""
    if isinstance(value, dict):
        return {str(k): strict_json(v, found, f"{where}.{k}" if where else str(k))
                for k, v in value.items()}  # fmt: skip
    if isinstance(value, (list, tuple)):
        return [strict_json(v, found, f"{where}.{i}") for i, v in enumerate(value)]
    if hasattr(value, "tolist"):  # numpy scalar or array
        return strict_json(value.tolist(), found, where)
    if isinstance(value, float) and not math.isfinite(value):
        if found is not None:
            found.append(where)
        return None
    return value


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: Path, text: str | bytes) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename, with
    the permissions a plain ``open`` would give. Raises FleetslamError when ``path`` exists and
    is not a regular file (a device or a pipe is never replaced) or cannot be written."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise FleetslamError(f"refusing to write {path}: it exists and is not a regular file")
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb" if isinstance(text, bytes) else "w") as f:
            f.write(text)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as e:
        raise FleetslamError(f"cannot write {path} ({e.strerror or e})") from None
    finally:
        if tmp is not None and Path(tmp).exists():
            Path(tmp).unlink()
    return path


class OutputFolder:
    """An output folder that refuses any path outside itself."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._resolved = self.root.resolve()

    def path(self, *parts: str) -> Path:
        """``root / parts``, with parent folders created. Raises FleetslamError when the parts
        would leave the folder (an absolute part, ``..``, an empty or hidden name)."""
        for part in parts:
            name = Path(part).name
            if not name or name.startswith(".") or Path(part).is_absolute():
                raise FleetslamError(f"refusing to write {part!r}: not a plain file name")
        path = self.root.joinpath(*parts)
        if not path.resolve().is_relative_to(self._resolved):
            raise FleetslamError(f"refusing to write {path}: it is outside {self.root}")
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def write_text(self, text: str, *parts: str) -> Path:
        """Write ``text`` atomically to ``root / parts``."""
        return write_atomic(self.path(*parts), text)

    def write_json(self, value, *parts: str, indent: int | None = 2) -> Path:
        """Write ``value`` as strict JSON atomically. A non-finite number (a quantity that
        could not be computed, such as an error over too few poses) becomes null, and a mapping
        gains ``"null_because_not_finite"``: the dotted paths of those values."""
        found: list[str] = []
        clean = strict_json(value, found)
        if found and isinstance(clean, dict):
            clean["null_because_not_finite"] = found
        text = json.dumps(clean, indent=indent, allow_nan=False)
        return write_atomic(self.path(*parts), text + "\n")
