"""MAC counter: hand counts for small topologies and the convolution calls torch actually makes."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from roadpred.perception.dense import dense_logits
from roadpred.perception.macs import (
    dense_macs,
    dense_macs_per_level_pixel,
    level_sizes,
    patch_macs,
    strided_macs,
)
from roadpred.perception.network import (
    branch_features,
    build_network,
    normalized_pyramid,
    pad_levels,
    parse_topology,
)
from roadpred.perception.strided import strided_logits

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_hand_count_of_a_one_pool_topology():
    topo = parse_topology("topo-1-1-16", n_pool=1)  # P = 20; blocks 1->16 and 16->32, kernel 7
    assert topo.patch_size == 20
    # patch: 14x14 outputs of 1->16, pool to 7x7, 1x1 output of 16->32, then the 6 x 32 output layer
    assert patch_macs(topo) == 14 * 14 * 16 * 49 + 1 * 16 * 32 * 49 + 6 * 32
    # dense on 4 x 6: padded 23 x 25 -> conv 17 x 19 -> pool 16 x 18 -> 4 fragments 8 x 9 -> conv 2 x 3
    assert dense_macs(topo, 4, 6) == 17 * 19 * 16 * 49 + 4 * 2 * 3 * 16 * 32 * 49 + 4 * 6 * 32 * 6
    assert dense_macs_per_level_pixel(topo) == 16 * 49 + 16 * 32 * 49 + 6 * 32


def test_paper_scale_mac_ratios():
    """The issue's figures: dense saves ~50x for topo-1-1-16 and several hundred x for topo-4-3-32."""
    for name, low, high in (("topo-1-1-16", 40, 60), ("topo-4-3-32", 200, 500)):
        ratio = 240 * 320 * patch_macs(name) / dense_macs(name, 240, 320)
        assert low < ratio < high, (name, ratio)


def test_level_sizes_pad_to_the_deepest_level():
    assert level_sizes("topo-3-1-16", 43, 61) == [(43, 61), (22, 32), (11, 16)]
    with pytest.raises(ValueError, match="positive"):
        level_sizes("topo-1-1-16", 0, 5)


class _ConvCounter:
    """Forward hooks adding up ``out.numel() * c_in * k**2`` of every Conv2d / Linear call."""

    def __init__(self, net: nn.Module) -> None:
        self.total = 0
        self.handles = [m.register_forward_hook(self._hook) for m in net.modules()
                        if isinstance(m, nn.Conv2d | nn.Linear)]

    def _hook(self, module, inputs, output) -> None:
        if isinstance(module, nn.Conv2d):
            self.total += output.numel() * module.in_channels * module.kernel_size[0] * module.kernel_size[1]
        else:
            self.total += output.numel() * module.in_features

    def close(self) -> None:
        for h in self.handles:
            h.remove()


def _output_layer(net, height, width, per_level):
    sizes = level_sizes(net.topology, height, width)
    return sum(per_level(h, w) * net.topology.block_channels[-1] * 6 for h, w in sizes)


@pytest.mark.parametrize("name, n_pool, height, width", [("topo-1-1-16", 2, 17, 23), ("topo-3-3-16", 1, 21, 30),
                                                        ("topo-2-1-32", 2, 30, 40)])
def test_counts_equal_the_convolutions_torch_runs(name, n_pool, height, width):
    net = build_network(name, generator=0, n_pool=n_pool)
    image = torch.rand(1, 1, height, width, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        counter = _ConvCounter(net)
        dense_logits(net, image)
        dense_convs, counter.total = counter.total, 0
        strided_logits(net, image)
        strided_convs, counter.total = counter.total, 0
        size = net.topology.patch_size
        net(torch.zeros(1, net.topology.n_levels, size, size))
        patch_total = counter.total
        counter.close()
    assert dense_macs(net.topology, height, width) == dense_convs + _output_layer(net, height, width, lambda h, w: h * w)
    with torch.inference_mode():  # the strided output layer runs on the whole coarse grid of each level
        padded = pad_levels(normalized_pyramid(image, net.topology.n_levels), net.topology.patch_size)
        grid = sum(branch_features(blocks, x)[0, 0].numel() * net.topology.block_channels[-1] * 6
                   for blocks, x in zip(net.branches, padded, strict=True))
    assert strided_macs(net.topology, height, width) == strided_convs + grid
    assert patch_macs(net.topology) == patch_total
