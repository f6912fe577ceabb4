"""Floor plans, walls <-> occupancy conversions and the ground-truth raster."""

import numpy as np
import pytest

from fleetslam.sim.floorplans import (
    FLOORPLANS,
    ROUTES,
    START_POSES,
    floorplan_walls,
    route_clearance,
)
from fleetslam.sim.occupancy import (
    free_space_from_seeds,
    free_space_mask,
    rasterize,
    walls_from_occupancy,
)
from tests.conftest import data_file


def _point_segment_distance(p, walls):
    a, b = walls[:, :2], walls[:, 2:]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    return np.linalg.norm(a + t[:, None] * ab - p, axis=1)


def _crossings(p, q, walls):
    """Number of walls the segment p-q properly crosses."""
    a, b = walls[:, :2], walls[:, 2:]

    def orient(u, v, w):
        return np.sign((v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1])
                       - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0]))  # fmt: skip

    p, q = np.broadcast_to(p, a.shape), np.broadcast_to(q, a.shape)
    return int(((orient(p, q, a) != orient(p, q, b)) & (orient(a, b, p) != orient(a, b, q))).sum())


def test_registry_and_did_you_mean():
    assert set(FLOORPLANS) == {"office", "warehouse", "loop", "maze", "campus", "hospital"}
    with pytest.raises(ValueError, match="did you mean 'office'"):
        floorplan_walls("ofice")


@pytest.mark.parametrize("name", sorted(FLOORPLANS))
def test_plan_size_and_routes_clear_of_walls(name):
    walls = floorplan_walls(name)
    assert walls.shape[1] == 4 and len(walls) >= 4
    xs, ys = walls[:, [0, 2]], walls[:, [1, 3]]
    if name == "campus":
        assert xs.max() - xs.min() == 60 and ys.max() - ys.min() == 40
    elif name == "hospital":  # a building of long corridors, for the 80 m lidar
        assert xs.max() - xs.min() == 140 and ys.max() - ys.min() == 50
    else:
        assert 15 <= xs.max() - xs.min() <= 31 and 13 <= ys.max() - ys.min() <= 21
    route = np.asarray(ROUTES[name])
    closed = np.vstack([route, route[:1]])
    for p, q in zip(closed[:-1], closed[1:], strict=True):
        assert _crossings(p, q, walls) == 0, f"route leg {p}->{q} crosses a wall"
        sampled = min(
            _point_segment_distance(p + f * (q - p), walls).min() for f in np.linspace(0, 1, 200)
        )
        assert sampled > 0.45
        assert route_clearance(walls, [p, q]) == pytest.approx(sampled, abs=0.02)
    assert route_clearance(walls, route, closed=True) > 0.45
    for x, y, _ in START_POSES[name]:
        assert _point_segment_distance(np.array([x, y]), walls).min() > 0.3


def test_route_clearance():
    walls = floorplan_walls("office")
    assert route_clearance(walls, [(2.0, 9.0), (2.0, 7.0)]) == 0.0  # through the wall y=8
    assert route_clearance(walls, [(5.0, 9.0), (5.0, 7.0)]) == pytest.approx(0.6)  # a door
    assert route_clearance(walls, [(2.0, 9.0)]) == pytest.approx(1.0)


@pytest.mark.parametrize("name", ["office", "campus"])
def test_plan_is_not_symmetric(name):
    occ, _ = rasterize(floorplan_walls(name), 0.1)
    for flipped in (occ[::-1], occ[:, ::-1], occ[::-1, ::-1]):
        assert (flipped != occ).mean() > 0.01


# a point in every room and corridor of the campus, and in every courtyard (no way in), metres
CAMPUS_ROOMS = {
    "AS1": (1.0, 8.0), "AS2": (7.0, 8.0), "AS3": (20.5, 2.0), "AN1": (2.0, 23.0),
    "AN2": (15.0, 22.0), "corridor A-AB-B": (30.0, 11.25), "BS1": (39.0, 1.0), "BS2": (59.0, 1.0),
    "BN1": (39.0, 14.0), "BN2": (39.0, 27.0), "BN3": (59.0, 27.0), "cross corridor": (50.25, 20.0),
    "link AC": (10.75, 27.0), "corridor C": (30.0, 31.25), "C1": (1.0, 39.0), "C2": (27.0, 39.0),
    "C3": (29.0, 39.0), "C4": (58.5, 34.0),
}  # fmt: skip
CAMPUS_COURTYARDS = [(30.0, 5.0), (30.0, 20.0), (5.0, 27.0), (55.0, 29.0)]


