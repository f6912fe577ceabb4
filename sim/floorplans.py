"""Built-in floor plans as wall segments, with their routes and start poses (walls and
occupancy grids convert in ``sim.occupancy``).

Walls are an (N, 4) float64 array of segments ``x1, y1, x2, y2`` in metres, in the world frame.
Occupancy grids are bool (H, W) arrays with row 0 at the TOP (largest y); ``origin`` is the
(x, y) of the lower-left corner of the lower-left cell and ``resolution`` is metres per cell,
the map_server convention (see ../shared/DESIGN.md).

Every built-in plan is a function returning fresh walls, listed in ``FLOORPLANS``. ``ROUTES`` and
``START_POSES`` give, for each plan, free-space waypoints forming a drivable route and start
poses whose car footprint is clear of every wall (both are checked by the tests).
"""

from __future__ import annotations

import difflib
from collections import deque
from collections.abc import Callable, Sequence

import numpy as np

from fleetslam.sim.occupancy import merge_collinear

DOOR_WIDTH = 1.2  # metres; a QCar is 0.19 m wide, its turning radius about 0.37 m


# --- building blocks ------------------------------------------------------------------------


def _wall(
    x1: float, y1: float, x2: float, y2: float, doors: Sequence[float] = (), width=DOOR_WIDTH
):
    """An axis-aligned wall from (x1, y1) to (x2, y2) with doors centred at the given positions.

    Door positions are the x (horizontal wall) or y (vertical wall) of the door centre.
    """
    horizontal = y1 == y2
    if not horizontal and x1 != x2:
        raise ValueError("_wall draws axis-aligned walls only")
    lo, hi = sorted((x1, x2) if horizontal else (y1, y2))
    cuts = [lo]
    for c in sorted(doors):
        cuts += [c - width / 2, c + width / 2]
    cuts.append(hi)
    out = []
    for a, b in zip(cuts[::2], cuts[1::2], strict=True):
        if b - a > 1e-9:
            out.append((a, y1, b, y1) if horizontal else (x1, a, x1, b))
    return out


def _polygon(points: Sequence[tuple[float, float]]):
    """The closed outline through ``points`` as segments."""
    pts = list(points)
    return [(*pts[i], *pts[(i + 1) % len(pts)]) for i in range(len(pts))]


def _box(xmin: float, ymin: float, xmax: float, ymax: float):
    """The outline of an axis-aligned rectangle (a table, a shelf, a pillar)."""
    return _polygon([(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)])


def _array(segments) -> np.ndarray:
    return np.asarray(segments, dtype=np.float64).reshape(-1, 4)


# --- built-in floor plans -------------------------------------------------------------------


def office() -> np.ndarray:
    """A lab floor, 30 m x 20 m (x 0..30, y 0..20), deliberately not symmetric.

    - Corridor: y 8.0..10.5 along the whole width.
    - South rooms (y 0..8): S1 x 0..8 (door x=5.0, a table 2..4 x 2..3.5), S2 x 8..14 (door
      x=9.5, a cabinet 12.6..14 x 6..8), S3 x 14..23 (door x=20.0, desks 16..18 x 2..3 and
      19.5..21.5 x 4.5..5.5), S4 x 23..30 (door x=25.0, empty). S2 and S3 also connect through a
      door in the wall x=14 at y=3.0.
    - North rooms (y 10.5..20): N1 x 0..11 (door x=3.0, a partial wall x=6 from y=14 to 20),
      N2 x 11..19 (door x=15.0, a box 14..16 x 17..18), N3 x 19..30 (doors x=21.0 and x=27.0,
      an island bench 22..27 x 14..15.5 and a pillar 24..24.5 x 18..18.5).
    Doors are 1.2 m wide.
    """
    w = []
    w += _box(0, 0, 30, 20)
    w += _wall(0, 8.0, 30, 8.0, doors=[5.0, 9.5, 20.0, 25.0])
    w += _wall(0, 10.5, 30, 10.5, doors=[3.0, 15.0, 21.0, 27.0])
    w += _wall(8, 0, 8, 8.0)
    w += _wall(14, 0, 14, 8.0, doors=[3.0])
    w += _wall(23, 0, 23, 8.0)
    w += _wall(11, 10.5, 11, 20)
    w += _wall(19, 10.5, 19, 20)
    w += _wall(6, 14, 6, 20)
    w += _box(2, 2, 4, 3.5)
    w += _box(12.6, 6, 14, 8)
    w += _box(16, 2, 18, 3)
    w += _box(19.5, 4.5, 21.5, 5.5)
    w += _box(14, 17, 16, 18)
    w += _box(22, 14, 27, 15.5)
    w += _box(24, 18, 24.5, 18.5)
    return _array(w)


