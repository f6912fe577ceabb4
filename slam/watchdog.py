"""Calls into a user's plug-in (a SLAM or merge method) under a watchdog: whatever the plug-in
does, the call returns, fails with a one-line reason, or is stopped.

``guarded_call(fn, args, kwargs, timeout_s)`` runs ``fn`` and
- turns anything it raises, ``SystemExit`` and ``KeyboardInterrupt`` included, into
  ``CallFailed`` with a one-line reason ("raised ValueError: ..."): the plug-in failed, the
  testbed did not;
- ends it after ``timeout_s`` seconds (a SIGALRM interval timer: the plug-in's Python code is
  interrupted where it is, ``time.sleep`` included) with ``CallFailed("did not return within
  60 s")``;
- lets a stop request through: a SIGINT or SIGTERM that arrives during the call is handed to
  the handler that was there before (the run's ``StopRequest`` notes it), and the call gets
  STOP_GRACE_S more seconds to return before ``Interrupted`` is raised inside it; a handler
  that raises at once (Ctrl-C outside a run) raises ``Interrupted`` at once. ``Interrupted``
  always passes through: a real stop is never mistaken for the plug-in's failure.

The timer and the handlers need the main thread (Python delivers signals only there): in
another thread (a Dask worker's task) the call is made without them, its exceptions still
turned into ``CallFailed``. A guarded call made inside another one (a plug-in calling a
plug-in) runs under the outer call's watchdog.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Mapping

DEFAULT_TIMEOUT_S = 60.0  # per call: more than any honest plug-in needs (slam/merge.timeout_s)
STOP_GRACE_S = 2.0  # after SIGINT/SIGTERM, how long a plug-in call may still take (s)
STOPS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal; ``exit_code`` is 128 + the signal number (130, 143)."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.exit_code = 128 + int(signum)


class CallFailed(Exception):
    """A plug-in call that raised or did not return; ``why`` is the one-line reason, e.g.
    "raised ValueError: bad scan" or "did not return within 60 s"; ``timed_out`` tells which."""

    def __init__(self, why: str, timed_out: bool = False, error: BaseException | None = None):
        super().__init__(why)
        self.why, self.timed_out, self.error = why, timed_out, error

    def what(self) -> str:
        """'ValueError: its message' of what the plug-in raised (the ``why`` of a timeout)."""
        if self.error is None:
            return self.why
        message = one_line(self.error)
        return type(self.error).__name__ + (f": {message}" if message else "")


class _Deadline(BaseException):
    """Raised inside a plug-in call by the timer (a BaseException, so that a plug-in's
    ``except Exception`` does not swallow it)."""


def one_line(text: object, limit: int = 500) -> str:
    """``text`` on one line (when it has line breaks or tabs, every run of whitespace becomes
    one space) and at most ``limit`` characters: plug-in messages are printed as one
    ``error:`` line."""
    flat = " ".join(str(text).split()) if any(c in str(text) for c in "\r\n\t\v\f") else str(text)
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def describe(error: BaseException) -> str:
    """'raised ValueError: its message' on one line ('raised SystemExit: 0')."""
    message = one_line(error)
    return f"raised {type(error).__name__}" + (f": {message}" if message else "")


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


class _Guard:
    """The state of one guarded call in the main thread: its deadline (monotonic s, or None),
    the stop signal that arrived during it, and whether the plug-in is still running."""

    def __init__(self, timeout_s: float | None):
        self.timeout_s = timeout_s
        self.deadline = None if timeout_s is None else time.monotonic() + timeout_s
        self.stop: int | None = None
        self.inside = False
        self.alarm = False  # whether this call has the interval timer

    def on_alarm(self, signum, frame) -> None:
        if not self.inside:
            return
        if self.stop is not None:
            raise Interrupted(self.stop)
        raise _Deadline

    def on_stop(self, previous: Callable) -> Callable:
        def handler(signum, frame):
            try:
                previous(signum, frame)  # the run's StopRequest notes it (a second one raises)
            except Interrupted:
                raise
            except KeyboardInterrupt:  # Python's own Ctrl-C handler: a real stop, at once
                raise Interrupted(signum) from None
            self.stop = signum
            if self.inside and self.alarm:  # the plug-in has STOP_GRACE_S more to return
                left = STOP_GRACE_S
                if self.deadline is not None:
                    left = min(left, max(self.deadline - time.monotonic(), 0.001))
                signal.setitimer(signal.ITIMER_REAL, left, 1.0)

        return handler


_active = threading.local()  # .guard: the guarded call running in this thread, if any


def guarded_call(
    fn: Callable, args: tuple = (), kwargs: Mapping | None = None, timeout_s: float | None = None
):
    """``fn(*args, **kwargs)`` under the watchdog (see the module docstring): its value, or
    CallFailed; Interrupted for a stop request. ``timeout_s`` None: no time limit."""
    kwargs = dict(kwargs or {})
    if getattr(_active, "guard", None) is not None:  # inside another guarded call: its watchdog
        return fn(*args, **kwargs)
    guard = _Guard(timeout_s)
    main = _main_thread()
    # the interval timer is ours only if nobody else's is running
    guard.alarm = main and signal.getitimer(signal.ITIMER_REAL)[0] == 0
    previous: dict = {}
    _active.guard = guard
    try:
        if guard.alarm:
            previous[signal.SIGALRM] = signal.signal(signal.SIGALRM, guard.on_alarm)
        for sig in STOPS if main else ():
            handler = signal.getsignal(sig)
            if callable(handler):  # SIG_DFL and SIG_IGN keep their meaning
                previous[sig] = signal.signal(sig, guard.on_stop(handler))
        try:
            try:
                guard.inside = True
                if guard.alarm and timeout_s is not None:  # then every second, if swallowed
                    # (at least 1 ms: a timer of 0 s, after rounding, would be no timer)
                    signal.setitimer(signal.ITIMER_REAL, max(timeout_s, 1e-3), 1.0)
                value = fn(*args, **kwargs)
            finally:
                guard.inside = False
                if guard.alarm:
                    signal.setitimer(signal.ITIMER_REAL, 0)
        except Interrupted:
            raise
        except _Deadline:
            raise CallFailed(f"did not return within {timeout_s:g} s", timed_out=True) from None
        except BaseException as e:  # noqa: BLE001 - the user's code: named, not a traceback
            raise CallFailed(describe(e), error=e) from e
        if guard.deadline is not None and time.monotonic() > guard.deadline:
            raise CallFailed(f"did not return within {timeout_s:g} s", timed_out=True)
        return value
    finally:
        _active.guard = None
        for sig, handler in previous.items():
            signal.signal(sig, handler)
