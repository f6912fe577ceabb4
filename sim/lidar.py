"""The RPLIDAR-A2 scanner: ray casting against wall segments, noise, dropouts, motion distortion.

Frames: a scan's ranges are measured from the sensor; beam i points at ``angle_min + i *
angle_increment`` radians counter-clockwise from the sensor's x axis (the ROS LaserScan
convention), and is taken at ``stamp + i * time_increment`` seconds. The sensor sits at
``LidarParams.mount`` (x, y, yaw) in the car frame.

Range values follow ROS REP 117: ``+inf`` no return within ``range_max``, ``-inf`` an object
closer than ``range_min``, ``nan`` a dropped beam.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

# --- ray casting ------------------------------------------------------------------------------

# fast-math without the no-NaN / no-inf assumptions: the kernels use inf as "no hit"
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}


@numba.njit(cache=True, fastmath=_FAST)
def _hit(ox, oy, dx, dy, x1, y1, x2, y2):
    """Distance along the unit ray (ox, oy) + t (dx, dy) to segment (x1, y1)-(x2, y2), or inf."""
    ex, ey = x2 - x1, y2 - y1
    denom = dx * ey - dy * ex
    if denom == 0.0:
        return np.inf
    ax, ay = x1 - ox, y1 - oy
    t = (ax * ey - ay * ex) / denom
    u = (ax * dy - ay * dx) / denom
    if t >= 0.0 and 0.0 <= u <= 1.0:
        return t
    return np.inf


@numba.njit(cache=True, fastmath=_FAST)
def _cast_brute(segments, ox, oy, dirs, max_range, out):
    """Every beam against every segment; one origin per beam (ox, oy arrays)."""
    n = dirs.shape[0]
    for i in range(n):
        best = max_range
        found = False
        for s in range(segments.shape[0]):
            t = _hit(
                ox[i], oy[i], dirs[i, 0], dirs[i, 1],
                segments[s, 0], segments[s, 1], segments[s, 2], segments[s, 3],
            )  # fmt: skip
            if t <= best:
                best = t
                found = True
        out[i] = best if found else np.inf


@numba.njit(cache=True, fastmath=_FAST)
def _cast_sweep(segments, ox, oy, angles, max_range, out):
    """A lidar turn: beam k from (ox[k], oy[k]) at world angle angles[k] = angles[0] + k*inc +
    dev_k with inc = 2 pi / n. Returns False (and casts nothing) unless the deviations dev_k
    stay within 1 rad of each other, i.e. unless the beams sweep the circle in order.

    Each segment is tested only against the beams that can point into the angle it subtends
    from the beams' mean origin, widened by how far the origins and the deviations spread, so
    the work is the number of (beam, segment) pairs that can meet, not beams x segments.
    """
    n = angles.shape[0]
    two_pi = 2.0 * np.pi
    inc = two_pi / n
    base = angles[0]
    dx = np.empty(n)
    dy = np.empty(n)
    dev_lo, dev_hi = np.inf, -np.inf
    for k in range(n):
        dev = (angles[k] - base - k * inc + np.pi) % two_pi - np.pi
        dev_lo = min(dev_lo, dev)
        dev_hi = max(dev_hi, dev)
        dx[k] = math.cos(angles[k])
        dy[k] = math.sin(angles[k])
    if dev_hi - dev_lo >= 1.0:
        return False
    cx, cy = 0.0, 0.0
    for k in range(n):
        out[k] = np.inf
        cx += ox[k]
        cy += oy[k]
    cx /= n
    cy /= n
    spread = 0.0  # how far any beam origin lies from the mean origin
    for k in range(n):
        spread = max(spread, math.hypot(ox[k] - cx, oy[k] - cy))
    for s in range(segments.shape[0]):
        x1, y1, x2, y2 = segments[s, 0], segments[s, 1], segments[s, 2], segments[s, 3]
        ax, ay, bx, by = x1 - cx, y1 - cy, x2 - cx, y2 - cy
        ex, ey = bx - ax, by - ay
        ee = ex * ex + ey * ey
        u = 0.0 if ee == 0.0 else min(1.0, max(0.0, -(ax * ex + ay * ey) / ee))
        near = math.hypot(ax + u * ex, ay + u * ey)
        if near > max_range + spread:
            continue
        if near <= spread + 1e-9:  # an origin may lie on the segment: every beam may hit it
            k0, k1 = 0, n - 1
        else:
            ta = math.atan2(ay, ax)
            span = (math.atan2(by, bx) - ta + np.pi) % two_pi - np.pi
            start = ta if span >= 0 else ta + span
            widen = math.asin(min(1.0, spread / near))
            lo = (start - widen - dev_hi - base) % two_pi
            width = abs(span) + 2 * widen + (dev_hi - dev_lo)
            k0 = int(math.floor(lo / inc)) - 1  # a beam of margin each side for rounding
            k1 = int(math.ceil((lo + width) / inc)) + 1
            if k1 - k0 >= n:
                k0, k1 = 0, n - 1
        for kk in range(k0, k1 + 1):
            k = kk % n
            t = _hit(ox[k], oy[k], dx[k], dy[k], x1, y1, x2, y2)
            if t < out[k]:
                out[k] = t
    for k in range(n):
        if out[k] > max_range:
            out[k] = np.inf
    return True


def _prepare(segments, origins, angles):
    segs = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    angles = np.ascontiguousarray(angles, dtype=np.float64).reshape(-1)
    n = angles.shape[0]
    origins = np.broadcast_to(np.asarray(origins, dtype=np.float64), (n, 2))
    ox = np.ascontiguousarray(origins[:, 0])
    oy = np.ascontiguousarray(origins[:, 1])
    return segs, angles, ox, oy, np.empty(n, np.float64)


def cast_rays(
    segments: np.ndarray, origins: np.ndarray, angles: np.ndarray, max_range: float
) -> np.ndarray:
    """Distance (metres, float32) from each origin along each world angle to the nearest wall.

    ``segments`` (M, 4) x1, y1, x2, y2 metres; ``origins`` (2,) for all beams or (n, 2) one per
    beam; ``angles`` (n,) world-frame radians. A beam with no wall within ``max_range`` gets inf.
    A lidar turn (n beams about 2 pi / n apart in order, also when the sensor moves and turns
    during the turn) uses an angular sweep; other beam sets test every beam against every
    segment.
    """
    segs, angles, ox, oy, out = _prepare(segments, origins, angles)
    if angles.shape[0] >= 8 and _cast_sweep(segs, ox, oy, angles, float(max_range), out):
        return out.astype(np.float32)
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    _cast_brute(segs, ox, oy, dirs, float(max_range), out)
    return out.astype(np.float32)


def cast_brute_force(
    segments: np.ndarray, origins: np.ndarray, angles: np.ndarray, max_range: float
) -> np.ndarray:
    """``cast_rays`` testing every beam against every segment (numba); the check on the sweep."""
    segs, angles, ox, oy, out = _prepare(segments, origins, angles)
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    _cast_brute(segs, ox, oy, dirs, float(max_range), out)
    return out.astype(np.float32)


def cast_fan(segments: np.ndarray, origin, angle0: float, n: int, max_range: float) -> np.ndarray:
    """Ranges (n,) float32 metres of a full turn of ``n`` evenly spaced beams from one
    ``origin`` (x, y), beam k at world angle ``angle0 + 2 pi k / n``; inf beyond ``max_range``."""
    return cast_rays(segments, origin, angle0 + 2 * np.pi / n * np.arange(n), max_range)


def cast_rays_numpy(
    segments: np.ndarray, origins: np.ndarray, angles: np.ndarray, max_range: float
) -> np.ndarray:
    """The same as ``cast_rays`` in plain numpy float32 broadcasting (beams x segments); the
    reference the fast kernels are tested and benchmarked against."""
    segs = np.asarray(segments, np.float32).reshape(-1, 4)
    angles = np.asarray(angles, np.float32).reshape(-1)
    o = np.broadcast_to(np.asarray(origins, np.float32), (angles.shape[0], 2))
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    p, e = segs[None, :, :2], (segs[:, 2:] - segs[:, :2])[None]
    a = p - o[:, None, :]
    denom = d[:, None, 0] * e[..., 1] - d[:, None, 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a[..., 0] * e[..., 1] - a[..., 1] * e[..., 0]) / denom
        u = (a[..., 0] * d[:, None, 1] - a[..., 1] * d[:, None, 0]) / denom
    t = np.where((denom != 0) & (t >= 0) & (u >= 0) & (u <= 1), t, np.float32(np.inf))
    r = t.min(axis=1) if segs.shape[0] else np.full(angles.shape[0], np.inf, np.float32)
    return np.where(r <= max_range, r, np.float32(np.inf)).astype(np.float32)


# --- the scanner ------------------------------------------------------------------------------


@dataclass
class LidarParams:
    """RPLIDAR-A2 settings. Rate in Hz (turns per second), ranges in metres, angles in radians.

    ``beams`` None means ``samples_per_second / rate`` (800 at 10 Hz). ``range_noise`` is the
    1-sigma Gaussian range error as a fraction of the range; ``dropout`` the probability that a
    beam returns nothing (NaN); ``mount`` the sensor pose (x, y, yaw) in the car frame;
    ``motion_distortion`` casts each beam from the pose at its own time within the turn.
    """

    rate: float = 10.0
    samples_per_second: float = 8000.0
    beams: int | None = None
    min_range: float = 0.15
    max_range: float = 12.0
    range_noise: float = 0.01
    dropout: float = 0.0
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    motion_distortion: bool = False

    def __post_init__(self):
        checks = [
            (5.0 <= self.rate <= 15.0, f"lidar rate must be 5..15 Hz, got {self.rate}"),
            (self.samples_per_second > 0, "lidar samples_per_second must be > 0"),
            (self.min_range >= 0, f"lidar min_range must be >= 0 m, got {self.min_range}"),
            (
                self.max_range > self.min_range,
                f"lidar max_range ({self.max_range}) must exceed min_range ({self.min_range})",
            ),
            (
                0 <= self.range_noise < 1,
                f"lidar range_noise must be in [0, 1), got {self.range_noise}",
            ),
            (0 <= self.dropout <= 1, f"lidar dropout must be in [0, 1], got {self.dropout}"),
            (len(self.mount) == 3, "lidar mount must be (x, y, yaw)"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        if self.beams is not None and (int(self.beams) != self.beams or self.beams < 1):
            raise ValueError(f"lidar beams must be a positive integer, got {self.beams}")
        if self.beams is None and round(self.samples_per_second / self.rate) < 1:
            raise ValueError("lidar samples_per_second / rate must give at least one beam")
        self.mount = tuple(float(v) for v in self.mount)

    @property
    def n_beams(self) -> int:
        """Beams per turn."""
        if self.beams is not None:
            return int(self.beams)
        return int(round(self.samples_per_second / self.rate))

    @property
    def scan_time(self) -> float:
        """Seconds per turn."""
        return 1.0 / self.rate


@dataclass
class LaserScan:
    """One lidar turn, shaped like a ROS sensor_msgs/LaserScan (seconds, radians, metres).

    ``ranges`` float32 (n,): +inf no return within ``range_max``, -inf closer than
    ``range_min``, NaN dropped beam.
    """

    stamp: float
    angle_min: float
    angle_increment: float
    time_increment: float
    scan_time: float
    range_min: float
    range_max: float
    ranges: np.ndarray

    def angles(self) -> np.ndarray:
        """Beam angles (n,) in the sensor frame, radians."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))

    def valid(self) -> np.ndarray:
        """Bool (n,): beams with a return inside [range_min, range_max]."""
        return np.isfinite(self.ranges)

    def points(self) -> np.ndarray:
        """The valid returns (M, 2) as x, y metres in the sensor frame."""
        ok = self.valid()
        a = self.angles()[ok]
        r = self.ranges[ok].astype(np.float64)
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def mount_poses(car_poses: np.ndarray, mount: tuple[float, float, float]) -> np.ndarray:
    """World poses (n, 3) of a sensor mounted at ``mount`` (car frame) on cars at ``car_poses``."""
    mx, my, myaw = mount
    if mx == 0.0 and my == 0.0 and myaw == 0.0:
        return np.array(np.atleast_2d(car_poses), np.float64)
    p = np.atleast_2d(np.asarray(car_poses, np.float64))
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    return np.stack([p[:, 0] + c * mx - s * my, p[:, 1] + s * mx + c * my, p[:, 2] + myaw], axis=1)


