"""The central localization service: robots without SLAM of their own are localized in the
global map from their scans and odometry (image-stitching paper, section 4.2: "the central
node uses the global map that has been obtained before to provide localization service").

Two steps per robot:

1. Global relocalization (the paper's section 3.3 places a new robot by matching what it sees
   against the global map): an exhaustive correlative search of the robot's scan over every
   rotation and every translation of the whole global map, by branch and bound on a coarse
   likelihood field (Olson 2009; Hess et al. 2016, Algorithm 3; slam.correlative), refined on
   the fine field by the scan matcher. The match is accepted only when it explains the scan
   (``accept_score``), is clearly better than the best *distinct* alternative (another
   position or heading, ``max_ambiguity``) and puts the robot on known free space: a corridor
   that looks the same in two places is not guessed, the robot stays where it is.
2. Tracking: every scan, the odometry increment since the previous scan predicts the pose and
   a correlative scan-to-map match around the prediction corrects it. A scan that matches
   badly keeps the prediction; ``max_misses`` bad scans in a row and the robot is lost again
   (back to step 1, and it must not be driven meanwhile).

Frames: poses (x, y, theta) and map points in the global map's frame (metres, radians); scan
points (N, 2) in the robot's frame; odometry in the robot's own odometry frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fleetslam.merge.refinement import wall_points
from fleetslam.slam import correlative, se2
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.scan_matcher import (
    CorrelativeScanMatcher,
    LikelihoodField,
    build_field,
    rotation_step,
    voxel_filter,
)

SECTORS = 8  # sectors of headings of the global search, one candidate pose each
FREE_FIELD = 0.05  # a return on a free cell with a field value below this contradicts the map
FREE_PENALTY = 1.0  # what a contradicting return costs, against a field value of 1 for a hit
COARSE_LEVELS = 6  # branch and bound starts from blocks of 2^6 cells of the coarse field


@dataclass(frozen=True)
class LocalizerParams:
    """``sigma`` (m): width of the fine likelihood field; ``coarse_resolution`` (m/cell) and
    ``coarse_sigma`` (m): the field of the global search; ``search_points``: scan points the
    global search scores; ``accept_score``: mean fine-field value a relocalization needs;
    ``max_ambiguity``: largest ratio of the best distinct alternative's score to the best;
    ``distinct_xy`` (m) / ``distinct_theta`` (rad): how far an alternative must be;
    ``track_xy`` (m) / ``track_theta`` (rad): the tracking window around the prediction;
    ``track_score``: mean field value of a good tracking match; ``max_misses``: bad matches in
    a row before the robot counts as lost; ``free_reach`` (m): how near known free space a
    relocalized pose must be."""

    sigma: float = 0.08
    coarse_resolution: float = 0.1
    coarse_sigma: float = 0.15
    search_points: int = 150
    accept_score: float = 0.45
    max_ambiguity: float = 0.85
    distinct_xy: float = 1.0
    distinct_theta: float = np.deg2rad(20.0)
    track_xy: float = 0.3
    track_theta: float = np.deg2rad(10.0)
    track_score: float = 0.3
    max_misses: int = 10
    free_reach: float = 0.3


@dataclass
class GlobalMatch:
    """A global relocalization: the ``pose`` (None when rejected, ``reason`` says why), its
    fine-field ``score`` and that of the best distinct alternative, both refined (the coarse
    field is too smooth to tell two similar places apart); ``ambiguity`` = alternative / best."""

    pose: np.ndarray | None
    score: float
    alternative_score: float
    reason: str | None = None

    @property
    def ambiguity(self) -> float:
        return self.alternative_score / self.score if self.score > 0 else 1.0


class MapLocalizer:
    """Localizes scans in one global map: ``relocalize`` (global search) and ``track``
    (around a prediction). Holds the map's two likelihood fields; stateless otherwise."""

    def __init__(self, grid: OccupancyMap, params: LocalizerParams | None = None):
        self.grid = grid
        self.params = p = params or LocalizerParams()
        points = wall_points(grid)
        xmin, xmax, ymin, ymax = grid.extent()
        bounds = (xmin, xmax, ymin, ymax)
        self.fine: LikelihoodField = build_field(points, grid.resolution, p.sigma, bounds)
        coarse = max(p.coarse_resolution, grid.resolution)
        # a block's bound reads the pyramid at its lowest translation, where points of a pose
        # in the map may fall up to a block below the map: the margin keeps them on the grid
        m = (1 << COARSE_LEVELS) * coarse
        padded = (xmin - m, xmax + m, ymin - m, ymax + m)
        self.coarse = build_field(points, coarse, p.coarse_sigma, padded, COARSE_LEVELS)
        self.centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
        self.half_size = np.array([(xmax - xmin) / 2, (ymax - ymin) / 2])
        self.matcher = CorrelativeScanMatcher(search_xy=p.track_xy, search_theta=p.track_theta)
        self.refiner = CorrelativeScanMatcher(search_xy=0.3, search_theta=np.deg2rad(5.0))
        k = 2 * int(np.ceil(p.free_reach / grid.resolution)) + 1
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        self.near_free = cv2.dilate(grid.free.astype(np.uint8), disk) > 0

    def on_free_space(self, pose) -> bool:
        """True when the robot's position lies within ``free_reach`` of a known free cell (a
        robot that stood in the mapping cars' view is its own outline on the map, with an
        unknown inside)."""
        rows, cols = self.grid.world_to_cell(np.asarray(pose, float)[None, :2])
        return bool(self.grid.contains(rows, cols)[0]) and bool(self.near_free[rows[0], cols[0]])

    def relocalize(self, points: np.ndarray) -> GlobalMatch:
        """The robot's pose from one scan's ``points`` (N, 2, robot frame) alone: the best
        pose of every sector of headings over the whole map, each refined on the fine field;
        the best refined one wins if it passes the acceptance tests. A sector's best on the
        coarse lattice is not always the true pose (lattice rounding costs a few percent of
        score, as much as a near-symmetric room's mirror image differs), hence one candidate
        per sector and the decision on the fine field."""
        p = self.params
        pts = np.asarray(points, float).reshape(-1, 2)
        if len(pts) < 10:
            return GlobalMatch(None, 0.0, 0.0, f"only {len(pts)} returns in the scan")
        field = self.coarse
        res = field.resolution
        sub = voxel_filter(pts, res)
        if len(sub) > p.search_points:
            sub = sub[np.linspace(0, len(sub) - 1, p.search_points).astype(np.int64)]
        sub = np.ascontiguousarray(sub)
        dth = rotation_step(res, float(np.quantile(np.hypot(sub[:, 0], sub[:, 1]), 0.95)))
        thetas = np.arange(0.0, 2 * np.pi, dth)
        # the window is the whole map: centred on it, half its size each way
        cx, cy = self.centre
        wx, wy = (int(v) for v in np.ceil(self.half_size / res))
        top = field.pyramid.shape[0] - 1
        dxy = int(np.ceil(p.distinct_xy / res))

        def search(sector: np.ndarray, exclude: tuple[int, int, int] | None = None):
            """Best (rotation index into ``thetas``, dx, dy) over the headings ``sector``."""
            ix, iy = correlative.rotated_cells(sub, thetas[sector], cx, cy, *field.origin, res, 0)
            ek, ex, ey = exclude or (0, 0, 0)
            dk = int(np.ceil(p.distinct_theta / dth)) if exclude else -1
            score, r, dx, dy = correlative.branch_and_bound(
                field.pyramid, ix, iy, top, wx, wy, float(len(sub)), np.ones(len(sector)),
                res, 0.0, 0.0, False, ek - sector[0], ex, ey, dk, dxy,
            )  # fmt: skip
            return None if r < 0 else (int(sector[r]), int(dx), int(dy))

        def refine(candidate):
            r, dx, dy = candidate
            coarse_pose = np.array([cx + dx * res, cy + dy * res, thetas[r]])
            match = self.refiner.match(self.fine, pts, coarse_pose)
            match.score = self.consistency(pts, match.pose)
            return match

        sectors = np.array_split(np.arange(len(thetas)), SECTORS)
        found = [(c, sector) for sector in sectors if (c := search(sector)) is not None]
        matches = [(refine(c), c, sector) for c, sector in found]
        # a robot stands on free space: poses in walls or in the unknown are no candidates
        matches = [m for m in matches if self.on_free_space(m[0].pose)]
        if not matches:
            return GlobalMatch(None, 0.0, 0.0, "nothing in the map matches the scan")
        _, candidate, sector = max(matches, key=lambda m: m[0].score)
        # and the best place in the winner's own sector of headings apart from it (a corridor)
        other = search(sector, exclude=candidate)
        poses = [m for m, *_ in matches] + ([refine(other)] if other is not None else [])
        poses = [m for m in poses if self.on_free_space(m.pose)]
        best = max(poses, key=lambda m: m.score)
        rivals = [m for m in poses if not self._same_pose(m.pose, best.pose)]
        rival = max(rivals, key=lambda m: m.score, default=None)
        alternative = rival.score if rival is not None else 0.0
        result = GlobalMatch(best.pose, best.score, alternative)
        if best.score < p.accept_score:
            result.reason = f"match score {best.score:.2f} below {p.accept_score:.2f}"
        elif result.ambiguity > p.max_ambiguity:
            result.reason = f"ambiguous: another pose scores {result.ambiguity:.0%} of the best"
        if result.reason is not None:
            result.pose = None
        return result

    def consistency(self, points: np.ndarray, pose) -> float:
        """How well a scan at ``pose`` agrees with the map: the mean fine-field value at its
        points less the share of its points that land on known free cells away from any
        wall (a return where the map says nothing is: the scan contradicts the map there).
        The field alone rewards any place with many occupied cells (a wall mapped twice, the
        speckle beyond the outer walls) as much as the right one."""
        world = se2.transform_points(np.asarray(pose, float), points)
        f = self.fine
        ix = np.floor((world[:, 0] - f.origin[0]) / f.resolution).astype(np.int64)
        iy = np.floor((world[:, 1] - f.origin[1]) / f.resolution).astype(np.int64)
        h, w = f.field.shape
        inside = (ix >= 0) & (iy >= 0) & (ix < w) & (iy < h)
        value = np.zeros(len(world))
        value[inside] = f.field[iy[inside], ix[inside]]
        rows, cols = self.grid.world_to_cell(world)
        on_map = self.grid.contains(rows, cols)
        free = np.zeros(len(world), bool)
        free[on_map] = self.grid.free[rows[on_map], cols[on_map]]
        contradicted = free & (value < FREE_FIELD)
        return float(value.mean() - FREE_PENALTY * contradicted.mean())

    def _same_pose(self, a, b) -> bool:
        """Two refined poses within ``distinct_xy`` and ``distinct_theta`` of each other."""
        near = np.hypot(*(np.asarray(a[:2]) - b[:2])) < self.params.distinct_xy
        return bool(near and abs(se2.wrap_angle(a[2] - b[2])) < self.params.distinct_theta)

    def track(self, points: np.ndarray, prediction) -> tuple[np.ndarray, float]:
        """(pose, score): the scan ``points`` (robot frame) matched around ``prediction``."""
        match = self.matcher.match(self.fine, points, np.asarray(prediction, float))
        return match.pose, match.score


