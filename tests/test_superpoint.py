"""SuperPoint for occupancy maps (merge.superpoint, merge.superpoint_training, fleetslam
train-features). Without torch (CI installs only '.[test]') the torch tests skip and the
one-line error for choosing superpoint is still tested (torch hidden where it is installed)."""

import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from fleetslam.merge.features import check_combination
from fleetslam.merge.superpoint_training import (
    Schedule,
    Source,
    apply,
    cell_labels,
    compose,
    correspondence,
    invert,
    similarity,
)
from fleetslam.scenarios.cli import app
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.map_server import write_map
from fleetslam.slam.occupancy_map import OccupancyMap


@pytest.fixture
def no_torch(monkeypatch):
    """As if torch were not installed: ``import torch`` raises ImportError."""
    monkeypatch.setitem(sys.modules, "torch", None)


def tiny_map(tmp_path, name: str) -> str:
    prob = np.zeros((40, 40), np.float32)
    prob[[0, -1], :] = prob[:, [0, -1]] = 1.0
    return str(write_map(OccupancyMap(prob, 0.1), tmp_path / f"{name}.yaml"))


def test_choosing_superpoint_without_torch_is_one_line_exit_2(tmp_path, no_torch):
    files = [tiny_map(tmp_path, "a"), tiny_map(tmp_path, "b")]
    args = ["merge", *files, "--out", str(tmp_path / "out")]
    res = CliRunner().invoke(app, [*args, "--detector", "superpoint", "--descriptor", "superpoint"])
    assert res.exit_code == 2
    lines = [line for line in res.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "superpoint needs PyTorch" in lines[0]
    assert "pip install -e '.[learned]'" in lines[0]
    assert not (tmp_path / "out").exists()  # refused before any work


def test_superpoint_descriptor_needs_its_detector():
    with pytest.raises(FleetslamError, match="needs superpoint keypoints"):
        check_combination("kaze", "superpoint")


def test_train_features_refuses_bad_minutes(tmp_path):
    res = CliRunner().invoke(app, ["train-features", "--out", str(tmp_path), "--minutes", "0"])
    assert res.exit_code == 2 and "--minutes" in res.output


def test_similarity_maths():
    a = similarity(0.7, 1.1, 3.0, -2.0)
    b = similarity(-2.0, 0.9, 10.0, 4.0)
    p = np.random.default_rng(0).uniform(0, 100, (20, 2))
    assert np.allclose(apply(compose(invert(a), a), p), p)
    assert np.allclose(apply(compose(b, a), p), apply(b, apply(a, p)))
    s, inside = correspondence(np.array([[1.0, 0, 0], [0, 1.0, 0]]), 4, 5)
    assert inside.all() and np.array_equal(s, np.eye(20, dtype=bool))  # 8 px: only itself


def test_cell_labels_index_pixels_within_cells():
    labels = cell_labels(np.array([[9.0, 17.0], [100.0, 3.0]]), 32, 32, np.random.default_rng(0))
    assert labels.shape == (4, 4)
    assert labels[2, 1] == 1 * 8 + 1  # pixel (x=9, y=17): cell (2, 1), row 1 column 1 inside
    assert (labels == 64).sum() == 15  # the point outside the image is dropped


# --- with torch -------------------------------------------------------------------------------


def floorplan_image(pixel_size=0.1) -> np.ndarray:
    from fleetslam.merge.superpoint_training import render
    from fleetslam.scenarios.feature_training import floorplan_matrix

    return render(floorplan_matrix("office", pixel_size))


def test_head_shapes_and_size():
    torch = pytest.importorskip("torch")
    from fleetslam.merge.superpoint import build_model, parameter_count

    model = build_model().eval()
    with torch.inference_mode():
        logits, desc = model(torch.zeros(2, 1, 64, 96))
    assert logits.shape == (2, 65, 8, 12) and desc.shape == (2, 64, 8, 12)
    assert 200_000 < parameter_count(model) < 250_000  # as the module docstring says


def test_shipped_weights_find_keypoints_on_a_floorplan():
    pytest.importorskip("torch")
    from fleetslam.merge.superpoint import SuperPointFeature2D, shipped_weights, weights_meta

    assert shipped_weights().is_file() and shipped_weights().stat().st_size < 1_000_000
    assert weights_meta(shipped_weights())["stage"] == "done"
    image = floorplan_image()
    sp = SuperPointFeature2D()
    kps = sp.detect(image, None)
    kps, desc = sp.compute(image, kps)
    pts = np.array([kp.pt for kp in kps])
    h, w = image.shape
    assert len(kps) >= 50
    assert (pts >= 0).all() and (pts[:, 0] < w).all() and (pts[:, 1] < h).all()
    assert desc.dtype == np.float32 and desc.shape == (len(kps), 64)
    assert np.allclose(np.linalg.norm(desc, axis=1), 1.0, atol=1e-5)
    # on walls (dark after rendering), not in blank free space or unknown
    near = image[pts[:, 1].astype(int), pts[:, 0].astype(int)]
    assert np.median(near) < 128


def test_mask_limits_detection():
    pytest.importorskip("torch")
    from fleetslam.merge.superpoint import SuperPointFeature2D

    image = floorplan_image()
    mask = np.zeros(image.shape, np.uint8)
    mask[:, : image.shape[1] // 2] = 255
    pts = np.array([kp.pt for kp in SuperPointFeature2D().detect(image, mask)])
    assert len(pts) and (pts[:, 0] < image.shape[1] // 2).all()


def tiny_sources():
    from fleetslam.scenarios.feature_training import floorplan_matrix

    return [Source("office@0.1", floorplan_matrix("office", 0.1), 0.1)]


TINY = Schedule(
    magicpoint_steps=40,
    views=4,
    adaptation_warps=3,
    joint_steps=6,
    batch=4,
    patch=64,
    view_size=96,
    checkpoint_every=10,
)


def test_tiny_training_decreases_the_loss(tmp_path):
    pytest.importorskip("torch")
    from fleetslam.merge.superpoint import load_weights
    from fleetslam.merge.superpoint_training import train

    res = train(tiny_sources(), tmp_path, TINY, seed=3)
    mp = res.log.magicpoint
    assert len(mp) == 4 and mp[-1] < mp[0]
    assert len(res.log.joint_descriptor) == 1 and np.isfinite(res.log.joint_descriptor[0])
    assert load_weights(res.weights) is not None  # the checkpoint loads back
    assert (tmp_path / "training.json").is_file()


def test_same_seed_same_weights(tmp_path):
    pytest.importorskip("torch")
    from dataclasses import replace

    from fleetslam.merge.superpoint_training import train

    short = replace(TINY, magicpoint_steps=10, joint_steps=2)
    a = train(tiny_sources(), tmp_path / "a", short, seed=5).weights
    b = train(tiny_sources(), tmp_path / "b", short, seed=5).weights
    with np.load(a) as za, np.load(b) as zb:
        assert all(np.array_equal(za[k], zb[k]) for k in za.files if not k.startswith("__"))


def test_feature_merger_runs_with_superpoint():
    pytest.importorskip("torch")
    from fleetslam.merge.methods import pair_method
    from fleetslam.scenarios.experiments.map_pairs import window_maps

    maps, truths = window_maps("office", [0.1, 0.1], 0.9, np.random.default_rng(2), 0.5)
    res = pair_method("feature")(
        maps[0], maps[1], rng=np.random.default_rng(0), detector="superpoint",
        descriptor="superpoint", dense_fallback=False,
    )  # fmt: skip
    assert res.keypoints_a > 10 and res.keypoints_b > 10 and res.matches > 0
    if res.accepted:  # when it merges, it merges right
        assert abs(np.angle(np.exp(1j * (res.transform.theta - truths[1].theta)))) < 0.05
