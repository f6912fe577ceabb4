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


def _wall(x1: float, y1: float, x2: float, y2: float, doors: Sequence = (), width=DOOR_WIDTH):
    """An axis-aligned wall from (x1, y1) to (x2, y2) with doors centred at the given positions.

    Door positions are the x (horizontal wall) or y (vertical wall) of the door centre; a door
    given as (centre, door width) has its own width, the others are ``width`` wide (metres).
    """
    horizontal = y1 == y2
    if not horizontal and x1 != x2:
        raise ValueError("_wall draws axis-aligned walls only")
    lo, hi = sorted((x1, x2) if horizontal else (y1, y2))
    cuts = [lo]
    for c, w in sorted((d, width) if np.isscalar(d) else tuple(d) for d in doors):
        cuts += [c - w / 2, c + w / 2]
    cuts.append(hi)
    out = []
    for a, b in zip(cuts[::2], cuts[1::2], strict=True):
        if b - a > 1e-9:
            out.append((a, y1, b, y1) if horizontal else (x1, a, x1, b))
    return out


def _recess(x1: float, x2: float, y: float, depth: float):
    """The three sides of a niche x1..x2 in a horizontal wall at ``y`` (leave the gap in the
    wall with ``_wall``), reaching to ``y - depth`` (metres; a negative depth goes up)."""
    return [(x1, y, x1, y - depth), (x1, y - depth, x2, y - depth), (x2, y - depth, x2, y)]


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


CORRIDOR_WIDTH = 2.5  # metres: the campus corridors and the openings between buildings


