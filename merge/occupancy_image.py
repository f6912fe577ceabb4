"""Occupancy images (feature-based merging paper, Sunil et al. 2023, section 4.1): an occupancy
grid rendered as a uint8 image on a pixel grid of a chosen size, with the exact map from image
pixels back to the map's metric frame.

Heterogeneous resolutions: both maps of a pair are rendered at one common pixel size, so their
features live at the same scale; in metric coordinates the scale between the maps is then 1 (the
paper's lambda = r_source / r_target is absorbed by the pixel <-> metre conversion).

Unknown cells are rendered as the background (free) value: a free/unknown frontier depends on
how far a robot explored, not on the world, so keypoints there do not repeat across maps. Only
walls make features; the known mask is kept for verification and fusion.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import cv2
import numpy as np

from fleetslam.slam.occupancy_map import OccupancyMap

WALL, FREE = 0, 255
UNKNOWN_MATRIX = -1


def map_version(grid: OccupancyMap) -> str:
    """A digest of a map's content (cells, resolution, origin, occupancy thresholds): equal
    digests, equal maps. About 5 ms for a million cells; the caches of occupancy images and
    features (merge.feature) and of pair results (merge.graph) key on it."""
    h = hashlib.blake2b(digest_size=16)
    h.update(np.ascontiguousarray(grid.probability).tobytes())
    meta = [*grid.shape, grid.resolution, *grid.origin, grid.occupied_thresh, grid.free_thresh]
    h.update(np.asarray(meta, float).tobytes())
    return h.hexdigest()


@dataclass
class OccupancyImage:
    """``image`` (H, W) uint8 of ``grid`` resampled to square pixels of ``pixel_size`` metres,
    cropped to the known cells' bounding box (its top-left pixel is ``crop`` = (row, col) of the
    resampled grid) and padded by ``pad`` pixels on every side; ``matrix`` holds the cropped
    occupancy matrix (occupied 1, free 0, unknown -1) without padding."""

    image: np.ndarray
    matrix: np.ndarray
    pixel_size: float
    pad: int
    grid: OccupancyMap
    crop: tuple[int, int] = (0, 0)

    def pixel_to_world(self, pts) -> np.ndarray:
        """OpenCV pixel coordinates (N, 2) as (x=col, y=row), pixel centres at integers, to
        points (N, 2) in the map's metric frame (metres)."""
        pts = np.asarray(pts, float).reshape(-1, 2)
        # continuous corner coordinates in units of this image's pixels, from the top-left corner
        u = pts[:, 0] - self.pad + self.crop[1] + 0.5
        v = pts[:, 1] - self.pad + self.crop[0] + 0.5
        k = self.pixel_size / self.grid.resolution  # map cells per image pixel
        return self.grid.cell_to_world(v * k - 0.5, u * k - 0.5)

    def world_to_pixel(self, points) -> np.ndarray:
        """Inverse of ``pixel_to_world``."""
        cr = self.grid.world_to_pixel(points)  # continuous (col, row) corner coords in map cells
        k = self.pixel_size / self.grid.resolution
        col = cr[:, 0] / k - 0.5 + self.pad - self.crop[1]
        row = cr[:, 1] / k - 0.5 + self.pad - self.crop[0]
        return np.stack([col, row], -1)


def resample_matrix(grid: OccupancyMap, pixel_size: float) -> np.ndarray:
    """The occupancy matrix of ``grid`` on square pixels of ``pixel_size`` metres sharing the
    grid's top-left corner. Coarser pixels take occupied if any occupied cell centre falls in
    them, else free if any free one, else unknown (thin walls survive); finer pixels take the
    cell under their centre."""
    src = grid.occupancy_matrix()
    h, w = src.shape
    k = pixel_size / grid.resolution  # map cells per pixel
    if abs(k - 1.0) < 1e-9:
        return src.copy()
    ph, pw = max(1, int(np.ceil(h / k - 1e-9))), max(1, int(np.ceil(w / k - 1e-9)))
    # gather: the cell under each pixel centre
    rows = np.minimum(((np.arange(ph) + 0.5) * k).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(pw) + 0.5) * k).astype(np.int64), w - 1)
    out = src[np.ix_(rows, cols)].astype(np.int8)
    if k > 1.0:
        # scatter: every cell centre votes into its pixel, occupied beating free beating unknown
        pr = np.minimum(((np.arange(h) + 0.5) / k).astype(np.int64), ph - 1)
        pc = np.minimum(((np.arange(w) + 0.5) / k).astype(np.int64), pw - 1)
        flat = (pr[:, None] * pw + pc[None, :]).ravel()
        rank = np.where(src == 1, 2, np.where(src == 0, 1, 0)).ravel()
        best = np.zeros(ph * pw, np.int8)
        np.maximum.at(best, flat, rank.astype(np.int8))
        out = np.array([-1, 0, 1], np.int8)[best].reshape(ph, pw)
    return out


def occupancy_image(
    grid: OccupancyMap,
    pixel_size: float | None = None,
    pad: int = 16,
    unknown_value: int = FREE,
    blur: float = 0.0,
    wall_radius: int = 0,
):
    """Render ``grid`` as an OccupancyImage with square pixels of ``pixel_size`` metres (default
    the grid's own resolution): walls 0, free 255, unknown ``unknown_value``, smoothed by a
    Gaussian of ``blur`` pixels, walls thickened by ``wall_radius`` pixels (a 1-pixel wall
    blurred is too faint for the detectors), padded (as unknown) so border features are kept."""
    pixel_size = grid.resolution if pixel_size is None else float(pixel_size)
    matrix = resample_matrix(grid, pixel_size)
    rows, cols = np.nonzero(matrix >= 0)
    crop = (0, 0)
    if len(rows):  # unknown margins hold no features: detect on the known bounding box only
        crop = (int(rows.min()), int(cols.min()))
        matrix = matrix[crop[0] : rows.max() + 1, crop[1] : cols.max() + 1]
    img = render_matrix(matrix, unknown_value, blur, wall_radius, pad)
    return OccupancyImage(img, matrix, pixel_size, pad, grid, crop)


def render_matrix(
    matrix: np.ndarray,
    unknown_value: int = FREE,
    blur: float = 0.0,
    wall_radius: int = 0,
    pad: int = 0,
) -> np.ndarray:
    """The uint8 image of an occupancy matrix (occupied 1, free 0, unknown -1) as
    ``occupancy_image`` draws it: walls 0 thickened by ``wall_radius`` pixels, free 255,
    unknown ``unknown_value``, ``pad`` unknown pixels around, then a Gaussian of ``blur``
    pixels (the learned detector's training images are drawn by this same function)."""
    img = np.full(matrix.shape, unknown_value, np.uint8)
    img[matrix == 0] = FREE
    walls = matrix == 1
    if wall_radius > 0:
        size = 2 * wall_radius + 1
        walls = cv2.dilate(walls.astype(np.uint8), np.ones((size, size), np.uint8)) > 0
    img[walls] = WALL
    if pad > 0:
        img = np.pad(img, pad, constant_values=unknown_value)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    return img
