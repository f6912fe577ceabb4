"""SIGTERM handled like Ctrl-C: ``kill``, systemd, Slurm and CI stop a run with SIGTERM, and a
background job started from a script ignores SIGINT (POSIX), so SIGTERM is the signal that must
leave a complete run folder. Both become an ``Interrupted`` exception in the main thread, which
unwinds through the runner's ``finally`` like a KeyboardInterrupt."""

from __future__ import annotations

import signal
import threading
import time
from contextlib import contextmanager

from fleetslam.slam.watchdog import Interrupted  # noqa: F401 - re-exported: the one class


def exit_code_of(interrupt: KeyboardInterrupt) -> int:
    """The shell's exit code for an interrupt: 143 for SIGTERM, 130 for Ctrl-C."""
    return getattr(interrupt, "exit_code", 128 + signal.SIGINT)


def _raise(signum, frame):
    raise Interrupted(signum)


@contextmanager
def sigterm_as_interrupt():
    """Within the block, SIGTERM raises ``Interrupted`` (exit code 143) in the main thread."""
    previous = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


STOPS = (signal.SIGINT, signal.SIGTERM)  # the signals that stop a run


def _main_thread() -> bool:
    # handlers can be set only there (and Python delivers signals only there)
    return threading.current_thread() is threading.main_thread()


@contextmanager
def signals_held():
    """Ignore SIGINT and SIGTERM within the block (a run folder being written must not be cut
    short); nothing outside the main thread."""
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in STOPS} if _main_thread() else {}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class StopRequest:
    """SIGINT and SIGTERM ask for a stop at a safe point: the handler only notes the signal,
    and the loop calls ``check()`` between steps, so no signal lands in the middle of a SLAM
    update and leaves its state half-written. A second signal stops at once.

    A context manager; outside the main thread (where handlers cannot be set) it does nothing.
    The latest one entered is ``StopRequest.current``: waits on another process (a SLAM
    worker, the merger) are safe points, and ``raise_if_stopped`` raises there at once.
    """

    current: StopRequest | None = None  # the latest one entered in this process

    def __init__(self):
        self.signum: int | None = None
        self.at: float | None = None  # time.monotonic() of the signal
        self.inside = False  # within the block (not yet in the run's shutdown)
        self._previous: dict = {}

    def __enter__(self) -> StopRequest:
        StopRequest.current, self.inside = self, True
        if _main_thread():
            for sig in STOPS:
                # a background job started by a script ignores SIGINT: leave it so (POSIX)
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    self._previous[sig] = signal.signal(sig, self._note)
        return self

    def __exit__(self, *exc) -> None:
        self.inside = False  # kept as ``current``: the shutdown still knows a stop came
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _note(self, signum, frame) -> None:
        if self.signum is not None:
            raise Interrupted(signum)
        self.signum, self.at = signum, time.monotonic()

    def check(self) -> None:
        """Raise ``Interrupted`` if a signal arrived since the last check."""
        if self.signum is not None:
            raise Interrupted(self.signum)


def stop_requested() -> StopRequest | None:
    """The current StopRequest if a stop signal has arrived (within its block or after it, in
    the run's shutdown), else None."""
    request = StopRequest.current
    return request if request is not None and request.signum is not None else None


def raise_if_stopped() -> None:
    """At a safe point of a wait on another process: raise ``Interrupted`` if a stop signal
    arrived within the current StopRequest's block (not in the shutdown after it, which must
    finish writing the run folder)."""
    request = stop_requested()
    if request is not None and request.inside:
        raise Interrupted(request.signum)
