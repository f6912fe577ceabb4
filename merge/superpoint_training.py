"""Training SuperPoint (merge.superpoint) on occupancy maps, self-supervised as in DeTone et al.
2018, section 5, with a similarity transform where the paper uses a homography (maps of one
floor differ by a rotation, a translation and at most a small scale):

1. MagicPoint: the detector alone on synthetic occupancy images (rooms with doors, polygons,
   polylines, lines, drawn as walls on free space with unknown regions) whose corners and wall
   ends are known exactly (``synthetic_shape``).
2. Similarity adaptation: MagicPoint run on many random similarity warps of each map view,
   the heatmaps warped back and averaged; the peaks of the average are the keypoint labels of
   that view (``adapted_keypoints``).
3. Joint training of the detector and the descriptor on pairs of warped views of one map, each
   with its own SLAM-like artefacts (``slam_artefacts``: ray fans of free space seen from a few
   poses, missing wall pieces, speckle, unknown regions), with the exact transform between
   them: cross-entropy of the 65-class cell softmax on both images and a hinge loss on the
   descriptors of corresponding 8x8 cells (``descriptor_loss``).

Everything here takes plain arrays: the map views come in as ``Source`` occupancy matrices
(the scenarios layer renders them from the floor plans and from SLAM maps of simulated runs,
scenarios.feature_training). Pixel coordinates are OpenCV's (x = column, y = row); a 2x3
affine ``A`` maps a pixel point p of one image to ``A[:, :2] @ p + A[:, 2]`` of the other.
Randomness: one numpy Generator and one torch seed; with one torch thread the same seed and
schedule give the same weights.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from fleetslam.merge.occupancy_image import render_matrix
from fleetslam.merge.superpoint import (
    CELL,
    WEIGHTS_NAME,
    DetectOptions,
    SuperPointConfig,
    build_model,
    heatmap_from_logits,
    parameter_count,
    require_torch,
    save_weights,
    select_keypoints,
)
from fleetslam.slam.output import strict_json, write_atomic

UNKNOWN_GREY, BLUR, WALL_RADIUS = 128, 1.0, 1  # as the feature merger renders (FeatureOptions)


@dataclass(frozen=True)
class Source:
    """An occupancy matrix (occupied 1, free 0, unknown -1; row 0 = top) at ``pixel_size``
    metres per pixel, named for the log (e.g. "office@0.10" or "slam:loop_qcar r10")."""

    name: str
    matrix: np.ndarray
    pixel_size: float


@dataclass(frozen=True)
class Schedule:
    """How long each stage runs, in steps (a step: one batch of ``batch`` images or pairs of
    ``patch`` x ``patch`` pixels), so a seed and a schedule fix the weights whatever the speed
    of the machine. ``for_minutes`` sizes one for a budget on the reference machine."""

    magicpoint_steps: int = 600
    views: int = 120
    adaptation_warps: int = 10
    joint_steps: int = 900
    batch: int = 8
    patch: int = 128
    view_size: int = 192
    lr: float = 2e-3
    descriptor_weight: float = 1.0
    checkpoint_every: int = 100

    # seconds per step on one core of this 2-core machine, with the step's data (measured:
    # MagicPoint 0.092 s, adaptation 0.14 s per view of 11 warps, joint 0.105 s)
    @classmethod
    def for_minutes(cls, minutes: float) -> Schedule:
        """A schedule of about ``minutes`` minutes on the reference machine: 40 % MagicPoint
        (its loss still falls after 600 steps), 8 % adaptation, 52 % joint training."""
        seconds = 60.0 * minutes
        return cls(
            magicpoint_steps=max(1, int(0.40 * seconds / 0.095)),
            views=max(4, int(0.08 * seconds / 0.15)),
            joint_steps=max(1, int(0.52 * seconds / 0.11)),
        )


# --- transforms: pure maths on 2x3 affine matrices -------------------------------------------


def similarity(theta: float, scale: float, tx: float, ty: float) -> np.ndarray:
    """The 2x3 matrix of p -> scale R(theta) p + (tx, ty) in pixel coordinates (theta in
    radians, counter-clockwise in the x-right, y-down image frame as drawn by OpenCV)."""
    c, s = scale * np.cos(theta), scale * np.sin(theta)
    return np.array([[c, -s, tx], [s, c, ty]], float)


def invert(a: np.ndarray) -> np.ndarray:
    """The inverse of a 2x3 affine matrix."""
    m = np.linalg.inv(a[:, :2])
    return np.hstack([m, -m @ a[:, 2:]])


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` after ``b``: p -> a(b(p))."""
    return np.hstack([a[:, :2] @ b[:, :2], a[:, :2] @ b[:, 2:] + a[:, 2:]])