def warehouse() -> np.ndarray:
    """A warehouse hall, 30 m x 20 m (x 0..30, y 0..20).

    - Shelf rows 0.8 m deep at y 3.0, 6.0, 9.0, 12.0 and 15.0 (each spans y..y+0.8), in two
      blocks x 5..14 and x 16..25 (a cross aisle x 14..16). The row at y=9 has an extra gap
      x 9..10.5 and the west block of the row at y=15 stops at x=12, so the rows differ.
    - Aisles between rows are 2.2 m wide; side aisles x 0..5 and x 25..30.
    - An office cubicle in the north-west corner (walls x=4 from y=17 to 20 and y=17 from x=0
      to 4, door at x=2.0) and pallets in the east aisle: 26.5..28 x 3..4.5 and 27..29 x 10..11.
    """
    w = []
    w += _box(0, 0, 30, 20)
    for y in (3.0, 6.0, 9.0, 12.0, 15.0):
        west_end = 12.0 if y == 15.0 else 14.0
        if y == 9.0:
            w += _box(5, y, 9, y + 0.8) + _box(10.5, y, west_end, y + 0.8)
        else:
            w += _box(5, y, west_end, y + 0.8)
        w += _box(16, y, 25, y + 0.8)
    w += _wall(4, 17, 4, 20)
    w += _wall(0, 17, 4, 17, doors=[2.0])
    w += _box(26.5, 3, 28, 4.5)
    w += _box(27, 10, 29, 11)
    return _array(w)


def loop() -> np.ndarray:
    """A ring corridor 2 m wide around a central block, for loop closure: 20 m x 15 m.

    Outer wall x 0..20, y 0..15; central block x 2..18, y 2..13, so the corridor is 2 m wide
    everywhere (centre lines x=1, x=19, y=1, y=14). Asymmetric landmarks: a recess in the block
    x 8..9.5 (y 2..2.6), a recess in the block x 14..15 (y 12.4..13), a niche in the outer wall
    x 5..6.5 reaching y=16 and a pillar 0.3 m square at (19.5, 5).
    """
    block = [
        (2, 2), (8, 2), (8, 2.6), (9.5, 2.6), (9.5, 2), (18, 2),
        (18, 13), (15, 13), (15, 12.4), (14, 12.4), (14, 13), (2, 13),
    ]  # fmt: skip
    outer = [(0, 0), (20, 0), (20, 15), (6.5, 15), (6.5, 16), (5, 16), (5, 15), (0, 15)]
    return _array(_polygon(outer) + _polygon(block) + _box(19.5, 4.85, 19.8, 5.15))


MAZE_CELL = 2.0  # metres
MAZE_SHAPE = (7, 10)  # rows (y), columns (x): 20 m x 14 m


