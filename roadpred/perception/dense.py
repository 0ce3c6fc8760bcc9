"""Dense full-resolution inference of :class:`~roadpred.perception.network.MultiScaleCNN`.

Limmer et al. (ITSC 2016), "Scene Labeling", after Giusti et al. (2013) and Thom & Hennig (2016):
the strided patch network is applied to whole images without losing resolution by

1. **overlapping pooling**: every 2x2 max pooling runs with stride 1;
2. **fragmentation** after each pooling: the pooled map is split into the 4 interleaved sub-maps
   ``x[..., di::2, dj::2]`` (``di, dj`` in {0, 1}), stacked along the batch axis, which the next
   block processes independently -- so the subsampling of the strided pooling is kept;
3. **defragmentation** after the last block: the fragmentations are undone in reverse order,
   interleaving the sub-maps back into one map at the resolution of the pyramid level;
4. **upscaling** of lower levels to level-0 resolution and cropping to ``H x W``, by one of two
   modes (``upscale``):

   - ``"nearest"`` (exact): level-0 pixel ``(r, c)`` takes level-``l`` pixel ``(r // 2**l,
     c // 2**l)``, the same alignment as the patch-wise path (and training);
   - ``"linear"``: the level's output is interpolated linearly in rows and columns between the
     centres of those blocks (level-``l`` pixel ``u`` stands for level-0 pixels ``u 2^l .. u 2^l +
     2^l - 1``, centre ``u 2^l + (2^l - 1) / 2``; clamped at the image edges). A coarse level then
     no longer paints its ``2^l x 2^l`` blocks onto the class boundaries: with nearest upscaling a
     road border crosses the image as a staircase of 4-pixel steps (level 2 of a 3-level model),
     and its position jumps with the block grid. The block average of a linear level map is kept;
     level 0 is unchanged. Measured on the bench's 300-frame quick sequences with the default model of the time (topo-3-3-16)
     (ego-lane centre 0-30 m against the trajectory, same pipeline otherwise): A 0.129 -> 0.121,
     C 0.199 -> 0.185, E 0.417 -> 0.328 m (E's left border 0-10 m 0.50 -> 0.36 m). The pipeline,
     ``roadpred evaluate`` and the bench use ``"linear"``; training (validation, bias tuning) and
     the Table I study use the exact ``"nearest"``, so their committed results reproduce.
5. the **fully connected layer as a 1x1 convolution** over the concatenated features of all levels.

Before the first block each normalized level is reflect-padded by the patch margins
``(P // 2, P - 1 - P // 2)`` (:func:`~roadpred.perception.network.pad_levels`), so the output has
one logit vector per input pixel and equals the patch-wise output at every pixel up to float
rounding. Where a pooled map has an odd size it is zero-padded by one row/column at the end before
fragmenting; such positions only feed outputs outside the valid region, which are cropped.

Because nearest-neighbour upscaling commutes with a 1x1 convolution, each level's slice of the output
layer is applied at the level's own resolution and the 6-channel result is upscaled: identical to
upscaling and concatenating the features first, but ``4**l`` times cheaper and without the
``nl * C_last``-channel full-resolution feature map.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from roadpred.perception.network import (
    N_CLASSES,
    MultiScaleCNN,
    check_image,
    normalized_pyramid,
    pad_levels,
)


def fragment(x: torch.Tensor) -> torch.Tensor:
    """Split a map into its 4 interleaved 2x2 sub-maps.

    Parameters
    ----------
    x : (N, C, H, W)
        ``H`` and ``W`` even.

    Returns
    -------
    (4 * N, C, H / 2, W / 2)
        Fragment ``(di, dj)`` of item ``n`` at batch index ``(2 * di + dj) * N + n`` holds
        ``x[n, :, di::2, dj::2]``.
    """
    n, c, h, w = x.shape
    if h % 2 or w % 2:
        raise ValueError(f"fragment needs even spatial sizes, got {h} x {w}")
    x = x.reshape(n, c, h // 2, 2, w // 2, 2).permute(3, 5, 0, 1, 2, 4)
    return x.reshape(4 * n, c, h // 2, w // 2)


def defragment(x: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`fragment`: ``(4 * N, C, h, w)`` -> ``(N, C, 2 * h, 2 * w)``."""
    n4, c, h, w = x.shape
    if n4 % 4:
        raise ValueError(f"defragment needs a batch size divisible by 4, got {n4}")
    x = x.reshape(2, 2, n4 // 4, c, h, w).permute(2, 3, 4, 0, 5, 1)
    return x.reshape(n4 // 4, c, 2 * h, 2 * w)


def _pad_to_even(x: torch.Tensor) -> torch.Tensor:
    """Zero-pad one row/column at the end of odd spatial axes of ``(N, C, H, W)``."""
    h, w = x.shape[-2:]
    if h % 2 or w % 2:
        x = F.pad(x, (0, w % 2, 0, h % 2))
    return x


def overlapping_max_pool(x: torch.Tensor) -> torch.Tensor:
    """2x2 max pooling with stride 1: ``(N, C, H, W)`` -> ``(N, C, H - 1, W - 1)``.

    Without gradients this is two elementwise maxima of shifted views (separable, exact: the same
    values as ``F.max_pool2d(x, 2, stride=1)``), several times faster than torch's CPU
    ``max_pool2d_with_indices`` for stride 1, which was over a quarter of the dense inference time.
    With gradients (training) ``F.max_pool2d`` is kept, so training runs stay bit-identical to
    earlier ones.
    """
    if torch.is_grad_enabled() and x.requires_grad:
        return F.max_pool2d(x, kernel_size=2, stride=1)
    rows = torch.maximum(x[..., :-1, :], x[..., 1:, :])
    return torch.maximum(rows[..., :-1], rows[..., 1:])


def dense_branch_features(blocks: nn.ModuleList, x: torch.Tensor) -> torch.Tensor:
    """Run one branch densely: overlapping pooling + fragmentation, then defragmentation.

    Parameters
    ----------
    blocks : nn.ModuleList
        One branch of :attr:`MultiScaleCNN.branches`.
    x : (B, 1, h + P - 1, w + P - 1) float
        Normalized level padded by the patch margins.

    Returns
    -------
    (B, C_last, >= h, >= w) float
        Output ``[..., i, j]`` equals the strided branch applied to the patch ``x[..., i:i+P, j:j+P]``;
        rows/columns beyond ``h``, ``w`` are padding artefacts to crop.
    """
    n_frag = 0
    for k, convs in enumerate(blocks):
        if k > 0:
            x = fragment(_pad_to_even(overlapping_max_pool(x)))
            n_frag += 1
        for conv in convs:
            x = F.relu(conv(x))
    for _ in range(n_frag):
        x = defragment(x)
    return x


UPSCALE_MODES = ("nearest", "linear")


def _linear_taps(n_out: int, n_in: int, level: int, device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Indices ``i0, i1`` (n_out,) and weight ``w`` of ``i1`` for linear upscaling of a level-``l`` axis.

    Level-``l`` pixel ``u`` stands for the level-0 pixels ``u 2^l .. u 2^l + 2^l - 1`` (the nearest
    alignment), so its centre is ``u 2^l + (2^l - 1) / 2``; level-0 pixel ``r`` sits at the fractional
    level coordinate ``(r - (2^l - 1) / 2) / 2^l``, clamped to the level's extent.
    """
    scale = 2**level
    t = (torch.arange(n_out, device=device, dtype=torch.float64) - 0.5 * (scale - 1)) / scale
    t = t.clamp(0.0, n_in - 1)
    i0 = t.floor().long()
    i1 = torch.clamp(i0 + 1, max=n_in - 1)
    return i0, i1, (t - i0).float()


def _upscale(level_logits: torch.Tensor, height: int, width: int, level: int, mode: str) -> torch.Tensor:
    """Level-``l`` logits (B, 6, h_l, w_l) at level-0 resolution (B, 6, H, W)."""
    device = level_logits.device
    if mode == "nearest" or level == 0:
        rows = torch.arange(height, device=device) // 2**level
        cols = torch.arange(width, device=device) // 2**level
        return level_logits.index_select(-2, rows).index_select(-1, cols)
    r0, r1, wr = _linear_taps(height, level_logits.shape[-2], level, device)
    c0, c1, wc = _linear_taps(width, level_logits.shape[-1], level, device)
    wr, wc = wr.to(level_logits.dtype), wc.to(level_logits.dtype)
    x = level_logits.index_select(-2, r0) * (1 - wr)[:, None] + level_logits.index_select(-2, r1) * wr[:, None]
    return x.index_select(-1, c0) * (1 - wc) + x.index_select(-1, c1) * wc


def dense_logits(net: MultiScaleCNN, image: torch.Tensor, *, upscale: str = "nearest") -> torch.Tensor:
    """Class logits for every pixel of whole images (dense application of the patch network).

    Wrap the call in ``torch.inference_mode()`` when no gradients are needed.

    Parameters
    ----------
    net : MultiScaleCNN
    image : (B, 1, H, W) float
        Intensities in [0, 1], same dtype as the network.

    upscale : ``"nearest"`` or ``"linear"``
        How lower pyramid levels reach level-0 resolution (module docstring, step 4).

    Returns
    -------
    (B, 6, H, W) float
        Logits; with ``upscale="nearest"``, ``[b, :, r, c]`` equals
        :func:`~roadpred.perception.network.patch_logits` at pixel ``(r, c)`` of image ``b``.
    """
    check_image(image)
    if upscale not in UPSCALE_MODES:
        raise ValueError(f"upscale must be one of {', '.join(UPSCALE_MODES)}, got {upscale!r}")
    topology = net.topology
    height, width = image.shape[-2:]
    levels = normalized_pyramid(image, topology.n_levels)
    padded = pad_levels(levels, topology.patch_size)
    channels = topology.block_channels[-1]
    weight = net.classifier.weight.view(N_CLASSES, topology.n_levels, channels, 1, 1)
    logits = net.classifier.bias.view(1, N_CLASSES, 1, 1).expand(image.shape[0], -1, height, width)
    for level, (blocks, level_input, level_image) in enumerate(
        zip(net.branches, padded, levels, strict=True)
    ):
        features = dense_branch_features(blocks, level_input)
        h_l, w_l = level_image.shape[-2:]
        level_logits = F.conv2d(features[..., :h_l, :w_l], weight[:, level])
        # Upscaling to level 0 and cropping to H x W (gathers along rows and columns).
        logits = logits + _upscale(level_logits, height, width, level, upscale)
    return logits