def apply(a: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) through the 2x3 matrix ``a``."""
    pts = np.asarray(pts, float).reshape(-1, 2)
    return pts @ a[:, :2].T + a[:, 2]


def centred_similarity(
    rng: np.random.Generator, centre, size: int, max_scale: float = 0.1
) -> np.ndarray:
    """A random similarity from a source image to a ``size`` x ``size`` patch that puts the
    source point ``centre`` at the patch centre: any rotation, scale 1 +- ``max_scale``."""
    theta = rng.uniform(-np.pi, np.pi)
    scale = float(np.exp(rng.uniform(np.log(1 - max_scale), np.log(1 + max_scale))))
    a = similarity(theta, scale, 0.0, 0.0)
    c = (size - 1) / 2.0
    a[:, 2] = np.array([c, c]) - a[:, :2] @ np.asarray(centre, float)
    return a


def warp_matrix(matrix: np.ndarray, a: np.ndarray, size: int) -> np.ndarray:
    """The occupancy matrix seen through the 2x3 ``a`` (source -> patch pixels), ``size`` x
    ``size``, nearest cell (no new values), unknown outside the source."""
    out = cv2.warpAffine(
        (matrix + 1).astype(np.uint8), a, (size, size), flags=cv2.INTER_NEAREST, borderValue=0
    )
    return out.astype(np.int8) - 1


def render(matrix: np.ndarray) -> np.ndarray:
    """The uint8 image the feature merger would detect on (merge.occupancy_image)."""
    return render_matrix(matrix, UNKNOWN_GREY, BLUR, WALL_RADIUS)


# --- labels -------------------------------------------------------------------------------------


def cell_labels(points: np.ndarray, h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """The detector target (h/8, w/8) int64 of keypoints (N, 2) in pixels: in each 8x8 cell
    the index (row * 8 + column within the cell) of one of its keypoints (a random one when
    several), 64 ("dustbin") for a cell without."""
    labels = np.full((h // CELL, w // CELL), 64, np.int64)
    if len(points) == 0:
        return labels
    p = np.floor(np.asarray(points, float) + 0.5).astype(int)
    ok = (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)
    p = p[ok][rng.permutation(int(ok.sum()))]
    labels[p[:, 1] // CELL, p[:, 0] // CELL] = (p[:, 1] % CELL) * CELL + p[:, 0] % CELL
    return labels


def supported(points: np.ndarray, matrix: np.ndarray, radius: int = 2) -> np.ndarray:
    """The keypoints (N, 2) inside the matrix with a wall cell within ``radius`` pixels: a
    corner whose walls a view lost (unknown, erased) is no keypoint of that view."""
    if len(points) == 0:
        return np.zeros((0, 2))
    h, w = matrix.shape
    near = cv2.dilate((matrix == 1).astype(np.uint8), np.ones((2 * radius + 1,) * 2, np.uint8))
    p = np.floor(np.asarray(points, float) + 0.5).astype(int)
    ok = (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)
    ok[ok] = near[p[ok, 1], p[ok, 0]] > 0
    return np.asarray(points, float)[ok]


# --- synthetic shapes (MagicPoint) ------------------------------------------------------------


def _segment_corners(segs: np.ndarray) -> np.ndarray:
    """Corners of wall segments (K, 4) as x1, y1, x2, y2: every end (wall ends, L and T
    junctions) and every crossing of two segments (X junctions), deduplicated to 1 pixel."""
    pts = [segs[:, :2], segs[:, 2:]]
    p, r = segs[:, None, :2], segs[:, None, 2:] - segs[:, None, :2]
    q, s = segs[None, :, :2], segs[None, :, 2:] - segs[None, :, :2]
    cross = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[..., 1] - qp[..., 1] * s[..., 0]) / cross
        u = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / cross
    hit = (np.abs(cross) > 1e-6) & (t > 0.02) & (t < 0.98) & (u > 0.02) & (u < 0.98)
    i, j = np.nonzero(np.triu(hit, 1))
    pts.append((p[i, 0] + t[i, j, None] * r[i, 0]).reshape(-1, 2))
    allp = np.vstack(pts)
    _, keep = np.unique(np.round(allp).astype(int), axis=0, return_index=True)
    return allp[np.sort(keep)]


def _room_segments(rng: np.random.Generator, size: int) -> tuple[list, np.ndarray]:
    """Axis-aligned rooms in a row-column grid with door gaps: segments and the outline."""
    x0, y0 = rng.uniform(-0.2, 0.3, 2) * size
    x1, y1 = x0 + rng.uniform(0.6, 1.2) * size, y0 + rng.uniform(0.6, 1.2) * size
    nx, ny = rng.integers(1, 4), rng.integers(1, 4)
    xs = np.sort(np.r_[x0, rng.uniform(x0 + 8, x1 - 8, nx - 1), x1])
    ys = np.sort(np.r_[y0, rng.uniform(y0 + 8, y1 - 8, ny - 1), y1])
    segs = []

    def wall(a, b, door: bool):
        a, b = np.asarray(a, float), np.asarray(b, float)
        length = np.linalg.norm(b - a)
        gap = rng.uniform(6, 14)
        if door and length > gap + 10:
            s = rng.uniform(4, length - gap - 4)
            d = (b - a) / length
            segs.append([*a, *(a + d * s)])
            segs.append([*(a + d * (s + gap)), *b])
        else:
            segs.append([*a, *b])

    for x in xs:
        for ya, yb in zip(ys[:-1], ys[1:], strict=True):
            wall((x, ya), (x, yb), rng.random() < (0.7 if x not in (x0, x1) else 0.2))
    for y in ys:
        for xa, xb in zip(xs[:-1], xs[1:], strict=True):
            wall((xa, y), (xb, y), rng.random() < (0.7 if y not in (y0, y1) else 0.2))
    outline = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return segs, outline


def synthetic_shape(rng: np.random.Generator, size: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic occupancy matrix (size, size) and its exact corners (N, 2) in pixels: one
    of rooms with doors (outside unknown or free), a polygon, a few polylines or lines, turned
    by a random angle; walls one pixel thick, as a grid map draws them."""
    kind = rng.choice(["rooms", "rooms", "polygon", "polylines", "lines"])
    segs: list = []
    outline = None
    if kind == "rooms":
        segs, outline = _room_segments(rng, size)
    elif kind == "polygon":
        n = rng.integers(3, 8)
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(0.2, 0.45, n) * size
        c = rng.uniform(0.35, 0.65, 2) * size
        poly = c + np.stack([np.cos(ang), np.sin(ang)], -1) * rad[:, None]
        segs = [[*poly[k], *poly[(k + 1) % n]] for k in range(n)]
        outline = poly if rng.random() < 0.5 else None
    else:
        for _ in range(rng.integers(2, 6)):
            k = rng.integers(2, 5) if kind == "polylines" else 2
            pts = np.cumsum(rng.uniform(-0.4, 0.4, (k, 2)) * size, 0)
            pts += rng.uniform(0.2, 0.8, 2) * size - pts.mean(0)
            segs += [[*pts[i], *pts[i + 1]] for i in range(k - 1)]
    segs = np.asarray(segs, float).reshape(-1, 4)
    # a random turn about the centre: maps come at any angle
    a = similarity(rng.uniform(-np.pi, np.pi), 1.0, 0, 0)
    c = np.array([size / 2, size / 2])
    a[:, 2] = c - a[:, :2] @ c
    segs = np.hstack([apply(a, segs[:, :2]), apply(a, segs[:, 2:])])
    segs = segs[np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1]) > 3]
    segs = np.round(segs)  # corners where the raster puts them
    matrix = np.zeros((size, size), np.int8)
    if outline is not None and rng.random() < 0.6:  # outside the building: unknown
        inside = np.zeros((size, size), np.uint8)
        cv2.fillPoly(inside, [np.round(apply(a, outline)).astype(np.int32)], 1)
        matrix[inside == 0] = -1
    walls = np.zeros((size, size), np.uint8)
    for x1, y1, x2, y2 in segs.astype(int):
        cv2.line(walls, (x1, y1), (x2, y2), 1, 1, cv2.LINE_8)
    matrix[walls > 0] = 1
    corners = _segment_corners(segs) if len(segs) else np.zeros((0, 2))
    inside = (corners >= 0).all(1) & (corners <= size - 1).all(1)
    return matrix, corners[inside]