class Rplidar:
    """An RPLIDAR-A2 that produces one turn at a time from the sensor's world pose(s)."""

    def __init__(self, params: LidarParams, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        n = params.n_beams
        # float32 values, as a ROS LaserScan carries them: a bag of the run gives a replay the
        # very beam angles the run's SLAM got (float64 ones drift 2e-7 rad and so do results)
        self.angle_min = float(np.float32(-np.pi))
        self.angle_increment = float(np.float32(2 * np.pi / n))
        self.time_increment = params.scan_time / n
        self.beam_angles = self.angle_min + self.angle_increment * np.arange(n)

    def beam_times(self, stamp: float) -> np.ndarray:
        """Times (n,) in seconds at which the beams of the turn starting at ``stamp`` fire."""
        return stamp + self.time_increment * np.arange(self.params.n_beams)

    def scan(self, segments: np.ndarray, stamp: float, sensor_poses: np.ndarray) -> LaserScan:
        """One turn starting at ``stamp`` (s) against wall ``segments`` (M, 4) metres.

        ``sensor_poses`` is the sensor's world pose (3,) for an instantaneous turn, or (n, 3)
        one pose per beam time (motion distortion).
        """
        p = self.params
        poses = np.asarray(sensor_poses, np.float64)
        if poses.shape == (3,):
            ranges = cast_rays(segments, poses[:2], self.beam_angles + poses[2], p.max_range)
        elif poses.shape == (p.n_beams, 3):
            ranges = cast_rays(segments, poses[:, :2], self.beam_angles + poses[:, 2], p.max_range)
        else:
            raise ValueError(f"sensor_poses must be (3,) or ({p.n_beams}, 3), got {poses.shape}")
        return LaserScan(
            stamp=float(stamp),
            angle_min=self.angle_min,
            angle_increment=self.angle_increment,
            time_increment=self.time_increment,
            scan_time=p.scan_time,
            range_min=p.min_range,
            range_max=p.max_range,
            ranges=self._measure(ranges),
        )

    def _measure(self, true_ranges: np.ndarray) -> np.ndarray:
        """True ranges -> measured: proportional Gaussian noise, dropouts, range limits."""
        p = self.params
        n = true_ranges.shape[0]
        # draw every random number every turn, so settings do not shift other draws
        noise = self.rng.standard_normal(n)
        drop = self.rng.random(n) < p.dropout
        r = true_ranges.astype(np.float64)
        hit = np.isfinite(r)
        r[hit] *= 1.0 + p.range_noise * noise[hit]
        r[hit & (r > p.max_range)] = np.inf
        r[hit & (r < p.min_range)] = -np.inf
        r[drop] = np.nan
        return r.astype(np.float32)
