"""The fast stride-1 max pooling of dense inference equals torch's, and training keeps torch's."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from roadpred.perception.dense import overlapping_max_pool

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize("shape", [(1, 1, 2, 2), (2, 3, 7, 10), (4, 16, 33, 41)])
def test_overlapping_max_pool_equals_torch_exactly(shape):
    x = torch.randn(shape, generator=torch.Generator().manual_seed(0))
    x[..., 1, :] = 0.0  # ties (ReLU zeros) too
    with torch.inference_mode():
        assert torch.equal(overlapping_max_pool(x), F.max_pool2d(x, kernel_size=2, stride=1))
    with torch.no_grad():
        assert torch.equal(overlapping_max_pool(x), F.max_pool2d(x, kernel_size=2, stride=1))


def test_overlapping_max_pool_with_gradients_is_torchs():
    x = torch.randn(1, 2, 6, 6, generator=torch.Generator().manual_seed(1), requires_grad=True)
    overlapping_max_pool(x).sum().backward()
    reference = x.detach().clone().requires_grad_(True)
    F.max_pool2d(reference, kernel_size=2, stride=1).sum().backward()
    assert torch.equal(x.grad, reference.grad)
