"""The rerun recording: the one module that owns entity paths and does all logging.

Entity paths (see ../shared/DESIGN.md): ``world/walls``; ``world/<robot>/{pose,scan,trajectory,
odometry,estimate,graph}``; ``maps/<robot>``; ``maps/global``; ``merge/...``; ``plan/...``;
``metrics/<quantity>/<robot>`` for time series. Everything spatial is logged in the world frame
at z = 0 and shown top-down in a 3D view (rerun's 2D views put y down; ours is up).
Time is the ``sim_time`` timeline, in seconds.

The per-turn series (poses, scans, scalars: most of a recording's rows) are held and sent in
batches with ``send_columns``, every BATCH_SECONDS simulated seconds or BATCH_ROWS rows and at
``close``: one ``log`` call costs about 0.15 ms, a row of a batch of 50 about a tenth of it. The
content is the same (entities, ``sim_time`` stamps, values); batched rows lack only rerun's
wall-clock ``log_time`` timeline.

rerun writes the file through a pipe that ``RecordingFile`` copies into it: rerun's own file
sink, on a full disk, logs the error from its thread and then blocks every flush forever, so a
run could neither finish nor know that its recording was cut. Here a failed write is noted
(``Recording.error``, reported by the runner) and rerun's bytes are drained and dropped.
"""

from __future__ import annotations

import os
import select
import threading
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from fleetslam.slam import se2
from fleetslam.slam.occupancy_map import OccupancyMap
from fleetslam.slam.output import OutputError

TIMELINE = "sim_time"
PALETTE = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (23, 190, 207),
    (188, 189, 34),
    (127, 127, 127),
]
CAR_HALF_SIZE = (0.21, 0.095, 0.05)
BATCH_SECONDS = 5.0  # simulated s of per-turn series held at most before they are sent
BATCH_ROWS = 2000  # rows held at most (a scan's row is about 10 kB)
SERIES = (  # the time series of every robot, coloured like the robot
    "speed",
    "odom_error_m",
    "slam_error_m",
    "acceptance_index",
    "merge_rotation_error_deg",
    "merge_translation_error_m",
)


def robot_colour(index: int) -> tuple[int, int, int]:
    """The colour of the index-th robot, the same in every view."""
    return PALETTE[index % len(PALETTE)]


def _xyz(points) -> np.ndarray:
    p = np.asarray(points, np.float32).reshape(-1, 2)
    return np.hstack([p, np.zeros((len(p), 1), np.float32)])


def _occupancy_image(grid: OccupancyMap) -> np.ndarray:
    """uint8 image of a map in nav_msgs values (0 free .. 100 occupied, 255 unknown), first row
    at the map origin: rerun's GridMap, like nav_msgs, starts at the origin while our row 0 is
    the top, hence the flip. One byte a cell keeps map-heavy recordings small."""
    p = np.flipud(grid.probability)
    return np.where(np.isnan(p), 255, np.round(np.nan_to_num(p) * 100)).astype(np.uint8)


def blueprint(robots: list[str]) -> rrb.Blueprint:
    """Default layout, readable without a click: the world top-down with every car, its scan,
    paths and the plan (left); the global map with the cars placed and each car's own map
    (right); time series of errors and acceptance index, and the event log (bottom)."""
    top_down = rrb.EyeControls3D(
        position=(15.0, 10.0, 40.0), look_target=(15.0, 10.0, 0.0), eye_up=(0.0, 1.0, 0.0)
    )
    world = rrb.Spatial3DView(
        name="world",
        origin="/",
        contents=["world/**", "plan/**", "explore/**", "search/**"],
        eye_controls=top_down,
    )
    global_view = rrb.Spatial3DView(
        name="global map (reference car's frame)",
        origin="/",
        contents=["maps/global/**", "merge/**"],
    )
    own_maps = [
        rrb.Spatial3DView(name=f"{r}'s map", origin="/", contents=[f"maps/{r}/**"]) for r in robots
    ]
    errors = rrb.TimeSeriesView(
        name="errors (m, deg)",
        origin="/",
        contents=[
            "metrics/odom_error_m/**",
            "metrics/slam_error_m/**",
            "metrics/merge_rotation_error_deg/**",
            "metrics/merge_translation_error_m/**",
        ],
    )
    acceptance = rrb.TimeSeriesView(name="acceptance index", origin="metrics/acceptance_index")
    speed = rrb.TimeSeriesView(name="speed (m/s)", origin="metrics/speed")
    events = rrb.TextLogView(
        name="events",
        origin="/",
        contents=[
            "events/**",
            "merge/events/**",
            "plan/events/**",
            "explore/events/**",
            "search/events/**",
        ],
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                world,
                rrb.Vertical(global_view, rrb.Horizontal(*own_maps) if own_maps else rrb.Grid()),
                column_shares=[3, 2],
            ),
            rrb.Horizontal(errors, acceptance, speed, events),
            row_shares=[3, 1],
        ),
        collapse_panels=True,
    )


