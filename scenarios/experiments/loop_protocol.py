"""Robustness of the wide-window loop matcher to the initial error, as in the loop-closure paper.

Corso & Zakhor 2013 (Remote Sensing 5, 6611), Sec. 3.1 and its three tables, report the success
rate of loop-closure transform estimation when the initial guess is off by Gaussian noise of
standard deviation sigma_T (translation) and sigma_theta (rotation). The paper's text as stored
here lost the section body, so the protocol below is ours and is stated in full:

* Pairs (``loop_pairs``): from a log with corrected poses, a query scan i and a reference node j
  from another pass (|t_i - t_j| >= ``min_gap_s``) whose poses are within ``max_distance`` m.
  The reference is a submap: the scans of nodes j - w .. j + w (all at least ``min_gap_s`` from
  i) rendered at their corrected poses into a likelihood grid. Truth = the corrected pose of i.
* Perturbation: initial guess = truth + (dx, dy, dtheta) with dx, dy ~ N(0, sigma_T^2) and
  dtheta ~ N(0, sigma_theta^2), wrapped.
* Search window: +-max(3 sigma_T, ``min_window_xy``) m and +-min(max(3 sigma_theta,
  ``min_window_theta``), pi) rad around the guess (a closure search knows its uncertainty).
* Success: the returned pose is within ``success_xy`` m and ``success_theta`` rad of the truth.
  ``accepted`` additionally requires that the matcher's own verification passed; a false accept
  is a passed match that is not a success (the case that would corrupt a map).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fleetslam.slam import se2
from fleetslam.slam.loop_matcher import LikelihoodGrid, WideWindowMatcher, render_submap

# Corso & Zakhor 2013, the three success-rate tables (percent).
PAPER_SIGMA_T = {
    "libpointmatcher": [93, 89, 82, 68, 58, 45, 30, 25],
    "Hybrid-GSM": [90, 91, 89, 73, 59, 42, 36, 30],
    "FGSM": [94, 95, 94, 91, 85, 75, 66, 62],
}
SIGMA_T_LEVELS = [0.25, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 10.0]
PAPER_SIGMA_THETA = {
    "libpointmatcher": [74, 59, 45, 34, 25, 17],
    "Hybrid-GSM": [60, 44, 31, 24, 17, 11],
    "FGSM": [92, 84, 73, 63, 49, 37],
}
SIGMA_THETA_LEVELS_DEG = [18, 30, 45, 60, 90, 180]
PAPER_JOINT = {
    "libpointmatcher": [74, 55, 42, 28, 18, 9],
    "Hybrid-GSM": [60, 43, 33, 21, 11, 6],
    "FGSM": [91, 84, 74, 61, 45, 33],
}
JOINT_LEVELS = [(0.25, 18), (0.5, 30), (1.0, 45), (2.0, 60), (3.0, 90), (5.0, 180)]


@dataclass(frozen=True)
class LoopPair:
    """A loop-closure test case: ``grid`` the submap around node j, ``points`` (N, 2) the query
    scan in its robot frame (m), ``truth`` its pose (x, y, theta) in the map frame, and the
    indices of the two nodes."""

    grid: LikelihoodGrid
    points: np.ndarray
    truth: np.ndarray
    i: int
    j: int


@dataclass(frozen=True)
class Trial:
    """One perturbed match: translation error (m), rotation error (rad), whether it succeeded
    (close to the truth), whether the matcher's verification passed, and the wall time (s)."""

    error_xy: float
    error_theta: float
    success: bool
    passed: bool
    seconds: float

    @property
    def accepted(self) -> bool:
        """Correct and passed: a closure that would enter the graph and be right."""
        return self.success and self.passed

    @property
    def false_accept(self) -> bool:
        """Passed but wrong: a closure that would corrupt the graph."""
        return self.passed and not self.success


