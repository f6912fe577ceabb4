"""The central merger in a run: every ``merge.every`` simulated seconds it fuses the cars'
current maps (each at its own r). It sees only the maps: scoring its placements against the
truth is ``scenarios.merge_scoring``'s job.

The merger is a central node: it runs in its own process, beside the simulation and the cars'
SLAM (two cores work at once). The maps sent at time t are merged while the run goes on, and the
result is taken at t + every, a fixed latency of one period, so runs stay deterministic.

The global frame is the reference car's map frame (the first car with a map).

Incremental (issue 13): the merger's process keeps one ``merge.pipeline.Merger`` for the whole
run (``RunMerger``, made when the process starts), so its caches of pair results, occupancy
images, features and the fused global map outlive one merge: a pair is matched again only when
one of its maps changed enough to matter (``merge.options.RematchRule``), whichever the
topology. Still deterministic: the merges run one after another in one process, what is
reused depends only on the maps' contents, and each merge draws from its own seed.
``merge: {incremental: false}`` merges from scratch every time, as before (the benchmark's
"before").

Starting poses as a prior (issue 14, ``merge: {prior: {sigma_xy, sigma_theta_deg}}``): each
merge is given every car's true start pose relative to the reference car's (the maps' frames
are the cars' start poses) plus a Gaussian error of those sigmas, drawn once per car from the
scenario seed and the car's name: a rough operator estimate, the same for the whole run
(``start_priors``). The priors used go to merge.json (``priors`` and each map's ``prior``) and
to metrics.json.
"""

from __future__ import annotations

import math
import os
import signal
import time
import zlib
from dataclasses import dataclass, field
from multiprocessing import get_context

import numpy as np

from fleetslam.merge.feature import FEATURE_CACHE
from fleetslam.merge.methods import pair_method_kind, set_plugin_timeout
from fleetslam.merge.options import MergeOptions
from fleetslam.merge.pipeline import Merger
from fleetslam.merge.prior import MapPrior
from fleetslam.merge.relocalization import relocalize
from fleetslam.merge.result import MergeResult
from fleetslam.scenarios.processes import die_with_parent
from fleetslam.scenarios.robot import RobotRun
from fleetslam.scenarios.schema import MergePriorSpec, MergeSpec
from fleetslam.scenarios.signals import raise_if_stopped
from fleetslam.slam import se2
from fleetslam.slam.errors import PluginError
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.watchdog import DEFAULT_TIMEOUT_S, one_line

PRIOR_STREAM = 14  # the random stream of the start-pose priors (issue 14), beside the seed
MERGER_SLACK_S = 10.0  # s beyond its calls' time limits before a plug-in's merge is given up


def merge_options(spec: MergeSpec) -> dict:
    """The MergeStage options of the scenario's merge entry: ``options``, the typed
    ``merge.options.MergeOptions`` (pair method, its options, topology, resolution) checked
    when the scenario loaded, ``incremental`` (keep the merger's caches across merges),
    ``prior`` (the MergePriorSpec of the start-pose priors, or None) and ``timeout_s`` (s a
    call of a merge plug-in may take)."""
    return dict(options=spec.merge_options(), incremental=spec.incremental, prior=spec.prior,
                timeout_s=spec.timeout_s)  # fmt: skip


def start_prior_noise(seed: int, name: str, spec: MergePriorSpec) -> np.ndarray:
    """The error (x, y metres, theta radians) of car ``name``'s start-pose prior: Gaussian with
    ``spec``'s sigmas, from a stream of its own (the scenario ``seed``, PRIOR_STREAM and the
    name's CRC-32), so it does not depend on the other cars or on when the car is merged."""
    rng = np.random.default_rng([seed, PRIOR_STREAM, zlib.crc32(name.encode())])
    sigma = np.array([spec.sigma_xy, spec.sigma_xy, math.radians(spec.sigma_theta_deg)])
    return rng.normal(0.0, sigma)


