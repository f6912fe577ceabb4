"""Child processes that never outlive their parent.

A SIGKILL of the main process runs no cleanup code, so the children (the cars' SLAM workers,
the merger, a sweep's workers) must learn of it on their own: on Linux the kernel sends them
SIGKILL when their parent dies (``PR_SET_PDEATHSIG``); elsewhere they fall back to the polling
of ``os.getppid()`` that their own loops do.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent: int | None = None) -> bool:
    """Ask the kernel to SIGKILL this process when the process that forked it dies (any way,
    SIGKILL included). ``parent``: the pid expected as parent; if it is already gone (it died
    between fork and this call) this process exits at once. Returns False where the kernel
    cannot do it (not Linux), True otherwise. Call it first thing in a child. The kernel acts
    when the *thread* that forked the child ends, so fork such children from a thread that
    lives as long as they should (the main thread: the runner, a sweep's submit calls)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        done = libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False
    if parent is not None and os.getppid() != parent:
        os._exit(1)  # the parent died before the request was in place
    return done
