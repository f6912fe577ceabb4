"""The scenario file: its schema, validation with "did you mean", and loading.

A scenario is YAML; every key is checked, and an unknown key is reported with the closest known
one (ir-sim's habit). Units: metres, radians, seconds; r in cells/m and T in Hz as the papers.
"""

from __future__ import annotations

import difflib
import math
import re
import typing
from collections.abc import Mapping
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    field_validator,
    model_validator,
)

from fleetslam.merge.methods import options_of, pair_method_kind
from fleetslam.merge.options import TOPOLOGIES, MergeOptions, RematchRule
from fleetslam.sim.floorplans import FLOORPLANS
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.occupancy_map import check_grid_size
from fleetslam.slam.registry import one_of
from fleetslam.slam.watchdog import DEFAULT_TIMEOUT_S

# Upper bounds where an unbounded value means an endless or impossible run
MAX_DURATION = 36_000.0  # simulated s (ten hours)
MAX_SPEED = 10.0  # m/s: a 1/10-scale car
MAX_RANGE = 100.0  # m
MAX_BEAMS = 20_000  # per turn (an A2M12 gives 3,200 at 5 Hz)
MAX_ROBOTS = 100
MAX_POINTS = 100_000  # route points, teleop entries, wall segments
NAME_PATTERN = re.compile(r"[A-Za-z0-9_-]{1,64}")

Seconds = Annotated[float, Field(ge=0, le=MAX_DURATION)]
Speed = Annotated[float, Field(gt=0, le=MAX_SPEED)]


def file_name(value: str, what: str) -> str:
    """A name that becomes part of file names: 1-64 letters, digits, '_' or '-'."""
    if not NAME_PATTERN.fullmatch(value):
        raise ValueError(
            f"{what} {value!r} is not allowed: use 1-64 letters, digits, '_' or '-' "
            "(it becomes a file name)"
        )
    return value


def as_value_error(check, *args):
    """``check(*args)``, its FleetslamError turned into the ValueError pydantic reports."""
    try:
        return check(*args)
    except FleetslamError as e:
        raise ValueError(str(e)) from None


def takes_number(annotation) -> bool:
    """Whether a field of type ``annotation`` holds numbers (int or float, alone or inside a
    union, tuple, list or Annotated) and never a boolean."""

    def numeric(a) -> bool:
        return a in (int, float) or any(numeric(b) for b in typing.get_args(a))

    def boolean(a) -> bool:
        return a is bool or any(boolean(b) for b in typing.get_args(a))

    return numeric(annotation) and not boolean(annotation)


def bool_in(value) -> bool | None:
    """The first boolean in ``value`` (itself, or a member of its lists and tuples), or None."""
    if isinstance(value, bool):
        return value
    if isinstance(value, list | tuple):
        return next((b for b in map(bool_in, value) if b is not None), None)
    return None