def test_campus_is_closed_and_every_room_is_reachable_by_a_qcar():
    """Grown by 0.3 m (a QCar's half width, 0.095 m, and a margin), the walls leave one free
    region: every room and corridor is in it, so every door and opening lets a car through,
    and it stays inside the outer boundary and out of the courtyards."""
    from scipy import ndimage

    res = 0.05
    walls = floorplan_walls("campus")
    occ, origin = rasterize(walls, res)
    radius = round(0.3 / res)
    disk = np.hypot(*np.mgrid[-radius : radius + 1, -radius : radius + 1]) <= radius
    grown = ndimage.binary_dilation(occ, disk)
    start = START_POSES["campus"][0]
    free = free_space_mask(grown, res, origin, start[:2])
    h = occ.shape[0]

    def cell(x, y):
        return h - 1 - int((y - origin[1]) / res), int((x - origin[0]) / res)

    for room, (x, y) in CAMPUS_ROOMS.items():
        assert free[cell(x, y)], f"{room} cannot be reached from {start}"
    for x, y in CAMPUS_COURTYARDS:
        assert not free[cell(x, y)], f"the courtyard at ({x}, {y}) is open"
    assert not free[0].any() and not free[-1].any() and not free[:, 0].any()
    assert not free[:, -1].any()
    # the floor of the buildings: most of the 60 m x 40 m site, but not the courtyards
    assert 1000 < free.sum() * res**2 < 1800


def test_walls_from_occupancy_single_cell_and_merging():
    occ = np.zeros((4, 5), bool)
    occ[1, 2] = True  # row 1 from the top of 4 rows -> y in [2, 3) cells
    walls = walls_from_occupancy(occ, 0.5, (10.0, 20.0))
    assert len(walls) == 4
    xs, ys = walls[:, [0, 2]], walls[:, [1, 3]]
    assert (xs.min(), xs.max(), ys.min(), ys.max()) == (11.0, 11.5, 21.0, 21.5)
    # a straight 1x30 wall becomes one rectangle: 4 segments, not 122 cell edges
    occ = np.zeros((10, 40), bool)
    occ[5, 3:33] = True
    assert len(walls_from_occupancy(occ, 0.05, (0, 0))) == 4


def test_walls_from_occupancy_encloses_exactly_the_occupied_cells():
    """Parity check: a ray from each cell centre crosses the boundary an odd number of times
    iff the cell is occupied, so the segments outline the occupied cells exactly."""
    rng = np.random.default_rng(3)
    occ = rng.random((30, 40)) < 0.3
    occ[:, 0] = True  # occupied cells on the grid border too
    res, origin = 0.1, (-1.0, 2.0)
    walls = walls_from_occupancy(occ, res, origin)
    vert = walls[walls[:, 0] == walls[:, 2]]
    h, w = occ.shape
    rows, cols = np.mgrid[0:h, 0:w]
    cx = origin[0] + (cols + 0.5) * res
    cy = origin[1] + (h - rows - 0.5) * res
    x = vert[:, 0][None, None]
    lo = np.minimum(vert[:, 1], vert[:, 3])[None, None]
    hi = np.maximum(vert[:, 1], vert[:, 3])[None, None]
    crossings = ((x > cx[..., None]) & (lo < cy[..., None]) & (hi > cy[..., None])).sum(-1)
    assert np.array_equal(crossings % 2 == 1, occ)


