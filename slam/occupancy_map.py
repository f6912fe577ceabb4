"""The occupancy-grid map every package trades in: values, resolution and origin.

Frames (see ../shared/DESIGN.md): the map frame is the metric frame its map_server YAML defines.
``origin`` is the pose (x, y, yaw) of the lower-left corner of the lower-left cell, in metres and
radians; ``resolution`` is metres per cell; image row 0 is the top row (largest y).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleetslam.slam import se2
from fleetslam.slam.errors import FleetslamError

OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
LOG_ODDS_CLAMP = 10.0
MAX_CELLS_PER_SIDE = 20_000  # larger grids are refused before anything is allocated


def check_grid_size(rows: float, cols: float, what: str) -> None:
    """Raise a FleetslamError if a grid of ``rows`` x ``cols`` cells would exceed the size limit
    (MAX_CELLS_PER_SIDE a side); ``what`` names the input that asked for it."""
    if not (rows <= MAX_CELLS_PER_SIDE and cols <= MAX_CELLS_PER_SIDE):
        raise FleetslamError(
            f"{what}: a grid of {rows:.0f} x {cols:.0f} cells exceeds the limit of "
            f"{MAX_CELLS_PER_SIDE} x {MAX_CELLS_PER_SIDE}; use a coarser resolution or a "
            "smaller map"
        )


@dataclass
class OccupancyMap:
    """An occupancy grid: ``probability`` (H, W) float32 in [0, 1], NaN where unknown."""

    probability: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    occupied_thresh: float = OCCUPIED_THRESH
    free_thresh: float = FREE_THRESH

    def __post_init__(self):
        self.probability = np.asarray(self.probability, dtype=np.float32)
        if self.probability.ndim != 2:
            raise ValueError("an occupancy map is a 2-D grid")
        self.resolution = float(self.resolution)
        if not self.resolution > 0:
            raise ValueError("resolution must be > 0 metres per cell")
        self.origin = tuple(float(v) for v in (list(self.origin) + [0.0, 0.0, 0.0])[:3])

    # --- construction -----------------------------------------------------------------------
    @classmethod
    def from_log_odds(cls, log_odds, resolution, origin=(0.0, 0.0, 0.0), known=None, **kw):
        """Map from log-odds; cells with log-odds exactly 0 (never observed) are unknown
        unless ``known`` (bool mask) says otherwise."""
        l = np.asarray(log_odds, dtype=np.float32)
        p = 1.0 / (1.0 + np.exp(-np.clip(l, -LOG_ODDS_CLAMP, LOG_ODDS_CLAMP)))
        known = (l != 0) if known is None else np.asarray(known, bool)
        return cls(np.where(known, p, np.nan).astype(np.float32), resolution, origin, **kw)

    @classmethod
    def from_occupancy_matrix(cls, matrix, resolution, origin=(0.0, 0.0, 0.0)):
        """Map from the papers' occupancy matrix M (occupied 1, free 0, unknown -1)."""
        m = np.asarray(matrix)
        p = np.where(m == 1, 1.0, np.where(m == 0, 0.0, np.nan))
        return cls(p.astype(np.float32), resolution, origin)

    # --- views -------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return self.probability.shape

    @property
    def cells_per_metre(self) -> float:
        """The papers' grid resolution r (cells per metre)."""
        return 1.0 / self.resolution

    @property
    def known(self) -> np.ndarray:
        return ~np.isnan(self.probability)

    @property
    def occupied(self) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return self.probability > self.occupied_thresh

    @property
    def free(self) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return self.probability < self.free_thresh

    def occupancy_matrix(self) -> np.ndarray:
        """The papers' M{r,T}: int8, occupied 1, free 0, unknown (or undecided) -1."""
        m = np.full(self.shape, -1, np.int8)
        m[self.free] = 0
        m[self.occupied] = 1
        return m

    def log_odds(self, clamp: float = LOG_ODDS_CLAMP) -> np.ndarray:
        """Log-odds (H, W) float32, 0 where unknown, clamped to +-clamp."""
        p = np.clip(np.nan_to_num(self.probability, nan=0.5), 1e-6, 1 - 1e-6)
        return np.clip(np.log(p / (1 - p)), -clamp, clamp).astype(np.float32)

    # --- geometry ------------------------------------------------------------------------------
    def cell_to_world(self, rows, cols) -> np.ndarray:
        """Centres (N, 2) in the map frame (metres) of cells given by row and column indices."""
        rows, cols = np.asarray(rows, float), np.asarray(cols, float)
        local = np.stack(
            [(cols + 0.5) * self.resolution, (self.shape[0] - rows - 0.5) * self.resolution], -1
        )
        return se2.transform_points(self.origin, local.reshape(-1, 2)).reshape(local.shape)

    def world_to_pixel(self, points) -> np.ndarray:
        """Continuous pixel coordinates (N, 2) as (col, row) of map-frame points (metres);
        cell (r, c) spans [c, c+1) x [r, r+1)."""
        pts = np.asarray(points, float).reshape(-1, 2)
        local = se2.transform_points(se2.inverse(self.origin), pts) / self.resolution
        return np.stack([local[:, 0], self.shape[0] - local[:, 1]], -1)

    def world_to_cell(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) integer indices of the cells holding map-frame points; may be outside."""
        px = np.floor(self.world_to_pixel(points)).astype(np.int64)
        return px[:, 1], px[:, 0]

    def contains(self, rows, cols) -> np.ndarray:
        rows, cols = np.asarray(rows), np.asarray(cols)
        return (rows >= 0) & (rows < self.shape[0]) & (cols >= 0) & (cols < self.shape[1])

    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the map's corners in the map frame (metres)."""
        h, w = self.shape
        corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], float) * self.resolution
        c = se2.transform_points(self.origin, corners)
        return c[:, 0].min(), c[:, 0].max(), c[:, 1].min(), c[:, 1].max()