def campus() -> np.ndarray:
    """A campus site, 60 m x 40 m (x 0..60, y 0..40): three buildings joined by corridors,
    with closed courtyards (no way in) between them. Corridors are 2.5 m wide, doors 1.2 m.

    - Building A (labs), x 0..22, y 0..24: corridor y 10..12.5 from the west wall to the link
      east. South rooms (y 0..10): AS1 x 0..6 (door x=3, a table, a cabinet), AS2 x 6..14
      (door x=10, two desks, a pillar; a door in the wall x=14 at y=4 into AS3), AS3 x 14..22
      (door x=19, a partition x=18 from y 0 to 5.5, a table). North rooms (y 12.5..24): AN1
      x 0..8 (door x=5, a partial wall y=18 from x 0 to 4.5, a door into AN2 at y=20), AN2
      x 8..22 (doors x=12 and x=19.5, an island bench 12..18 x 17..18.5, a pillar, a cabinet),
      which opens north (x 9.5..12) into link AC.
    - Link AB: the corridor y 10..12.5 from x 22 to 38, with a niche in each wall (x 28..29.5
      on the south side, x 33..34 on the north side).
    - Building B (library), x 38..60, y 0..28: corridor y 10..12.5 from the link to the east
      wall. South: BS1 x 38..47 (door x=43, reading tables), BS2 x 47..60 (doors x=50.5 and
      x=57, three stacks of different lengths, a door into BS1 at y=5). North of the corridor a
      cross corridor x 49..51.5 runs north to link BC; west of it BN1 y 12.5..20 (door x=42 on
      the corridor, y=17 on the cross corridor, a table, a pillar) and BN2 y 20..28 (door y=24
      on the cross corridor, a door x=41 into BN1, an L-shaped counter); east of it BN3
      x 51.5..60 (door x=56 on the corridor, doors y=15.5 and y=25 on the cross corridor, two
      stacks and a box).
    - Links AC x 9.5..12, y 24..30 and BC x 49..51.5, y 28..30 into building C.
    - Building C (hall), x 0..60, y 30..40: corridor y 30..32.5 along the whole width, with
      pilasters on its south wall at x 24 and x 37 and niches in it at x 16..17 and 44..45.5;
      rooms north of it: C1 x 0..15 (doors x=4 and x=12.5, a partial wall x=8 from y 35 to 40,
      two boxes), C2 x 15..28 (door x=21, an octagonal table), C3 x 28..39 (door x=33.5, two
      pillars, a door into C4 at y=36), C4 x 39..60 (doors x=43 and x=55, an island 45..53 x
      35..36.5, a box).
    """
    cw = CORRIDOR_WIDTH
    w = _box(0, 0, 60, 40)
    # building A: walls
    w += _wall(0, 10, 22, 10, doors=[3.0, 10.0, 19.0])
    w += _wall(0, 12.5, 22, 12.5, doors=[5.0, 12.0, 19.5])
    w += _wall(6, 0, 6, 10)
    w += _wall(14, 0, 14, 10, doors=[4.0])
    w += _wall(8, 12.5, 8, 24, doors=[20.0])
    w += _wall(22, 0, 22, 24, doors=[11.25], width=cw)
    w += _wall(0, 24, 22, 24, doors=[10.75], width=cw)
    # building A: furniture
    w += _box(1.5, 3, 3.5, 5) + _box(4.8, 0, 6, 1.5)  # AS1
    w += _box(7.5, 2, 9.5, 3) + _box(10.5, 5.5, 12.5, 6.5) + _box(12.3, 8.3, 12.7, 8.7)  # AS2
    w += _wall(18, 0, 18, 5.5) + _box(15.5, 6.5, 16.5, 8)  # AS3
    w += _wall(0, 18, 4.5, 18) + _box(5.5, 21, 7, 23)  # AN1
    w += _box(12, 17, 18, 18.5) + _box(19.5, 21, 20, 21.5) + _box(8, 22.5, 9, 24)  # AN2
    # link AB, a niche in each wall
    w += _wall(22, 10, 38, 10, doors=[(28.75, 1.5)]) + _recess(28, 29.5, 10, 0.7)
    w += _wall(22, 12.5, 38, 12.5, doors=[(33.5, 1.0)]) + _recess(33, 34, 12.5, -0.7)
    # building B: walls
    w += _wall(38, 0, 38, 28, doors=[11.25], width=cw)
    w += _wall(38, 10, 60, 10, doors=[43.0, 50.5, 57.0])
    w += _wall(38, 12.5, 49, 12.5, doors=[42.0]) + _wall(51.5, 12.5, 60, 12.5, doors=[56.0])
    w += _wall(47, 0, 47, 10, doors=[5.0])
    w += _wall(49, 12.5, 49, 28, doors=[17.0, 24.0])
    w += _wall(51.5, 12.5, 51.5, 28, doors=[15.5, 25.0])
    w += _wall(38, 20, 49, 20, doors=[41.0])
    w += _wall(38, 28, 60, 28, doors=[50.25], width=cw)
    # building B: furniture
    w += _box(40, 3, 42, 4.5) + _box(43.5, 6, 45.5, 7)  # BS1
    w += _box(49.5, 2, 55, 2.6) + _box(50.5, 4.5, 57, 5.1) + _box(52, 7, 58.5, 7.6)  # BS2
    w += _box(44, 15, 46, 17) + _box(39.5, 18, 40, 18.5)  # BN1
    w += _polygon([(41, 23), (46, 23), (46, 24), (42, 24), (42, 26), (41, 26)])  # BN2
    w += _box(54, 14.5, 54.6, 21) + _box(57, 17, 57.6, 26) + _box(52.5, 21.5, 53.5, 22.5)  # BN3
    # links AC and BC
    w += _wall(9.5, 24, 9.5, 30) + _wall(12, 24, 12, 30)
    w += _wall(49, 28, 49, 30) + _wall(51.5, 28, 51.5, 30)
    # building C: walls
    w += _wall(0, 30, 60, 30, doors=[(10.75, cw), (16.5, 1.0), (44.75, 1.5), (50.25, cw)])
    w += _recess(16, 17, 30, 0.6) + _recess(44, 45.5, 30, 0.7)  # niches in the corridor
    w += _wall(0, 32.5, 60, 32.5, doors=[4.0, 12.5, 21.0, 33.5, 43.0, 55.0])
    w += _wall(15, 32.5, 15, 40) + _wall(28, 32.5, 28, 40) + _wall(39, 32.5, 39, 40, doors=[36.0])
    # building C: furniture
    w += _box(24, 30, 24.5, 30.3) + _box(37, 30, 37.5, 30.3)  # pilasters in the corridor
    w += _wall(8, 35, 8, 40) + _box(2, 36, 4, 37.5) + _box(11, 37, 13.5, 38)  # C1
    octagon = [(21.5 + 1.6 * np.cos(a), 36.4 + 1.6 * np.sin(a)) for a in np.arange(8) * np.pi / 4]
    w += _polygon(octagon)  # C2
    w += _box(31, 35, 31.5, 35.5) + _box(35, 37.5, 35.5, 38)  # C3
    w += _box(45, 35, 53, 36.5) + _box(57.5, 37.5, 59.2, 39.2)  # C4
    return _array(w)


