"""Dense training on image crops: aligned crops of the normalized pyramid and class-balanced pixel masks.

A crop of ``h x w`` output pixels with origin ``(r0, c0)`` needs, at pyramid level ``l``, the rows
``r0 / 2**l .. r0 / 2**l + h / 2**l + P - 2`` (and likewise columns) of the level after
:func:`~roadpred.perception.network.pad_levels` - the patches of its pixels. With ``r0``, ``c0``,
``h``, ``w`` multiples of ``2**(nl - 1)`` these windows have the same size for every crop, so crops of
different frames stack into one batch, and :func:`crop_logits` of them equals
:func:`~roadpred.perception.dense.dense_logits` of the whole image cut to the crop (tested). The
pyramid and its local normalization are computed on the whole image, as at inference.

:class:`CropBatches` places each crop around a pixel from
:class:`~roadpred.perception.data.ClassBalancedSampler` and weights the crop pixels either by counts
of a class-balanced draw (``balance="sample"``, the paper's "equal but random" examples per class:
the weighted loss is exactly the mean patch-wise loss over the drawn pixels) or by their expectation,
inverse class frequency within the batch (``balance="inverse"``).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from roadpred.perception.data import (
    ClassBalancedSampler,
    DataError,
    RoadpredDataset,
    inverse_frequency_weights,
    pixel_weights,
    sample_balanced_pixels,
    weighted_cross_entropy,
)
from roadpred.perception.dense import dense_branch_features
from roadpred.perception.metrics import N_CLASSES
from roadpred.perception.network import MultiScaleCNN, Topology, normalized_pyramid, pad_levels

BALANCE_MODES = ("sample", "inverse")


def crop_logits(net: MultiScaleCNN, level_crops: list[torch.Tensor], height: int, width: int) -> torch.Tensor:
    """Dense logits of aligned crops (equal to ``dense_logits`` of the whole image, cropped).

    Parameters
    ----------
    net : MultiScaleCNN
    level_crops : list of (B, 1, height / 2**l + P - 1, width / 2**l + P - 1) float
        Window of level ``l`` of the padded normalized pyramid (module docstring).
    height, width : int
        Crop size [level-0 pixels], multiples of ``2**(nl - 1)``.

    Returns
    -------
    (B, 6, height, width) float
    """
    topo = net.topology
    weight = net.classifier.weight.view(N_CLASSES, topo.n_levels, topo.block_channels[-1], 1, 1)
    logits = net.classifier.bias.view(1, N_CLASSES, 1, 1)
    for level, (blocks, x) in enumerate(zip(net.branches, level_crops, strict=True)):
        h_l, w_l = height >> level, width >> level
        features = dense_branch_features(blocks, x)[..., :h_l, :w_l]
        level_logits = F.conv2d(features, weight[:, level])
        rows = torch.arange(height, device=level_logits.device) >> level
        cols = torch.arange(width, device=level_logits.device) >> level
        logits = logits + level_logits.index_select(-2, rows).index_select(-1, cols)
    return logits


def cut_crop(levels: list[torch.Tensor], r0: int, c0: int, size: int, patch_size: int) -> list[torch.Tensor]:
    """Per-level windows of a ``size x size`` crop at ``(r0, c0)`` from :func:`pad_levels` output."""
    out = []
    for level, padded in enumerate(levels):
        a, b, n = r0 >> level, c0 >> level, size >> level
        out.append(padded[:, :, a : a + n + patch_size - 1, b : b + n + patch_size - 1])
    return out


@dataclass(frozen=True)
class CropBatch:
    """One training batch of ``B`` square crops of side ``size``.

    Attributes
    ----------
    crops : list of (B, 1, size / 2**l + P - 1, ...) float
        Network input per pyramid level (for :func:`crop_logits`).
    labels : (B, size, size) int64
    weights : (B, size, size) float32
        Per-pixel loss weights (class-balanced).
    frames, rows, cols : (B,) int64
        Dataset index and crop origin [pixels] of each crop.
    """

    crops: list[torch.Tensor]
    labels: torch.Tensor
    weights: torch.Tensor
    frames: np.ndarray
    rows: np.ndarray
    cols: np.ndarray

    @property
    def size(self) -> int:
        return int(self.labels.shape[-1])


def batch_loss(net: MultiScaleCNN, batch: CropBatch) -> torch.Tensor:
    """Class-balanced cross-entropy of a :class:`CropBatch` (scalar)."""
    return weighted_cross_entropy(crop_logits(net, batch.crops, batch.size, batch.size), batch.labels, batch.weights)


class CropBatches:
    """Class-balanced crop batches of a data set.

    Parameters
    ----------
    dataset : RoadpredDataset
    topology : Topology
    crop_px : int
        Crop side [pixels], a multiple of ``2**(nl - 1)`` that fits the images.
    crops_per_step : int
    samples_per_class : int
        Pixels drawn per class present in a batch (``balance="sample"``).
    balance : {"sample", "inverse"}
    cache_frames : int
        Padded pyramids kept in memory (least recently used dropped).
    """

    def __init__(self, dataset: RoadpredDataset, topology: Topology, *, crop_px: int, crops_per_step: int,
                 samples_per_class: int, balance: str = "sample", cache_frames: int = 64) -> None:
        if len(dataset) == 0:
            raise DataError("the training split holds no frames")
        if balance not in BALANCE_MODES:
            raise ValueError(f"balance must be one of {BALANCE_MODES}, got {balance!r}")
        self.dataset, self.topology = dataset, topology
        self.crop_px, self.crops_per_step, self.samples_per_class = crop_px, crops_per_step, samples_per_class
        self.balance = balance
        self.labels = dataset.load_labels()
        self.sampler = ClassBalancedSampler(self.labels)
        self.align = 2 ** (topology.n_levels - 1)
        height, width = self.labels.shape[1:]
        if crop_px % self.align or crop_px > min(height, width) // self.align * self.align:
            raise DataError(
                f"crop of {crop_px} px must be a multiple of {self.align} that fits the {width}x{height} images"
            )
        self._cache: OrderedDict[int, list[torch.Tensor]] = OrderedDict()
        self._cache_frames = cache_frames

    def levels(self, index: int) -> list[torch.Tensor]:
        """Padded normalized pyramid ``[(1, 1, H_l + P - 1, W_l + P - 1)]`` of frame ``index``."""
        if index in self._cache:
            self._cache.move_to_end(index)
            return self._cache[index]
        image = self.dataset[index]["image"][None]
        with torch.no_grad():
            levels = pad_levels(normalized_pyramid(image, self.topology.n_levels), self.topology.patch_size)
        self._cache[index] = levels
        if len(self._cache) > self._cache_frames:
            self._cache.popitem(last=False)
        return levels

    def origins(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Aligned crop origins ``(r0, c0)`` [pixels] near anchor pixels, crops inside the image."""
        height, width = self.labels.shape[1:]
        size, a = self.crop_px, self.align
        r0 = np.clip(rows - size // 2, 0, height - size) // a * a
        c0 = np.clip(cols - size // 2, 0, width - size) // a * a
        return r0, c0

    def batch(self, rng: np.random.Generator) -> CropBatch:
        """Draw one batch (a pure function of the ``rng`` state and the data)."""
        size = self.crop_px
        anchors = self.sampler.draw(self.crops_per_step, rng)
        r0, c0 = self.origins(anchors.row, anchors.col)
        per_level: list[list[torch.Tensor]] = [[] for _ in range(self.topology.n_levels)]
        labels = []
        for f, r, c in zip(anchors.frame, r0, c0, strict=True):
            for level, window in enumerate(cut_crop(self.levels(int(f)), int(r), int(c), size,
                                                    self.topology.patch_size)):
                per_level[level].append(window)
            labels.append(self.labels[f, r : r + size, c : c + size])
        labels_np = np.stack(labels)
        if self.balance == "sample":
            weights = pixel_weights(sample_balanced_pixels(labels_np, self.samples_per_class, rng), labels_np.shape)
        else:
            weights = inverse_frequency_weights(labels_np)
        return CropBatch(crops=[torch.cat(w) for w in per_level],
                         labels=torch.from_numpy(labels_np.astype(np.int64)),
                         weights=torch.from_numpy(weights), frames=anchors.frame.copy(),
                         rows=r0.astype(np.int64), cols=c0.astype(np.int64))
