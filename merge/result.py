"""Plain data of a merge: the metric similarity between map frames, per-pair results and the
placement of every map in the global frame, with the ``merge.json`` contract (issue 4).

Frames: a map's frame is the metric frame its map_server YAML defines (origin, resolution, row 0
at the top). A transform maps points of a source map's frame into a target frame:
p_target = scale * R(theta) * p_source + (x, y), metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.se2 import wrap_angle


@dataclass(frozen=True)
class Similarity2D:
    """p_target = scale * R(theta) * p_source + (x, y); x, y in metres, theta in radians."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    scale: float = 1.0

    def matrix(self) -> np.ndarray:
        """3x3 homogeneous matrix."""
        c, s = self.scale * np.cos(self.theta), self.scale * np.sin(self.theta)
        return np.array([[c, -s, self.x], [s, c, self.y], [0.0, 0.0, 1.0]])

    @classmethod
    def from_matrix(cls, m) -> Similarity2D:
        """From a 3x3 (or 2x3) similarity matrix; any shear is ignored."""
        m = np.asarray(m, float)
        scale = float(np.hypot(m[0, 0], m[1, 0]))
        theta = float(np.arctan2(m[1, 0], m[0, 0]))
        return cls(float(m[0, 2]), float(m[1, 2]), theta, scale)

    def apply(self, points) -> np.ndarray:
        """Points (N, 2) of the source frame mapped to the target frame (metres)."""
        pts = np.asarray(points, float).reshape(-1, 2)
        m = self.matrix()
        return pts @ m[:2, :2].T + m[:2, 2]

    def compose(self, other: Similarity2D) -> Similarity2D:
        """self * other: first ``other`` (source -> middle), then ``self`` (middle -> target)."""
        return Similarity2D.from_matrix(self.matrix() @ other.matrix())

    def inverse(self) -> Similarity2D:
        """The transform from the target frame back to the source frame."""
        s = 1.0 / self.scale
        c, sn = np.cos(-self.theta), np.sin(-self.theta)
        x = -s * (c * self.x - sn * self.y)
        y = -s * (sn * self.x + c * self.y)
        return Similarity2D(float(x), float(y), float(wrap_angle(-self.theta)), s)

    def as_dict(self) -> dict:
        return {"x": self.x, "y": self.y, "theta": self.theta, "scale": self.scale}


def _opt(value: float | None) -> float | None:
    return None if value is None else float(value)


def confidence(inliers: int, matches: int) -> float:
    """Pairwise match confidence c = inliers / (8 + 0.3 * matches) (image-stitching paper, 3.2)."""
    return float(inliers) / (8.0 + 0.3 * float(matches))


@dataclass(frozen=True)
class PriorCheck:
    """How a found (verified) transform compares with a prior (merge.prior, issue 14):
    ``agrees`` (None: nothing was verified to compare), the offset of the map frame's
    position (metres) and heading (degrees) from the prior, the Mahalanobis ``distance``
    (sigmas) and, unless it agrees, a one-line ``reason``."""

    agrees: bool | None
    offset_m: float | None = None
    offset_deg: float | None = None
    distance: float | None = None
    reason: str | None = None

    def to_json(self) -> dict:
        """The ``prior`` entry of merge.json for a map or pair that was given one."""
        return {
            "given": True,
            "agrees": self.agrees,
            "offset_m": _opt(self.offset_m),
            "offset_deg": _opt(self.offset_deg),
            "distance_sigmas": _opt(self.distance),
            "reason": self.reason,
        }


@dataclass
class PairEstimate:
    """What a merge plug-in returns for a pair of maps (a, b): ``transform`` maps b's map frame
    into a's (p_a = s R(theta) p_b + t; metres, radians), or None for "no merge" with the
    ``reason``; ``confidence`` is the method's own (for the topology graph's edge weights)."""

    transform: Similarity2D | None
    confidence: float = 0.0
    reason: str = ""