def _maze_cells() -> tuple[np.ndarray, np.ndarray]:
    """The maze's open passages: (east, north) bool arrays, True where a cell opens that way.

    A depth-first maze from a fixed private seed (the plan is part of the product, not a
    random draw of a scenario), braided by opening a few extra walls so routes can loop.
    """
    rows, cols = MAZE_SHAPE
    rng = np.random.default_rng(20240611)
    east = np.zeros((rows, cols), bool)
    north = np.zeros((rows, cols), bool)
    seen = np.zeros((rows, cols), bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    while stack:
        r, c = stack[-1]
        options = [
            (r + dr, c + dc)
            for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= r + dr < rows and 0 <= c + dc < cols and not seen[r + dr, c + dc]
        ]
        if not options:
            stack.pop()
            continue
        nr, nc = options[rng.integers(len(options))]
        if nr == r:
            east[r, min(c, nc)] = True
        else:
            north[min(r, nr), c] = True
        seen[nr, nc] = True
        stack.append((nr, nc))
    east[0, 0] = east[2, 6] = north[2, 9] = True  # braids: a loop through all four corners
    return east, north


def maze() -> np.ndarray:
    """A braided grid maze of 2 m cells, 10 x 7 cells: x 0..20, y 0..14.

    Cell (row, col) is the square x 2*col..2*col+2, y 2*row..2*row+2; its centre
    (2*col+1, 2*row+1) is always free. Passages are 2 m wide. ``maze_route`` gives cell-centre
    routes through it.
    """
    rows, cols = MAZE_SHAPE
    s = MAZE_CELL
    east, north = _maze_cells()
    w = _box(0, 0, cols * s, rows * s)
    for r in range(rows):
        for c in range(cols):
            if c < cols - 1 and not east[r, c]:
                w.append(((c + 1) * s, r * s, (c + 1) * s, (r + 1) * s))
            if r < rows - 1 and not north[r, c]:
                w.append((c * s, (r + 1) * s, (c + 1) * s, (r + 1) * s))
    return merge_collinear(_array(w))


def _maze_path(start, goal, avoid=frozenset()) -> list[tuple[int, int]]:
    """The cells (row, col) of the shortest maze path from ``start`` to ``goal`` (BFS) that
    does not enter the cells in ``avoid``."""
    rows, cols = MAZE_SHAPE
    east, north = _maze_cells()
    prev = {start: None}
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        if (r, c) == goal:
            break
        steps = []
        if c < cols - 1 and east[r, c]:
            steps.append((r, c + 1))
        if c > 0 and east[r, c - 1]:
            steps.append((r, c - 1))
        if r < rows - 1 and north[r, c]:
            steps.append((r + 1, c))
        if r > 0 and north[r - 1, c]:
            steps.append((r - 1, c))
        for n in steps:
            if n not in prev and n not in avoid:
                prev[n] = (r, c)
                queue.append(n)
    if goal not in prev:
        raise ValueError(f"maze cell {goal} is not reachable from {start}")
    cells = [goal]
    while prev[cells[-1]] is not None:
        cells.append(prev[cells[-1]])
    return cells[::-1]


def maze_route(
    start: tuple[int, int], goal: tuple[int, int], avoid: frozenset = frozenset()
) -> list[tuple[float, float]]:
    """Cell-centre waypoints (metres) of the shortest maze path from cell ``start`` to ``goal``
    (cells are (row, col)) avoiding the cells in ``avoid``; only the path's corners are kept."""
    cells = _maze_path(start, goal, avoid)
    corners = [
        cells[i]
        for i in range(len(cells))
        if i in (0, len(cells) - 1)
        or (cells[i - 1][0] != cells[i + 1][0] and cells[i - 1][1] != cells[i + 1][1])
    ]
    return [(MAZE_CELL * c + MAZE_CELL / 2, MAZE_CELL * r + MAZE_CELL / 2) for r, c in corners]


def _register(*plans: Callable[[], np.ndarray]) -> dict[str, Callable[[], np.ndarray]]:
    registry: dict[str, Callable[[], np.ndarray]] = {}
    for plan in plans:
        if plan.__name__ in registry:
            raise ValueError(f"floor plan {plan.__name__!r} registered twice")
        registry[plan.__name__] = plan
    return registry


FLOORPLANS: dict[str, Callable[[], np.ndarray]] = _register(office, warehouse, loop, maze)

# Suggested closed routes (world metres) through free space; drive them with loop=True.
ROUTES: dict[str, list[tuple[float, float]]] = {
    # one lap, drivable by several cars at once: eastbound in the corridor's south lane
    # (y=8.75), S1 round the table, S2 and on through the inner door into S3, N3 in by the east
    # door and round the bench, out by the west door, westbound in the north lane (y=9.75),
    # N2 round the box, N1 round the partial wall's west side, back to the south lane
    "office": [
        (5.0, 8.75), (5.0, 6.0), (6.5, 4.5), (6.0, 1.0), (1.0, 1.0), (1.0, 5.0), (3.5, 6.3),
        (5.0, 7.0), (5.0, 8.75), (9.5, 8.75), (9.5, 6.5), (10.5, 3.0), (15.0, 3.0),
        (16.5, 4.0), (20.0, 6.5), (20.0, 8.75), (27.0, 8.75), (27.0, 12.0), (28.5, 13.5),
        (28.5, 17.0), (20.5, 17.0), (20.5, 13.0), (21.0, 11.5), (21.0, 9.75), (15.0, 9.75),
        (15.0, 12.0), (12.5, 14.5), (12.5, 19.0), (17.5, 19.0), (17.5, 14.5), (15.0, 12.0),
        (15.0, 9.75), (3.0, 9.75), (3.0, 12.5), (4.5, 16.0), (3.0, 18.5), (1.0, 16.0),
        (1.5, 12.5), (3.0, 12.5), (3.0, 9.75),
    ],
    # east along the south aisle, round the pallets and up the east aisle, west along the north
    # aisle, down the cross aisle x 14..16, west in the aisle y 9.8..12, down the west aisle
    "warehouse": [
        (2.5, 1.5), (27.5, 1.5), (29.0, 3.0), (29.0, 6.0), (26.0, 9.0), (26.0, 11.5),
        (27.5, 13.0), (27.5, 17.8), (15.0, 17.8), (15.0, 10.9), (2.5, 10.9),
    ],
    # the ring corridor, counter-clockwise along its centre line
    "loop": [(10.0, 1.0), (19.0, 1.0), (19.0, 14.0), (1.0, 14.0), (1.0, 1.0)],
}  # fmt: skip
# out to the far corner and back along other passages (the braids make the loop possible)
ROUTES["maze"] = (
    maze_route((0, 0), (6, 9))
    + maze_route((6, 9), (0, 0), frozenset(_maze_path((0, 0), (6, 9))[1:-1]))[1:-1]
)

# Start poses (x, y, yaw) in metres and radians whose QCar footprint is clear of the walls. Each
# lies on (or just before) a leg of the plan's route, facing along it, spread round the lap so
# four cars can drive ``rotate_route(ROUTES[name], pose)`` at one speed without meeting.
START_POSES: dict[str, list[tuple[float, float, float]]] = {
    "office": [(2.0, 8.75, 0.0), (12.5, 3.0, 0.0), (20.5, 15.5, -np.pi / 2),
               (15.0, 11.0, -np.pi / 2)],
    "warehouse": [(2.5, 1.5, 0.0), (27.5, 15.0, np.pi / 2), (15.0, 14.0, -np.pi / 2),
                  (2.5, 6.0, -np.pi / 2)],
    "loop": [(10.0, 1.0, 0.0), (19.0, 8.0, np.pi / 2), (10.0, 14.0, np.pi), (1.0, 8.0, -np.pi / 2)],
    "maze": [(1.0, 1.0, 0.0), (19.0, 7.0, np.pi / 2), (9.0, 7.0, np.pi), (1.0, 3.0, -np.pi / 2)],
}  # fmt: skip


def rotate_route(route: Sequence[tuple[float, float]], pose) -> list[tuple[float, float]]:
    """The closed ``route`` re-started at the end of the leg nearest to ``pose`` (x, y, yaw)
    among the legs running within 90 degrees of its heading: the waypoint the car should
    drive to first. Metres, radians."""
    pts = np.asarray(route, np.float64)
    a, b = pts, np.roll(pts, -1, axis=0)
    ab = b - a
    p = np.asarray(pose[:2], np.float64)
    f = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
    dist = np.linalg.norm(a + f[:, None] * ab - p, axis=1)
    heading = np.array([np.cos(pose[2]), np.sin(pose[2])])
    dist[(ab @ heading) <= 0] = np.inf
    k = (int(np.argmin(dist)) + 1) % len(pts) if np.isfinite(dist).any() else 0
    out = [tuple(map(float, q)) for q in pts]
    return out[k:] + out[:k]


def route_clearance(walls: np.ndarray, route, closed: bool = False) -> float:
    """The smallest distance (metres) between the polyline through ``route`` (K, 2) and any wall
    segment: a QCar (0.19 m wide, cutting corners by up to its lookahead) wants > 0.35 m.
    ``closed`` adds the leg from the last waypoint back to the first."""
    pts = np.asarray(route, np.float64).reshape(-1, 2)
    if closed and len(pts) > 1:
        pts = np.vstack([pts, pts[:1]])
    walls = np.asarray(walls, np.float64).reshape(-1, 4)
    if len(pts) == 1:
        return float(_point_segments_distance(pts[0], walls).min())
    best = np.inf
    for p, q in zip(pts[:-1], pts[1:], strict=True):
        best = min(best, _segment_segments_distance(p, q, walls))
    return float(best)


def _point_segments_distance(p: np.ndarray, walls: np.ndarray) -> np.ndarray:
    a, b = walls[:, :2], walls[:, 2:]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * ab - p, axis=1)


