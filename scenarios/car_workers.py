"""The cars' SLAM in worker processes: every car's SLAM object lives in one of a few forked
workers, and the runner asks it through a proxy that behaves like the car's CarSlam.

Each step is one hand-off: ``send`` gives every worker the scans of its cars, the runner does
its own work (the recording) while they compute, and ``collect`` takes back, per scan, whether
SLAM used it, with the car's new pose and counters. The SLAM code and its inputs are those of
an in-process run, so the results are the same bit for bit; only where it runs changes.

Cars go to workers in turn (the i-th car with SLAM to worker i mod n). A proxy keeps what it
learnt since its car's last scan (pose, map, trajectory, pose graph, loop closures), so maps
cross the pipe only when the runner asks for them (merges, map logs, the end of the run).

``InProcessSlam`` is the same hand-off in this process (``slam_workers=0``), so the runner has
one way to drive the cars' SLAM either way.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from contextlib import contextmanager
from multiprocessing import current_process, get_context

import numpy as np

from fleetslam.scenarios.car_slam import CarSlam, ScanOffer
from fleetslam.scenarios.processes import die_with_parent
from fleetslam.scenarios.signals import raise_if_stopped, stop_requested
from fleetslam.slam.errors import FleetslamError, PluginError

MAX_SLAM_WORKERS = 256
STOPS = (signal.SIGINT, signal.SIGTERM)
SETTLE_SECONDS = 3.0  # after an interrupt: how long to wait for a worker still computing
POLL_SECONDS = 0.1  # waits are this short, so Ctrl-C works while a worker computes
WORKER_SLACK_S = 10.0  # s beyond its plug-ins' time limits before a worker is given up


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def worker_count(requested: int | None, cars: int) -> int:
    """How many SLAM workers a run with ``cars`` cars with SLAM gets: ``None`` is automatic
    (one per core when there are two cars or more and two cores or more, else none; none in
    a daemonic process such as a Dask worker, which may not start processes), 0 is none
    (in-process); never more than the cars."""
    if requested is None:
        daemon = current_process().daemon
        requested = cores() if cars > 1 and cores() > 1 and not daemon else 0
    if isinstance(requested, bool) or not isinstance(requested, int | np.integer):
        raise FleetslamError(f"slam_workers must be an integer or None, got {requested!r}")
    if not 0 <= requested <= MAX_SLAM_WORKERS:
        raise FleetslamError(
            f"slam_workers must be from 0 to {MAX_SLAM_WORKERS} (0: in-process), got {requested}"
        )
    return min(int(requested), cars)


def car_slams(slams: dict[str, CarSlam], workers: int | None) -> InProcessSlam | SlamWorkers:
    """The cars' SLAM (``slams`` by car name) run in this process or in worker processes."""
    n = worker_count(workers, len(slams))
    return SlamWorkers(slams, n) if n else InProcessSlam(slams)


# --- what a car's SLAM does with a step's scans, here or in a worker ---------------------------
def offer_scans(slams: dict, offers: list[ScanOffer]) -> list[tuple[bool, np.ndarray | None]]:
    """Offer each scan to its car's SLAM, in order: (used, the pose if used). A plug-in's
    failure does not stop the others (its CarSlam keeps it in ``failure``), so a step does the
    same work wherever it runs; ``raise_failures`` raises it afterwards."""
    out = []
    for o in offers:
        slam = slams[o.robot]
        try:
            used = slam.add_scan(o.stamp, o.scan, o.odometry)
            # the runner asks the pose after every used scan: it is the answer that goes back
            out.append((used, slam.pose if used else None))
        except PluginError:
            out.append((False, None))
    return out


def raise_failures(slams: dict, offers: list[ScanOffer]) -> None:
    """The first failure (in the scans' order) of a car offered a scan, as a PluginError."""
    for o in offers:
        if slams[o.robot].failure is not None:
            raise PluginError(slams[o.robot].failure)


