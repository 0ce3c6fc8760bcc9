"""Tests of seeded low-variance resampling."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from roadpred.localization.resampling import effective_sample_size, low_variance_resample

weight_arrays = arrays(
    np.float64,
    st.integers(1, 300),
    elements=st.one_of(st.just(0.0), st.floats(1e-6, 1e3)),
).filter(lambda w: w.sum() > 0.0)


@settings(max_examples=200, deadline=None)
@given(weights=weight_arrays, seed=st.integers(0, 2**32 - 1))
def test_counts_match_n_times_weight_within_one(weights, seed):
    n = weights.size
    idx = low_variance_resample(weights, np.random.default_rng(seed))
    assert idx.shape == (n,) and idx.dtype == np.int64
    assert np.all(np.diff(idx) >= 0) and idx.min() >= 0 and idx.max() < n
    counts = np.bincount(idx, minlength=n)
    expected = n * weights / weights.sum()
    assert np.all(np.abs(counts - expected) <= 1.0 + 1e-9)
    assert np.all(counts[weights == 0.0] == 0)


def test_deterministic_for_seeded_generator():
    w = np.random.default_rng(1).random(1000)
    a = low_variance_resample(w, np.random.default_rng(42))
    b = low_variance_resample(w, np.random.default_rng(42))
    np.testing.assert_array_equal(a, b)
    c = low_variance_resample(w, np.random.default_rng(43))
    assert not np.array_equal(a, c)


def test_known_values():
    # N = 4, w = (0.5, 0.25, 0, 0.25): pointers u + k/4 always give two, one, none, one
    for seed in range(20):
        idx = low_variance_resample([2.0, 1.0, 0.0, 1.0], np.random.default_rng(seed))
        np.testing.assert_array_equal(idx, [0, 0, 1, 3])
    np.testing.assert_array_equal(low_variance_resample([0.0, 0.0, 5.0], np.random.default_rng(0)), [2, 2, 2])


def test_effective_sample_size():
    assert effective_sample_size(np.ones(50)) == pytest.approx(50.0)
    assert effective_sample_size([0.0, 3.0, 0.0]) == pytest.approx(1.0)
    assert effective_sample_size([1.0, 1.0, 2.0]) == pytest.approx(16.0 / 6.0)


@pytest.mark.parametrize(
    ("weights", "message"),
    [
        ([0.5, -0.1, 0.6], "weights must be >= 0"),
        ([0.0, 0.0, 0.0], "positive, finite sum"),
        ([0.5, np.nan], "weights must be finite"),
        ([0.5, np.inf], "weights must be finite"),
        ([], "non-empty 1-D"),
        ([[0.5, 0.5]], "non-empty 1-D"),
        ([1e308, 1e308], "positive, finite sum"),
    ],
)
def test_bad_weights_raise(weights, message):
    with pytest.raises(ValueError, match=message):
        low_variance_resample(weights, np.random.default_rng(0))
    with pytest.raises(ValueError, match=message):
        effective_sample_size(weights)


def test_rng_is_required_generator():
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        low_variance_resample([1.0, 1.0], 0)
    with pytest.raises(TypeError):
        low_variance_resample([1.0, 1.0])