def non_finite_in(value) -> float | None:
    """The first NaN or infinite float in ``value`` (itself, or inside its lists, tuples and
    mappings), or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else value
    members = value.values() if isinstance(value, Mapping) else value
    if isinstance(value, Mapping | list | tuple):
        return next((x for x in map(non_finite_in, members) if x is not None), None)
    return None


class Strict(BaseModel):
    # every float in a scenario is finite: NaN and infinity are refused with the field's name
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def no_bool_as_number(cls, value, info):
        # pydantic reads true as 1 for an int or float field (and YAML reads yes as true)
        field = cls.model_fields.get(info.field_name)
        if field is not None and takes_number(field.annotation):
            found = bool_in(value)
            if found is not None:
                raise ValueError(f"give a number, not {str(found).lower()}")
        return value


class WorldSpec(Strict):
    """Exactly one of: a built-in floor plan, wall segments, or a map_server map."""

    floorplan: str | None = None
    walls: list[tuple[float, float, float, float]] | None = Field(None, max_length=MAX_POINTS)
    map: str | None = None

    @model_validator(mode="after")
    def one_source(self):
        given = [k for k in ("floorplan", "walls", "map") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("world needs exactly one of floorplan, walls or map")
        return self

    @field_validator("floorplan")
    @classmethod
    def known_floorplan(cls, v):
        return None if v is None else as_value_error(one_of, v, FLOORPLANS, "floor plan")


class LidarSpec(Strict):
    """The RPLIDAR-A2: rate Hz, beams per turn (default samples_per_second / rate)."""

    rate: float = Field(10.0, ge=5.0, le=15.0)
    beams: int | None = Field(None, gt=0, le=MAX_BEAMS)
    samples_per_second: float = Field(8000.0, gt=0, le=MAX_BEAMS * 15.0)
    min_range: float = Field(0.15, ge=0, le=MAX_RANGE)
    max_range: float = Field(12.0, gt=0, le=MAX_RANGE)
    range_noise: float = Field(0.01, ge=0, le=1.0)  # a fraction of the range
    dropout: float = Field(0.0, ge=0, le=1)
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    motion_distortion: bool = False

    @model_validator(mode="after")
    def ranges_ordered(self):
        if not self.min_range < self.max_range:
            raise ValueError(
                f"lidar: min_range ({self.min_range} m) must be below max_range "
                f"({self.max_range} m)"
            )
        if self.beams is None and self.samples_per_second / self.rate > MAX_BEAMS:
            raise ValueError(f"lidar: samples_per_second / rate gives more than {MAX_BEAMS} beams")
        if max(abs(self.mount[0]), abs(self.mount[1])) > 1.0:
            raise ValueError("lidar.mount: x and y are offsets on the car, within 1 m")
        return self


class SlamSpec(Strict):
    """Per-robot SLAM: the method (the built-in ``grid``, a registered or entry-point name, or
    ``package.module:Class``), its grid resolution r (cells/m), scan rate T (Hz) and options,
    checked against the method's signature when the scenario loads."""

    method: str = "grid"
    r: float = Field(20.0, ge=1.0, le=100.0)
    T: float = Field(2.5, ge=0.01, le=100.0)
    options: dict = Field(default_factory=dict)
    # s a call of a plug-in may take (slam.watchdog); then the run ends with exit 4
    timeout_s: float = Field(DEFAULT_TIMEOUT_S, gt=0, le=MAX_DURATION)

    @model_validator(mode="after")
    def known_method(self):
        from fleetslam.slam.methods import (  # the SLAM code only when used
            SLAM_METHODS,
            check_options,
        )

        method = as_value_error(SLAM_METHODS.lookup, self.method)
        as_value_error(
            check_option_values, method.options, self.options, self.method, method.cls.__init__
        )
        as_value_error(check_options, method, self.method, self.options)
        return self


class CarSpec(Strict):
    """QCar limits and odometry noise overrides (defaults are the QCar's)."""

    max_speed: Speed | None = None
    slip_noise: float | None = Field(None, ge=0, le=1.0)  # fraction of wheel travel
    gyro_noise: float | None = Field(None, ge=0, le=1.0)  # rad/s
    gyro_bias: float | None = Field(None, ge=-1.0, le=1.0)  # rad/s


class BurstSpec(Strict):
    """Lidar dropout bursts: the scanner returns nothing for ``duration`` s every ``every`` s."""

    every: float = Field(gt=0, le=MAX_DURATION)
    duration: float = Field(gt=0, le=MAX_DURATION)
    first: Seconds = 0.0


class KidnapSpec(Strict):
    """At ``at`` s the car is carried to ``to`` (x, y, yaw, world); its odometry does not know."""

    at: Seconds
    to: tuple[float, float, float]


class FaultSpec(Strict):
    """Faults and bad conditions of one car (all off by default)."""

    dropout_bursts: BurstSpec | None = None
    link_lost_at: Seconds | None = None  # s: its map stops reaching the merger
    map_delay: Seconds = 0.0  # s: its map updates reach the merger this late
    kidnap: KidnapSpec | None = None


class Placed(Strict):
    """What a robot and a searcher are first given: a ``name`` (part of file names) and a
    ``start`` pose (x, y in metres, yaw in radians, world frame). Their other shared fields
    (speed, lidar, car) stay in each model, where they sit in the order of its keys (inherited
    fields would come first, and the order shows in the resolved scenario.yaml and in errors)."""

    name_is: ClassVar[str] = "name"  # what the name-error message calls the name

    name: str
    start: tuple[float, float, float]

    @field_validator("name")
    @classmethod
    def plain_name(cls, v):
        return file_name(v, cls.name_is)


