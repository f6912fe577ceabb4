"""Known or approximate starting poses as a merge prior (issue 14).

A ``MapPrior`` is the pose (x, y, theta) of a map's frame in the reference map's frame with its
1-sigma uncertainty (``sigma_xy`` per axis, isotropic; ``sigma_theta``): where an operator says
a robot started. The reference map's prior, if it has one, defines the frame the priors are
given in; without one the priors are given in the reference map's frame itself.

A prior narrows the search (merge.feature: tentative correspondences gated by the prior's
prediction, a windowed dense search), never the verification: a transform is accepted only
by the same verification as without a prior, a map nothing verifies is not placed at its prior,
and a verified transform that disagrees with the prior wins, with the prior reported refused
(``PriorCheck``). Priors in a file: ``read_priors`` (PRIORS.yaml).

The agreement test is a Mahalanobis distance over (x, y, theta) with independent errors; one
gate, ``PRIOR_SIGMAS`` = 4, is used for the agreement, the correspondence gate and the dense
window: a correct prior's errors fall outside it with a probability of about 0.1 % (chi-square
with 3 degrees of freedom at 16: 0.0011; 2 degrees: 0.0003).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fleetslam.merge.result import MapPlacement, PairResult, PriorCheck, Similarity2D
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.inputs import number, read_yaml_mapping
from fleetslam.slam.registry import did_you_mean
from fleetslam.slam.se2 import wrap_angle

PRIOR_SIGMAS = 4.0  # the gate, in sigmas, of agreement, correspondences and dense window
MAX_OFFSET = 1.0e5  # metres: a prior farther than 100 km is a typo, not a building
MAX_SIGMA_XY = 1.0e4  # metres
MAX_THETA = 4 * math.pi  # radians either way (two turns: 720 degrees)
MAX_SIGMA_THETA = math.pi  # radians: beyond half a turn a prior says nothing of the heading
PRIOR_KEYS = "x, y, theta (or theta_deg), sigma_xy, sigma_theta (or sigma_theta_deg)"


@dataclass(frozen=True)
class MapPrior:
    """The pose of a map's frame in the reference map's frame (x, y metres, theta radians) and
    its 1-sigma uncertainty: ``sigma_xy`` metres per axis, ``sigma_theta`` radians. Zero
    sigmas mean exact (the implicit prior of a reference map without one)."""

    x: float
    y: float
    theta: float
    sigma_xy: float
    sigma_theta: float

    def transform(self) -> Similarity2D:
        """The prior as a transform map frame -> reference frame (scale 1)."""
        return Similarity2D(self.x, self.y, self.theta, 1.0)

    def as_dict(self) -> dict:
        """Plain floats for JSON (metres, radians)."""
        return {k: float(getattr(self, k)) for k in ("x", "y", "theta", "sigma_xy", "sigma_theta")}


EXACT = MapPrior(0.0, 0.0, 0.0, 0.0, 0.0)  # the reference's own frame, when it has no prior


def _angle(raw: dict, rad: str, deg: str, where: str, low: float, high: float, low_open: bool):
    """The angle under exactly one of the keys ``rad`` (radians) and ``deg`` (degrees), checked
    within [low, high] radians (``low_open``: (low, high]), in radians."""
    if rad in raw and deg in raw:
        raise FleetslamError(f"{where}: give {rad} (radians) or {deg} (degrees), not both")
    if rad not in raw and deg not in raw:
        raise FleetslamError(f"{where}: missing {rad} (radians) or {deg} (degrees)")
    if rad in raw:
        return number(raw[rad], f"{where}: {rad}", low, high, low_open, " rad")
    d = math.degrees(1.0)
    return math.radians(number(raw[deg], f"{where}: {deg}", low * d, high * d, low_open, " deg"))


def prior_from_mapping(raw: object, where: str) -> MapPrior:
    """A checked MapPrior from ``raw`` = {x, y, theta | theta_deg, sigma_xy, sigma_theta |
    sigma_theta_deg} (metres, radians or degrees); ``where`` names the file and map in the
    one-line FleetslamError for a missing, unknown or doubled key and for a number that is not
    finite, out of bounds or a non-positive sigma."""
    if not isinstance(raw, dict):
        raise FleetslamError(f"{where}: give a mapping of {PRIOR_KEYS}, not {raw!r:.40}")
    known = ("x", "y", "theta", "theta_deg", "sigma_xy", "sigma_theta", "sigma_theta_deg")
    for key in raw:
        if key not in known:
            hint = did_you_mean(key, known)
            raise FleetslamError(f"{where}: unknown key {key!r:.40} ({hint}keys: {PRIOR_KEYS})")
    for key in ("x", "y", "sigma_xy"):
        if key not in raw:
            raise FleetslamError(f"{where}: missing {key} (keys: {PRIOR_KEYS})")
    x = number(raw["x"], f"{where}: x", -MAX_OFFSET, MAX_OFFSET, unit=" m")
    y = number(raw["y"], f"{where}: y", -MAX_OFFSET, MAX_OFFSET, unit=" m")
    sxy = number(raw["sigma_xy"], f"{where}: sigma_xy", 0, MAX_SIGMA_XY, True, " m")
    theta = _angle(raw, "theta", "theta_deg", where, -MAX_THETA, MAX_THETA, False)
    sth = _angle(raw, "sigma_theta", "sigma_theta_deg", where, 0.0, MAX_SIGMA_THETA, True)
    return MapPrior(x, y, float(wrap_angle(theta)), sxy, sth)


def read_priors(path: str | Path, names: Sequence[str] | None = None) -> dict[str, MapPrior]:
    """The priors in PRIORS.yaml ``path``: a mapping of map name -> {x, y (metres), theta
    (radians) or theta_deg, sigma_xy (metres), sigma_theta (radians) or sigma_theta_deg}, the
    pose of each map's frame in the reference map's frame. With ``names`` (the merge's map
    names, merge.pipeline.map_names), a name that is none of them is refused, listing them.
    One-line FleetslamError naming the file, map and key for anything wrong: an unreadable,
    binary or malformed file, a missing or unknown key, a number that is NaN, infinite, out of
    bounds, or a sigma that is not > 0."""
    raw = read_yaml_mapping(path, "priors file", "map name: {" + PRIOR_KEYS + "}")
    priors = {}
    for name, entry in raw.items():
        if not isinstance(name, (str, int)) or isinstance(name, bool):
            raise FleetslamError(f"{path}: a map name is text, not {name!r:.40}")
        priors[str(name)] = prior_from_mapping(entry, f"{path}: map {name}")
    if not priors:
        raise FleetslamError(f"{path}: no prior in it (give map name: {{{PRIOR_KEYS}}})")
    if names is not None:
        check_prior_names(priors, names, str(path))
    return priors


def check_prior_names(priors: Mapping[str, object], names: Sequence[str], where: str = "") -> None:
    """FleetslamError (listing the known names) when a prior is for a map not among ``names``."""
    at = f"{where}: " if where else ""
    for name in priors:
        if name not in names:
            hint = did_you_mean(name, names)
            raise FleetslamError(
                f"{at}prior for unknown map {name!r:.60} ({hint}the maps: {', '.join(names)})"
            )


def check_priors(priors: Mapping[str, MapPrior] | None, names: Sequence[str]) -> dict:
    """``priors`` (None: none) checked for the maps ``names``: each a MapPrior of finite,
    bounded numbers with positive sigmas, for a known map. Returns a plain dict."""
    if priors is None:
        return {}
    if not isinstance(priors, Mapping):
        raise FleetslamError("priors is a mapping of map name -> merge.prior.MapPrior")
    check_prior_names(priors, names)
    out = {}
    for name, p in priors.items():
        if not isinstance(p, MapPrior):
            raise FleetslamError(f"the prior of map {name} is not a merge.prior.MapPrior")
        # the numbers go through the file reader's checks, so a prior built in code with a NaN
        # or a zero sigma is refused just as one read from a file
        out[name] = prior_from_mapping(p.as_dict(), f"the prior of map {name}")
    return out


def priors_in_frame(priors: Mapping[str, MapPrior], reference: str) -> dict[str, MapPrior]:
    """``priors`` with the reference map's implicit exact prior (its own frame) when it has
    none: then every other prior is given in the reference's frame."""
    return dict(priors) if reference in priors else {reference: EXACT, **priors}