def start_priors(robots: list[RobotRun], seed: int, spec: MergePriorSpec) -> dict[str, MapPrior]:
    """The merge priors of ``robots``' maps in the first one's frame (the reference): each
    car's true start pose relative to the reference car's, plus ``start_prior_noise``, with
    ``spec``'s sigmas. The reference has none: its frame is the frame of the others."""
    reference, out = robots[0], {}
    sigma_theta = math.radians(spec.sigma_theta_deg)
    for robot in robots[1:]:
        x, y, theta = se2.relative(reference.start_pose, robot.start_pose)
        nx, ny, nt = start_prior_noise(seed, robot.name, spec)
        heading = float(se2.wrap_angle(theta + nt))
        noisy = (float(x + nx), float(y + ny), heading)
        out[robot.name] = MapPrior(*noisy, spec.sigma_xy, sigma_theta)
    return out


@dataclass
class MergeReport:
    """One merge as the merger's process reports it: the result, the CPU seconds the process
    spent on it (``time.process_time``), the pair-method calls made, the pair results reused
    and the seconds of the matched pairs."""

    result: MergeResult
    cpu_seconds: float
    pairs_matched: int
    pairs_reused: int
    pair_seconds: float


class RunMerger:
    """The merger process's side of a MergeStage: one ``Merger`` kept for the whole run
    (``incremental``), or a fresh one for every merge with the feature cache off (every pair
    matched again and every occupancy image extracted again, as before issue 13)."""

    def __init__(self, options: MergeOptions, incremental: bool = True):
        self.options, self.incremental = options, incremental
        self.merger = Merger(options)  # replaced by a fresh one each merge unless incremental

    def merge(
        self,
        grids: list[OccupancyMap],
        names: list[str],
        seed: list[int],
        priors: dict[str, MapPrior] | None = None,
    ) -> MergeReport:
        """Merge the cars' maps with a generator seeded by ``seed`` and the maps' ``priors``."""
        t0 = time.process_time()
        rng = np.random.default_rng(seed)
        m = self.merger if self.incremental else Merger(self.options)
        before = (m.pairs_matched, m.pairs_reused, m.pair_seconds)
        if self.incremental:
            result = m.merge(grids, names, rng=rng, priors=priors)
        else:
            with FEATURE_CACHE.disabled():  # as before issue 13: every image extracted afresh
                result = m.merge(grids, names, rng=rng, priors=priors)
        return MergeReport(
            result,
            time.process_time() - t0,
            m.pairs_matched - before[0],
            m.pairs_reused - before[1],
            m.pair_seconds - before[2],
        )


# The merger process's RunMerger, made as the process starts: the process is the merger, and its
# state must outlive one merge. Never set in the process that runs the scenario.
_RUN_MERGER: RunMerger | None = None


def _serve_merges(conn, other, options: MergeOptions, incremental: bool, timeout_s: float,
                  parent: int) -> None:  # fmt: skip
    """The merger's process: it dies with the process that runs the scenario (``parent``,
    SIGKILL included), a merge plug-in's calls may take ``timeout_s`` s each, and it answers
    every request ``(grids, names, seed, priors)`` on ``conn`` with ``("ok", MergeReport)`` or
    ``("raised", exception)`` until the runner's end closes. ``other``: the runner's end, closed
    here so that EOF reaches it."""
    global _RUN_MERGER
    die_with_parent(parent)
    _ignore_interrupts()
    other.close()
    set_plugin_timeout(timeout_s)
    _RUN_MERGER = RunMerger(options, incremental)
    try:
        while True:
            try:
                request = conn.recv()
            except EOFError:
                return
            try:
                reply = ("ok", merge_job(*request))
            except Exception as e:  # noqa: BLE001 - raised again in the runner
                reply = ("raised", e)
            try:
                conn.send(reply)
            except OSError:
                raise
            except Exception as e:  # noqa: BLE001 - a value that cannot be pickled
                why = f"the merger's answer cannot be sent back: {one_line(e)}"
                conn.send(("raised", RuntimeError(why)))
    except OSError:  # the runner's end is gone: a quiet exit
        return


