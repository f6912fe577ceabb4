"""The central merger in a run: every ``merge.every`` simulated seconds it fuses the cars'
current maps (each at its own r) and scores each placement against the truth.

The merger is a central node: it runs in its own process, beside the simulation and the cars'
SLAM (two cores work at once). The maps sent at time t are merged while the run goes on, and the
result is taken at t + every, a fixed latency of one period, so runs stay deterministic.

The global frame is the reference car's map frame (the first car with a map). A car's true
transform into it is inv(start_ref) * start_car, known only because the world is simulated.
"""

from __future__ import annotations

import signal
from dataclasses import dataclass, field
from multiprocessing import get_context
from multiprocessing.pool import AsyncResult, Pool

import numpy as np

from merge.evaluation import transform_error
from merge.pipeline import merge_maps
from merge.relocalization import relocalize
from merge.result import MergeResult, Similarity2D
from scenarios.robot import RobotRun
from scenarios.schema import MergeSpec
from slam import se2
from slam.evaluation import map_iou
from slam.occupancy_map import OccupancyMap


def merge_options(spec: MergeSpec) -> dict:
    """merge_maps keyword arguments from the scenario's merge entry (``graph`` is the feature
    method placed along the matching topology graph)."""
    method, topology = ("feature", "graph") if spec.method == "graph" else (spec.method, "auto")
    return dict(
        method=method,
        topology=topology,
        detector=spec.detector,
        descriptor=spec.descriptor,
        estimator=spec.estimator,
        model=spec.model,
        resolution=spec.resolution,
    )


def true_transform(reference: RobotRun, robot: RobotRun) -> Similarity2D:
    """The true metric transform from ``robot``'s map frame into ``reference``'s."""
    x, y, theta = se2.relative(reference.start_pose, robot.start_pose)
    return Similarity2D(float(x), float(y), float(theta), 1.0)


def _ignore_interrupts() -> None:
    """In the merger's process: Ctrl-C reaches the whole process group, but only the parent
    acts on it (it terminates this process); SIGTERM keeps its default, a quiet exit."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def merge_job(grids: list[OccupancyMap], names: list[str], seed: list[int], options: dict):
    """One merge in the merger's process: a pure function of its inputs."""
    return merge_maps(grids, names, rng=np.random.default_rng(seed), **options)


