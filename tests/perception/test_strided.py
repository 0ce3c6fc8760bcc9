"""Strided fast mode: exact on its grid, cheap approximation elsewhere."""

from __future__ import annotations

import pytest
import torch

from roadpred.perception.dense import dense_logits
from roadpred.perception.network import build_network
from roadpred.perception.strided import strided_logits

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize("name, height, width", [("topo-1-1-16", 41, 57), ("topo-1-3-16", 40, 56), ("topo-3-1-16", 43, 61)])
def test_strided_equals_dense_on_its_grid(name, height, width):
    gen = torch.Generator().manual_seed(0)
    net = build_network(name, generator=gen)
    image = torch.rand(2, 1, height, width, generator=gen)
    with torch.no_grad():
        dense, fast = dense_logits(net, image), strided_logits(net, image)
    assert fast.shape == dense.shape
    step = 2**net.topology.n_pool * 2 ** (net.topology.n_levels - 1)  # every level pixel on its grid
    grid = (slice(None), slice(None), slice(None, None, step), slice(None, None, step))
    assert float((dense[grid] - fast[grid]).abs().max()) <= 1e-4
    assert float(dense[grid].std()) > 1e-3
    assert float((dense - fast).abs().max()) > 1e-3  # elsewhere it is an approximation


def test_strided_rejects_bad_images():
    net = build_network("topo-1-1-16", generator=0)
    with pytest.raises(ValueError, match="float"):
        strided_logits(net, torch.zeros(1, 1, 8, 8, dtype=torch.uint8))


def test_max_pool_2x2_equals_torch_max_pool():
    import torch.nn.functional as F

    from roadpred.perception.network import max_pool_2x2

    x = torch.randn((2, 3, 9, 12), generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        assert torch.equal(max_pool_2x2(x), F.max_pool2d(x, 2, stride=2))
        assert torch.equal(max_pool_2x2(x[..., :8, :11]), F.max_pool2d(x[..., :8, :11], 2, stride=2))
    y = x.clone().requires_grad_(True)
    assert torch.equal(max_pool_2x2(y), F.max_pool2d(y, 2, stride=2))  # training keeps torch's kernel


def test_class_argmax_equals_torch_argmax_with_ties_and_nan():
    from roadpred.perception.inference import class_argmax

    gen = torch.Generator().manual_seed(3)
    logits = torch.randint(0, 3, (2, 6, 17, 23), generator=gen).float()  # many ties
    assert torch.equal(class_argmax(logits), logits.argmax(dim=1).to(torch.uint8))
    logits[0, 2, 4, 5] = float("nan")
    assert torch.equal(class_argmax(logits), logits.argmax(dim=1).to(torch.uint8))


@pytest.mark.parametrize("height, width", [(240, 320), (61, 83)])
def test_add_upsampled_equals_gather(height, width):
    from roadpred.perception.strided import _add_upsampled

    gen = torch.Generator().manual_seed(4)
    for factor in (1, 2, 4, 16):
        h_l, w_l = -(-height // factor), -(-width // factor)
        level = torch.randn(1, 6, h_l, w_l, generator=gen)
        base = torch.randn(1, 6, height, width, generator=gen)
        rows, cols = torch.arange(height) // factor, torch.arange(width) // factor
        expected = base + level.index_select(-2, rows).index_select(-1, cols)
        got = base.clone()
        _add_upsampled(got, level, factor)
        assert torch.equal(got, expected)