def _ignore_interrupts() -> None:
    """In the merger's process: Ctrl-C reaches the whole process group, but only the parent
    acts on it (it terminates this process); SIGTERM keeps its default, a quiet exit."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def merge_job(
    grids: list[OccupancyMap], names: list[str], seed: list[int], priors: dict | None = None
) -> MergeReport:
    """One merge in the merger's process: a function of its inputs and of the maps merged
    before in this run (what the process's caches hold)."""
    return _RUN_MERGER.merge(grids, names, seed, priors)


@dataclass
class MergeStage:
    """Merges the maps the cars sent, in its own process, and keeps the latest result.
    ``submit`` starts a merge; ``collect`` takes the one started before. The process is one
    forked ``multiprocessing.Process`` with a pipe (not a Pool: a Pool whose worker died or was
    killed can leave its queue's lock taken, and its terminate then waits forever)."""

    options: dict  # merge_options(): the MergeOptions, incremental, prior and timeout_s
    seed: int
    result: MergeResult | None = None
    reference: RobotRun | None = None
    inputs: dict = field(default_factory=dict)  # the maps of the latest merge, by car
    relocalizations: dict = field(default_factory=dict)
    merges: int = 0
    submitted: int = 0
    seconds: float = 0.0  # seconds of the pairs matched, summed over the merges
    cpu_seconds: float = 0.0  # CPU seconds of the merger's process in the merges
    pairs_matched: int = 0
    pairs_reused: int = 0
    priors: dict = field(default_factory=dict)  # the start-pose priors of the latest merge
    pending: tuple[list, float | None] | None = None  # (maps, deadline) of the merge sent
    process: object = None  # the merger's multiprocessing.Process
    conn: object = None  # the runner's end of its pipe

    @property
    def timeout_s(self) -> float:
        """Seconds a call of a merge plug-in may take."""
        return float(self.options.get("timeout_s", DEFAULT_TIMEOUT_S))

    @property
    def method(self) -> str:
        return self.options["options"].method

    @property
    def plugin(self) -> bool:
        """Whether the pair method is a user's plug-in."""
        return pair_method_kind(self.method).plugin

    def start(self) -> None:
        """Start the merger's process. Call it before any thread exists (the recording and
        the progress bar start threads): the process is forked, which, unlike spawn and
        forkserver, does not re-import the user's main script."""
        if self.process is None:
            o, context = self.options, get_context("fork")
            self.conn, child = context.Pipe()
            args = (child, self.conn, o["options"], o.get("incremental", True), self.timeout_s,
                    os.getpid())  # fmt: skip
            self.process = context.Process(target=_serve_merges, args=args, daemon=True,
                                           name="fleetslam-merger")  # fmt: skip
            self.process.start()
            child.close()

    def submit(self, maps: list[tuple[RobotRun, OccupancyMap]]) -> None:
        """Start merging the maps the cars have sent (each at its own resolution); nothing
        with fewer than two. The first car's map frame is the global frame."""
        if len(maps) < 2:
            return
        self.start()
        if self.pending is not None:  # one merge at a time on the pipe (both ends block else)
            self.collect()
        grids, names = [g for _, g in maps], [r.name for r, _ in maps]
        seed = [self.seed, self.submitted]  # one stream per merge, whatever the timing
        self.submitted += 1
        spec = self.options.get("prior")
        priors = None if spec is None else start_priors([r for r, _ in maps], self.seed, spec)
        try:
            self.conn.send((grids, names, seed, priors))
        except OSError:
            self._check_merger(None)
            raise
        # a plug-in's calls end by themselves (the watchdog in the merger's process); this is
        # for one stuck where that cannot reach it (in C code): every pair once, then some
        deadline = None
        if self.plugin:
            deadline = time.monotonic() + len(maps) ** 2 * self.timeout_s + MERGER_SLACK_S
        self.pending = (maps, deadline)

    def collect(self) -> MergeResult | None:
        """The result of the merge started before (waiting for it if need be), or None. A
        stop signal raises ``Interrupted`` while it waits; a merger's process that died or
        a plug-in's merge that does not end is a PluginError (RuntimeError for a built-in
        method)."""
        if self.pending is None:
            return None
        maps, deadline = self.pending
        while not self.conn.poll(0.1):  # short waits keep Ctrl-C working
            raise_if_stopped()  # a wait on another process is a safe point
            self._check_merger(deadline)
        self.pending = None
        try:
            kind, value = self.conn.recv()
        except (EOFError, OSError):
            self.process.join(1.0)
            self._check_merger(None)
            raise
        except Exception as e:  # noqa: BLE001 - an exception that cannot be unpickled here
            raise RuntimeError(f"the merger's answer cannot be read: {one_line(e)}") from None
        if kind == "raised":
            raise value
        report = value
        result = report.result
        # the graph may fuse in another car's frame when a larger component leaves maps[0] out
        reference = next(robot for robot, _ in maps if robot.name == result.reference)
        self.result, self.reference, self.merges = result, reference, self.merges + 1
        self.priors = dict(result.priors)
        self.inputs = {robot.name: grid for robot, grid in maps}
        self.seconds += report.pair_seconds
        self.cpu_seconds += report.cpu_seconds
        self.pairs_matched += report.pairs_matched
        self.pairs_reused += report.pairs_reused
        return result

    def _check_merger(self, deadline: float | None) -> None:
        """PluginError (RuntimeError for a built-in method) if the merger's process died, or
        if a plug-in's merge is past its ``deadline``."""
        error = PluginError if self.plugin else RuntimeError
        if self.process is not None and self.process.exitcode is not None:
            raise error(
                f"merge method {self.method!r}: the merger's process stopped (exit code "
                f"{self.process.exitcode}) during a merge"
            )
        if deadline is not None and time.monotonic() > deadline:
            raise PluginError(
                f"merge method {self.method!r}: a merge did not end in time (each call may "
                f"take merge.timeout_s = {self.timeout_s:g} s): a call stuck where the "
                "watchdog cannot stop it"
            )

    def close(self) -> None:
        """Stop the merger's process at once (an unfinished merge is dropped: after a normal
        end nothing is pending, after an interrupt nobody waits for it): SIGTERM, then SIGKILL
        after a second (a plug-in stuck in it, or one that ignores SIGTERM, must not hold the
        run)."""
        if self.process is not None:
            self.process.terminate()
            self.process.join(1.0)
            if self.process.exitcode is None:
                self.process.kill()
                self.process.join()
            self.conn.close()
            self.process = self.conn = None
        self.pending = None

    def relocalize(self, robot: RobotRun, t: float):
        """A late joiner's small local map matched against the latest global map gives its
        pose in the global frame (image-stitching paper 3.3). Returns the
        ``merge.relocalization`` result, or None while there is nothing to match."""
        local = robot.map()
        if self.result is None or local is None:
            return None
        _, estimate = robot.slam.trajectory()  # at the latest used scan
        rng = np.random.default_rng([self.seed, self.merges, len(self.relocalizations)])
        found = relocalize(
            local, self.result.global_map, estimate[-1], rng=rng, names=("global", robot.name)
        )
        self.relocalizations[robot.name] = {
            "at_s": t,
            "accepted": found.accepted,
            "reason": found.reason,
            "acceptance_index": found.pair.acceptance_index,
            **({"pose": [float(v) for v in found.pose]} if found.accepted else {}),
        }
        return found

    def relocalized(self, name: str) -> bool:
        return self.relocalizations.get(name, {}).get("accepted", False)

    def placement(self, name: str):
        """The latest result's placement of car ``name`` (None before it took part)."""
        if self.result is None:
            return None
        return next((m for m in self.result.maps if m.name == name), None)

    def metrics(self, method: str) -> dict:
        """What the merger itself knows for the ``merge`` entry of metrics.json: besides the
        placements, ``pairs_matched`` (pair-method calls over the run), ``pairs_reused`` (pair
        results taken from the merger's caches), ``merge_cpu_seconds`` (CPU seconds of the
        merger's process in its merges) and ``merge_seconds`` (the matched pairs' seconds); with
        start-pose priors, ``priors`` (those of the latest merge, in its reference's frame:
        metres, radians) and ``prior_checks`` (each map's prior against its placement)."""
        work = {
            "incremental": bool(self.options.get("incremental", True)),
            "pairs_matched": self.pairs_matched,
            "pairs_reused": self.pairs_reused,
            "merge_cpu_seconds": self.cpu_seconds,
        }
        if self.options.get("prior") is not None:
            work["priors"] = {name: p.as_dict() for name, p in self.priors.items()}
            if self.result is not None:
                checks = {m.name: m.prior.to_json() for m in self.result.maps if m.prior}
                work["prior_checks"] = checks
        if self.result is None:
            return {"method": method, "merges": 0, "merged": [], "unmerged": [], **work}
        return {
            "method": method,
            "merges": self.merges,
            "reference": self.result.reference,
            "merged": [m.name for m in self.result.maps if m.merged],
            "unmerged": [m.name for m in self.result.maps if not m.merged],
            "global_map_shape": list(self.result.global_map.shape),
            "merge_seconds": self.seconds,
            **work,
        }