@dataclass
class PairResult:
    """The outcome of matching map ``b`` against map ``a``: ``transform`` maps b's map frame into
    a's map frame. A rejected pair keeps ``accepted=False`` and a one-line ``reason``."""

    a: str
    b: str
    transform: Similarity2D | None
    matches: int = 0
    inliers: int = 0
    acceptance_index: float | None = None
    confidence: float = 0.0
    accepted: bool = False
    reason: str | None = None
    seconds: float = 0.0
    keypoints_a: int = 0
    keypoints_b: int = 0
    t_detection: float = 0.0
    t_description: float = 0.0
    t_matching: float = 0.0
    t_estimation: float = 0.0
    # inlier correspondences in metric coordinates: (K, 2) points of a's frame and of b's frame
    inlier_points_a: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    inlier_points_b: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    method: str = ""
    wall_agreement: float | None = None
    overlap_fraction: float | None = None
    self_similarity: float | None = None
    # the pair's prior (merge.prior: b's frame in a's) and how the result compares with it;
    # ``prior_search``: how the pair method used it (None: it did not)
    prior: PriorCheck | None = None
    prior_search: str | None = None

    def to_json(self) -> dict:
        t = self.transform
        prior = None
        if self.prior is not None:
            prior = {**self.prior.to_json(), "search": self.prior_search}
        return {
            "a": self.a,
            "b": self.b,
            "matches": int(self.matches),
            "inliers": int(self.inliers),
            "acceptance_index": _opt(self.acceptance_index),
            "confidence": float(self.confidence),
            "accepted": bool(self.accepted),
            "seconds": float(self.seconds),
            "reason": self.reason,
            "method": self.method,
            "wall_agreement": _opt(self.wall_agreement),
            "overlap_fraction": _opt(self.overlap_fraction),
            "self_similarity": _opt(self.self_similarity),
            "transform": None if t is None else t.as_dict(),
            "keypoints_a": int(self.keypoints_a),
            "keypoints_b": int(self.keypoints_b),
            "t_detection": float(self.t_detection),
            "t_description": float(self.t_description),
            "t_matching": float(self.t_matching),
            "t_estimation": float(self.t_estimation),
            "prior": prior,
        }


@dataclass
class MapPlacement:
    """Where one input map sits in the global frame (``transform``: map frame -> global frame),
    or why it could not be merged."""

    name: str
    file: str | None
    merged: bool
    transform: Similarity2D | None
    reason: str | None = None
    prior: PriorCheck | None = None  # the map's prior against its placement (None: no prior)

    def to_json(self) -> dict:
        t = self.transform if self.merged and self.transform is not None else None
        return {
            "name": self.name,
            "file": self.file,
            "merged": bool(self.merged),
            "x": None if t is None else float(t.x),
            "y": None if t is None else float(t.y),
            "theta": None if t is None else float(t.theta),
            "scale": None if t is None else float(t.scale),
            "reason": self.reason,
            "prior": {"given": False} if self.prior is None else self.prior.to_json(),
        }


@dataclass
class MergeResult:
    """All maps placed in the reference (first map's) frame, the pair results behind the
    placements, the fused global map and the priors the merge was given (merge.prior)."""

    reference: str
    maps: list[MapPlacement]
    pairs: list[PairResult]
    global_map: OccupancyMap | None
    priors: dict = field(default_factory=dict)  # name -> merge.prior.MapPrior, as given

    def placement(self, name: str) -> MapPlacement:
        return next(m for m in self.maps if m.name == name)

    @property
    def merged(self) -> list[str]:
        return [m.name for m in self.maps if m.merged]

    @property
    def unmerged(self) -> list[str]:
        return [m.name for m in self.maps if not m.merged]

    def to_json(self) -> dict:
        """The ``merge.json`` contract of issue 4."""
        return {
            "reference": self.reference,
            "maps": [m.to_json() for m in self.maps],
            "pairs": [p.to_json() for p in self.pairs],
            "priors": {name: p.as_dict() for name, p in self.priors.items()},
        }