class InProcessSlam:
    """The cars' SLAM in this process: ``collect`` does the work that ``send`` was given."""

    def __init__(self, slams: dict[str, CarSlam]):
        self.slams = dict(slams)
        self.offers: list[ScanOffer] = []

    def send(self, offers: list[ScanOffer]) -> None:
        self.offers = list(offers)

    def collect(self) -> list[bool]:
        """Whether SLAM used each scan sent; raises the first PluginError of the step."""
        offers, self.offers = self.offers, []
        used = [u for u, _ in offer_scans(self.slams, offers)]
        raise_failures(self.slams, offers)
        return used

    def settle(self) -> None:
        pass

    def close(self) -> None:
        pass


# --- the worker process ------------------------------------------------------------------------
def _state(slam: CarSlam) -> tuple:
    return slam.scans_used, slam.failure, slam.seconds


def _answer(slams: dict[str, CarSlam], request: tuple):
    """A worker's answer: to ``("step", offers)`` (used, pose, state) per scan; to ``("ask",
    car, what)`` (kind, value, state), kind "ok", "failed" (a PluginError's message) or
    "raised" (any other exception, raised again in the runner)."""
    if request[0] == "step":
        offers = request[1]
        found = offer_scans(slams, offers)
        return [(*f, _state(slams[o.robot])) for o, f in zip(offers, found, strict=True)]
    _, name, what = request
    slam = slams[name]
    try:
        value = getattr(slam, what)
        return "ok", value() if callable(value) else value, _state(slam)
    except PluginError as e:
        return "failed", str(e), _state(slam)
    except Exception as e:  # noqa: BLE001 - raised again where the runner asked
        return "raised", e, _state(slam)


def _serve(conn, slams: dict[str, CarSlam], others: list, parent: int) -> None:
    """A worker's loop: answer requests until told to stop, until the runner's end of the pipe
    closes or until the runner is gone (the kernel kills it with the runner, SIGKILL
    included; elsewhere it polls). A runner gone mid-answer is a quiet exit, not a
    BrokenPipeError traceback."""
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the group: the runner acts
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # terminate(): a quiet exit
    for c in others:  # the other ends: the runner's end must close for EOF to reach us
        c.close()
    try:
        _answer_requests(conn, slams, parent)
    except OSError:  # the runner's end is gone (BrokenPipeError, ConnectionResetError)
        return


def _answer_requests(conn, slams: dict[str, CarSlam], parent: int) -> None:
    """``_serve``'s loop; OSError when the runner's end of the pipe is gone."""
    while True:
        while not conn.poll(1.0):
            if os.getppid() != parent:
                return
        try:
            request = conn.recv()
        except EOFError:
            return
        if request is None:
            return
        reply = _answer(slams, request)
        try:
            conn.send(reply)
        except OSError:
            raise
        except Exception as e:  # noqa: BLE001 - e.g. a plug-in's value that cannot be pickled
            if request[0] != "ask":
                raise
            conn.send(("raised", RuntimeError(f"a SLAM answer cannot be sent back: {e}"), reply[2]))