def pair_prior(prior_a: MapPrior, prior_b: MapPrior) -> MapPrior:
    """The prior of map b's frame in map a's frame from the two maps' priors (both in one
    frame): inv(A) * B, sigmas combined to first order. Heading: sqrt(sa^2 + sb^2). Position:
    both position sigmas and a's heading error acting over the lever arm between the two
    frames' origins, sqrt(sxy_a^2 + sxy_b^2 + (|t_b - t_a| sigma_theta_a)^2)."""
    t = prior_a.transform().inverse().compose(prior_b.transform())
    arm = math.hypot(prior_b.x - prior_a.x, prior_b.y - prior_a.y)
    sxy = math.sqrt(prior_a.sigma_xy**2 + prior_b.sigma_xy**2 + (arm * prior_a.sigma_theta) ** 2)
    sth = math.hypot(prior_a.sigma_theta, prior_b.sigma_theta)
    return MapPrior(t.x, t.y, t.theta, sxy, sth)


def prior_distance(transform: Similarity2D, prior: MapPrior) -> tuple[float, float, float]:
    """(offset metres, offset radians, Mahalanobis distance in sigmas) of ``transform`` (map
    frame -> the prior's frame) from ``prior``: the distance over (x, y, theta) with
    independent errors of ``sigma_xy`` per axis and ``sigma_theta``; infinite for any offset
    against a zero sigma."""
    dxy = math.hypot(transform.x - prior.x, transform.y - prior.y)
    dth = abs(float(wrap_angle(transform.theta - prior.theta)))

    def ratio(d: float, sigma: float) -> float:
        return d / sigma if sigma > 0 else (0.0 if d < 1e-9 else math.inf)

    return dxy, dth, math.hypot(ratio(dxy, prior.sigma_xy), ratio(dth, prior.sigma_theta))


