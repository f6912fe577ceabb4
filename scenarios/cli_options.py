"""Option types of the command line: finite numbers in a range, checked before anything runs,
each failure a one-line usage error naming the option and the allowed range."""

from __future__ import annotations

from collections.abc import Callable

import typer

from fleetslam.scenarios.schema import MAX_DURATION
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.inputs import MIN_R as MIN_R  # the bounds of r and T, re-exported
from fleetslam.slam.inputs import MIN_T as MIN_T
from fleetslam.slam.inputs import number as checked_number

MAX_SEED = 2**32 - 1
MAX_R = 100.0  # cells per metre (1 cm cells), as the scenario schema's slam.r
MAX_WORKERS = 256


def number(
    option: str, lo: float, hi: float, *, lo_open: bool = False, unit: str = ""
) -> Callable[[str], float]:
    """A typer ``parser`` for ``option``: a finite float in [lo, hi] (or (lo, hi]), checked by
    the readers' own ``slam.inputs.number``."""

    def parse(text) -> float:
        try:
            return checked_number(text, option, lo, hi, lo_open, unit)
        except FleetslamError as e:
            message = str(e).removeprefix(f"{option} ")
            raise typer.BadParameter(message, param_hint=f"'{option}'") from None

    return parse


def integer(option: str, lo: int, hi: int) -> Callable[[str], int]:
    """A typer ``parser`` for ``option``: an integer in [lo, hi]."""

    def parse(text) -> int:
        try:
            value = int(str(text).strip())
        except ValueError:
            value = None
        if value is None or not lo <= value <= hi:
            raise typer.BadParameter(
                f"give an integer from {lo} to {hi}, got {text!r}", param_hint=f"'{option}'"
            )
        return value

    return parse


def numbers(
    text: str | None, option: str, lo: float, hi: float, unit: str = ""
) -> list[float] | None:
    """A comma-separated list of finite numbers in [lo, hi] (``unit`` follows the bounds in
    the message), or None."""
    if text is None:
        return None
    parse = number(option, lo, hi, unit=unit)
    values = [parse(v.strip()) for v in text.split(",") if v.strip()]
    if not values:
        raise typer.BadParameter(
            f"give a comma-separated list of numbers, e.g. 8,14,20; got {text!r}",
            param_hint=f"'{option}'",
        )
    return values


SEED_HELP = f"Override the scenario's seed (0..{MAX_SEED})."
Seed = integer("--seed", 0, MAX_SEED)
Duration = number("--duration", 0, MAX_DURATION, lo_open=True, unit=" s")


def workers_option(default: int = 2, help: str = "Local worker processes (1: in-process)."):
    """The ``--workers`` option of the commands that run cases in parallel."""
    return typer.Option(
        default, "--workers", parser=integer("--workers", 1, MAX_WORKERS), help=help
    )


def scheduler_option():
    """The ``--scheduler`` option: a Dask scheduler instead of local processes."""
    return typer.Option(
        None, "--scheduler", help="Dask scheduler address tcp://HOST:PORT (default: local)."
    )
