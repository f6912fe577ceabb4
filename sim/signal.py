"""The target's radio signal: what a searcher's receiver measures at its true position.

A log-distance path-loss model with a loss per wall crossed (the multi-wall model of indoor
propagation, Seidel & Rappaport, "914 MHz path loss prediction models for indoor wireless
communications in multifloored buildings", IEEE Trans. Antennas Propag. 1992; COST 231):

    P(d) = P0 - 10 n log10(max(d, d0) / d0) - L_w * walls(target, receiver) + N(0, sigma^2)

in dBm, d in metres from the target. Walls are the simulator's wall segments (world frame,
metres); a segment the straight line from the target to the receiver crosses counts once, so a
table's outline crossed through counts twice (its two sides). The noise is drawn from the
generator the caller passes (seeded per scenario). Line of sight means no wall crossed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SignalParams:
    """``tx_power_dbm``: strength at ``reference_m`` from the target (dBm); ``exponent``: the
    path-loss exponent n (2 in free space, 1.6-3.3 indoors); ``wall_loss_db``: attenuation
    per wall crossed (dB; 3-7 dB for plasterboard and brick at 2.4 GHz); ``noise_db``: the
    standard deviation of the Gaussian measurement noise (dB)."""

    tx_power_dbm: float = -40.0
    reference_m: float = 1.0
    exponent: float = 2.0
    wall_loss_db: float = 5.0
    noise_db: float = 1.0

    def __post_init__(self):
        if not (self.reference_m > 0 and self.exponent > 0):
            raise ValueError("signal reference distance and path-loss exponent must be > 0")
        if self.wall_loss_db < 0 or self.noise_db < 0:
            raise ValueError("signal wall loss and noise must be >= 0 dB")


def walls_crossed(walls: np.ndarray, a, points) -> np.ndarray:
    """How many wall segments (N, 4: x1, y1, x2, y2) the segment from ``a`` (2,) to each of
    ``points`` (M, 2) crosses (M,) int; all in one frame, metres. A wall touched only at an
    end point of the segment, or lying along it, does not count."""
    w = np.asarray(walls, float).reshape(-1, 4)
    a = np.asarray(a, float).reshape(2)
    b = np.asarray(points, float).reshape(-1, 2)
    p, q = w[None, :, :2], w[None, :, 2:]  # (1, N, 2)
    d = (b - a)[:, None, :]  # (M, 1, 2)
    e = q - p  # (1, N, 2)
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]  # (M, N)
    ap = p - a  # (1, N, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ap[..., 0] * e[..., 1] - ap[..., 1] * e[..., 0]) / denom  # along a -> b
        u = (ap[..., 0] * d[..., 1] - ap[..., 1] * d[..., 0]) / denom  # along the wall
    eps = 1e-9
    hit = (np.abs(denom) > eps) & (t > eps) & (t < 1 - eps) & (u >= -eps) & (u <= 1 + eps)
    return hit.sum(axis=1)


def path_loss_dbm(distance_m, walls: np.ndarray | int, params: SignalParams) -> np.ndarray:
    """Noise-free strength (dBm) at ``distance_m`` from the target behind ``walls`` walls."""
    d = np.maximum(np.asarray(distance_m, float), params.reference_m)
    loss = 10.0 * params.exponent * np.log10(d / params.reference_m)
    return params.tx_power_dbm - loss - params.wall_loss_db * np.asarray(walls, float)


class TargetSignal:
    """The target at ``target`` (x, y, world frame, m) among ``walls`` (N, 4, world frame):
    ``strength`` is the noise-free signal, ``measure`` a noisy reading (dBm) from ``rng``."""

    def __init__(self, target, walls: np.ndarray, params: SignalParams, rng: np.random.Generator):
        self.target = np.asarray(target, float).reshape(2)
        self.walls = np.asarray(walls, float).reshape(-1, 4)
        self.params = params
        self.rng = rng

    def distance(self, positions) -> np.ndarray:
        """Distance (M,) m from the target to each of ``positions`` (M, 2)."""
        return np.hypot(*(np.asarray(positions, float).reshape(-1, 2) - self.target).T)

    def strength(self, positions) -> np.ndarray:
        """Noise-free strength (M,) dBm at ``positions`` (M, 2, world frame)."""
        crossed = walls_crossed(self.walls, self.target, positions)
        return path_loss_dbm(self.distance(positions), crossed, self.params)

    def measure(self, position) -> float:
        """One reading (dBm) of the receiver at world ``position`` (x, y[, yaw])."""
        clean = float(self.strength(np.asarray(position, float)[:2])[0])
        return clean + float(self.rng.normal(0.0, self.params.noise_db))

    def line_of_sight(self, position) -> bool:
        """True when no wall lies between the target and world ``position``."""
        return int(walls_crossed(self.walls, self.target, np.asarray(position, float)[:2])[0]) == 0

    def detects(self, position, detect_range: float) -> bool:
        """A receiver at ``position`` finds the target: within ``detect_range`` m and in line
        of sight."""
        near = float(self.distance(np.asarray(position, float)[:2])[0]) <= detect_range
        return near and self.line_of_sight(position)