def agrees_with(transform: Similarity2D, prior: MapPrior, sigmas: float = PRIOR_SIGMAS) -> bool:
    """Whether ``transform`` is within ``sigmas`` Mahalanobis sigmas of ``prior``."""
    return prior_distance(transform, prior)[2] <= sigmas


def check_against(
    transform: Similarity2D | None, prior: MapPrior, sigmas: float = PRIOR_SIGMAS
) -> PriorCheck:
    """The PriorCheck of a verified ``transform`` (map frame -> the prior's frame; None: nothing
    verified) against ``prior``: agreeing within ``sigmas``, or refused with the reason."""
    if transform is None:
        return PriorCheck(
            None,
            reason="nothing verified, and a map is never placed at its prior alone",
        )
    dxy, dth, d = prior_distance(transform, prior)
    deg = math.degrees(dth)
    if d <= sigmas:
        return PriorCheck(True, dxy, deg, d)
    away = f"{d:.1f}" if math.isfinite(d) else "infinitely many"
    return PriorCheck(
        False,
        dxy,
        deg,
        d if math.isfinite(d) else None,
        f"prior refused: the verified transform is {dxy:.2f} m and {deg:.1f} deg from it "
        f"({away} sigmas, more than {sigmas:g}; sigma_xy {prior.sigma_xy:g} m, "
        f"sigma_theta {math.degrees(prior.sigma_theta):g} deg)",
    )


def gate_correspondences(
    prior: MapPrior, pa: np.ndarray, pb: np.ndarray, slack: float, sigmas: float = PRIOR_SIGMAS
) -> np.ndarray:
    """Which tentative correspondences pa[i] (map a's frame) <-> pb[i] (map b's frame), (N, 2)
    metres, agree with ``prior`` (b's frame in a's): pa[i] within ``sigmas`` sigmas of where
    the prior puts pb[i], the sigma of a point at distance rho from b's origin being
    sqrt(sigma_xy^2 + (rho sigma_theta)^2), plus ``slack`` metres (the inlier threshold).
    Returns a bool mask (N,)."""
    if len(pa) == 0:
        return np.zeros(0, bool)
    predicted = prior.transform().apply(pb)
    rho = np.linalg.norm(pb, axis=1)
    sigma = np.sqrt(prior.sigma_xy**2 + (rho * prior.sigma_theta) ** 2)
    return np.linalg.norm(pa - predicted, axis=1) <= sigmas * sigma + slack


def checked_pair(pair: PairResult, prior: MapPrior | None) -> PairResult:
    """``pair`` with its ``prior`` check (b's frame in a's; None: the pair had no prior, and
    ``pair`` is returned as it is): its transform, if accepted, against the prior."""
    if prior is None:
        return pair
    return replace(pair, prior=check_against(pair.transform if pair.accepted else None, prior))


def pair_priors(
    priors: Mapping[str, MapPrior], reference: str, pairs: Sequence[tuple[str, str]]
) -> dict[tuple[str, str], MapPrior]:
    """The prior of b's frame in a's for each pair (a, b) of ``pairs`` whose two maps have a
    prior (the ``reference`` always has one: its own frame, unless it was given another)."""
    if not priors:
        return {}
    frame = priors_in_frame(priors, reference)
    return {(a, b): pair_prior(frame[a], frame[b]) for a, b in pairs if a in frame and b in frame}


def placement_checks(
    maps: Sequence[MapPlacement],
    frame_of: str,
    priors: Mapping[str, MapPrior],
    reference: str,
) -> list[MapPlacement]:
    """``maps`` with each given prior checked against the map's placement in the global frame,
    the frame of map ``frame_of`` (the requested ``reference``'s, unless the matching graph
    fused another component): agreeing, refused with the reason, or, for a map not placed,
    the reminder that a prior alone never places a map."""
    if not priors:
        return list(maps)
    frame = priors_in_frame(priors, reference)
    out = []
    for m in maps:
        if m.name not in priors:
            out.append(m)
            continue
        if frame_of not in frame:
            check = PriorCheck(None, reason=f"the global frame is {frame_of}'s, which has no prior")
        else:
            verified = m.transform if m.merged else None
            check = check_against(verified, pair_prior(frame[frame_of], frame[m.name]))
        out.append(replace(m, prior=check))
    return out


def takes_prior(fn: Callable) -> bool:
    """Whether the pair method ``fn`` takes a ``prior`` keyword (merge.feature does; plug-ins
    and the other built-ins do not: their results are only checked against the prior)."""
    try:
        return "prior" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