def _segment_segments_distance(p: np.ndarray, q: np.ndarray, walls: np.ndarray) -> float:
    """Distance from segment p-q to the nearest wall: 0 if they cross, else the smallest
    end-point-to-segment distance (exact for non-crossing segments)."""
    a, b = walls[:, :2], walls[:, 2:]

    def side(u, v, w):
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (
            w[..., 0] - u[..., 0]
        )

    crosses = (np.sign(side(p, q, a)) != np.sign(side(p, q, b))) & (
        np.sign(side(a, b, p)) != np.sign(side(a, b, q))
    )
    if crosses.any():
        return 0.0
    d = min(_point_segments_distance(p, walls).min(), _point_segments_distance(q, walls).min())
    pq = np.stack([np.broadcast_to(p, a.shape), np.broadcast_to(q, a.shape)], axis=1)
    for end in (a, b):
        e = pq[:, 1] - pq[:, 0]
        t = np.clip(((end - pq[:, 0]) * e).sum(1) / max(float((e[0] * e[0]).sum()), 1e-12), 0, 1)
        d = min(d, np.linalg.norm(pq[:, 0] + t[:, None] * e - end, axis=1).min())
    return float(d)


def floorplan_walls(name: str) -> np.ndarray:
    """The wall segments (N, 4) ``x1, y1, x2, y2`` in metres of the built-in plan ``name``."""
    if name not in FLOORPLANS:
        close = difflib.get_close_matches(name, FLOORPLANS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(
            f"unknown floor plan {name!r}{hint} (built-in: {', '.join(sorted(FLOORPLANS))})"
        )
    return FLOORPLANS[name]()


# --- walls <-> occupancy ----------------------------------------------------------------------
