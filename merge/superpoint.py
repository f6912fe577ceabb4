"""SuperPoint keypoints and descriptors for occupancy images (DeTone, Malisiewicz and Rabinovich,
"SuperPoint: Self-Supervised Interest Point Detection and Description", CVPR-W 2018), the
detector and descriptor of the image-stitching map fusion paper, sized for maps and trained
here on the simulator's own floor plans (merge.superpoint_training, ``fleetslam
train-features``).

The network (``SuperPointNet``): a shared VGG-style encoder of four levels of two 3x3
convolutions (channels ``SuperPointConfig.channels``, BatchNorm + ReLU) with a 2x2 max-pool
between levels, so the heads see the image at 1/8 resolution (an 8x8 pixel cell per output
cell); a keypoint head (3x3 conv, 1x1 conv to 65 channels: a softmax over the 64 pixels of the
cell plus a "no keypoint" dustbin, reshaped to a full-resolution heatmap); a descriptor head
(3x3 conv, 1x1 conv to ``descriptor_dim`` channels) whose coarse map is sampled bilinearly at
each keypoint and L2-normalised.

Size: the original has 64-64-128-128 channels, 256 in the heads and 1.3 M parameters, for
photographs. An occupancy image has three grey levels (wall, free, unknown) and its structure
is walls, their ends and corners: 16-32-64-64 channels with 64 in the heads and 64-dimensional
descriptors (about 0.23 M parameters, 0.46 MB as float16) train on 2 CPU cores in minutes and
describe a 500 x 500 image in about 0.1-0.2 s on one core, like KAZE. The receptive field of
an output cell is about 90 pixels, 9 m at 0.1 m pixels: a room corner with its walls.

Frames: image pixels in OpenCV's convention (x = column, y = row, pixel centres at integers);
the occupancy image (merge.occupancy_image) maps them to metres.

Torch is an optional extra (``pip install -e '.[learned]'``): this module imports it inside
functions only, and ``require_torch`` turns its absence into one FleetslamError.
"""

from __future__ import annotations

import functools
import io
import json
import os
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.output import write_atomic

CELL = 8  # pixels per output cell: three 2x2 poolings
INSTALL_HINT = (
    "superpoint needs PyTorch: pip install -e '.[learned]' "
    "--extra-index-url https://download.pytorch.org/whl/cpu"
)
WEIGHTS_NAME = "superpoint_maps.npz"
# another weights file (e.g. from `fleetslam train-features`) for --detector superpoint
WEIGHTS_ENV = "FLEETSLAM_SUPERPOINT_WEIGHTS"


def require_torch():
    """The torch module; FleetslamError (one line saying how to install it) without it."""
    try:
        import torch
    except ImportError:
        raise FleetslamError(INSTALL_HINT) from None
    return torch


def shipped_weights() -> Path:
    """The weights file shipped in the package (merge/weights/superpoint_maps.npz)."""
    return Path(str(resources.files("fleetslam.merge") / "weights" / WEIGHTS_NAME))


def default_weights() -> Path:
    """The weights ``--detector superpoint`` loads: $FLEETSLAM_SUPERPOINT_WEIGHTS when set,
    else the shipped ones."""
    chosen = os.environ.get(WEIGHTS_ENV)
    return Path(chosen) if chosen else shipped_weights()


@dataclass(frozen=True)
class SuperPointConfig:
    """Network shape: encoder ``channels`` per level (four levels, three poolings), ``head``
    channels of both heads, ``descriptor_dim`` (D)."""

    channels: tuple[int, int, int, int] = (16, 32, 64, 64)
    head: int = 64
    descriptor_dim: int = 64

    def __post_init__(self):
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))


@dataclass(frozen=True)
class DetectOptions:
    """Keypoint selection on the heatmap: probability >= ``threshold``, local maxima within
    ``nms_radius`` pixels, at most ``max_keypoints`` (highest first), none within ``border``
    pixels of the image edge (the zero padding of the convolutions is no map structure)."""

    # the trained heatmap peaks at 0.05-0.3 on corners: 0.001 keeps weaker wall ends too
    # (about 40 keypoints on a 13 x 10 m office window at 0.1 m against 23 at 0.01)
    threshold: float = 0.001
    nms_radius: int = 4
    max_keypoints: int = 1500
    border: int = 4


