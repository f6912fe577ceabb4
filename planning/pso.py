"""Particle swarm search for a signal source, with robots as the particles, on an occupancy map.

Plain PSO (Kennedy & Eberhart 1995, with the inertia weight of Shi & Eberhart 1998) moves each
particle i by a velocity

    v_i <- w v_i + c1 r1 (p_i - x_i) + c2 r2 (g - x_i),    x_i <- x_i + v_i

towards its personal best p_i and the swarm's global best g (r1, r2 ~ U(0, 1) per axis). Robots
are not points in an empty plane, so this module makes it obstacle-aware and robot-aware (the
improvement the image-stitching paper's section 4.2 asks for; its own variant is in a reference
we do not have):

1. Goals on reachable free space: x_i + v_i is projected onto the nearest cell of the map that
   is known free, at least a clearance away from walls and unknown space, and in the same
   connected free region as the robot (``FreeSpace.project``), so every goal can be planned to.
2. Velocity from real motion: the next iteration's v_i is the displacement the robot actually
   made (walls bend paths and planners give up), not the wished-for one.
3. Readings along the way: every reading on the path, not only the one at the goal, can become
   a personal or global best, averaged over a short window (``smoothing`` readings) so that one
   lucky noisy reading does not become the global best.
4. Repulsion: goals closer than ``repulsion_radius`` m push each other apart (linearly fading
   to 0 at the radius), so robots spread around the best spot instead of queueing for one cell.
5. Velocity clamp: |v_i| <= ``max_step`` m per iteration (Eberhart & Shi 2000), a leg a car
   drives in tens of seconds.
6. Restart on stagnation: walls make local optima (the signal through a wall from the room
   next to the target's beats the corridor's); when the global best has not risen by
   ``stall_db`` over the last ``stall_iterations`` steps of every particle, each robot's next
   step starts from a fresh random velocity of ``max_step`` (the "craziness" of Kennedy &
   Eberhart 1995), keeping its bests.
7. Asynchronous steps: ``next_goals`` may move only some robots (``active``), those done with
   their goals, while the others drive on; their goals still repel the new ones.

``RandomSearch`` is the baseline: each robot drives to a uniformly random reachable free cell.
Both take positions in one map frame (metres) and know nothing about the truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt

from fleetslam.planning.clearance import blocked_cells, cell_clearance
from fleetslam.slam.occupancy_map import OccupancyMap


@dataclass(frozen=True)
class PsoParams:
    """Inertia ``inertia`` w, cognitive ``cognitive`` c1 and social ``social`` c2 weights;
    ``max_step`` (m): the velocity clamp; ``repulsion`` (m): the push between goals at zero
    distance, fading to 0 at ``repulsion_radius`` (m); ``smoothing``: readings averaged into
    one fitness value; ``initial_step`` (m): the speed of the random first velocities;
    ``stall_iterations`` and ``stall_db``: the restart on stagnation."""

    inertia: float = 0.5
    cognitive: float = 1.2
    social: float = 1.6
    max_step: float = 5.0
    repulsion: float = 1.5
    repulsion_radius: float = 2.5
    smoothing: int = 5
    initial_step: float = 3.0
    stall_iterations: int = 3
    stall_db: float = 1.0


# --- the maths, as pure functions --------------------------------------------------------------
def velocity_update(v, x, pbest, gbest, r1, r2, params: PsoParams) -> np.ndarray:
    """PSO velocities (N, 2): w v + c1 r1 (pbest - x) + c2 r2 (gbest - x); ``r1``, ``r2``
    (N, 2) uniform draws; ``gbest`` (2,). Metres per iteration."""
    v, x = np.asarray(v, float), np.asarray(x, float)
    cognitive = params.cognitive * np.asarray(r1) * (np.asarray(pbest, float) - x)
    social = params.social * np.asarray(r2) * (np.asarray(gbest, float)[None, :] - x)
    return params.inertia * v + cognitive + social


def clamp_norm(v, max_norm: float) -> np.ndarray:
    """Each row of ``v`` (N, 2) shortened to at most ``max_norm`` (its direction kept)."""
    v = np.asarray(v, float)
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    scale = np.where(norm > max_norm, max_norm / np.maximum(norm, 1e-12), 1.0)
    return v * scale


def repulsion(points, gain: float, radius: float, fixed=None) -> np.ndarray:
    """Pushes (N, 2) m apart for ``points`` (N, 2) closer than ``radius``: each pair pushes
    both away from each other by gain (1 - d / radius), summed over partners; ``fixed`` (M, 2)
    points (the goals of robots already on their way) push but are not pushed. Coincident
    points are pushed along a fixed direction by index (deterministic)."""
    p = np.asarray(points, float).reshape(-1, 2)
    n = len(p)
    q = p if fixed is None else np.vstack([p, np.asarray(fixed, float).reshape(-1, 2)])
    d = p[:, None, :] - q[None, :, :]  # (N, N + M, 2): from j to i
    dist = np.linalg.norm(d, axis=2)
    # coincident points: a direction by index difference, so they separate deterministically
    angle = np.add.outer(np.arange(n), -np.arange(len(q))) * 2.399963  # golden angle
    fallback = np.stack([np.cos(angle), np.sin(angle)], axis=2)
    unit = np.where(dist[..., None] > 1e-9, d / np.maximum(dist, 1e-9)[..., None], fallback)
    weight = np.clip(1.0 - dist / radius, 0.0, None) * gain
    weight[np.arange(n), np.arange(n)] = 0.0
    return (weight[..., None] * unit).sum(axis=1)


# --- the map -----------------------------------------------------------------------------------
class FreeSpace:
    """Where a car can stand on ``grid``: known free cells at least ``clearance`` m from every
    cell that is not confidently free (walls and unknown), grouped in 8-connected regions.
    Points are (x, y) in the map frame (metres); answers are cell centres. ``clearance_m``:
    the (H, W) ``cell_clearance`` of every cell (metres), which ``plan_path`` on the same grid
    can take."""

    def __init__(self, grid: OccupancyMap, clearance: float):
        self.grid = grid
        self.clearance_m = cell_clearance(blocked_cells(grid), grid.resolution)
        self.valid = self.clearance_m >= clearance
        self.count, self.labels = cv2.connectedComponents(self.valid.astype(np.uint8), 8)
        self._nearest: dict[int, np.ndarray] = {}  # region (0: any) -> (2, H, W) indices

    def _cell(self, point) -> tuple[int, int]:
        rows, cols = self.grid.world_to_cell(np.asarray(point, float)[None, :2])
        h, w = self.grid.shape
        return int(np.clip(rows[0], 0, h - 1)), int(np.clip(cols[0], 0, w - 1))

    def _nearest_cells(self, region: int) -> np.ndarray:
        if region not in self._nearest:
            mask = self.valid if region == 0 else self.labels == region
            _, index = distance_transform_edt(~mask, return_indices=True)
            self._nearest[region] = index
        return self._nearest[region]

    def is_valid(self, point) -> bool:
        """True when ``point`` lies in a valid cell of the map."""
        rows, cols = self.grid.world_to_cell(np.asarray(point, float)[None, :2])
        inside = bool(self.grid.contains(rows, cols)[0])
        return inside and bool(self.valid[rows[0], cols[0]])

    def region(self, point) -> int:
        """The free region (1..) of the valid cell nearest to ``point``; 0 on a map with none."""
        if not self.valid.any():
            return 0
        r, c = self._cell(point)
        index = self._nearest_cells(0)
        return int(self.labels[index[0, r, c], index[1, r, c]])

    def project(self, point, origin=None) -> np.ndarray | None:
        """The centre (2,) of the valid cell nearest to ``point``, in the region of ``origin``
        when given (so it can be reached from there); None when there is no such cell."""
        region = 0 if origin is None else self.region(origin)
        if not self.valid.any() or (origin is not None and region == 0):
            return None
        r, c = self._cell(point)
        index = self._nearest_cells(region)
        return self.grid.cell_to_world(index[0, r, c], index[1, r, c]).reshape(2)

    def sample(self, rng: np.random.Generator, origin=None) -> np.ndarray | None:
        """A uniformly random valid cell centre (2,) (in ``origin``'s region), or None."""
        mask = self.valid if origin is None else self.labels == self.region(origin)
        rows, cols = np.nonzero(mask & self.valid)
        if len(rows) == 0:
            return None
        k = int(rng.integers(len(rows)))
        return self.grid.cell_to_world(rows[k], cols[k]).reshape(2)


# --- the searches ------------------------------------------------------------------------------
@dataclass
class Best:
    """A best reading: ``value`` (higher is better, e.g. dBm) at ``position`` (x, y, m)."""

    value: float = -np.inf
    position: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))


