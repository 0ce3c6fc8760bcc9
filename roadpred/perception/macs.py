"""Analytic multiply-accumulate (MAC) counts of the multi-scale CNN: dense, patch-wise and strided.

One MAC is one multiply and one add (2 FLOPs). Only the convolutions and the output layer are counted
(ReLU, pooling, the pyramid and the local normalization are a few operations per pixel and are left
out; :func:`preprocessing_ops` estimates them). A valid ``k x k`` convolution from ``c_in`` to
``c_out`` channels with an ``h x w`` output costs ``h * w * c_in * c_out * k**2`` MACs.

* :func:`patch_macs`: the strided network on one patch per level (``P x P`` -> ``1 x 1``) plus the
  fully connected layer: the cost of one output pixel when the network is applied patch by patch.
* :func:`dense_macs`: exactly what :func:`~roadpred.perception.dense.dense_logits` computes for a
  frame, shape by shape: each level padded by the patch margins, overlapping pooling, zero padding to
  even sizes, fragmentation (4 times the maps at half the size), and the per-level slice of the output
  layer at the level's resolution. :func:`dense_macs_per_level_pixel` is the same without any border
  overhead (each layer once per level pixel).
* :func:`strided_macs`: what :func:`~roadpred.perception.strided.strided_logits` computes (ordinary
  stride-2 pooling over the padded level, output layer on the coarse grid).

The ratio ``H * W * patch_macs / dense_macs`` is the speed-up that dense inference can give over
patch-wise application: about 50 for ``topo-1-1-16`` and several hundred for ``topo-4-3-32``.
"""

from __future__ import annotations

from roadpred.perception.metrics import N_CLASSES
from roadpred.perception.network import Topology, parse_topology


def _topology(topology: Topology | str) -> Topology:
    return parse_topology(topology) if isinstance(topology, str) else topology


def level_sizes(topology: Topology | str, height: int, width: int) -> list[tuple[int, int]]:
    """``(h_l, w_l)`` of every pyramid level of an ``height x width`` frame [level pixels].

    Level 0 is the frame; level ``l >= 1`` is ``H' / 2**l`` with ``H'`` the height rounded up to a
    multiple of ``2**(nl - 1)`` (:func:`~roadpred.perception.network.build_pyramid`), likewise width.
    """
    topo = _topology(topology)
    if height < 1 or width < 1:
        raise ValueError(f"frame size must be positive, got {height} x {width}")
    step = 2 ** (topo.n_levels - 1)
    h_pad, w_pad = -(-height // step) * step, -(-width // step) * step
    return [(height, width)] + [(h_pad >> level, w_pad >> level) for level in range(1, topo.n_levels)]


def _block_convs(topo: Topology):
    """``(block index, c_in, c_out)`` of every convolution of a branch, in order."""
    c_in = 1
    for k, c_out in enumerate(topo.block_channels):
        for _ in range(topo.n_conv):
            yield k, c_in, c_out
            c_in = c_out


def patch_macs(topology: Topology | str) -> int:
    """MACs of one patch-wise output (all levels' branches on their ``P x P`` patches + output layer)."""
    topo = _topology(topology)
    kk, size, total = topo.kernel**2, topo.patch_size, 0
    block = 0
    for k, c_in, c_out in _block_convs(topo):
        if k != block:  # strided 2x2 pooling between blocks
            size, block = size // 2, k
        size -= topo.kernel - 1
        total += size * size * c_in * c_out * kk
    if size != 1:
        raise AssertionError(f"patch of {topo.patch_size} px does not end in 1 x 1 (got {size})")
    return topo.n_levels * total + N_CLASSES * topo.feature_channels


def dense_macs_per_level_pixel(topology: Topology | str) -> int:
    """MACs per level pixel of one branch with no border overhead (each layer once per pixel)."""
    topo = _topology(topology)
    return sum(c_in * c_out * topo.kernel**2 for _, c_in, c_out in _block_convs(topo)) + \
        N_CLASSES * topo.block_channels[-1]


def dense_macs(topology: Topology | str, height: int, width: int) -> int:
    """MACs of :func:`~roadpred.perception.dense.dense_logits` on one ``height x width`` frame (exact)."""
    topo = _topology(topology)
    kk, margin = topo.kernel**2, topo.patch_size - 1
    total = 0
    for h_l, w_l in level_sizes(topo, height, width):
        n, h, w = 1, h_l + margin, w_l + margin  # fragments, their size
        block = 0
        for k, c_in, c_out in _block_convs(topo):
            if k != block:  # overlapping pooling, zero padding to even, fragmentation
                h, w = h - 1, w - 1
                h, w = (h + h % 2) // 2, (w + w % 2) // 2
                n, block = 4 * n, k
            h, w = h - (topo.kernel - 1), w - (topo.kernel - 1)
            total += n * h * w * c_in * c_out * kk
        total += h_l * w_l * topo.block_channels[-1] * N_CLASSES  # output layer at level resolution
    return total


def strided_macs(topology: Topology | str, height: int, width: int) -> int:
    """MACs of :func:`~roadpred.perception.strided.strided_logits` on one ``height x width`` frame."""
    topo = _topology(topology)
    kk, margin = topo.kernel**2, topo.patch_size - 1
    total = 0
    for h_l, w_l in level_sizes(topo, height, width):
        h, w = h_l + margin, w_l + margin
        block = 0
        for k, c_in, c_out in _block_convs(topo):
            if k != block:
                h, w, block = h // 2, w // 2, k
            h, w = h - (topo.kernel - 1), w - (topo.kernel - 1)
            total += h * w * c_in * c_out * kk
        total += h * w * topo.block_channels[-1] * N_CLASSES
    return total


def preprocessing_ops(topology: Topology | str, height: int, width: int) -> int:
    """Rough multiply-adds of the pyramid and local normalization (two separable 15-tap filters per
    level, each over the padded level) -- small next to the convolutions, reported for context."""
    topo = _topology(topology)
    return sum(2 * 2 * 15 * (h + 14) * (w + 14) for h, w in level_sizes(topo, height, width))