@functools.lru_cache(maxsize=1)
def _classes():
    """The torch modules, defined on first use so that importing this file needs no torch."""
    torch = require_torch()
    nn = torch.nn

    def block(cin: int, cout: int) -> nn.Sequential:
        return nn.Sequential(
            nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(True)
        )

    class SuperPointNet(nn.Module):
        """Encoder + keypoint head + descriptor head; ``forward(x)`` with x (B, 1, H, W) in
        [0, 1], H and W multiples of 8, returns (logits (B, 65, H/8, W/8), raw descriptors
        (B, D, H/8, W/8), not normalised)."""

        def __init__(self, config: SuperPointConfig):
            super().__init__()
            self.config = config
            c1, c2, c3, c4 = config.channels
            layers, cin = [], 1
            for i, c in enumerate((c1, c2, c3, c4)):
                layers += [block(cin, c), block(c, c)]
                if i < 3:
                    layers.append(nn.MaxPool2d(2))
                cin = c
            self.encoder = nn.Sequential(*layers)
            self.detector = nn.Sequential(block(c4, config.head), nn.Conv2d(config.head, 65, 1))
            self.descriptor = nn.Sequential(
                block(c4, config.head), nn.Conv2d(config.head, config.descriptor_dim, 1)
            )

        def forward(self, x):
            f = self.encoder(x)
            return self.detector(f), self.descriptor(f)

    return SuperPointNet


def build_model(config: SuperPointConfig | None = None):
    """A freshly initialised ``SuperPointNet`` (needs torch)."""
    return _classes()(config or SuperPointConfig())