def _nanos(t: float) -> int:
    """Simulated time (s) in integer nanoseconds, rounded as ``rr.set_time`` rounds it."""
    return round(1e9 * float(t))


@dataclass
class HeldRows:
    """Rows of one entity not sent yet: their times (ns) and values, and ``columns(values)``,
    which makes the archetype's columns of them for ``send_columns``."""

    columns: object
    times: list = field(default_factory=list)
    values: list = field(default_factory=list)


F_SETPIPE_SZ = 1031  # linux/fcntl.h: a 1 MB pipe lets the copy take big bites
PIPE_BYTES = 1 << 20
POLL_SECONDS = 0.2


class RecordingFile:
    """A file rerun writes through a pipe (``sink``, a path to give ``RecordingStream.save``)
    while a thread of ours copies the bytes into ``path``. The first write that fails (disk
    full, I/O error) is kept in ``error`` and the rest is drained and dropped, so rerun never
    blocks; ``close()`` (after rerun disconnected) waits for the last bytes."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.error: str | None = None
        try:
            flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC
            self.fd = os.open(self.path, flags, 0o666)
        except OSError as e:
            raise OutputError.of(self.path, e) from None
        self.read_end, self.write_end = os.pipe()
        try:
            import fcntl

            fcntl.fcntl(self.write_end, F_SETPIPE_SZ, PIPE_BYTES)
        except (ImportError, OSError):
            pass  # the default pipe size: slower, the same bytes
        self.closing = False
        self.thread = threading.Thread(target=self._copy, name="recording-file", daemon=True)
        self.thread.start()

    @property
    def sink(self) -> str:
        """The pipe's write end as a path (``/dev/fd/N``) for rerun to open."""
        return f"/dev/fd/{self.write_end}"

    def opened(self) -> None:
        """rerun has opened the sink: close our copy of the write end, so the copy ends when
        rerun closes its own."""
        os.close(self.write_end)
        self.write_end = -1

    def _copy(self) -> None:
        while True:
            ready, _, _ = select.select([self.read_end], [], [], POLL_SECONDS)
            if not ready:
                if self.closing:  # rerun is done; a forked child may hold a copy of the pipe
                    break
                continue
            data = os.read(self.read_end, PIPE_BYTES)
            if not data:
                break
            if self.error is None:
                self._write(memoryview(data))

    def _write(self, data: memoryview) -> None:
        try:
            while data:
                data = data[os.write(self.fd, data) :]
        except OSError as e:
            self.error = f"cannot write {self.path} ({e.strerror or e})"

    def close(self) -> None:
        """Copy the last bytes and close the file; safe to call twice."""
        if self.write_end >= 0:
            os.close(self.write_end)
            self.write_end = -1
        self.closing = True
        self.thread.join()
        if self.fd >= 0:
            os.close(self.fd)
            os.close(self.read_end)
            self.fd = -1