def hospital() -> np.ndarray:
    """A hospital floor, 140 m x 50 m (x 0..140, y 0..50): two long wings of patient rooms
    joined by three cross corridors, so that a drive round it closes loops of 190 and 385 m.
    Corridors are 2.5 m wide, doors 1.2 m; long stretches of blank wall are on purpose (the
    corridors of a real hospital constrain a scan across, hardly along).

    - South corridor y 10..12.5 and north corridor y 37.5..40, each along the whole width;
      cross corridors x 0..2.5 (west), 68.75..71.25 (middle) and 137.5..140 (east),
      y 12.5..37.5.
    - South rooms (y 0..10) and north rooms (y 40..50) of mixed widths (6 to 27 m), one door
      each on the corridor (two for the widest); some beds and cabinets behind the doors.
      Blank stretches: the south corridor x 18..43 (no door on either side, 25 m) and the
      north corridor x 80..96 (16 m), its south side blank from x 72 to 115.
    - Between the corridors two closed blocks with a few rooms opening onto the corridors
      (one door each): WA x 2.5..12 y 20..30, WB x 55..65 y 12.5..20, WC x 25..40
      y 30..37.5, WD x 60..68.75 y 26..32; EA x 85..97 y 12.5..19, EB x 110..122 y 30..37.5,
      EC x 128..137.5 y 18..27, ED x 71.25..80 y 20..27.
    """
    w = _box(0, 0, 140, 50)
    # the corridors' walls, with the doors of the rooms along them
    w += _wall(0, 10, 140, 10, doors=[3.5, 8, 16, 43.5, 47, 55, 59.5, 66, 73, 78.5, 83, 91, 95,
                                      102.5, 107, 128, 134])  # fmt: skip
    w += _wall(0, 40, 140, 40, doors=[5, 12.5, 18, 29, 34.5, 44, 52, 61, 66.5, 74, 78, 98, 104,
                                      112.5, 118, 129, 135])  # fmt: skip
    w += _wall(2.5, 12.5, 68.75, 12.5, doors=[60]) + _wall(71.25, 12.5, 137.5, 12.5, doors=[88])
    w += _wall(2.5, 37.5, 68.75, 37.5, doors=[27]) + _wall(71.25, 37.5, 137.5, 37.5, doors=[116])
    w += _wall(2.5, 12.5, 2.5, 37.5, doors=[25]) + _wall(137.5, 12.5, 137.5, 37.5, doors=[22])
    w += _wall(68.75, 12.5, 68.75, 37.5, doors=[29]) + _wall(71.25, 12.5, 71.25, 37.5, doors=[24])
    # south and north rooms: partitions
    for x in (6, 12, 18, 45, 51, 57, 63, 75, 81, 87, 93, 99, 105, 125, 131):
        w += _wall(x, 0, x, 10)
    for x in (8, 16, 24, 32, 40, 48, 56, 64, 76, 100, 108, 116, 124, 132):
        w += _wall(x, 40, x, 50)
    # rooms in the blocks between the corridors
    w += _wall(2.5, 20, 12, 20) + _wall(2.5, 30, 12, 30) + _wall(12, 20, 12, 30)  # WA
    w += _wall(55, 20, 65, 20) + _wall(55, 12.5, 55, 20) + _wall(65, 12.5, 65, 20)  # WB
    w += _wall(25, 30, 40, 30) + _wall(25, 30, 25, 37.5) + _wall(40, 30, 40, 37.5)  # WC
    w += _wall(60, 26, 68.75, 26) + _wall(60, 32, 68.75, 32) + _wall(60, 26, 60, 32)  # WD
    w += _wall(85, 19, 97, 19) + _wall(85, 12.5, 85, 19) + _wall(97, 12.5, 97, 19)  # EA
    w += _wall(110, 30, 122, 30) + _wall(110, 30, 110, 37.5) + _wall(122, 30, 122, 37.5)  # EB
    w += _wall(128, 18, 137.5, 18) + _wall(128, 27, 137.5, 27) + _wall(128, 18, 128, 27)  # EC
    w += _wall(71.25, 20, 80, 20) + _wall(71.25, 27, 80, 27) + _wall(80, 20, 80, 27)  # ED
    # furniture: beds (1 x 2 m), cabinets, a reception desk, tables
    w += _box(1, 1, 2, 3) + _box(4, 6.5, 5.5, 7.2) + _box(13, 2, 14, 4)  # south rooms
    w += _box(30, 3, 33, 6) + _box(48, 1, 49, 3) + _box(64, 4, 70, 5)
    w += _box(83, 1, 84, 3) + _box(108, 2, 122, 3) + _box(133, 6, 135, 7.5)
    w += _box(2, 45, 3, 47) + _box(20, 46, 21, 48) + _box(36, 43, 37.5, 44)  # north rooms
    w += _box(66, 44, 72, 45.5) + _box(85, 47, 92, 48) + _box(113, 46, 114, 48)
    w += _box(5, 23, 7, 24) + _box(30, 33, 32, 34) + _box(89, 15, 91, 16)  # block rooms
    w += _box(130, 21, 131, 23) + _box(75, 22, 76.5, 25)
    return _array(w)


