"""Writing into an output folder: the one place that turns names into file paths.

Every file the project writes goes through an ``OutputFolder``: a name given by a user (a robot
name, a log's stem) cannot make a path outside the folder, a JSON file is strict JSON (no NaN or
Infinity tokens), and files are replaced atomically so a run killed midway leaves either the old
or the new file, never half of one.

A command claims its output folder (``claim_out_dir``: an advisory lock on ``FOLDER/.lock``,
held while the command runs and released by the kernel when its process dies, SIGKILL
included), so a second command into the same folder at the same time is refused instead of
mixing its files with the first one's. A write that fails (disk full, I/O error, read-only file
system) raises ``OutputError``, whose exit code (5) tells it from a bad input (2).
"""

from __future__ import annotations

import errno
import json
import math
import os
import tempfile
import unicodedata
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from fleetslam.slam.errors import FleetslamError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: folders are used unclaimed
    fcntl = None

LOCK_NAME = ".lock"  # in a claimed folder; hidden, so no output file can take its name
WRITE_FAILED = 5  # the exit code of a command whose output could not be written
# the errors of the storage rather than of the path the user gave: exit 5, not 2
STORAGE_ERRORS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EROFS, errno.EFBIG})


class OutputError(FleetslamError):
    """An output file could not be written. ``exit_code`` 5 when the storage failed (disk full,
    I/O error, read-only file system: ``STORAGE_ERRORS``), 2 when the path itself cannot be
    written (no such folder, no permission: the user's input)."""

    def __init__(self, message: str, exit_code: int = WRITE_FAILED):
        super().__init__(message, exit_code=exit_code)

    @classmethod
    def of(cls, path, e: OSError, what: str = "write") -> OutputError:
        """``cannot <what> PATH (reason)`` for the OSError ``e``, with its exit code."""
        code = WRITE_FAILED if e.errno in STORAGE_ERRORS else 2
        return cls(f"cannot {what} {path} ({e.strerror or e})", exit_code=code)


def check_out_name(path: str | Path, what: str = "--out") -> Path:
    """``path`` as a Path, or a FleetslamError when it is empty (it would mean the current
    folder) or holds a control character such as a newline (a path printed on stdout must be
    one line a script can read back)."""
    text = os.fspath(path)
    if text == "":
        raise FleetslamError(f"{what} is empty: give a folder name (. for the current folder)")
    bad = next((c for c in text if unicodedata.category(c) == "Cc"), None)
    if bad is not None:
        raise FleetslamError(
            f"{what} {text!r} holds a control character ({bad!r}): give a folder name on one "
            "line, without control characters"
        )
    return Path(text)


def prepare_out_dir(path: str | Path, what: str = "--out") -> Path:
    """Create the output folder ``path`` (parents too) or raise a FleetslamError saying why it
    cannot be used (it is empty or holds a control character, it is a file, or it cannot be
    created or written). Returns the path."""
    path = check_out_name(path, what)
    if path.exists() and not path.is_dir():
        raise FleetslamError(f"{what} {path} is a file: give a folder to write into")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FleetslamError(f"{what} {path} cannot be created ({e.strerror or e})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise FleetslamError(f"{what} {path} is not writable: give a folder you can write to")
    return path


_claims: dict[Path, int] = {}  # folder (resolved) -> the open lock file this process holds


def claim_out_dir(path: str | Path, what: str = "--out") -> bool:
    """Claim the existing folder ``path`` for this process: an exclusive ``flock`` on its
    ``.lock`` file, held until ``release_out_dir`` (or until the process and the children it
    forked are gone: a killed command leaves no stale claim). A folder another process holds is
    a FleetslamError (exit 2), before anything is written into it. Returns True when this call
    took the claim, False when this process held it already (or the file system cannot lock:
    the folder is then used unclaimed)."""
    key = Path(path).resolve()
    if key in _claims or fcntl is None:
        return False
    lock = key / LOCK_NAME
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        except OSError as e:
            raise FleetslamError(f"{what} {path} cannot be written ({e.strerror or e})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise FleetslamError(
                    f"{what} {path} is in use by another fleetslam command: wait for it to end "
                    "or give another folder"
                ) from None
            return False  # no locking on this file system (ENOLCK, ...)
        try:  # the holder before us may have removed the file as we opened it: lock anew
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except OSError:
            same = False
        if same:
            _claims[key] = fd
            return True
        os.close(fd)


def release_out_dir(path: str | Path) -> None:
    """Give up this process's claim on ``path`` (if it holds one) and remove its lock file."""
    fd = _claims.pop(Path(path).resolve(), None)
    if fd is None:
        return
    try:
        os.unlink(Path(path).resolve() / LOCK_NAME)  # while still locked: no one else took it
    except OSError:
        pass
    os.close(fd)


@contextmanager
def new_out_dir(path: str | Path, what: str = "--out") -> Iterator[Path]:
    """``prepare_out_dir(path)`` and ``claim_out_dir`` for a block (the claim is released at
    its end); if the block fails with a user error, a folder this call created is removed again
    when it is still empty (nothing ran)."""
    path = check_out_name(path, what)
    existed = path.exists()
    prepare_out_dir(path, what)
    claimed = claim_out_dir(path, what)
    try:
        yield path
    except FleetslamError:
        if claimed:
            release_out_dir(path)
            claimed = False
        if not existed:
            try:
                path.rmdir()
            except OSError:
                pass
        raise
    finally:
        if claimed:
            release_out_dir(path)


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
    is not a regular file (a device or a pipe is never replaced), OutputError when it cannot be
    written (exit 5 for a full disk, an I/O error, a read-only file system; 2 for a path that
    cannot be written, such as a missing folder)."""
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
        raise OutputError.of(path, e) from None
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
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputError.of(path.parent, e, "create") from None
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