# --- SLAM-like artefacts -------------------------------------------------------------------------


def ray_fans(
    matrix: np.ndarray, viewpoints: np.ndarray, rays: int = 360, max_range: float = 120.0
) -> np.ndarray:
    """What a lidar at the pixel ``viewpoints`` (K, 2) would map of ``matrix``: free pixels
    along each ray up to the first wall (or ``max_range`` pixels), the walls that bound them;
    everything else unknown."""
    h, w = matrix.shape
    occ = matrix == 1
    seen = np.zeros((h, w), bool)
    ang = np.linspace(0, 2 * np.pi, rays, endpoint=False)
    t = np.arange(0.0, max_range, 0.7)
    for x, y in viewpoints:
        c = np.floor(x + np.cos(ang)[:, None] * t + 0.5).astype(int)
        r = np.floor(y + np.sin(ang)[:, None] * t + 0.5).astype(int)
        inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        cc, rr = np.clip(c, 0, w - 1), np.clip(r, 0, h - 1)
        stop = (occ[rr, cc] | (matrix[rr, cc] == -1)) | ~inside
        first = np.where(stop.any(1), stop.argmax(1), len(t))
        ok = np.arange(len(t))[None, :] < first[:, None]
        seen[rr[ok], cc[ok]] = True
    out = np.full((h, w), -1, np.int8)
    out[seen & (matrix == 0)] = 0
    near_seen = cv2.dilate(seen.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    out[occ & near_seen] = 1
    return out


def slam_artefacts(matrix: np.ndarray, rng: np.random.Generator, pixel_size: float) -> np.ndarray:
    """``matrix`` as a SLAM map of it might look: seen from a few poses by ray fans (8 m
    range), with wall pieces missing, speckle (single wrong cells) and unknown blobs, each
    with some probability; a fresh copy."""
    m = matrix.copy()
    h, w = m.shape
    if rng.random() < 0.6:
        free = np.argwhere(m == 0)
        if len(free):
            k = rng.integers(2, 9)
            pick = free[rng.integers(0, len(free), k)][:, ::-1].astype(float)
            m = ray_fans(m, pick, 360, min(8.0 / pixel_size, 2.0 * max(h, w)))
    if rng.random() < 0.5:  # missing wall pieces: a wall cell the lidar never hit
        walls = np.argwhere(m == 1)
        for r, c in walls[rng.integers(0, len(walls), min(len(walls), rng.integers(1, 8)))]:
            k = int(rng.integers(1, 4))
            block = m[max(0, r - k) : r + k + 1, max(0, c - k) : c + k + 1]
            block[block == 1] = 0
    if rng.random() < 0.5:  # speckle: isolated occupied cells in free space and holes
        noise = rng.random((h, w))
        rate = rng.uniform(0.0005, 0.004)
        m[(noise < rate) & (m == 0)] = 1
        m[(noise > 1 - rate) & (m == 1)] = 0
    if rng.random() < 0.3:  # unknown blobs (a region nobody drove)
        for _ in range(rng.integers(1, 3)):
            cx, cy = rng.integers(0, w), rng.integers(0, h)
            blob = np.zeros((h, w), np.uint8)
            cv2.circle(blob, (int(cx), int(cy)), int(rng.integers(5, max(6, h // 4))), 1, -1)
            m[blob > 0] = -1
    return m


# --- views of the sources --------------------------------------------------------------------


def wall_rich_centre(matrix: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A random wall pixel (x, y) of ``matrix`` (a view centred there has structure), or the
    centre when it has no walls."""
    walls = np.argwhere(matrix == 1)
    if len(walls) == 0:
        return np.array([matrix.shape[1] / 2, matrix.shape[0] / 2])
    r, c = walls[rng.integers(0, len(walls))]
    return np.array([c, r], float)


def source_views(
    sources: list[Source], count: int, size: int, rng: np.random.Generator
) -> list[tuple[Source, np.ndarray]]:
    """``count`` axis-aligned crops (size x size, unknown outside) of the sources, the sources
    taken in turn, each centred on a random wall pixel and needing some walls."""
    out = []
    tries = 0
    while len(out) < count and tries < 50 * count:
        src = sources[(len(out) + tries) % len(sources)]
        tries += 1
        cx, cy = wall_rich_centre(src.matrix, rng) + rng.uniform(-size / 4, size / 4, 2)
        a = np.array([[1.0, 0, size / 2 - cx], [0, 1.0, size / 2 - cy]])
        view = warp_matrix(src.matrix, a, size)
        if (view == 1).mean() > 0.01 and (view == 0).mean() > 0.1:
            out.append((src, view))
    return out


# --- losses (torch) ----------------------------------------------------------------------------


def detector_loss(logits, labels):
    """Cross-entropy of the 65-class cell softmax (B, 65, Hc, Wc) against labels (B, Hc, Wc)."""
    torch = require_torch()
    return torch.nn.functional.cross_entropy(logits, labels)


def cell_centres(hc: int, wc: int) -> np.ndarray:
    """Pixel centres (hc * wc, 2) of the 8x8 cells in row-major order (x, y)."""
    ys, xs = np.mgrid[0:hc, 0:wc]
    return np.stack([xs.ravel(), ys.ravel()], -1) * CELL + (CELL - 1) / 2.0


def correspondence(a_to_b: np.ndarray, hc: int, wc: int) -> tuple[np.ndarray, np.ndarray]:
    """For cells of image a and b (both hc x wc): s (Na, Nb) bool, cell j of b closer than 8
    pixels to cell i's centre mapped into b (DeTone et al. eq. 5 says <= 8, which at the
    identity also pairs each cell with its four neighbours), and which a cells land in b."""
    ca = apply(a_to_b, cell_centres(hc, wc))
    cb = cell_centres(hc, wc)
    d = np.linalg.norm(ca[:, None, :] - cb[None, :, :], axis=-1)
    inside = (ca >= 0).all(1) & (ca[:, 0] <= wc * CELL - 1) & (ca[:, 1] <= hc * CELL - 1)
    return d < CELL, inside


def descriptor_loss(da, db, s, rows, pos_margin: float = 1.0, neg_margin: float = 0.2):
    """Hinge loss of DeTone et al. eq. 6 on unit descriptors of one pair: da (D, Na) and db
    (D, Nb) cell descriptors, s (Na, Nb) bool correspondences, ``rows`` the a cells that count
    (inside b, with walls). Positives and negatives are averaged apart (the paper's lambda_d
    balances their counts): max(0, m_p - d.d') over corresponding cells plus max(0, d.d' -
    m_n) over the others."""
    torch = require_torch()
    dot = da[:, rows].T @ db  # (R, Nb)
    sr = s[rows]
    pos = torch.relu(pos_margin - dot)[sr]
    neg = torch.relu(dot - neg_margin)[~sr]
    zero = dot.new_zeros(())
    return (pos.mean() if pos.numel() else zero) + (neg.mean() if neg.numel() else zero)


# --- the stages -----------------------------------------------------------------------------------


@dataclass
class TrainingLog:
    """Losses per stage (one mean per ``every`` steps) and seconds per stage."""

    magicpoint: list[float] = field(default_factory=list)
    joint_detector: list[float] = field(default_factory=list)
    joint_descriptor: list[float] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    labels_per_view: float = 0.0


def to_batch(images: list[np.ndarray]):
    torch = require_torch()
    return torch.from_numpy(np.stack(images).astype(np.float32)[:, None] / 255.0)


def magicpoint_batch(rng: np.random.Generator, batch: int, size: int):
    """Synthetic images (B, 1, size, size) and their cell labels, half with SLAM artefacts."""
    torch = require_torch()
    images, labels = [], []
    for _ in range(batch):
        m, corners = synthetic_shape(rng, size)
        if rng.random() < 0.5:
            m = slam_artefacts(m, rng, 0.1)
            corners = supported(corners, m)
        images.append(render(m))
        labels.append(cell_labels(corners, size, size, rng))
    return to_batch(images), torch.from_numpy(np.stack(labels))


def adapted_keypoints(
    model, view: np.ndarray, rng: np.random.Generator, warps: int, options: DetectOptions
) -> np.ndarray:
    """Similarity adaptation (DeTone et al. 5.2, with similarities for homographies): the
    detector's heatmap on the view and on ``warps`` random turns and scalings of it, each
    warped back and averaged over the warps that saw a pixel; keypoints (N, 2) at its peaks."""
    torch = require_torch()
    size = view.shape[0]
    transforms = [np.array([[1.0, 0, 0], [0, 1.0, 0]])]
    transforms += [centred_similarity(rng, ((size - 1) / 2,) * 2, size, 0.15) for _ in range(warps)]
    images = [render(warp_matrix(view, a, size)) for a in transforms]
    with torch.inference_mode():
        heat = heatmap_from_logits(model(to_batch(images))[0]).numpy()
    total = np.zeros((size, size), np.float32)
    count = np.zeros((size, size), np.float32)
    ones = np.ones((size, size), np.float32)
    for a, h in zip(transforms, heat, strict=True):
        back = invert(a)
        total += cv2.warpAffine(h, back, (size, size), flags=cv2.INTER_LINEAR)
        count += cv2.warpAffine(ones, back, (size, size), flags=cv2.INTER_NEAREST)
    mean = total / np.maximum(count, 1.0)
    return select_keypoints(mean, options)[:, :2]


def pair_sample(view: np.ndarray, points: np.ndarray, pixel_size: float, patch: int, rng):
    """Two patches of one view, each with its own artefacts and its own random similarity
    (any rotation, scale +-10 %, centres up to a quarter patch apart), the labels of each
    and the exact 2x3 transform from patch a's pixels to patch b's."""
    centre = wall_rich_centre(view, rng)
    aa = centred_similarity(rng, centre, patch)
    ab = centred_similarity(rng, centre + rng.uniform(-patch / 4, patch / 4, 2), patch)
    out = []
    for a in (aa, ab):
        m = warp_matrix(slam_artefacts(view, rng, pixel_size), a, patch)
        kp = supported(apply(a, points), m)
        out.append((render(m), cell_labels(kp, patch, patch, rng), m))
    return out[0], out[1], compose(ab, invert(aa))


class Trainer:
    """The three stages on one model; ``checkpoint`` is called with the model after every
    ``schedule.checkpoint_every`` steps and after each stage."""

    def __init__(
        self,
        sources: list[Source],
        schedule: Schedule,
        seed: int,
        checkpoint: Callable[[object, str], None],
        log: Callable[[str], None] = lambda s: None,
        config: SuperPointConfig | None = None,
    ):
        torch = require_torch()
        torch.manual_seed(seed)
        self.torch, self.sources, self.schedule = torch, sources, schedule
        self.rng = np.random.default_rng(seed)
        self.model = build_model(config)
        self.checkpoint, self.say = checkpoint, log
        self.record = TrainingLog()

    def run(self) -> TrainingLog:
        self.magicpoint()
        labelled = self.adapt()
        self.joint(labelled)
        return self.record

    def _optimiser(self):
        return self.torch.optim.Adam(self.model.parameters(), lr=self.schedule.lr)

    def magicpoint(self) -> None:
        """Stage 1: the detector on synthetic shapes with exact corners."""
        t0, sch = time.perf_counter(), self.schedule
        opt, acc = self._optimiser(), []
        self.model.train()
        for step in range(1, sch.magicpoint_steps + 1):
            x, y = magicpoint_batch(self.rng, sch.batch, sch.patch)
            loss = detector_loss(self.model(x)[0], y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            acc.append(loss.item())
            if step % sch.checkpoint_every == 0 or step == sch.magicpoint_steps:
                self.record.magicpoint.append(float(np.mean(acc)))
                self.say(f"magicpoint {step}/{sch.magicpoint_steps}: loss {np.mean(acc):.3f}")
                acc = []
                self.checkpoint(self.model, "magicpoint")
        self.record.seconds["magicpoint"] = time.perf_counter() - t0

    def adapt(self) -> list[tuple[Source, np.ndarray, np.ndarray]]:
        """Stage 2: keypoint labels of map views by similarity adaptation."""
        t0, sch = time.perf_counter(), self.schedule
        self.model.eval()
        views = source_views(self.sources, sch.views, sch.view_size, self.rng)
        options = DetectOptions(threshold=0.02, nms_radius=4, max_keypoints=300, border=8)
        labelled = [
            (src, v, adapted_keypoints(self.model, v, self.rng, sch.adaptation_warps, options))
            for src, v in views
        ]
        self.record.labels_per_view = float(np.mean([len(p) for _, _, p in labelled]))
        self.record.seconds["adaptation"] = time.perf_counter() - t0
        self.say(
            f"adaptation: {len(labelled)} views, {self.record.labels_per_view:.1f} keypoints each"
        )
        return labelled

    def joint(self, labelled) -> None:
        """Stage 3: detector and descriptor on pairs with the exact transform."""
        torch, sch = self.torch, self.schedule
        t0 = time.perf_counter()
        opt, acc_k, acc_d = self._optimiser(), [], []
        self.model.train()
        hc = wc = sch.patch // CELL
        for step in range(1, sch.joint_steps + 1):
            images, labels, pairs = [], [], []
            for _ in range(sch.batch // 2):
                src, view, pts = labelled[int(self.rng.integers(0, len(labelled)))]
                a, b, a_to_b = pair_sample(view, pts, src.pixel_size, sch.patch, self.rng)
                images += [a[0], b[0]]
                labels += [a[1], b[1]]
                s, inside = correspondence(a_to_b, hc, wc)
                # a cells with walls: blank free space has nothing to describe
                walls = a[2].reshape(hc, CELL, wc, CELL).max(axis=(1, 3)).ravel() == 1
                pairs.append((torch.from_numpy(s), torch.from_numpy(np.nonzero(inside & walls)[0])))
            logits, desc = self.model(to_batch(images))
            k_loss = detector_loss(logits, torch.from_numpy(np.stack(labels)))
            desc = torch.nn.functional.normalize(desc, dim=1).flatten(2)  # (B, D, Hc*Wc)
            d_losses = [
                descriptor_loss(desc[2 * i], desc[2 * i + 1], s, rows)
                for i, (s, rows) in enumerate(pairs)
                if len(rows)
            ]
            d_loss = torch.stack(d_losses).mean() if d_losses else k_loss.new_zeros(())
            loss = k_loss + sch.descriptor_weight * d_loss
            opt.zero_grad()
            loss.backward()
            opt.step()
            acc_k.append(k_loss.item())
            acc_d.append(d_loss.item())
            if step % sch.checkpoint_every == 0 or step == sch.joint_steps:
                self.record.joint_detector.append(float(np.mean(acc_k)))
                self.record.joint_descriptor.append(float(np.mean(acc_d)))
                self.say(
                    f"joint {step}/{sch.joint_steps}: detector {np.mean(acc_k):.3f}, "
                    f"descriptor {np.mean(acc_d):.3f}"
                )
                acc_k, acc_d = [], []
                self.checkpoint(self.model, "joint")
        self.record.seconds["joint"] = time.perf_counter() - t0


@dataclass
class TrainingResult:
    """A finished training: the weights file, the log, the parameter count, the seconds."""

    weights: Path
    log: TrainingLog
    parameters: int
    seconds: float


def train(
    sources: list[Source],
    out_dir: str | Path,
    schedule: Schedule | None = None,
    seed: int = 0,
    log: Callable[[str], None] = lambda s: None,
    threads: int = 1,
    config: SuperPointConfig | None = None,
) -> TrainingResult:
    """Train SuperPoint on ``sources`` and write ``out_dir/superpoint_maps.npz`` (and
    ``training.json``: schedule, seed, losses, seconds). The weights file is replaced
    atomically at every checkpoint, so an interrupted training leaves the last one.
    ``threads``: torch's intra-op threads (1: leaves the other core alone; needed for
    bit-identical weights)."""
    torch = require_torch()
    torch.set_num_threads(int(threads))
    schedule = schedule or Schedule()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    weights = out / WEIGHTS_NAME
    t0 = time.perf_counter()
    meta = {"seed": seed, "schedule": asdict(schedule), "sources": [s.name for s in sources]}

    def checkpoint(model, stage: str) -> None:
        save_weights(model, weights, {**meta, "stage": stage})

    trainer = Trainer(sources, schedule, seed, checkpoint, log, config)
    record = trainer.run()
    seconds = time.perf_counter() - t0
    params = parameter_count(trainer.model)
    save_weights(trainer.model, weights, {**meta, "stage": "done", "parameters": params})
    summary = {**meta, "parameters": params, "seconds": seconds, "log": asdict(record)}
    write_atomic(out / "training.json", json.dumps(strict_json(summary), indent=1) + "\n")
    return TrainingResult(weights, record, params, seconds)
