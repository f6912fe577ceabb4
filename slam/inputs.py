"""Reading what a user gives us: text and YAML files, and numbers from files or options.

Every reader of the project goes through these helpers, so that a bad input is always the same
kind of one-line FleetslamError naming the file (or option) and the field, never a traceback:
a folder instead of a file, an unreadable or binary file, YAML that is malformed, nested too deep
or empty, a number that is NaN, infinite or out of range.
"""

from __future__ import annotations

import math
from pathlib import Path

import yaml

from fleetslam.slam.errors import FleetslamError

MAX_TEXT_BYTES = 64 * 2**20  # a YAML or relations file larger than this is not one of ours
# the least grid resolution r and scan rate T an option takes: coarser than 10 m cells is no
# map, and below a scan every 100 s a log or run yields one scan (the scenario's slam.T bound)
MIN_R = 0.1  # cells per metre
MIN_T = 0.01  # Hz


def read_text_file(path: str | Path, what: str) -> str:
    """The UTF-8 text of ``path``; ``what`` names the file for messages ("map file", ...).
    Raises FleetslamError when it is missing, a folder, unreadable, huge or not UTF-8 text."""
    path = Path(path)
    if path.is_dir():
        raise FleetslamError(f"{what} {path} is a folder: give the file itself")
    if not path.is_file():
        raise FleetslamError(f"{what} not found: {path}")
    try:
        if path.stat().st_size > MAX_TEXT_BYTES:
            raise FleetslamError(
                f"{path}: {path.stat().st_size} bytes is too large for a {what} "
                f"(limit {MAX_TEXT_BYTES} bytes)"
            )
        data = path.read_bytes()
    except OSError as e:
        raise FleetslamError(f"{path}: cannot read the {what} ({e.strerror or e})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise FleetslamError(
            f"{path}: not UTF-8 text (byte {e.start}): is it really a {what}?"
        ) from None


def read_yaml_mapping(path: str | Path, what: str, keys: str = "") -> dict:
    """The YAML mapping in ``path`` (``what`` names the file, ``keys`` hints at the expected keys
    for the message when it is not a mapping). Raises FleetslamError for everything
    ``read_text_file`` refuses, malformed YAML, YAML nested too deeply, an empty file and a
    document that is not a mapping of keys."""
    path = Path(path)
    text = read_text_file(path, what)
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise FleetslamError(f"{path}: not valid YAML (malformed YAML{at}: {problem})") from None
    except RecursionError:
        # PyYAML composes nested nodes recursively; thousands of levels exhaust the stack
        raise FleetslamError(f"{path}: YAML nested too deeply: is it really a {what}?") from None
    if raw is None:
        raise FleetslamError(f"{path}: the {what} is empty")
    if not isinstance(raw, dict):
        hint = f" ({keys})" if keys else ""
        raise FleetslamError(f"{path}: a {what} is a YAML mapping of keys{hint}")
    return raw


def number(
    value,
    what: str,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    unit: str = "",
) -> float:
    """``value`` as a finite float in [low, high] (``low_open``: (low, high]); ``what`` names
    the option or file field, ``unit`` follows the bounds in the message (" m", ...). Raises
    FleetslamError "<what> must be > 0 m and finite, got nan" otherwise. Booleans are refused
    (YAML reads ``yes`` as True, and float(True) is 1)."""
    try:
        x = math.nan if isinstance(value, bool) else float(value)
    except (TypeError, ValueError, OverflowError):
        x = math.nan
    too_low = x <= low if low_open else x < low
    if math.isfinite(x) and not too_low and x <= high:
        return x
    bounds = []
    if low > -math.inf:
        bounds.append(f"{'>' if low_open else '>='} {low:g}")
    if high < math.inf:
        bounds.append(f"<= {high:g}")
    wanted = f"{' and '.join(bounds)}{unit} and finite" if bounds else "a finite number"
    raise FleetslamError(f"{what} must be {wanted}, got {value!r}")
