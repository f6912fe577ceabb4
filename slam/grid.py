"""A growing log-odds occupancy grid, updated ray by ray with an inverse sensor model.

Frames: the grid lives in the robot's map frame (its odometry frame at the first pose). Cell
(ix, iy) of the infinite lattice covers [ix*res, (ix+1)*res) x [iy*res, (iy+1)*res) in metres;
the stored array is indexed [iy - iy0, ix - ix0] (row 0 = smallest y, unlike image rows) and
grows by padding when a scan reaches beyond it. Exports flip rows so row 0 is the top, as
``OccupancyMap`` and map_server expect.
"""

from __future__ import annotations

import numba
import numpy as np

from fleetslam.slam.occupancy_map import OccupancyMap

LOG_ODDS_HIT = 1.0  # p = 0.73: one hit makes a cell occupied (> 0.65)
LOG_ODDS_MISS = -0.75  # p = 0.32: two passes make it free (< 0.196)
LOG_ODDS_MIN = -4.0
LOG_ODDS_MAX = 4.0


@numba.njit(cache=True, nogil=True)
def _integrate_rays(
    log_odds, stamp, scan_id, ox, oy, ex, ey, hit, l_hit, l_miss, l_min, l_max
):  # pragma: no cover - compiled
    """Bresenham from (ox, oy) to each (ex[k], ey[k]) (array cell coordinates). Each cell is
    updated at most once per scan and a hit wins over a pass, so a grazing ray through a wall
    cell seen in the same scan does not erase it (as Cartographer's update marker does)."""
    h, w = log_odds.shape
    for k in range(ex.shape[0]):
        if hit[k]:
            x, y = ex[k], ey[k]
            if 0 <= x < w and 0 <= y < h and stamp[y, x] != scan_id:
                stamp[y, x] = scan_id
                v = log_odds[y, x] + l_hit
                log_odds[y, x] = l_max if v > l_max else v
    for k in range(ex.shape[0]):
        x0, y0, x1, y1 = ox, oy, ex[k], ey[k]
        dx = abs(x1 - x0)
        dy = -abs(y1 - y0)
        sx = 1 if x0 < x1 else -1
        sy = 1 if y0 < y1 else -1
        err = dx + dy
        while x0 != x1 or y0 != y1:
            if 0 <= x0 < w and 0 <= y0 < h and stamp[y0, x0] != scan_id:
                stamp[y0, x0] = scan_id
                v = log_odds[y0, x0] + l_miss
                log_odds[y0, x0] = l_min if v < l_min else v
            e2 = 2 * err
            if e2 >= dy:
                err += dy
                x0 += sx
            if e2 <= dx:
                err += dx
                y0 += sy
        if not hit[k] and 0 <= x1 < w and 0 <= y1 < h and stamp[y1, x1] != scan_id:
            stamp[y1, x1] = scan_id
            v = log_odds[y1, x1] + l_miss
            log_odds[y1, x1] = l_min if v < l_min else v


