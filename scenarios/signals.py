"""SIGTERM handled like Ctrl-C: ``kill``, systemd, Slurm and CI stop a run with SIGTERM, and a
background job started from a script ignores SIGINT (POSIX), so SIGTERM is the signal that must
leave a complete run folder. Both become an ``Interrupted`` exception in the main thread, which
unwinds through the runner's ``finally`` like a KeyboardInterrupt."""

from __future__ import annotations

import signal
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