class Recording:
    """Logs a run to a ``.rrd`` file, no viewer needed. ``batch``: hold the per-turn series and
    send them in batches (False: one ``log`` call a row, the same content). ``error``: why the
    file is incomplete (a write failed), else None."""

    def __init__(self, path: str | Path, robots: list[str], application_id: str = "fleetslam",
                 batch: bool = True):  # fmt: skip
        self.colours = {name: robot_colour(i) for i, name in enumerate(robots)}
        self.rec = rr.RecordingStream(application_id)
        self.file = RecordingFile(path)
        try:
            self.rec.save(self.file.sink, default_blueprint=blueprint(robots))
        except BaseException:
            self.file.close()
            raise
        self.file.opened()
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.log("maps", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.batch = batch
        self.held: dict[str, HeldRows] = {}  # by entity
        self.held_rows = 0
        self.held_since: int | None = None  # ns, the time of the oldest row held
        self.now = 0  # ns

    def set_time(self, t: float) -> None:
        """Current simulated time (s); sends the rows held once they span BATCH_SECONDS."""
        self.rec.set_time(TIMELINE, duration=float(t))
        self.now = _nanos(t)
        if self.held_since is not None and self.now - self.held_since >= _nanos(BATCH_SECONDS):
            self.send_held()

    # --- batches of rows ----------------------------------------------------------------------
    def hold(self, entity: str, columns, value) -> None:
        """Hold one row of ``entity`` at the current time (``columns`` makes its columns)."""
        rows = self.held.get(entity)
        if rows is None:
            rows = self.held[entity] = HeldRows(columns)
        rows.times.append(self.now)
        rows.values.append(value)
        self.held_rows += 1
        if self.held_since is None:
            self.held_since = self.now
        if self.held_rows >= BATCH_ROWS:
            self.send_held()

    def send_held(self) -> None:
        """Send every row held, one ``send_columns`` call per entity."""
        for entity, rows in self.held.items():
            times = rr.TimeColumn(TIMELINE, duration=np.array(rows.times, "timedelta64[ns]"))
            self.rec.send_columns(entity, [times], rows.columns(rows.values))
        self.held, self.held_rows, self.held_since = {}, 0, None

    def _box_columns(self, robot: str, kind: str, poses: list) -> list:
        """The columns of ``robot_pose`` rows: poses (x, y, theta), world frame."""
        colour, fill, label = self._box_style(robot, kind)
        k = len(poses)
        return rr.Boxes3D.columns(
            half_sizes=[CAR_HALF_SIZE] * k,
            centers=[(x, y, 0.05) for x, y, _ in poses],
            rotation_axis_angles=[rr.RotationAxisAngle((0, 0, 1), radians=th) for *_, th in poses],
            colors=[colour] * k,
            fill_mode=[fill] * k,
            labels=None if label is None else [label] * k,
        )

    def _scan_columns(self, robot: str, scans: list) -> list:
        """The columns of ``scan`` rows: points (N_i, 3), world frame."""
        k = len(scans)
        positions = rr.Points3D.columns(positions=np.concatenate(scans))
        style = rr.Points3D.columns(radii=[0.02] * k, colors=[self.colours[robot]] * k)
        return [*positions.partition([len(p) for p in scans]), *style]

    def _box_style(self, robot: str, kind: str):
        """(colour, fill mode, label) of a robot's footprint of ``kind``."""
        colour = self.colours[robot] if kind == "pose" else (*self.colours[robot], 110)
        fill = "solid" if kind == "pose" else "majorwireframe"
        return colour, fill, robot if kind == "pose" else None

    # --- what is logged ------------------------------------------------------------------------
    def walls(self, segments: np.ndarray) -> None:
        """Static wall segments (N, 4) x1, y1, x2, y2 in the world frame (m)."""
        seg = np.asarray(segments, np.float32).reshape(-1, 2, 2)
        strips = np.concatenate([seg, np.zeros(seg.shape[:2] + (1,), np.float32)], -1)
        self.rec.log(
            "world/walls", rr.LineStrips3D(strips, radii=0.03, colors=(60, 60, 60)), static=True
        )

    def robot_pose(self, robot: str, pose, kind: str = "pose") -> None:
        """A robot's pose (x, y, theta) in the world frame as its footprint; ``kind`` is
        ``pose`` (truth), ``odometry`` or ``estimate`` (SLAM)."""
        x, y, th = (float(v) for v in pose)
        if self.batch:
            self.hold(f"world/{robot}/{kind}", partial(self._box_columns, robot, kind), (x, y, th))
            return
        colour, fill, label = self._box_style(robot, kind)
        self.rec.log(
            f"world/{robot}/{kind}",
            rr.Boxes3D(
                half_sizes=[CAR_HALF_SIZE],
                centers=[(x, y, 0.05)],
                rotation_axis_angles=[rr.RotationAxisAngle((0, 0, 1), radians=th)],
                colors=[colour],
                fill_mode=fill,
                labels=None if label is None else [label],
            ),
        )

    def scan(self, robot: str, points_world: np.ndarray) -> None:
        """A scan's returns (N, 2) in the world frame (m)."""
        if self.batch:
            self.hold(f"world/{robot}/scan", partial(self._scan_columns, robot), _xyz(points_world))
            return
        self.rec.log(
            f"world/{robot}/scan",
            rr.Points3D(_xyz(points_world), radii=0.02, colors=self.colours[robot]),
        )

    def trajectory(self, robot: str, poses: np.ndarray, kind: str = "trajectory") -> None:
        """A robot's path so far, poses (N, >=2) in the world frame; ``kind`` names the entity
        (``trajectory`` for truth, ``odometry_path``, ``estimate_path``)."""
        if len(poses) < 2:
            return
        colour = self.colours[robot] if kind == "trajectory" else (*self.colours[robot], 140)
        self.rec.log(
            f"world/{robot}/{kind}",
            rr.LineStrips3D([_xyz(np.asarray(poses)[:, :2])], radii=0.015, colors=colour),
        )

    def scalar(self, quantity: str, robot: str, value: float) -> None:
        """One sample of a time series ``metrics/<quantity>/<robot>``."""
        if self.batch:
            self.hold(f"metrics/{quantity}/{robot}", _scalar_columns, float(value))
            return
        self.rec.log(f"metrics/{quantity}/{robot}", rr.Scalars(float(value)))

    def series_style(self, quantity: str, robot: str) -> None:
        """Colour a robot's series like the robot (static)."""
        self.rec.log(
            f"metrics/{quantity}/{robot}",
            rr.SeriesLines(colors=self.colours.get(robot, (0, 0, 0)), names=robot),
            static=True,
        )

    def grid_map(
        self,
        entity: str,
        grid: OccupancyMap,
        placement=(0.0, 0.0, 0.0),
        scale: float = 1.0,
        opacity: float = 1.0,
    ) -> None:
        """An occupancy map at ``entity`` (``maps/<robot>``, ``maps/global``), placed by the
        similarity transform (placement pose, scale) from its own frame into the viewed frame."""
        img = _occupancy_image(grid)
        lower_left = se2.compose(placement, np.array(grid.origin) * [scale, scale, 1.0])
        h, w = grid.shape
        self.rec.log(
            entity,
            rr.GridMap(
                data=img.tobytes(),
                format=rr.components.ImageFormat(
                    width=w, height=h, color_model="L", channel_datatype="U8"
                ),
                colormap=rr.components.Colormap.RvizMap,
                cell_size=grid.resolution * scale,
                translation=[float(lower_left[0]), float(lower_left[1]), -0.01],
                rotation_axis_angle=rr.RotationAxisAngle((0, 0, 1), radians=float(lower_left[2])),
                opacity=opacity,
            ),
        )

    def pose_graph(self, robot: str, nodes_world: np.ndarray, edges: list) -> None:
        """A robot's pose graph placed in the world: nodes (N, >=2), edges (i, j, kind)."""
        nodes = _xyz(np.asarray(nodes_world)[:, :2])
        self.rec.log(
            f"world/{robot}/graph/nodes", rr.Points3D(nodes, radii=0.03, colors=self.colours[robot])
        )
        loops = [[nodes[i], nodes[j]] for i, j, kind in edges if kind == "loop"]
        self.rec.log(
            f"world/{robot}/graph/loops", rr.LineStrips3D(loops, radii=0.02, colors=(220, 20, 60))
        )

    def points(self, entity: str, points: np.ndarray, colour=(0, 0, 0), radius=0.05) -> None:
        """Points (N, 2) in the world frame at any entity (``merge/...``, ``plan/...``)."""
        self.rec.log(entity, rr.Points3D(_xyz(points), radii=radius, colors=colour))

    def path(self, entity: str, path: np.ndarray, colour=(0, 160, 0), radius=0.04) -> None:
        """A polyline (N, >=2) in the world frame at any entity (``plan/path``, ``merge/...``)."""
        self.rec.log(
            entity, rr.LineStrips3D([_xyz(np.asarray(path)[:, :2])], radii=radius, colors=colour)
        )

    def segments(self, entity: str, pairs: np.ndarray, colour=(0, 0, 0), radius=0.02) -> None:
        """Line segments (N, 2, 2) in the world frame (inlier correspondences, loop closures)."""
        pairs = np.asarray(pairs, np.float32).reshape(-1, 2, 2)
        strips = np.concatenate([pairs, np.zeros(pairs.shape[:2] + (1,), np.float32)], -1)
        self.rec.log(entity, rr.LineStrips3D(strips, radii=radius, colors=colour))

    def text(self, entity: str, message: str, level: str = "INFO") -> None:
        """A log line (events: merges accepted or rejected, faults, plan found)."""
        self.rec.log(entity, rr.TextLog(message, level=level))

    # --- the run's records: what the runner logs, by what it is ----------------------------
    def start(self, walls: np.ndarray) -> None:
        """What never changes: the walls (N, 4) and each robot's series colours."""
        self.walls(walls)
        for name in self.colours:
            for quantity in SERIES:
                self.series_style(quantity, name)

    def turn(self, robot: str, true_pose, scan_world: np.ndarray) -> None:
        """A lidar turn: the car's true pose and its returns (N, 2), world frame."""
        self.robot_pose(robot, true_pose)
        self.scan(robot, scan_world)

    def odometry(self, robot: str, pose_world, speed: float, error_m: float) -> None:
        """A sample of the car's odometry pose (world frame), speed (m/s) and error (m)."""
        self.robot_pose(robot, pose_world, "odometry")
        self.scalar("speed", robot, speed)
        self.scalar("odom_error_m", robot, error_m)

    def estimate(self, robot: str, pose_world, error_m: float) -> None:
        """The SLAM estimate at a scan SLAM used (world frame) and its error (m)."""
        self.robot_pose(robot, pose_world, "estimate")
        self.scalar("slam_error_m", robot, error_m)

    def paths(self, robot: str, truth, odometry, estimate=None) -> None:
        """The car's paths so far (N, 3) in the world frame: truth, odometry, SLAM estimate."""
        self.trajectory(robot, truth)
        self.trajectory(robot, odometry, "odometry_path")
        if estimate is not None:
            self.trajectory(robot, estimate, "estimate_path")

    def robot_map(self, robot: str, grid: OccupancyMap, nodes_world, edges: list) -> None:
        """The car's own map (its frame) and its pose graph placed in the world."""
        self.grid_map(f"maps/{robot}", grid)
        self.pose_graph(robot, nodes_world, edges)

    def event(self, robot: str, message: str, level: str = "WARN") -> None:
        """A fault event of a car (joined, kidnapped, link lost)."""
        self.text("events", f"{robot}: {message}", level)

    def merge_event(self, message: str, level: str = "INFO") -> None:
        self.text("merge/events", message, level)

    def merge_result(self, result, inputs: dict, positions: dict, scores: dict) -> None:
        """A merge: the global map; each merged car's map placed by its transform with its
        position (``positions``: (2,) in its own map frame), its errors and acceptance index
        (``scores``, by car); why the others were not merged; the inliers of accepted pairs."""
        self.grid_map("maps/global", result.global_map)
        placements = {m.name: m for m in result.maps}
        for name, place in placements.items():
            score = scores[name]
            if score["acceptance_index"] is not None:
                self.scalar("acceptance_index", name, score["acceptance_index"])
            if not place.merged:
                self.merge_event(f"{name} not merged: {place.reason}", "WARN")
                continue
            t = place.transform
            self.grid_map(
                f"merge/{name}/map", inputs[name], (t.x, t.y, t.theta), t.scale, opacity=0.5
            )
            self.points(f"merge/{name}/pose", t.apply(positions[name][None, :2]),
                        self.colours[name], radius=0.15)  # fmt: skip
            self.scalar("merge_rotation_error_deg", name, score["rotation_error_deg"])
            self.scalar("merge_translation_error_m", name, score["translation_error_m"])
        inliers = [
            placements[p.a].transform.apply(p.inlier_points_a)
            for p in result.pairs
            if p.accepted and placements[p.a].merged
        ]
        if inliers:
            self.points("merge/inliers", np.vstack(inliers), (255, 0, 255), radius=0.06)

    def plan(self, robot: str, plan, path_world, goal_world, inflated: OccupancyMap,
             reference_start) -> None:  # fmt: skip
        """A plan found: the path and goal in the world, the path in the global frame, and the
        inflated global map it was planned on placed in the world by the reference car's
        start pose."""
        self.path("plan/path", path_world)
        self.points("plan/goal", np.asarray(goal_world)[None, :2], (0, 160, 0), radius=0.2)
        self.path("merge/plan_path", plan.path, radius=0.05)
        self.grid_map("plan/inflated", inflated, tuple(reference_start), opacity=0.4)
        self.plan_event(f"{robot}: path of {plan.length_m:.1f} m found")

    def plan_event(self, message: str, level: str = "INFO") -> None:
        self.text("plan/events", message, level)

    def exploration(self, frame: str, frontiers, goals, frame_to_world) -> None:
        """The frontier cells (N, 2) and the frontiers' goals (M, 2) found on decision frame
        ``frame`` (``global`` or an unmerged car's own map), placed in the world by that
        frame's pose ``frame_to_world`` (x, y, theta): ``explore/frontiers/<frame>``."""
        world = se2.transform_points(
            np.asarray(frame_to_world, float), np.reshape(frontiers, (-1, 2))
        )
        self.points(f"explore/frontiers/{frame}", world, (255, 140, 0), radius=0.04)
        goals = se2.transform_points(np.asarray(frame_to_world, float), np.reshape(goals, (-1, 2)))
        self.points(f"explore/frontiers/{frame}/goals", goals, (255, 140, 0), radius=0.1)

    def explore_goal(self, robot: str, path_world, goal_world) -> None:
        """A goal given to an exploring car and its path, world frame, in the car's colour
        (``explore/<robot>/{goal,path}``), as a plan's path and goal are shown."""
        colour = self.colours[robot]
        goal = np.asarray(goal_world, float).reshape(-1, 2)
        self.path(f"explore/{robot}/path", path_world, colour)
        self.points(f"explore/{robot}/goal", goal, colour, radius=0.2)
        self.explore_event(f"{robot}: frontier goal ({goal[0, 0]:.1f}, {goal[0, 1]:.1f}) world")

    def explore_event(self, message: str, level: str = "INFO") -> None:
        self.text("explore/events", message, level)

    def search_start(self, target_world, searchers: list[str]) -> None:
        """The target search switched on: the target (static, ``search/target``) and the
        searchers' colours (after the mapping robots') and series styles."""
        for name in searchers:
            self.colours.setdefault(name, robot_colour(len(self.colours)))
            for quantity in ("signal_dbm", "localization_error_m"):
                self.series_style(quantity, name)
        self.rec.log(
            "search/target",
            rr.Points3D(_xyz(target_world), radii=0.25, colors=(220, 0, 0), labels=["target"]),
            static=True,
        )

    def searcher(self, robot: str, true_pose, localized_world, signal_dbm: float,
                 error_m: float) -> None:  # fmt: skip
        """A searcher's lidar turn: its true pose (``world/<robot>/pose``), the central node's
        localized pose in the world (``world/<robot>/estimate``, None while not localized) and
        its error (m), the signal it read (dBm): ``metrics/{signal_dbm,localization_error_m}``."""
        self.robot_pose(robot, true_pose)
        if localized_world is not None:
            self.robot_pose(robot, localized_world, "estimate")
            self.scalar("localization_error_m", robot, error_m)
        self.scalar("signal_dbm", robot, signal_dbm)

    def search_goals(self, goals_world, best_world) -> None:
        """An iteration's goals (N, 2) and the swarm's best reading's position (world frame)."""
        self.points("search/goals", goals_world, (255, 0, 255), radius=0.15)
        self.points("search/best", best_world, (255, 215, 0), radius=0.2)

    def search_event(self, message: str, level: str = "INFO") -> None:
        self.text("search/events", message, level)

    @property
    def error(self) -> str | None:
        """Why the file is incomplete (its first failed write), or None."""
        return self.file.error

    def status(self) -> dict:
        """``{"complete", "error"}`` for metrics.json: complete once closed without an error."""
        return {"complete": self.rec is None and self.error is None, "error": self.error}

    def close(self) -> None:
        """Send the rows held and flush everything to the file; safe to call twice."""
        if self.rec is not None:
            try:
                self.send_held()
                self.rec.flush()
                self.rec.disconnect()
            except Exception as e:
                self.file.error = (
                    self.file.error or f"rerun could not finish {self.file.path} ({e})"
                )
                raise
            finally:
                self.rec = None
                self.file.close()


def _scalar_columns(values: list) -> list:
    return rr.Scalars.columns(scalars=values)


class NullRecording:
    """The do-nothing recorder used with ``--no-record``: every Recording method is a no-op,
    so the runner never checks a flag. Unknown names still fail, as on Recording."""

    error = None

    def status(self) -> None:
        return None  # no recording: nothing to report

    def __getattr__(self, name):
        if not hasattr(Recording, name):
            raise AttributeError(name)
        return _nothing


def _nothing(*args, **kwargs) -> None:
    return None
