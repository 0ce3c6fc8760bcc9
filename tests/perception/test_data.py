"""RoadpredDataset, drive splits, evaluation-seed refusal, class-balanced sampling and the balanced loss."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from roadpred.perception.data import (
    ClassBalancedSampler,
    DataError,
    RoadpredDataset,
    assign_splits,
    collate_frames,
    inverse_frequency_weights,
    pixel_weights,
    sample_balanced_pixels,
    weighted_cross_entropy,
)
from roadpred.perception.dense import dense_logits
from roadpred.perception.network import build_network, patch_logits

from .conftest import FRAMES, SEEDS, copy_with_seed
from .tamper import resign

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# --- data set reading -------------------------------------------------------------------------------


def test_items_have_documented_shapes(tiny_data):
    ds = RoadpredDataset(tiny_data, split="all")
    assert len(ds) == FRAMES * len(SEEDS) and ds.resolution == (160, 120)
    item = ds[0]
    assert item["image"].shape == (1, 120, 160) and item["image"].dtype == torch.float32
    assert 0.0 <= float(item["image"].min()) and float(item["image"].max()) <= 1.0
    assert item["label"].shape == (120, 160) and item["label"].dtype == torch.int64
    assert set(np.unique(item["label"].numpy())) <= {0, 1, 2, 3, 4, 5, 255}
    assert item["calib"]["image_size"] == {"width_px": 160, "height_px": 120}
    assert item["road_course"]["x_m"].shape == (101,) and item["seed"] == SEEDS[0]
    batch = collate_frames([ds[0], ds[1]])
    assert batch["image"].shape == (2, 1, 120, 160) and batch["label"].shape == (2, 120, 160)


def test_resolution_resizes_images_labels_and_intrinsics(tiny_data):
    native = RoadpredDataset(tiny_data[0])
    small = RoadpredDataset(tiny_data[0], resolution=(80, 60))
    item = small[0]
    assert item["image"].shape == (1, 60, 80) and item["label"].shape == (60, 80)
    assert set(np.unique(item["label"].numpy())) <= set(np.unique(native[0]["label"].numpy()))
    k0, k1 = native[0]["calib"]["intrinsics"], item["calib"]["intrinsics"]
    assert k1["fx"] == pytest.approx(k0["fx"] / 2) and k1["cx"] == pytest.approx((k0["cx"] + 0.5) / 2 - 0.5)


def test_splits_are_by_drive_disjoint_and_deterministic(tiny_data):
    parts = {s: RoadpredDataset(tiny_data, split=s) for s in ("train", "val", "eval")}
    drives = [set(p.drives) for p in parts.values()]
    assert all(len(d) == 1 for d in drives)  # 3 drives: one each
    assert set.union(*drives) == {("tiny", s) for s in SEEDS}
    assert sum(len(p) for p in parts.values()) == FRAMES * len(SEEDS)
    again = RoadpredDataset(list(reversed(tiny_data)), split="val")
    assert again.drives == parts["val"].drives


def test_assign_splits_rule():
    drives = [("mix.rain", s) for s in range(40)]
    split = assign_splits(drives + drives[:5], (0.1, 0.2))
    assert len(split) == 40
    counts = {k: sum(v == k for v in split.values()) for k in ("train", "val", "eval")}
    assert counts == {"train": 28, "val": 4, "eval": 8}
    assert assign_splits(list(reversed(drives)), (0.1, 0.2)) == split
    with pytest.raises(ValueError, match="fractions"):
        assign_splits(drives, (0.6, 0.5))


def test_evaluation_seeds_refused_for_training(tiny_data, tmp_path):
    bad = resign(copy_with_seed(tiny_data[0], tmp_path / "a_regular", 1001), "frames.jsonl")
    for split in ("train", "val"):
        with pytest.raises(DataError, match="1001"):
            RoadpredDataset([bad], split=split, fractions=(0.0, 0.0))
    assert len(RoadpredDataset([bad], split="all")) == FRAMES  # evaluation may read it


def test_bad_data_sets_raise(tiny_data, tmp_path):
    with pytest.raises(DataError, match="manifest.json"):
        RoadpredDataset(tmp_path / "nothing")
    no_labels = tmp_path / "no_labels"
    shutil.copytree(tiny_data[0], no_labels)
    shutil.rmtree(no_labels / "labels")
    with pytest.raises(DataError, match="no labels"):
        RoadpredDataset(no_labels)
    assert len(RoadpredDataset(no_labels, require_labels=False)) == FRAMES
    with pytest.raises(DataError, match="split"):
        RoadpredDataset(tiny_data, split="test")


# --- class-balanced sampling ------------------------------------------------------------------------


def _imbalanced_labels(rng):
    labels = rng.choice(3, size=(4, 30, 40), p=(0.9, 0.09, 0.01)).astype(np.uint8)
    labels[:, :2] = 255  # an ignored band
    labels[0, 10, 10] = 4  # one vru pixel
    return labels


def test_sampler_draws_classes_equally_and_correctly():
    rng = np.random.default_rng(0)
    labels = _imbalanced_labels(rng)
    sampler = ClassBalancedSampler(labels)
    assert list(sampler.classes) == [0, 1, 2, 4]
    draw = sampler.draw(20000, np.random.default_rng(1))
    assert np.array_equal(labels[draw.frame, draw.row, draw.col], draw.cls)  # right class, never 255
    counts = np.bincount(draw.cls, minlength=6)[[0, 1, 2, 4]]
    assert np.all(np.abs(counts / 20000 - 0.25) < 0.02)
    again = sampler.draw(20000, np.random.default_rng(1))
    assert np.array_equal(again.row, draw.row) and np.array_equal(again.frame, draw.frame)


def test_balanced_pixel_weights():
    rng = np.random.default_rng(2)
    labels = _imbalanced_labels(rng)
    flat = sample_balanced_pixels(labels, 50, rng)
    weights = pixel_weights(flat, labels.shape)
    assert weights.sum() == 4 * 50 and weights[labels == 255].sum() == 0
    for c in (0, 1, 2, 4):
        assert weights[labels == c].sum() == 50
    expected = inverse_frequency_weights(labels)
    assert expected.sum() == pytest.approx(1.0)
    for c in (0, 1, 2, 4):
        assert expected[labels == c].sum() == pytest.approx(0.25)


def test_weighted_dense_loss_equals_mean_patch_loss_on_sampled_pixels():
    """The balanced mask trains exactly what patch-wise sampling would (paper: class-balanced patches)."""
    gen = torch.Generator().manual_seed(0)
    net = build_network("topo-2-1-16", generator=gen)
    image = torch.rand(2, 1, 38, 52, generator=gen)
    rng = np.random.default_rng(4)
    labels = rng.choice(6, size=(2, 38, 52), p=(0.5, 0.3, 0.1, 0.05, 0.03, 0.02))
    labels[:, :, :3] = 255
    flat = sample_balanced_pixels(labels, 20, rng)
    weights = torch.from_numpy(pixel_weights(flat, labels.shape))
    labels_t = torch.from_numpy(labels.astype(np.int64))
    with torch.no_grad():
        dense = weighted_cross_entropy(dense_logits(net, image), labels_t, weights)
        b, r, c = np.unravel_index(flat, labels.shape)
        patch = patch_logits(net, image, torch.from_numpy(r), torch.from_numpy(c), batch_index=torch.from_numpy(b))
        reference = F.cross_entropy(patch, torch.from_numpy(labels[b, r, c].astype(np.int64)))
    assert float(dense) == pytest.approx(float(reference), rel=1e-5)
    assert np.std(patch.numpy()) > 1e-3  # a live network, not a constant output


def test_weighted_cross_entropy_rejects_zero_weights():
    with pytest.raises(ValueError, match="positive"):
        weighted_cross_entropy(torch.zeros(1, 6, 2, 2), torch.zeros(1, 2, 2, dtype=torch.long), torch.zeros(1, 2, 2))