@dataclass
class TrackState:
    """One robot as the service sees it: ``pose`` (global frame) at the odometry pose
    ``odometry`` (its odometry frame) of the latest scan, or None while not localized;
    ``relocalizations``: global searches that placed it; ``last_score``: the score of its
    latest scan match (tracking, or the global search that placed it; NaN before any)."""

    pose: np.ndarray | None = None
    odometry: np.ndarray | None = None
    misses: int = 0
    relocalizations: int = 0
    lost: int = 0  # times it was lost after being localized
    last_score: float = float("nan")
    last_global: GlobalMatch | None = None

    @property
    def localized(self) -> bool:
        return self.pose is not None


class ScanTracker:
    """Keeps one robot localized in a ``MapLocalizer``'s map: ``update`` with each scan.
    ``relocalize_every`` (scans): how often a global search is tried while not localized
    (it costs tens to hundreds of milliseconds)."""

    def __init__(self, localizer: MapLocalizer, relocalize_every: int = 20):
        self.localizer = localizer
        self.relocalize_every = relocalize_every
        self.state = TrackState()
        self._scans_unlocalized = 0

    def predict(self, odometry) -> np.ndarray | None:
        """The pose now (global frame) from the latest localized pose and the odometry
        increment since its scan; None while not localized."""
        s = self.state
        if s.pose is None:
            return None
        return se2.compose(s.pose, se2.relative(s.odometry, np.asarray(odometry, float)))

    def update(self, points: np.ndarray, odometry) -> np.ndarray | None:
        """One scan (``points`` (N, 2) robot frame, ``odometry`` (3,) its odometry frame): the
        pose in the global frame, or None while the robot is not localized."""
        s = self.state
        odometry = np.asarray(odometry, float)
        p = self.localizer.params
        if s.pose is None:
            due = self._scans_unlocalized % self.relocalize_every == 0
            self._scans_unlocalized += 1
            if not due:
                return None
            s.last_global = found = self.localizer.relocalize(points)
            if found.pose is None:
                return None
            s.relocalizations += 1
            s.pose, s.odometry, s.misses, s.last_score = found.pose, odometry, 0, found.score
            return s.pose.copy()
        prediction = self.predict(odometry)
        pose, score = self.localizer.track(points, prediction)
        s.last_score = score
        if score >= p.track_score and np.all(np.isfinite(pose)):
            s.pose, s.misses = pose, 0
        else:
            s.pose, s.misses = prediction, s.misses + 1  # dead reckoning for a few scans
        s.odometry = odometry
        if s.misses >= p.max_misses:
            s.pose, s.odometry, s.lost = None, None, s.lost + 1
            self._scans_unlocalized = 0
            return None
        return s.pose.copy()