class ParticleSwarm:
    """The improved PSO of the module docstring over ``n`` robots. ``observe`` feeds readings,
    ``next_goals`` gives every robot its next goal on ``FreeSpace``."""

    def __init__(self, n: int, params: PsoParams, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.velocity = np.zeros((n, 2))
        self.last_position = np.full((n, 2), np.nan)  # where each robot was given its goal
        self.personal = [Best() for _ in range(n)]
        self.best = Best()
        self._window: list[list[tuple[np.ndarray, float]]] = [[] for _ in range(n)]
        self._bests: list[float] = []  # the global best at each step of a particle
        self._restart = np.zeros(n, bool)  # a fresh velocity at the robot's next step
        self.restarts = 0  # times the velocities were re-drawn (metrics.json)

    def observe(self, i: int, position, value: float) -> None:
        """Robot ``i`` read ``value`` at ``position`` (x, y, m): the mean of its last
        ``smoothing`` readings, at their mean position, may become a personal or global best."""
        window = self._window[i]
        window.append((np.asarray(position, float)[:2].copy(), float(value)))
        del window[: -self.params.smoothing]
        if len(window) < self.params.smoothing:
            return
        fitness = float(np.mean([v for _, v in window]))
        where = np.mean([p for p, _ in window], axis=0)
        if fitness > self.personal[i].value:
            self.personal[i] = Best(fitness, where)
        if fitness > self.best.value:
            self.best = Best(fitness, where)

    def next_goals(self, positions, free: FreeSpace, active=None, busy_goals=None) -> np.ndarray:
        """Goals (N, 2) for robots at ``positions`` (N, 2, map frame); robots not ``active``
        (bool (N,)) keep their position and neither push nor are pushed; ``busy_goals``
        (M, 2): the goals robots not active are driving to, which push the new ones."""
        x = np.asarray(positions, float).reshape(-1, 2)
        n = len(x)
        active = np.ones(n, bool) if active is None else np.asarray(active, bool)
        p = self.params
        moved = active & np.isfinite(self.last_position).all(axis=1)
        # velocity from the real motion since the last goal (the obstacle-aware part)
        self.velocity[moved] = x[moved] - self.last_position[moved]
        fresh = active & ~moved
        if self.stalled(int(active.sum())):
            self._restart[:], self._bests = True, []
            self.restarts += 1
        restart = active & self._restart
        self._restart[active] = False
        angle = self.rng.uniform(0, 2 * np.pi, n)
        unit = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        self.velocity[fresh] = p.initial_step * unit[fresh]
        self.velocity[restart] = p.max_step * unit[restart]
        pbest = np.array([b.position if np.isfinite(b.value) else xi
                          for b, xi in zip(self.personal, x, strict=True)])  # fmt: skip
        gbest = self.best.position if np.isfinite(self.best.value) else x[active].mean(axis=0)
        r1, r2 = self.rng.uniform(size=(n, 2)), self.rng.uniform(size=(n, 2))
        v = clamp_norm(velocity_update(self.velocity, x, pbest, gbest, r1, r2, p), p.max_step)
        wished = x + v
        pushed = wished.copy()
        pushed[active] += repulsion(wished[active], p.repulsion, p.repulsion_radius, busy_goals)
        goals = x.copy()
        for i in np.flatnonzero(active):
            goal = free.project(pushed[i], origin=x[i])
            goals[i] = x[i] if goal is None else goal
        self.last_position[active] = x[active]
        return goals

    def stalled(self, steps: int) -> bool:
        """The global best rose by less than ``stall_db`` over the last ``stall_iterations``
        steps of every particle (``steps`` more are noted now)."""
        self._bests += [self.best.value] * steps
        k = self.params.stall_iterations * len(self.personal)
        if len(self._bests) <= k or not np.isfinite(self._bests[-1 - k]):
            return False
        return self._bests[-1] - self._bests[-1 - k] < self.params.stall_db


class RandomSearch:
    """The baseline: every active robot drives to a uniformly random reachable free cell;
    readings are kept only to report the best."""

    def __init__(self, n: int, rng: np.random.Generator):
        self.rng = rng
        self.best = Best()

    def observe(self, i: int, position, value: float) -> None:
        if value > self.best.value:
            self.best = Best(float(value), np.asarray(position, float)[:2].copy())

    def next_goals(self, positions, free: FreeSpace, active=None, busy_goals=None) -> np.ndarray:
        """Random reachable goals for the ``active`` robots (``busy_goals`` is not used)."""
        x = np.asarray(positions, float).reshape(-1, 2)
        active = np.ones(len(x), bool) if active is None else np.asarray(active, bool)
        goals = x.copy()
        for i in np.flatnonzero(active):
            goal = free.sample(self.rng, origin=x[i])
            goals[i] = x[i] if goal is None else goal
        return goals


SEARCHES = ("pso", "random")


def make_search(algorithm: str, n: int, rng: np.random.Generator, params: PsoParams | None = None):
    """The search ``algorithm`` (``SEARCHES``) over ``n`` robots."""
    if algorithm == "pso":
        return ParticleSwarm(n, params or PsoParams(), rng)
    if algorithm == "random":
        return RandomSearch(n, rng)
    raise ValueError(f"unknown search algorithm {algorithm!r}; known: {', '.join(SEARCHES)}")
