"""SIGTERM handled like Ctrl-C: ``kill``, systemd, Slurm and CI stop a run with SIGTERM, and a
background job started from a script ignores SIGINT (POSIX), so SIGTERM is the signal that must
leave a complete run folder. Both become an ``Interrupted`` exception in the main thread, which
unwinds through the runner's ``finally`` like a KeyboardInterrupt."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal; ``exit_code`` is 128 + the signal number (130, 143)."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.exit_code = 128 + int(signum)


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
    """

    def __init__(self):
        self.signum: int | None = None
        self._previous: dict = {}

    def __enter__(self) -> StopRequest:
        if _main_thread():
            for sig in STOPS:
                # a background job started by a script ignores SIGINT: leave it so (POSIX)
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    self._previous[sig] = signal.signal(sig, self._note)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _note(self, signum, frame) -> None:
        if self.signum is not None:
            raise Interrupted(signum)
        self.signum = signum

    def check(self) -> None:
        """Raise ``Interrupted`` if a signal arrived since the last check."""
        if self.signum is not None:
            raise Interrupted(self.signum)
