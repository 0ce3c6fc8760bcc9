"""Seeded low-variance resampling for the map-matching particle filter (paper, "Map Matching").

Low-variance (systematic) resampling (Thrun, Burgard, Fox, *Probabilistic Robotics*, table 4.4):
one uniform offset ``u ~ U[0, 1/N)`` and the N equally spaced pointers ``u + k/N`` select particles
from the cumulative normalized weights. Each particle ``i`` is drawn ``floor(N w_i)`` or
``ceil(N w_i)`` times, the least resampling noise of the standard schemes, at O(N) cost. The random
generator is a required argument: there is no global randomness here.
"""

from __future__ import annotations

import numpy as np


def _normalized(weights) -> np.ndarray:
    w = np.asarray(weights, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise ValueError(f"weights must be a non-empty 1-D array (N,), got shape {w.shape}")
    if not np.isfinite(w).all():
        raise ValueError("weights must be finite (no NaN or inf)")
    if w.min() < 0.0:
        raise ValueError(f"weights must be >= 0, got minimum {w.min()!r}")
    with np.errstate(over="ignore"):
        total = w.sum()
    if not total > 0.0 or not np.isfinite(total):
        raise ValueError(f"weights must have a positive, finite sum, got {total!r}")
    return w / total


def effective_sample_size(weights) -> float:
    """Effective sample size ``1 / sum(w_i^2)`` of (N,) non-negative weights (normalized first).

    Between 1 (one particle holds all weight) and N (uniform weights).
    """
    w = _normalized(weights)
    return float(1.0 / np.dot(w, w))


def low_variance_resample(weights, rng: np.random.Generator) -> np.ndarray:
    """Indices (N,) int of the particles drawn by low-variance resampling.

    Parameters
    ----------
    weights : (N,) float
        Non-negative particle weights, any positive finite sum (normalized here).
    rng : numpy.random.Generator
        Source of the single uniform offset; the same generator state gives the same indices.

    Returns
    -------
    (N,) int64
        Sorted indices into the particles; particle ``i`` appears ``floor(N w_i)`` or
        ``ceil(N w_i)`` times (normalized ``w``).
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    w = _normalized(weights)
    n = w.size
    cumulative = np.cumsum(w)
    pointers = (rng.random() + np.arange(n)) / n
    indices = np.searchsorted(cumulative, pointers, side="right")
    # round-off can leave cumulative[-1] a hair below a pointer: give it to the last particle that
    # has weight (never to a zero-weight one)
    last_positive = int(np.flatnonzero(w > 0.0)[-1])
    return np.minimum(indices, last_positive).astype(np.int64)