class RobotSpec(Placed):
    name_is: ClassVar[str] = "robot name"

    # waypoints (world frame, m), or "explore": frontier exploration (scenarios/exploration.py)
    route: list[tuple[float, float]] | Literal["explore"] | None = Field(
        None, min_length=1, max_length=MAX_POINTS
    )
    loop_route: bool = False
    teleop: list[tuple[float, float, float]] | None = Field(
        None, min_length=1, max_length=MAX_POINTS
    )
    speed: Speed = 0.8
    lidar: LidarSpec = LidarSpec()
    slam: SlamSpec | None = Field(default_factory=SlamSpec)
    car: CarSpec = CarSpec()
    join_at: Seconds = 0.0  # s: parked and silent until then (a late joiner)
    faults: FaultSpec = FaultSpec()

    @field_validator("route", mode="before")
    @classmethod
    def waypoints_or_explore(cls, v):
        # one clear line instead of pydantic's error per member of the union
        if v is not None and v != "explore" and not isinstance(v, list | tuple):
            raise ValueError(f"give a list of [x, y] waypoints or 'explore', got {v!r:.40}")
        return v

    @property
    def explores(self) -> bool:
        """Whether the car explores (``route: explore``) rather than driving waypoints."""
        return self.route == "explore"

    @model_validator(mode="after")
    def one_driver(self):
        if self.explores and self.slam is None:
            raise ValueError(f"robot {self.name}: route: explore needs its SLAM (slam: null)")
        if self.explores and self.loop_route:
            raise ValueError(f"robot {self.name}: route: explore does not loop (loop_route)")
        if self.route is not None and self.teleop is not None:
            raise ValueError(f"robot {self.name}: give a route or a teleop timeline, not both")
        for t, speed, steering in self.teleop or ():
            if not (0 <= t <= MAX_DURATION and abs(speed) <= MAX_SPEED and abs(steering) <= 3.2):
                raise ValueError(
                    f"robot {self.name}: teleop entries are [t (0..{MAX_DURATION:.0f} s), "
                    f"speed (|v| <= {MAX_SPEED} m/s), steering (rad)], got {[t, speed, steering]}"
                )
        return self


class MergePriorSpec(Strict):
    """Starting poses as a merge prior (issue 14): the run gives the merger each car's true
    start pose relative to the reference car's, perturbed by Gaussian noise of ``sigma_xy``
    metres per axis and ``sigma_theta_deg`` degrees (seeded by the scenario seed), as an
    operator's rough estimate with those 1-sigma uncertainties (merge.prior.MapPrior)."""

    sigma_xy: float = Field(0.5, gt=0, le=100.0)  # m
    sigma_theta_deg: float = Field(10.0, gt=0, le=180.0)  # degrees