@dataclass
class MergeStage:
    """Merges the maps the cars sent, in its own process, and keeps the latest result and its
    scores. ``submit`` starts a merge; ``collect`` takes the one started before."""

    options: dict
    seed: int
    result: MergeResult | None = None
    reference: RobotRun | None = None
    scores: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)  # the maps of the latest merge, by car
    relocalizations: dict = field(default_factory=dict)
    merges: int = 0
    submitted: int = 0
    seconds: float = 0.0
    pending: tuple[list, AsyncResult] | None = None
    pool: Pool | None = None

    def start(self) -> None:
        """Start the merger's process. Call it before any thread exists (the recording and
        the progress bar start threads): the process is forked, which, unlike spawn and
        forkserver, does not re-import the user's main script."""
        if self.pool is None:
            self.pool = get_context("fork").Pool(1, initializer=_ignore_interrupts)

    def submit(self, maps: list[tuple[RobotRun, OccupancyMap]]) -> None:
        """Start merging the maps the cars have sent (each at its own resolution); nothing
        with fewer than two. The first car's map frame is the global frame."""
        if len(maps) < 2:
            return
        self.start()
        grids, names = [g for _, g in maps], [r.name for r, _ in maps]
        seed = [self.seed, self.submitted]  # one stream per merge, whatever the timing
        self.submitted += 1
        job = self.pool.apply_async(merge_job, (grids, names, seed, self.options))
        self.pending = (maps, job)

    def collect(self) -> MergeResult | None:
        """The result of the merge started before (waiting for it if need be), or None."""
        if self.pending is None:
            return None
        maps, job = self.pending
        while not job.ready():  # short waits keep Ctrl-C working while other threads run
            job.wait(0.1)
        self.pending = None
        result = job.get()
        # the graph may fuse in another car's frame when a larger component leaves maps[0] out
        reference = next(robot for robot, _ in maps if robot.name == result.reference)
        self.result, self.reference, self.merges = result, reference, self.merges + 1
        self.inputs = {robot.name: grid for robot, grid in maps}
        self.seconds += sum(p.seconds for p in result.pairs)
        self.scores = {robot.name: self.score(robot, grid) for robot, grid in maps}
        return result

    def close(self) -> None:
        """Stop the merger's process at once (an unfinished merge is dropped: after a normal
        end nothing is pending, after an interrupt nobody waits for it)."""
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None

    def relocalize(self, robot: RobotRun, t: float) -> dict | None:
        """A late joiner's small local map matched against the latest global map gives its
        pose in the global frame (image-stitching paper 3.3); scored on the truth."""
        local = robot.map()
        if self.result is None or local is None:
            return None
        _, estimate, truth = robot.slam_trajectory()  # at the latest used scan, both ways
        rng = np.random.default_rng([self.seed, self.merges, len(self.relocalizations)])
        found = relocalize(
            local, self.result.global_map, estimate[-1], rng=rng, names=("global", robot.name)
        )
        out = {
            "at_s": t,
            "accepted": found.accepted,
            "reason": found.reason,
            "acceptance_index": found.pair.acceptance_index,
        }
        if found.accepted:
            to_global = se2.relative(self.reference.start_pose, robot.start_pose)
            true_pose = se2.compose(to_global, truth[-1])
            out["position_error_m"] = float(np.hypot(*(found.pose[:2] - true_pose[:2])))
            out["rotation_error_deg"] = float(
                np.degrees(abs(se2.wrap_angle(found.pose[2] - true_pose[2])))
            )
            out["pose"] = [float(v) for v in found.pose]
        self.relocalizations[robot.name] = out
        return out

    def relocalized(self, name: str) -> bool:
        return self.relocalizations.get(name, {}).get("accepted", False)

    def placement(self, name: str):
        return next(m for m in self.result.maps if m.name == name)

    def score(self, robot: RobotRun, grid) -> dict:
        """Errors of a car's placement against the truth, and the acceptance index of the
        accepted pair that placed it."""
        place = self.placement(robot.name)
        pairs = [p for p in self.result.pairs if robot.name in (p.a, p.b) and p.accepted]
        best = max(pairs, key=lambda p: p.confidence, default=None)
        score = {
            "merged": place.merged,
            "reason": place.reason,
            "acceptance_index": None if best is None else best.acceptance_index,
        }
        if place.merged:
            err = transform_error(place.transform, true_transform(self.reference, robot), grid)
            score.update(rotation_error_deg=err.rotation_deg, translation_error_m=err.translation_m)
        return score

    def metrics(self, method: str, truth_raster=None) -> dict:
        """The ``merge`` entry of metrics.json; ``global_map_iou`` only with ``truth_raster``
        (as in RobotRun.slam_metrics)."""
        if self.result is None:
            return {"method": method, "merges": 0, "merged": [], "unmerged": [], "robots": {}}
        g = self.result.global_map
        metrics = {
            "method": method,
            "merges": self.merges,
            "reference": self.result.reference,
            "merged": [m.name for m in self.result.maps if m.merged],
            "unmerged": [m.name for m in self.result.maps if not m.merged],
            "robots": self.scores,
            "global_map_shape": list(g.shape),
            "merge_seconds": self.seconds,
            "relocalization": self.relocalizations,
        }
        if truth_raster is not None:
            occupied, origin = truth_raster(g.resolution)
            metrics["global_map_iou"] = map_iou(
                g,
                occupied,
                g.resolution,
                (*origin, 0.0),
                self.reference.start_pose,
                tolerance_cells=1,
            )
        return metrics
