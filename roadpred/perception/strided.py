"""Strided fast mode: the patch network slid over whole images with ordinary (stride-2) pooling.

An approximation for quick runs, not the paper's full-resolution inference
(:mod:`roadpred.perception.dense`). Each branch runs :func:`~roadpred.perception.network.branch_features`
unchanged on its padded normalized level, so its output ``k`` is *exactly* the patch-wise output at
level pixel ``u = k * s`` with ``s = 2**np`` (4 for the default ``np = 2``): the features are computed
on a grid ``s`` times coarser per axis, ``s**2`` times cheaper in the last block. Each level's
contribution to the output logits (its slice of the fully connected layer) is interpolated bilinearly
from that grid to every level pixel (held constant past the last grid point), mapped to level 0 like
the dense path (level-0 pixel ``r`` uses level pixel ``r // 2**l``), and summed with the bias.

At level-0 pixels whose every level pixel lies on its grid (for ``nl = 1``: rows and columns that are
multiples of ``s``) the result equals :func:`~roadpred.perception.dense.dense_logits` exactly.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from roadpred.perception.metrics import N_CLASSES
from roadpred.perception.network import (
    MultiScaleCNN,
    branch_features,
    check_image,
    normalized_pyramid,
    pad_levels,
)


def _interpolate_axis(x: torch.Tensor, n_out: int, stride: int, dim: int) -> torch.Tensor:
    """Linear interpolation along ``dim`` from grid points ``k * stride`` to positions ``0 .. n_out-1``."""
    n_grid = x.shape[dim]
    position = torch.arange(n_out, dtype=torch.float64, device=x.device) / stride
    k0 = position.floor().long().clamp(max=n_grid - 1)
    k1 = (k0 + 1).clamp(max=n_grid - 1)
    t = (position - k0.double()).clamp(0.0, 1.0).to(x.dtype)
    shape = [1] * x.ndim
    shape[dim] = n_out
    t = t.view(shape)
    return x.index_select(dim, k0) * (1 - t) + x.index_select(dim, k1) * t


def strided_logits(net: MultiScaleCNN, image: torch.Tensor) -> torch.Tensor:
    """Approximate class logits for every pixel (see module docstring).

    Parameters
    ----------
    net : MultiScaleCNN
    image : (B, 1, H, W) float
        Intensities in [0, 1].

    Returns
    -------
    (B, 6, H, W) float
    """
    check_image(image)
    topology = net.topology
    height, width = image.shape[-2:]
    stride = 2**topology.n_pool
    levels = normalized_pyramid(image, topology.n_levels)
    padded = pad_levels(levels, topology.patch_size)
    weight = net.classifier.weight.view(N_CLASSES, topology.n_levels, topology.block_channels[-1], 1, 1)
    logits = net.classifier.bias.view(1, N_CLASSES, 1, 1).expand(image.shape[0], -1, height, width).clone()
    for level, (blocks, level_input, level_image) in enumerate(zip(net.branches, padded, levels, strict=True)):
        h_l, w_l = level_image.shape[-2:]
        grid = F.conv2d(branch_features(blocks, level_input), weight[:, level])
        n_rows, n_cols = (h_l - 1) // stride + 1, (w_l - 1) // stride + 1
        grid = grid[..., :n_rows, :n_cols]
        full = _interpolate_axis(_interpolate_axis(grid, h_l, stride, -2), w_l, stride, -1)
        _add_upsampled(logits, full, 2**level)
    return logits


def _add_upsampled(logits: torch.Tensor, level_logits: torch.Tensor, factor: int) -> None:
    """``logits`` (B, C, H, W) += ``level_logits`` (B, C, h, w) at level-0 pixel ``r`` taken from level pixel
    ``r // factor`` (in place). Where ``h * factor == H`` and ``w * factor == W`` this is a broadcast add over a
    (B, C, h, factor, w, factor) view, no gathered copy; the sums are the same floats either way."""
    b, c, height, width = logits.shape
    h_l, w_l = level_logits.shape[-2:]
    if factor == 1 and (h_l, w_l) == (height, width):
        logits += level_logits
    elif h_l * factor == height and w_l * factor == width:
        logits.view(b, c, h_l, factor, w_l, factor).add_(level_logits[:, :, :, None, :, None])
    else:
        rows = torch.arange(height, device=logits.device) // factor
        cols = torch.arange(width, device=logits.device) // factor
        logits += level_logits.index_select(-2, rows).index_select(-1, cols)