class MergeSpec(Strict):
    """The central merger (merge.pipeline.MergeOptions): every ``every`` simulated seconds it
    registers the cars' maps pairwise with the pair ``method`` (a registered name,
    merge.methods) and places them along the ``topology`` (star, graph, or auto: the graph for
    three maps or more) into a global map of ``resolution`` m/cell (default: the finest map's).
    ``detector``, ``descriptor``, ``estimator`` and ``model`` are options of the feature
    method, ``options`` any further options of the pair method (merge.feature.FeatureOptions,
    merge.histogram.HistogramOptions, ...): an option the method does not take is refused
    with "did you mean". ``method: graph`` is read as the deprecated spelling of
    ``method: feature, topology: graph``. ``prior``: the cars' start poses, with noise, as a
    merge prior (``MergePriorSpec``; none by default). ``partners``: a map not linked to the
    others is matched again with at most this many maps per merge (merge.options.RematchRule;
    null: with all of them)."""

    method: str = "feature"
    topology: str = "auto"
    every: float = Field(10.0, ge=0.5, le=MAX_DURATION)
    detector: str | None = None
    descriptor: str | None = None
    estimator: str | None = None
    model: str | None = None
    options: dict[str, Any] = Field(default_factory=dict)
    resolution: float | None = Field(None, ge=0.005, le=5.0)  # m/cell of the global map
    incremental: bool = True  # keep the merger's caches across merges (false: merge from scratch)
    prior: MergePriorSpec | None = None  # noisy true start poses as a merge prior (issue 14)
    partners: int | None = Field(RematchRule().partners, ge=1, le=10_000)
    # s a call of a merge plug-in may take (slam.watchdog); then the run ends with exit 4
    timeout_s: float = Field(DEFAULT_TIMEOUT_S, gt=0, le=MAX_DURATION)

    @model_validator(mode="before")
    @classmethod
    def graph_is_a_topology(cls, raw):
        # before issue 11 the matching graph was a third "method"; old files keep loading
        if isinstance(raw, dict) and raw.get("method") == "graph":
            if raw.get("topology", "graph") != "graph":
                raise ValueError(
                    "method: graph means topology: graph; give method: feature with a topology"
                )
            raw = {**raw, "method": "feature", "topology": "graph"}
        return raw

    @field_validator("method")
    @classmethod
    def known_method(cls, v):
        as_value_error(pair_method_kind, v)
        return v

    @field_validator("topology")
    @classmethod
    def known_topology(cls, v):
        return as_value_error(one_of, v, TOPOLOGIES, "topology")

    @model_validator(mode="after")
    def options_taken(self):
        as_value_error(self.merge_options)
        return self

    def merge_options(self) -> MergeOptions:
        """The checked options of the merger (FleetslamError for an option the method does
        not take, or a value of the wrong type)."""
        named = dict(
            detector=self.detector,
            descriptor=self.descriptor,
            estimator=self.estimator,
            model=self.model,
        )
        given = {k: v for k, v in named.items() if v is not None} | self.options
        options = merge_settings(self.method, self.topology, self.resolution, given)
        return replace(options, rematch=RematchRule(partners=self.partners))


class PlanSpec(Strict):
    """A plan for car ``robot`` to ``goal`` (x, y[, yaw], world frame: metres, radians) from
    where the car is, by OMPL ``planner`` in state ``space`` (registered names, planning/)
    for a disk of ``radius`` m within ``time`` s, driven at ``speed`` m/s."""

    robot: str
    goal: tuple[float, float] | tuple[float, float, float]
    planner: str = "rrt"
    space: str = "r2"
    radius: float = Field(0.3, gt=0, le=5.0)
    time: float = Field(1.0, gt=0, le=600.0)
    speed: Speed = 0.6
    after: Seconds | None = None  # s; default: once the car's own route is done

    @model_validator(mode="after")
    def planner_fits_space(self):
        # imported here: planning brings OMPL and scipy, which `fleetslam --help` need not load
        from fleetslam.planning.plan import check_planner_space

        as_value_error(check_planner_space, self.planner, self.space)
        return self


class ExploreSpec(Strict):
    """Exploration (cars with ``route: explore``): the run ends once the global map marks free
    ``until_coverage`` of the free space reachable from the starts (None: the full duration)."""

    until_coverage: float | None = Field(None, gt=0, le=1)


def repeated(names) -> list[str]:
    """The names that occur more than once, sorted."""
    names = list(names)
    return sorted({n for n in names if names.count(n) > 1})


class SearcherSpec(Placed):
    """A searcher of the target search: a QCar with its own lidar and no SLAM; the central
    localization service places it on the global map (merge.localization)."""

    name_is: ClassVar[str] = "searcher name"

    speed: Speed = 0.8
    lidar: LidarSpec = LidarSpec()
    car: CarSpec = CarSpec()


class SearchSpec(Strict):
    """The target search (image-stitching paper 4.2, scenarios/search.py): a target at
    ``target`` (x, y, world frame, m) that a searcher finds within ``detect_range`` m in line of
    sight; the searchers switch on at ``after`` s (None: once the mapping cars' global map
    covers 90 % of the reachable free space or stops growing) and search with ``algorithm``
    (pso: the improved particle swarm, random: the baseline); ``stop_when_found`` ends the
    run then."""

    target: tuple[float, float]
    detect_range: float = Field(1.5, gt=0, le=MAX_RANGE)
    after: Seconds | None = None
    algorithm: str = "pso"
    robots: list[SearcherSpec] = Field(min_length=1, max_length=MAX_ROBOTS)
    stop_when_found: bool = True

    @field_validator("algorithm")
    @classmethod
    def known_algorithm(cls, v):
        from fleetslam.planning.pso import SEARCHES  # planning loads OMPL: only when used

        return as_value_error(one_of, v, SEARCHES, "search algorithm")

    @model_validator(mode="after")
    def unique_names(self):
        if dup := repeated(r.name for r in self.robots):
            raise ValueError(f"search.robots: names must be unique: {dup}")
        return self