def test_large_map_gives_few_segments():
    occ = np.zeros((500, 500), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[100:400, 250] = True
    occ[200, 50:450] = True
    assert len(walls_from_occupancy(occ, 0.05, (0, 0))) < 50


@pytest.mark.parametrize("cells_per_metre", [8, 10, 20, 25, 50])
def test_rasterize_resolutions(cells_per_metre):
    res = 1.0 / cells_per_metre
    walls = np.array([[0.0, 0.0, 4.0, 0.0], [0.0, 0.0, 0.0, 3.0], [0.3, 0.3, 3.7, 2.9]])
    occ, origin = rasterize(walls, res, margin=1.0)
    assert origin == (-1.0, -1.0)
    h, w = occ.shape
    assert w == round(6.0 / res) and h == round(5.0 / res)
    # the horizontal wall at y=0 lies on a grid line: the rows on both sides are touched
    row_above = h - 1 - round(1.0 / res)
    x_cols = slice(round(1.0 / res), round(5.0 / res))
    assert occ[row_above, x_cols].all() and occ[row_above + 1, x_cols].all()
    # the diagonal is 8-connected without gaps: its cells cover every column it spans
    diag, _ = rasterize(walls[2:], res, bounds=(-0.5, 4.5, -0.5, 3.5))
    c0, c1 = int(0.8 / res), int(4.2 / res) - 1
    assert diag[:, c0:c1].any(axis=0).all()
    # no cell far from every wall is marked
    rr, cc = np.nonzero(occ)
    pts = np.stack([origin[0] + (cc + 0.5) * res, origin[1] + (h - rr - 0.5) * res], axis=1)
    far = [(_point_segment_distance(p, walls).min()) for p in pts]
    assert max(far) <= res * np.sqrt(2) / 2 + 1e-9


def test_round_trip_floorplan_through_occupancy():
    """office walls -> raster -> walls -> raster: the second raster only thickens the first by
    the one cell the boundary edges touch, and loses none of it."""
    res = 0.05
    walls = floorplan_walls("office")
    occ, origin = rasterize(walls, res)
    walls2 = walls_from_occupancy(occ, res, origin)
    assert len(walls2) < 1000
    h, w = occ.shape
    occ2, origin2 = rasterize(walls2, res, bounds=(origin[0], origin[0] + w * res,
                                                   origin[1], origin[1] + h * res))  # fmt: skip
    assert origin2 == origin and occ2.shape == occ.shape
    assert occ2[occ].all()
    from scipy import ndimage

    assert not (occ2 & ~ndimage.binary_dilation(occ, np.ones((3, 3)))).any()


def test_free_space_mask_stays_inside():
    occ, origin = rasterize(floorplan_walls("loop"), 0.1)
    free = free_space_mask(occ, 0.1, origin, (10.0, 1.0))
    h = occ.shape[0]

    def cell(x, y):
        return h - 1 - int((y - origin[1]) / 0.1), int((x - origin[0]) / 0.1)

    assert free[cell(19.0, 8.0)] and not free[cell(10.0, 7.0)] and not free[cell(-0.5, -0.5)]


def test_free_space_from_seeds_is_the_union_of_the_usable_seeds():
    """Two rooms split by a wall: a seed in each fills both; a seed on the wall or off the
    grid adds nothing; no seed, nothing."""
    occ = np.zeros((10, 20), bool)
    occ[:, 10] = True  # the wall, x in [1.0, 1.1) m at 0.1 m cells
    origin = (0.0, 0.0)
    west = free_space_mask(occ, 0.1, origin, (0.5, 0.5))
    east = free_space_mask(occ, 0.1, origin, (1.5, 0.5))
    both = free_space_from_seeds(occ, 0.1, origin, [[0.5, 0.5], [0.2, 0.7], [1.5, 0.5]])
    assert (both == (west | east)).all() and not both[:, 10].any()
    only_west = free_space_from_seeds(occ, 0.1, origin, [[0.5, 0.5], [1.05, 0.5], [5.0, 0.5]])
    assert (only_west == west).all()
    assert not free_space_from_seeds(occ, 0.1, origin, np.zeros((0, 2))).any()


def test_real_map_server_map_becomes_walls_the_lidar_sees():
    """Willow Garage map (0.1 m cells): the walls lie on the occupied cells' edges, so every lidar
    return from a free cell lands within one cell of an occupied cell."""
    path = data_file("maps/willow-2010-02-18-0.10.yaml")
    from scipy import ndimage

    from fleetslam.sim.lidar import cast_rays
    from fleetslam.slam.map_server import read_map

    grid = read_map(path)
    walls = walls_from_occupancy(grid.occupied, grid.resolution, grid.origin[:2])
    assert 100 < len(walls) < 5000  # merged runs, not one segment per cell edge
    h = grid.occupied.shape[0]
    # free cells at least 0.5 m from any obstacle, a few spread over the map
    clear = ndimage.distance_transform_edt(~grid.occupied) * grid.resolution > 0.5
    rows, cols = np.nonzero(clear & grid.free)
    pick = np.random.default_rng(0).choice(len(rows), 5, replace=False)
    near_occ = ndimage.binary_dilation(grid.occupied, np.ones((3, 3)))
    angles = -np.pi + 2 * np.pi / 800 * np.arange(800)
    for r, c in zip(rows[pick], cols[pick], strict=True):
        x = grid.origin[0] + (c + 0.5) * grid.resolution
        y = grid.origin[1] + (h - r - 0.5) * grid.resolution
        ranges = cast_rays(walls, np.array([x, y]), angles, 12.0)
        ok = np.isfinite(ranges)
        assert ok.sum() >= 20
        hx = x + ranges[ok] * np.cos(angles[ok])
        hy = y + ranges[ok] * np.sin(angles[ok])
        hc = np.floor((hx - grid.origin[0]) / grid.resolution).astype(int)
        hr = h - 1 - np.floor((hy - grid.origin[1]) / grid.resolution).astype(int)
        inside = (hr >= 0) & (hr < h) & (hc >= 0) & (hc < grid.occupied.shape[1])
        assert near_occ[hr[inside], hc[inside]].all()