def _register(*plans: Callable[[], np.ndarray]) -> dict[str, Callable[[], np.ndarray]]:
    registry: dict[str, Callable[[], np.ndarray]] = {}
    for plan in plans:
        if plan.__name__ in registry:
            raise ValueError(f"floor plan {plan.__name__!r} registered twice")
        registry[plan.__name__] = plan
    return registry


FLOORPLANS: dict[str, Callable[[], np.ndarray]] = _register(
    office, warehouse, loop, maze, campus, hospital
)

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
    # the ring through all three buildings in the right-hand lanes: out of AN2 by the door x=12,
    # east along the corridors of A, AB and B (y=10.7), north up the cross corridor and link BC
    # (x=50.9), west along C's corridor (y=31.8), south down link AC (x=10.2) and through AN2
    "campus": [
        (12.0, 11.4), (13.0, 10.7), (50.2, 10.7), (50.9, 12.0), (50.9, 29.5), (50.4, 31.8),
        (10.8, 31.8), (10.2, 29.0), (10.2, 24.5), (10.4, 15.0), (12.0, 13.3),
    ],
    # a figure of eight on the corridors' centre lines, 385 m: east along the south corridor's
    # west half, north up the middle cross corridor, east along the north corridor, south down
    # the east cross corridor, west along the south corridor's east half, north up the middle
    # again, west along the north corridor and south down the west cross corridor
    "hospital": [
        (5.0, 11.25), (68.5, 11.25), (70.0, 13.0), (70.0, 37.0), (71.5, 38.75),
        (137.0, 38.75), (138.75, 37.0), (138.75, 13.0), (137.0, 11.25), (71.5, 11.25),
        (70.0, 13.0), (70.0, 37.0), (68.5, 38.75), (3.0, 38.75), (1.25, 37.0), (1.25, 13.0),
        (3.0, 11.25),
    ],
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
    "campus": [(20.0, 10.7, 0.0), (50.9, 20.0, np.pi / 2), (30.0, 31.8, np.pi),
               (10.2, 27.0, -np.pi / 2)],
    "hospital": [(10.0, 11.25, 0.0), (100.0, 38.75, 0.0), (100.0, 11.25, np.pi),
                 (30.0, 38.75, np.pi)],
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