def loop_pairs(
    stamps: np.ndarray,
    poses: np.ndarray,
    scans: list[np.ndarray],
    rng: np.random.Generator,
    n_pairs: int = 50,
    max_distance: float = 1.0,
    min_gap_s: float = 30.0,
    half_window: int = 5,
    resolution: float = 0.05,
    sigma: float | None = None,
    min_overlap: float = 0.5,
) -> list[LoopPair]:
    """Draw up to ``n_pairs`` revisits from a corrected log: stamps (N,) s, poses (N, 3) map
    frame, scans N arrays (M_k, 2) robot frame (m). A pair is kept only if at least
    ``min_overlap`` of the query's points lie within two field widths of a submap point at the
    true pose (the two views overlap). See the module docstring for the rule."""
    stamps = np.asarray(stamps, float)
    poses = np.asarray(poses, float)
    candidates = []
    for i in range(len(stamps)):
        d = np.hypot(*(poses[:, :2] - poses[i, :2]).T)
        ok = np.flatnonzero((d <= max_distance) & (np.abs(stamps - stamps[i]) >= min_gap_s))
        if len(ok):
            candidates.append((i, ok))
    pairs = []
    for c in rng.permutation(len(candidates)):
        if len(pairs) == n_pairs:
            break
        i, ok = candidates[c]
        j = int(rng.choice(ok))
        nodes = np.arange(max(0, j - half_window), min(len(stamps), j + half_window + 1))
        nodes = nodes[np.abs(stamps[nodes] - stamps[i]) >= min_gap_s]
        grid = render_submap(poses[nodes], [scans[k] for k in nodes], resolution, sigma)
        points = np.asarray(scans[i], float)
        if len(points) == 0 or overlap(grid, points, poses[i]) < min_overlap:
            continue
        pairs.append(LoopPair(grid, points, poses[i].copy(), i, j))
    return pairs


def overlap(grid: LikelihoodGrid, points: np.ndarray, pose: np.ndarray) -> float:
    """Fraction of points (N, 2, robot frame) that fall, at ``pose`` (map frame), where the
    likelihood is at least exp(-2), i.e. within two field widths of a submap point."""
    world = se2.transform_points(pose, points)
    ix = np.floor((world[:, 0] - grid.origin[0]) / grid.resolution).astype(int)
    iy = np.floor((world[:, 1] - grid.origin[1]) / grid.resolution).astype(int)
    h, w = grid.values.shape
    inside = (ix >= 0) & (iy >= 0) & (ix < w) & (iy < h)
    val = np.zeros(len(world))
    val[inside] = grid.values[iy[inside], ix[inside]]
    return float(np.mean(val >= np.exp(-2.0)))


def robustness_trial(
    pair: LoopPair,
    sigma_t: float,
    sigma_theta: float,
    rng: np.random.Generator,
    success_xy: float = 0.2,
    success_theta: float = np.deg2rad(2.0),
    min_window_xy: float = 0.5,
    min_window_theta: float = np.deg2rad(10.0),
    **matcher_args,
) -> Trial:
    """Perturb the pair's true pose by N(0, sigma_t^2) per axis (m) and N(0, sigma_theta^2)
    (rad), run the wide-window matcher with a window of three sigmas, and score the result."""
    noise = rng.normal(0.0, 1.0, 3) * [sigma_t, sigma_t, sigma_theta]
    initial = pair.truth + noise
    initial[2] = se2.wrap_angle(initial[2])
    matcher = WideWindowMatcher(
        search_xy=max(3.0 * sigma_t, min_window_xy),
        search_theta=min(max(3.0 * sigma_theta, min_window_theta), np.pi),
        **matcher_args,
    )
    t0 = time.perf_counter()
    m = matcher.match(pair.grid, pair.points, initial)
    seconds = time.perf_counter() - t0
    err = se2.relative(pair.truth, m.pose)
    exy, eth = float(np.hypot(*err[:2])), float(abs(err[2]))
    success = exy <= success_xy and eth <= success_theta
    return Trial(exy, eth, success, m.passed, seconds)


@dataclass(frozen=True)
class RobustnessRow:
    """Success statistics of one (sigma_T m, sigma_theta rad) level over ``trials`` matches:
    ``success`` and ``accepted`` rates (fractions), ``false_accept`` rate (passed but wrong),
    and the median match time (s)."""

    sigma_t: float
    sigma_theta: float
    trials: int
    success: float
    accepted: float
    false_accept: float
    median_seconds: float


def success_rates(
    pairs: list[LoopPair],
    levels: list[tuple[float, float]],
    trials_per_level: int,
    rng: np.random.Generator,
    **trial_args,
) -> list[RobustnessRow]:
    """For each (sigma_T m, sigma_theta rad) level, ``trials_per_level`` trials cycling over the
    pairs; returns one row per level."""
    rows = []
    for sigma_t, sigma_theta in levels:
        trials = [
            robustness_trial(pairs[k % len(pairs)], sigma_t, sigma_theta, rng, **trial_args)
            for k in range(trials_per_level)
        ]
        n = len(trials)
        rows.append(
            RobustnessRow(
                sigma_t,
                sigma_theta,
                n,
                sum(t.success for t in trials) / n,
                sum(t.accepted for t in trials) / n,
                sum(t.false_accept for t in trials) / n,
                float(np.median([t.seconds for t in trials])),
            )
        )
    return rows