@contextmanager
def _signals_deferred():
    """SIGINT and SIGTERM wait (noted, then raised again) while a message crosses the pipe: a
    message cut in half would leave the pipe out of step. Only the main thread has handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum))
                for sig in STOPS}  # fmt: skip
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in caught:
            signal.raise_signal(sig)


# --- the runner's side ---------------------------------------------------------------------------
class SlamProxy:
    """A car's SLAM in a worker, asked like its CarSlam (``pose``, ``trajectory()``, ``map()``,
    ``pose_graph()``, ``loop_closures``, ``failure``, ``scans_used``, ``seconds``). The
    counters come back with every step; the rest is asked when needed and kept until the car's
    next scan (the SLAM methods' getters have no side effects)."""

    def __init__(self, workers: SlamWorkers, name: str, slam: CarSlam):
        self.method, self.r, self.T = slam.method, slam.r, slam.T
        self.timeout_s = slam.timeout_s  # a plug-in's limit per call (None: the built-in)
        self.scans_used, self.failure, self.seconds = _state(slam)
        self._workers, self._name = workers, name
        self.known: dict = {}  # answers since the car's last scan

    def update(self, state: tuple) -> None:
        self.scans_used, self.failure, self.seconds = state

    def _ask(self, what: str, checked: bool = True):
        if checked and self.failure is not None:  # as CarSlam: a failed method is not asked
            raise PluginError(self.failure)
        if what not in self.known:
            self.known[what] = self._workers.ask(self._name, what)
        return self.known[what]

    def map(self):
        return self._ask("map")

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (N,) and poses (N, 3) of its estimate, map frame."""
        return self._ask("trajectory")

    @property
    def pose(self) -> np.ndarray:
        """The latest estimated pose (x, y, theta), map frame."""
        return self._ask("pose")

    def pose_graph(self) -> tuple[np.ndarray, list]:
        return self._ask("pose_graph")

    @property
    def loop_closures(self) -> list | None:
        return self._ask("loop_closures", checked=False)  # CarSlam does not check it either


class SlamWorkers:
    """The cars' SLAM objects in ``n`` worker processes, forked with them (so users' plug-ins
    registered in this process work there too); ``slams`` are the proxies, by car.

    Create it before any thread exists (fork copies only the calling thread); ``close`` ends
    the workers. Every worker has at most one request in flight: ``pending``."""

    def __init__(self, slams: dict[str, CarSlam], n: int):
        names = list(slams)
        self.worker_of = {name: i % n for i, name in enumerate(names)}
        context = get_context("fork")
        pipes = [context.Pipe() for _ in range(n)]
        ends = [end for pipe in pipes for end in pipe]
        self.processes = []
        for i, (_, child) in enumerate(pipes):
            own = {name: slams[name] for name in names if self.worker_of[name] == i}
            others = [end for end in ends if end is not child]
            process = context.Process(target=_serve, args=(child, own, others, os.getpid()),
                                      name=f"fleetslam-slam-{i}", daemon=True)  # fmt: skip
            process.start()
            self.processes.append(process)
        for _, child in pipes:
            child.close()
        self.conns = [parent for parent, _ in pipes]
        self.pending: list[tuple | None] = [None] * n
        self.offers: list[ScanOffer] = []
        self.slams = {name: SlamProxy(self, name, slams[name]) for name in names}

    # the hand-off of a step
    def send(self, offers: list[ScanOffer]) -> None:
        """Give each worker the step's scans of its cars (one message per worker)."""
        self.offers = list(offers)
        for name in {o.robot for o in offers}:
            self.slams[name].known.clear()
        for i in range(len(self.conns)):
            mine = [o for o in offers if self.worker_of[o.robot] == i]
            if mine:
                self._send(i, ("step", mine))

    def collect(self) -> list[bool]:
        """Whether SLAM used each scan sent (waiting for the workers); the proxies learn the
        new poses and counters. Raises the step's first PluginError, as in-process."""
        offers, self.offers = self.offers, []
        answers = [iter(self._settle(i, timeout=None) or ()) for i in range(len(self.conns))]
        # each worker answers its cars' scans in the order sent (nothing from a lost one)
        used = [next(answers[self.worker_of[o.robot]], (False,))[0] for o in offers]
        raise_failures(self.slams, offers)
        return used

    def settle(self) -> None:
        """Take the answers still in flight (after an interrupt), waiting at most
        SETTLE_SECONDS for each worker: the run folder is written from a consistent state."""
        for i in range(len(self.conns)):
            self._settle(i, timeout=SETTLE_SECONDS)

    # a question to one car
    def ask(self, name: str, what: str):
        """``what`` of car ``name``'s CarSlam (a method's result or an attribute)."""
        i, proxy = self.worker_of[name], self.slams[name]
        self._settle(i, timeout=SETTLE_SECONDS)  # only after an interrupt is one in flight
        reply = None if proxy.failure else self._exchange(i, ("ask", name, what))
        if reply is None:  # its worker was lost
            raise PluginError(proxy.failure)
        kind, value, state = reply
        proxy.update(state)
        if kind == "failed":
            raise PluginError(value)
        if kind == "raised":
            raise value
        return value

    # the pipe
    def _exchange(self, i: int, request: tuple):
        """Worker ``i``'s answer to ``request`` (None when the worker was lost)."""
        return self._settle(i, timeout=None) if self._send(i, request) else None

    def _send(self, i: int, request: tuple) -> bool:
        """Send worker ``i`` a request; False when it is gone (and so lost)."""
        try:
            with _signals_deferred():
                self.conns[i].send(request)
        except OSError:
            self._stopped(i)
            return False
        self.pending[i] = request
        return True

    def _limit(self, request: tuple) -> float | None:
        """Seconds worker ``i`` may take over ``request`` when all the cars it asks run
        plug-ins (three calls a scan: add_scan, pose, trajectory; two a question), None when
        a built-in is among them (its first scans compile for a while). The plug-ins' own
        watchdog ends a call first; this is for one stuck where it cannot reach (in C code)."""
        cars = [o.robot for o in request[1]] if request[0] == "step" else [request[1]]
        limits = [self.slams[name].timeout_s for name in cars]
        if not limits or any(t is None for t in limits):
            return None
        calls = 3 if request[0] == "step" else 2
        return calls * sum(limits) + WORKER_SLACK_S

    def _settle(self, i: int, timeout: float | None):
        """Wait for worker ``i``'s answer to its request in flight and take it (None when none
        is in flight). A step's answer updates the proxies. A worker that died, or did not
        answer within ``timeout`` s (or within its plug-ins' time limits, ``_limit``), is
        lost: its cars' SLAM has failed (None). A stop signal raises ``Interrupted`` while it
        waits in the run; in the run's shutdown it waits SETTLE_SECONDS at most."""
        request = self.pending[i]
        if request is None:
            return None
        conn, process = self.conns[i], self.processes[i]
        limit = self._limit(request)
        if limit is not None and (timeout is None or limit < timeout):
            timeout = limit
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            while not conn.poll(POLL_SECONDS):
                # a wait on another process is a safe point (checked first: a SIGTERM sent to
                # the process group has stopped the workers too)
                raise_if_stopped()
                if not process.is_alive():
                    raise EOFError
                stop = stop_requested()
                if stop is not None and (timeout is None or timeout > SETTLE_SECONDS):
                    timeout = SETTLE_SECONDS  # the shutdown after a stop: not for long
                    deadline = time.monotonic() + timeout
                if deadline is not None and time.monotonic() > deadline:
                    what = "add_scan" if request[0] == "step" else request[2]
                    why = f"its SLAM worker did not answer within {timeout:g} s"
                    if stop is not None:
                        why += f" of the stop ({signal.Signals(stop.signum).name})"
                    elif timeout == limit:
                        why += f" (its {what} is stuck where slam.timeout_s cannot stop it)"
                    return self._lose(i, why)
            with _signals_deferred():
                reply = conn.recv()
        except (EOFError, OSError):
            return self._stopped(i)
        self.pending[i] = None
        if request[0] == "step":
            for o, (used, pose, state) in zip(request[1], reply, strict=True):
                self.slams[o.robot].update(state)
                if used:
                    self.slams[o.robot].known["pose"] = pose
        return reply

    def _stopped(self, i: int) -> None:
        """Worker ``i`` has exited: it is lost."""
        self.processes[i].join(1.0)
        return self._lose(i, f"its SLAM worker stopped (exit code {self.processes[i].exitcode})")

    def _lose(self, i: int, why: str) -> None:
        """Worker ``i`` is gone or stuck: stop it; its cars' SLAM has failed (returns None)."""
        self.pending[i] = None
        self.processes[i].kill()
        for name, worker in self.worker_of.items():
            proxy = self.slams[name]
            if worker == i and proxy.failure is None:
                proxy.failure = f"SLAM method {proxy.method!r} of car {name!r}: {why}"
        return None

    def close(self) -> None:
        """End the workers at once (whatever they were doing) and wait for them."""
        for process in self.processes:
            process.terminate()
        for process in self.processes:
            process.join(2.0)
            if process.is_alive():
                process.kill()
                process.join()
        for conn in self.conns:
            conn.close()
        self.processes, self.conns, self.pending = [], [], []