class Scenario(Strict):
    name: str
    seed: int = Field(0, ge=0, le=2**32 - 1)
    duration: float = Field(gt=0, le=MAX_DURATION)
    dt: float = Field(0.01, ge=0.001, le=0.05)
    world: WorldSpec
    robots: list[RobotSpec] = Field(min_length=1, max_length=MAX_ROBOTS)
    merge: MergeSpec | None = None
    plan: PlanSpec | None = None
    explore: ExploreSpec | None = None
    search: SearchSpec | None = None

    @field_validator("name")
    @classmethod
    def plain_name(cls, v):
        return file_name(v, "scenario name")

    @model_validator(mode="after")
    def names_consistent(self):
        names = [r.name for r in self.robots]
        if dup := repeated(names):
            raise ValueError(f"robot names must be unique: {dup}")
        if self.plan is not None and self.plan.robot not in names:
            raise ValueError(f"plan.robot '{self.plan.robot}' is not one of the robots {names}")
        explorers = [r.name for r in self.robots if r.explores]
        if self.plan is not None and self.plan.robot in explorers:
            raise ValueError(f"plan.robot '{self.plan.robot}' explores (route: explore)")
        if self.explore is not None and not explorers:
            raise ValueError("explore is given, but no robot has route: explore")
        return self

    @model_validator(mode="after")
    def search_before_the_end(self):
        after = self.search.after if self.search is not None else None
        if after is not None and after >= self.duration:
            raise ValueError(
                f"search.after ({after:g} s) is not before the end of the run (duration "
                f"{self.duration:g} s): give a smaller search.after or a longer duration"
            )
        return self

    @model_validator(mode="after")
    def searchers_apart(self):
        clash = sorted({r.name for r in self.robots} & {r.name for r in self.search.robots}
                       if self.search else set())  # fmt: skip
        if clash:
            raise ValueError(f"search.robots: {clash} are mapping robots' names; rename them")
        return self


def merge_settings(
    method: str, topology: str, resolution: float | None, given: Mapping[str, Any]
) -> MergeOptions:
    """MergeOptions for pair ``method`` along ``topology`` with the pair method's options
    ``given`` by name (a scenario's merge entry, ``fleetslam merge --option``): each name must
    be an option of the method ("did you mean" otherwise) and each value of its field's type
    (numbers given as text are read as numbers). Raises FleetslamError."""
    kind = pair_method_kind(method)
    options_of(kind.options, None, given, method)  # unknown names first, with "did you mean"
    check_option_values(kind.options, given, method)
    pair = None
    if kind.options is not None:
        try:
            pair = TypeAdapter(kind.options).validate_python(dict(given))
        except ValidationError as e:
            err = e.errors()[0]
            where = ".".join(str(p) for p in err["loc"])
            raise FleetslamError(
                f"{method} method option {where}: {err['msg']} (got {err.get('input')!r:.60})"
            ) from None
    return MergeOptions(method, pair, topology, resolution=resolution)


def type_hints(obj) -> dict[str, Any]:
    """The resolved annotations of a class or function; {} for None or annotations that do
    not resolve (a plug-in's)."""
    try:
        return typing.get_type_hints(obj) if obj is not None else {}
    except Exception:
        return {}


def check_option_values(
    options: type | None, given: Mapping[str, Any], method: str, signature=None
) -> None:
    """Refuse in the options ``given`` by name to a method (``options`` its dataclass, None:
    it has none) a NaN or infinite number anywhere, and a boolean for a field typed as a number
    in the dataclass or in the annotations of ``signature`` (the constructor a dataclass made
    from a signature came from; a dataclass would take true as 1). Raises FleetslamError
    "<method> method option <name>: give a finite number, got nan"."""
    declared = {k: v for k, v in type_hints(options).items() if v is not object}
    types = type_hints(signature) | declared
    for name, value in given.items():
        bad = non_finite_in(value)
        if bad is not None:
            raise FleetslamError(f"{method} method option {name}: give a finite number, got {bad}")
        found = bool_in(value) if takes_number(types.get(name)) else None
        if found is not None:
            raise FleetslamError(
                f"{method} method option {name}: give a number, not {str(found).lower()}"
            )


