"""Seeded component streams: deterministic, independent, stable when components are added."""

from __future__ import annotations

import numpy as np
import pytest

from roadpred.rng import COMPONENTS, component_rngs


def test_same_seed_same_streams_and_components_independent():
    a, b = component_rngs(42), component_rngs(42)
    for name in COMPONENTS:
        assert np.array_equal(a[name].random(5), b[name].random(5))
    c = component_rngs(42)
    draws = {name: c[name].random(3).tobytes() for name in COMPONENTS}
    assert len(set(draws.values())) == len(COMPONENTS)
    assert not np.array_equal(component_rngs(43)["road"].random(5), component_rngs(42)["road"].random(5))


@pytest.mark.parametrize("bad", [-1, 1.5, "3", True])
def test_bad_seed(bad):
    with pytest.raises(ValueError, match="non-negative integer"):
        component_rngs(bad)