class LogOddsGrid:
    """Occupancy grid in log-odds at ``resolution`` metres per cell that grows with the map.

    Inverse sensor model: the cell of a return gains ``l_hit``, every cell a beam passes loses
    ``|l_miss|``; values are clamped to [l_min, l_max] so the map can still change
    (Thrun, Burgard, Fox, Probabilistic Robotics, sec. 9.2).
    """

    def __init__(
        self,
        resolution: float,
        l_hit: float = LOG_ODDS_HIT,
        l_miss: float = LOG_ODDS_MISS,
        l_min: float = LOG_ODDS_MIN,
        l_max: float = LOG_ODDS_MAX,
        grow_margin_m: float = 5.0,
    ):
        self.resolution = float(resolution)
        self.l_hit, self.l_miss, self.l_min, self.l_max = l_hit, l_miss, l_min, l_max
        self.grow_margin = max(1, int(np.ceil(grow_margin_m / self.resolution)))
        self.reset()

    def reset(self) -> None:
        """Forget everything (used before re-rendering from optimised poses)."""
        self.log_odds = np.zeros((0, 0), np.float32)
        self.stamp = np.full((0, 0), -1, np.int32)
        self.ix0 = self.iy0 = 0
        self.scans = 0

    @property
    def shape(self) -> tuple[int, int]:
        return self.log_odds.shape

    def _ensure(self, ix_min: int, ix_max: int, iy_min: int, iy_max: int) -> None:
        """Pad the arrays so lattice cells [ix_min, ix_max] x [iy_min, iy_max] are stored."""
        h, w = self.log_odds.shape
        if h and self.ix0 <= ix_min and ix_max < self.ix0 + w:
            if self.iy0 <= iy_min and iy_max < self.iy0 + h:
                return
        m = self.grow_margin
        if not h:
            nx0, ny0 = ix_min - m, iy_min - m
            nx1, ny1 = ix_max + m + 1, iy_max + m + 1
        else:
            nx0 = min(self.ix0, ix_min - m) if ix_min < self.ix0 else self.ix0
            ny0 = min(self.iy0, iy_min - m) if iy_min < self.iy0 else self.iy0
            nx1 = max(self.ix0 + w, ix_max + m + 1) if ix_max >= self.ix0 + w else self.ix0 + w
            ny1 = max(self.iy0 + h, iy_max + m + 1) if iy_max >= self.iy0 + h else self.iy0 + h
        lo = np.zeros((ny1 - ny0, nx1 - nx0), np.float32)
        st = np.full(lo.shape, -1, np.int32)
        if h:
            lo[self.iy0 - ny0 : self.iy0 - ny0 + h, self.ix0 - nx0 : self.ix0 - nx0 + w] = (
                self.log_odds
            )
            st[self.iy0 - ny0 : self.iy0 - ny0 + h, self.ix0 - nx0 : self.ix0 - nx0 + w] = (
                self.stamp
            )
        self.log_odds, self.stamp, self.ix0, self.iy0 = lo, st, nx0, ny0

    def integrate(self, origin_xy, endpoints, hit) -> None:
        """Add one scan: rays from ``origin_xy`` (sensor position, map frame, m) to
        ``endpoints`` (N, 2) map frame (m); ``hit`` (N,) bool is True for a return, False for
        a beam that saw nothing up to that point (only free space is marked)."""
        endpoints = np.asarray(endpoints, float).reshape(-1, 2)
        hit = np.asarray(hit, bool).reshape(-1)
        o = np.floor(np.asarray(origin_xy, float) / self.resolution).astype(np.int64)
        e = np.floor(endpoints / self.resolution).astype(np.int64)
        allx = np.concatenate([e[:, 0], o[:1]])
        ally = np.concatenate([e[:, 1], o[1:2]])
        self._ensure(int(allx.min()), int(allx.max()), int(ally.min()), int(ally.max()))
        _integrate_rays(
            self.log_odds,
            self.stamp,
            np.int32(self.scans),
            int(o[0] - self.ix0),
            int(o[1] - self.iy0),
            (e[:, 0] - self.ix0).astype(np.int64),
            (e[:, 1] - self.iy0).astype(np.int64),
            hit,
            np.float32(self.l_hit),
            np.float32(self.l_miss),
            np.float32(self.l_min),
            np.float32(self.l_max),
        )
        self.scans += 1

    def known(self) -> np.ndarray:
        """(H, W) bool of cells observed at least once (array layout, row 0 = smallest y)."""
        return self.stamp >= 0

    def to_occupancy_map(self, crop: bool = True, pad_cells: int = 1) -> OccupancyMap:
        """The grid as an ``OccupancyMap`` (probability, NaN unknown, row 0 = top), cropped to
        the observed cells plus ``pad_cells`` unless ``crop`` is False."""
        lo, known = self.log_odds, self.known()
        ix0, iy0 = self.ix0, self.iy0
        if crop and known.any():
            rows = np.flatnonzero(known.any(1))
            cols = np.flatnonzero(known.any(0))
            r0, r1 = max(rows[0] - pad_cells, 0), min(rows[-1] + pad_cells + 1, lo.shape[0])
            c0, c1 = max(cols[0] - pad_cells, 0), min(cols[-1] + pad_cells + 1, lo.shape[1])
            lo, known = lo[r0:r1, c0:c1], known[r0:r1, c0:c1]
            ix0, iy0 = ix0 + c0, iy0 + r0
        if lo.size == 0:
            lo, known = np.zeros((1, 1), np.float32), np.zeros((1, 1), bool)
        p = 1.0 / (1.0 + np.exp(-lo.astype(np.float64)))
        p = np.where(known, p, np.nan).astype(np.float32)[::-1]
        origin = (ix0 * self.resolution, iy0 * self.resolution, 0.0)
        return OccupancyMap(np.ascontiguousarray(p), self.resolution, origin)