def key_values(items: list[str]) -> dict:
    """``--option KEY=VALUE`` items as a dict, each VALUE read as YAML (0.8 a number, true a
    boolean, [0.1, 0.2] a list, text a string); FleetslamError for an item without "="."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise FleetslamError(f"--option takes KEY=VALUE, e.g. ratio=0.8; got {item!r}")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            out[key.strip()] = value  # not YAML: the text itself, the type check decides
    return out


def check_against_world(
    scenario: Scenario, bounds: tuple[float, float, float, float], walls=None
) -> None:
    """Cross-field checks that need the world's extent (xmin, xmax, ymin, ymax), metres: route
    points, plan goals and kidnap targets lie inside it, and no grid (a car's map at its r, the
    global map, the ground-truth raster) would exceed the size limit; with the world's
    ``walls`` (N, 4) m, the search target lies in free space (``check_target``). Raises
    FleetslamError."""
    xmin, xmax, ymin, ymax = bounds

    def inside(point, what: str) -> None:
        x, y = point[0], point[1]
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            raise FleetslamError(
                f"{what} ({x:g}, {y:g}) is outside the world "
                f"(x {xmin:g}..{xmax:g}, y {ymin:g}..{ymax:g} m)"
            )

    width, height = xmax - xmin, ymax - ymin
    reach = max((r.lidar.max_range for r in scenario.robots), default=0.0)
    for i, robot in enumerate(scenario.robots):
        for j, point in enumerate(robot.route if isinstance(robot.route, list) else ()):
            inside(point, f"robots.{i}.route.{j}")
        if robot.faults.kidnap is not None:
            inside(robot.faults.kidnap.to, f"robots.{i}.faults.kidnap.to")
        if robot.slam is not None:
            # a car's map grows over what it sees: the world plus a lidar range around it
            side = (max(width, height) + 2 * reach) * robot.slam.r
            check_grid_size(side, side, f"robots.{i}.slam.r = {robot.slam.r:g}")
    if scenario.plan is not None:
        inside(scenario.plan.goal, "plan.goal")
    if scenario.search is not None:
        inside(scenario.search.target, "search.target")
        if walls is not None:
            check_target(scenario, walls)
    if scenario.merge is not None and scenario.merge.resolution is not None:
        cells = (max(width, height) + 2 * reach) / scenario.merge.resolution
        check_grid_size(cells, cells, f"merge.resolution = {scenario.merge.resolution:g}")


TARGET_CLEARANCE = 0.1  # m: a search target at least this far from every wall
TARGET_RASTER = 0.05  # m per cell of the ground-truth raster its free space is checked on


def check_target(scenario: Scenario, walls) -> None:
    """The search target of ``scenario`` in free space: at least TARGET_CLEARANCE m from
    every wall segment (``walls`` (N, 4), metres; not on a wall or its corner) and in the free
    space reachable from the cars' and searchers' starts on the ground-truth raster (not inside
    a thick wall, outside the building or in a closed room). Raises FleetslamError."""
    import numpy as np

    from fleetslam.sim.occupancy import free_space_from_seeds, rasterize

    x, y = scenario.search.target
    where = f"search.target ({x:g}, {y:g})"
    walls = np.asarray(walls, float).reshape(-1, 4)
    a, b = walls[:, :2], walls[:, 2:]
    ab, ap = b - a, np.array([x, y]) - a
    length2 = np.maximum((ab**2).sum(1), 1e-18)
    u = np.clip((ap * ab).sum(1) / length2, 0.0, 1.0)
    gap = float(np.hypot(*(ap - u[:, None] * ab).T).min()) if len(walls) else np.inf
    if gap < TARGET_CLEARANCE:
        raise FleetslamError(
            f"{where} is {gap:.2f} m from a wall: move it at least {TARGET_CLEARANCE:g} m "
            "into free space"
        )
    occupied, origin = rasterize(walls, TARGET_RASTER)
    starts = [r.start[:2] for r in [*scenario.robots, *scenario.search.robots]]
    free = free_space_from_seeds(occupied, TARGET_RASTER, origin, starts)
    row = occupied.shape[0] - 1 - int((y - origin[1]) // TARGET_RASTER)
    col = int((x - origin[0]) // TARGET_RASTER)
    if not (0 <= row < free.shape[0] and 0 <= col < free.shape[1] and free[row, col]):
        raise FleetslamError(
            f"{where} is not in the free space the cars can reach from their starts (inside "
            "a wall, outside the building or in a closed room): move it into a room they reach"
        )


DEFAULT_SCENARIO = "office_3qcars"


def builtin_scenarios() -> dict[str, Path]:
    """Built-in scenario names and their files (shipped with the package)."""
    folder = resources.files("fleetslam.scenarios") / "builtin"
    return {Path(str(p)).stem: Path(str(p)) for p in folder.iterdir() if p.name.endswith(".yaml")}


def resolve_scenario_path(name_or_path: str | None) -> Path:
    """A path to a scenario file, or a built-in name; None is the default scenario."""
    if name_or_path is None:
        name_or_path = DEFAULT_SCENARIO
    path = Path(name_or_path)
    if path.is_file():
        return path
    builtins = builtin_scenarios()
    if name_or_path in builtins:
        return builtins[name_or_path]
    close = difflib.get_close_matches(str(name_or_path), builtins, n=1)
    hint = (
        f"; did you mean '{close[0]}'?" if close else f"; built-in: {', '.join(sorted(builtins))}"
    )
    raise FleetslamError(
        f"scenario not found: {name_or_path} (neither a file nor a built-in){hint}"
    )


def load_scenario(name_or_path: str | None = None, **overrides) -> tuple[Scenario, Path]:
    """Read and validate a scenario (file path or built-in name); ``overrides`` replace top-level
    keys (seed, duration). Returns the scenario and its file. Raises FleetslamError."""
    from fleetslam.slam.inputs import read_yaml_mapping

    path = resolve_scenario_path(name_or_path)
    raw = read_yaml_mapping(path, "scenario", "name, duration, world, robots, ...")
    raw.update({k: v for k, v in overrides.items() if v is not None})
    return parse_scenario(raw, source=str(path)), path


def parse_scenario(raw: dict, source: str = "scenario") -> Scenario:
    """Validate a scenario mapping; the first problem becomes a one-line FleetslamError."""
    try:
        return Scenario.model_validate(raw)
    except ValidationError as e:
        # an unknown key usually explains a "missing" one (a typo), so report it first
        errors = sorted(e.errors(), key=lambda err: err["type"] != "extra_forbidden")
        raise FleetslamError(f"{source}: {describe_error(errors[0], raw)}") from None


def describe_error(err: dict, raw: dict) -> str:
    """One line for a pydantic error, with "did you mean" for unknown keys."""
    # union members name themselves in the path (route: "list[tuple[float, float]]")
    skip = ("function-", "tagged-", "list[")
    loc = [str(p) for p in err["loc"] if not str(p).startswith(skip)]
    where = ".".join(loc) or "scenario"
    if err["type"] == "extra_forbidden":
        key = loc[-1]
        model = _model_at(Scenario, err["loc"][:-1], raw)
        known = list(model.model_fields) if model else []
        lower = {k.lower(): k for k in known}
        close = difflib.get_close_matches(key.lower(), lower, n=1)
        hint = f"; did you mean '{lower[close[0]]}'?" if close else f"; known: {', '.join(known)}"
        return f"unknown key '{where}'{hint}"
    if err["type"] == "missing":
        return f"missing key '{where}'"
    msg = err["msg"].removeprefix("Value error, ")
    given = err.get("input")
    if err["type"] != "value_error" and isinstance(given, (int, float, str)):
        msg += f" (got {repr(given)[:60]})"
    return f"{where}: {msg}" if loc else msg


def _model_at(model, loc, raw):
    """The pydantic model class at a location path, for listing its known keys."""
    for part in loc:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return None
        ann = field.annotation
        args = getattr(ann, "__args__", ()) or (ann,)
        inner = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
        if not inner:
            nested = [getattr(a, "__args__", ()) for a in args]
            inner = [
                b for n in nested for b in n if isinstance(b, type) and issubclass(b, BaseModel)
            ]
        if not inner:
            return None
        model = inner[0]
    return model