def parameter_count(model) -> int:
    """Trainable parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def save_weights(model, path: str | Path, meta: dict | None = None) -> Path:
    """Write ``model``'s state (parameters and BatchNorm statistics) as float16 arrays and its
    config as JSON into an .npz at ``path``, atomically (an interrupted write leaves the file
    that was there). ``meta``: plain JSON-able facts stored beside (seed, steps, losses)."""
    path = Path(path)
    arrays = {
        k: v.detach().cpu().numpy().astype(np.float16 if v.is_floating_point() else np.int64)
        for k, v in model.state_dict().items()
    }
    arrays["__config__"] = np.array(json.dumps(asdict(model.config)))
    arrays["__meta__"] = np.array(json.dumps(meta or {}))
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return write_atomic(path, buffer.getvalue())


def load_weights(path: str | Path):
    """A ``SuperPointNet`` in eval mode from an .npz written by ``save_weights``;
    FleetslamError for a missing or unreadable file."""
    torch = require_torch()
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            config = SuperPointConfig(**json.loads(str(z["__config__"])))
            state = {
                k: torch.from_numpy(z[k].astype(np.float32 if z[k].dtype.kind == "f" else np.int64))
                for k in z.files
                if not k.startswith("__")
            }
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise FleetslamError(f"cannot read SuperPoint weights {path}: {e}") from None
    model = build_model(config)
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        raise FleetslamError(f"SuperPoint weights {path} do not fit the network: {e}") from None
    return model.eval()


def weights_meta(path: str | Path) -> dict:
    """The ``meta`` stored with the weights (no torch needed)."""
    with np.load(Path(path), allow_pickle=False) as z:
        return json.loads(str(z["__meta__"]))


@functools.lru_cache(maxsize=4)
def _cached_model(path: str):
    # weights are read once per process and never changed: an lru_cache, like FEATURE_CACHE
    return load_weights(path)


def to_tensor(image: np.ndarray):
    """A uint8 image (H, W) as a float tensor (1, 1, H', W') in [0, 1], padded on the bottom
    and right to multiples of 8 with the unknown grey (128) the merger renders around maps."""
    torch = require_torch()
    h, w = image.shape
    ph, pw = -h % CELL, -w % CELL
    padded = np.pad(image, ((0, ph), (0, pw)), constant_values=128) if ph or pw else image
    return torch.from_numpy(np.ascontiguousarray(padded, np.float32) / 255.0)[None, None]


def heatmap_from_logits(logits):
    """Keypoint probability per pixel (B, H, W) from cell logits (B, 65, Hc, Wc): softmax over
    the 65 classes, dustbin dropped, the 64 channels laid out as the 8x8 pixels of their cell
    (channel k = row k // 8, column k % 8 of the cell)."""
    torch = require_torch()
    prob = torch.softmax(logits, 1)[:, :-1]
    return torch.nn.functional.pixel_shuffle(prob, CELL)[:, 0]


def sample_descriptors(coarse, points: np.ndarray):
    """Descriptors (N, D) float32, unit L2 norm, sampled bilinearly from the coarse map
    (1, D, Hc, Wc) at OpenCV pixel points (N, 2): cell j covers pixels 8j..8j+7, its centre
    at pixel 8j + 3.5 (align_corners=False sampling)."""
    torch = require_torch()
    if len(points) == 0:
        return np.zeros((0, coarse.shape[1]), np.float32)
    hc, wc = coarse.shape[-2:]
    pts = torch.from_numpy(np.asarray(points, np.float32))
    grid = torch.stack(
        [(pts[:, 0] + 0.5) / (CELL * wc) * 2 - 1, (pts[:, 1] + 0.5) / (CELL * hc) * 2 - 1], -1
    )
    d = torch.nn.functional.grid_sample(coarse, grid[None, None], align_corners=False)
    d = torch.nn.functional.normalize(d[0, :, 0].T, dim=1)
    return d.numpy().astype(np.float32)


def select_keypoints(
    heat: np.ndarray, o: DetectOptions, mask: np.ndarray | None = None
) -> np.ndarray:
    """Keypoints (N, 3) as (x, y, probability) from a heatmap (H, W): local maxima within
    ``o.nms_radius`` above ``o.threshold``, off the border and where ``mask`` is nonzero,
    strongest first, at most ``o.max_keypoints``."""
    size = 2 * o.nms_radius + 1
    peaks = (heat >= o.threshold) & (heat >= cv2.dilate(heat, np.ones((size, size), np.uint8)))
    b = o.border
    if b > 0:
        peaks[:b], peaks[-b:], peaks[:, :b], peaks[:, -b:] = False, False, False, False
    if mask is not None:
        peaks &= mask[: heat.shape[0], : heat.shape[1]] > 0
    ys, xs = np.nonzero(peaks)
    score = heat[ys, xs]
    order = np.argsort(-score, kind="stable")[: o.max_keypoints]
    return np.stack([xs[order], ys[order], score[order]], -1).astype(np.float64).reshape(-1, 3)


class SuperPoint:
    """The network on one image: ``run(image)`` -> (heatmap (H, W), coarse descriptors)."""

    def __init__(self, model, options: DetectOptions | None = None):
        self.model, self.options = model, options or DetectOptions()

    def run(self, image: np.ndarray):
        torch = require_torch()
        h, w = image.shape
        with torch.inference_mode():
            logits, desc = self.model(to_tensor(image))
            heat = heatmap_from_logits(logits)[0, :h, :w].numpy()
        return heat, desc


class SuperPointFeature2D:
    """SuperPoint behind the two calls merge.features.FeatureExtractor makes of a cv2.Feature2D:
    ``detect(image, mask) -> [cv2.KeyPoint]`` and ``compute(image, keypoints) -> (keypoints,
    descriptors float32 (N, D))``. The network runs once per image: ``detect`` keeps the
    image's coarse descriptor map for the ``compute`` that follows on the same image."""

    def __init__(self, weights: str | Path | None = None, options: DetectOptions | None = None):
        path = str(default_weights() if weights is None else weights)
        self.net = SuperPoint(_cached_model(path), options)
        self._last: tuple[np.ndarray, object] | None = None

    def detect(self, image: np.ndarray, mask: np.ndarray | None = None) -> list[cv2.KeyPoint]:
        heat, desc = self.net.run(image)
        self._last = (image, desc)
        kps = select_keypoints(heat, self.net.options, mask)
        # size: one cell (the scale the descriptor sees); angle -1: none assigned
        return [cv2.KeyPoint(float(x), float(y), float(CELL), -1, float(p)) for x, y, p in kps]

    def compute(self, image: np.ndarray, keypoints):
        if self._last is None or self._last[0] is not image:
            _, desc = self.net.run(image)
        else:
            desc = self._last[1]
        self._last = None
        pts = np.array([kp.pt for kp in keypoints], np.float64).reshape(-1, 2)
        return list(keypoints), sample_descriptors(desc, pts)
