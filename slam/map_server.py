"""Reading and writing ROS map_server maps (YAML + PGM), the format every tool of the field reads.

PGM values: 0 occupied, 254 free, 205 unknown (negate 0). ``resolution`` in the YAML is metres
per cell and ``origin`` the pose of the lower-left pixel.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.inputs import number, read_yaml_mapping
from fleetslam.slam.occupancy_map import FREE_THRESH, OCCUPIED_THRESH, OccupancyMap, check_grid_size
from fleetslam.slam.output import write_atomic

PGM_OCCUPIED, PGM_FREE, PGM_UNKNOWN = 0, 254, 205
MODES = ("trinary", "scale", "raw")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

# OpenCV prints its own "[ERROR:0@...] imread_ ..." lines on stderr for images it cannot decode;
# every failure is reported here as one FleetslamError instead, so its log is silenced once.
cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)


def read_map(yaml_path: str | Path) -> OccupancyMap:
    """Read a map_server map. Trinary (default) leaves cells between the thresholds unknown;
    ``mode: scale`` keeps their probability; ``mode: raw`` reads pixel values 0..100 as the
    occupancy percentage (values above 100 unknown), as map_server does. Raises FleetslamError
    naming the file and the field on any unreadable or invalid input."""
    path = Path(yaml_path)
    meta = read_yaml_mapping(path, "map file", "image, resolution, origin, ...")
    if "image" not in meta or "resolution" not in meta:
        raise FleetslamError(f"{path}: a map_server YAML needs 'image' and 'resolution' keys")
    resolution = number(
        meta["resolution"], f"{path}: resolution", 0, low_open=True, unit=" metres per cell"
    )
    origin = _origin(meta.get("origin", [0.0, 0.0, 0.0]), path)
    occ_t = number(meta.get("occupied_thresh", OCCUPIED_THRESH), f"{path}: occupied_thresh", 0, 1)
    free_t = number(meta.get("free_thresh", FREE_THRESH), f"{path}: free_thresh", 0, 1)
    if not occ_t > free_t:
        raise FleetslamError(
            f"{path}: occupied_thresh ({occ_t:g}) must be above free_thresh ({free_t:g}); "
            "are they swapped?"
        )
    negate = meta.get("negate", 0)
    if negate not in (0, 1):  # True and False compare equal to 1 and 0
        raise FleetslamError(f"{path}: negate must be 0 or 1, got {negate!r}")
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise FleetslamError(f"{path}: unknown mode {mode!r}; choose one of: {', '.join(MODES)}")
    img = _read_image(path, meta["image"])
    value = (255 - img if negate else img).astype(np.float32)
    if mode == "raw":
        p = np.where(value <= 100, value / 100.0, np.nan)
    else:
        p = (255.0 - value) / 255.0
        if mode == "trinary":
            p = np.where(p > occ_t, 1.0, np.where(p < free_t, 0.0, np.nan))
    return OccupancyMap(p.astype(np.float32), resolution, origin, occ_t, free_t)


def read_world_map(yaml_path: str | Path, what: str = "world.map") -> OccupancyMap:
    """``read_map`` for a map used as a simulated world (``what`` names the scenario field):
    its occupied cells become the walls, so a map without any is refused."""
    grid = read_map(yaml_path)
    if not grid.occupied.any():
        raise FleetslamError(
            f"{what}: {yaml_path} has no occupied cells: it cannot be a world; "
            "give a map with walls"
        )
    return grid


def _origin(value, path: Path) -> tuple[float, float, float]:
    """The YAML ``origin`` as (x, y, yaw), metres and radians; [x, y] means yaw 0."""
    if not isinstance(value, list | tuple) or len(value) not in (2, 3):
        raise FleetslamError(f"{path}: origin must be [x, y, yaw] (metres, radians), got {value!r}")
    xs = [number(v, f"{path}: origin[{i}]") for i, v in enumerate(value)]
    return tuple(xs + [0.0] * (3 - len(xs)))


def _read_image(path: Path, name) -> np.ndarray:
    """The map image (grayscale uint8) named by the YAML ``image`` field, relative to the YAML.
    Its size is checked from the header before OpenCV allocates anything."""
    if not isinstance(name, str) or not name.strip():
        raise FleetslamError(f"{path}: image must be a file name (a string), got {name!r}")
    image_path = Path(name)
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    if not image_path.is_file():
        raise FleetslamError(f"{path}: cannot read its image {image_path} (no such file)")
    _check_header(path, image_path)
    try:
        img = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
    except cv2.error:
        img = None
    if img is None:
        raise FleetslamError(
            f"{path}: cannot read its image {image_path} (truncated, or not an image OpenCV reads)"
        )
    if img.size == 0:
        raise FleetslamError(f"{path}: its image {image_path} has no pixels")
    check_grid_size(*img.shape, f"{path}: image {image_path.name}")
    return img


def _check_header(path: Path, image_path: Path) -> None:
    """Refuse, from its header, a PGM/PPM/PBM or PNG image too large for a grid, a PNM header
    that does not parse, and a binary PNM shorter than its pixels (other formats: OpenCV's own
    limits, then the decoded size)."""
    what = f"{path}: image {image_path.name}"
    try:
        with image_path.open("rb") as f:
            head = f.read(512)
    except OSError as e:
        raise FleetslamError(f"{what}: cannot read it ({e.strerror or e})") from None
    if head.startswith(PNG_SIGNATURE) and len(head) >= 24:
        width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        check_grid_size(height, width, what)
        return
    if len(head) < 2 or head[:1] != b"P" or head[1:2] not in b"123456":
        return
    fields, end = _pnm_fields(head, 2 if head[1:2] in b"14" else 3)
    if fields is None:
        raise FleetslamError(f"{what}: its PNM header does not parse (width height maxval)")
    width, height = fields[0], fields[1]
    if width <= 0 or height <= 0:
        raise FleetslamError(f"{what}: its header says {width} x {height} pixels")
    check_grid_size(height, width, what)
    kind = head[1:2]
    if kind in b"56":  # binary grey / colour: the pixels must all be there
        depth = (1 if fields[2] < 256 else 2) * (3 if kind == b"6" else 1)
        needed = end + width * height * depth
        have = image_path.stat().st_size
        if have < needed:
            raise FleetslamError(
                f"{what} is truncated: its header says {width} x {height} pixels "
                f"({needed} bytes) but the file has {have} bytes"
            )


def _pnm_fields(head: bytes, count: int) -> tuple[list[int] | None, int]:
    """The first ``count`` integers after the magic of a PNM header (comments skipped) and the
    offset of the first pixel byte (after one whitespace byte)."""
    values, i = [], 2
    while len(values) < count:
        while i < len(head) and (head[i : i + 1].isspace() or head[i : i + 1] == b"#"):
            if head[i : i + 1] == b"#":
                while i < len(head) and head[i : i + 1] not in b"\r\n":
                    i += 1
            else:
                i += 1
        j = i
        while j < len(head) and head[j : j + 1].isdigit():
            j += 1
        if j == i or j - i > 12:
            return None, 0
        values.append(int(head[i:j]))
        i = j
    return values, i + 1


def write_map(grid: OccupancyMap, yaml_path: str | Path) -> Path:
    """Write ``grid`` as ``<stem>.yaml`` + ``<stem>.pgm`` (trinary), each replaced atomically.
    Returns the YAML path."""
    path = Path(yaml_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.full(grid.shape, PGM_UNKNOWN, np.uint8)
    img[grid.free] = PGM_FREE
    img[grid.occupied] = PGM_OCCUPIED
    pgm = path.with_suffix(".pgm")
    ok, data = cv2.imencode(".pgm", img)
    if not ok:
        raise FleetslamError(f"cannot encode the map image {pgm}")
    write_atomic(pgm, data.tobytes())
    meta = {
        "image": pgm.name,
        "mode": "trinary",
        "resolution": float(grid.resolution),
        "origin": [float(v) for v in grid.origin],
        "negate": 0,
        "occupied_thresh": float(grid.occupied_thresh),
        "free_thresh": float(grid.free_thresh),
    }
    write_atomic(path, yaml.safe_dump(meta, sort_keys=False))
    return path
