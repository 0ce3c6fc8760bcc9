"""Road-course error metric: fallback counts, truth gaps excluded, bins, failure semantics."""

from __future__ import annotations

import numpy as np
import pytest

from roadpred.bench.metrics import bin_stats, frame_errors, method_summary

X = np.arange(0.0, 101.0)


def _arrays(value, n=4):
    return np.full((n, len(X)), value, dtype=float)


def test_known_values_and_bins():
    truth = _arrays(1.0)
    est = truth + np.linspace(0.0, 1.0, len(X))[None, :]  # error grows linearly with distance: d / 100
    err = frame_errors(est, np.ones_like(est, bool), _arrays(0.0), np.ones_like(est, bool), truth,
                       np.ones_like(est, bool))
    stats = bin_stats(err, X)
    assert stats["0-30"].mean_m == pytest.approx(np.mean(np.arange(0, 30)) / 100)
    assert stats["30-60"].mean_m == pytest.approx(np.mean(np.arange(30, 60)) / 100)
    assert stats["60-100"].mean_m == pytest.approx(np.mean(np.arange(60, 101)) / 100)
    assert stats["0-30"].median_m == pytest.approx(stats["0-30"].mean_m) and stats["0-30"].n_frames == 4


def test_invalid_estimate_counts_with_the_fallback_never_dropped():
    truth = _arrays(0.0)
    est = _arrays(0.1)
    valid = np.ones_like(est, bool)
    valid[:, 20:] = False  # the method gives up beyond 20 m ...
    fallback = _arrays(2.0)  # ... where the digital map is 2 m off
    err = frame_errors(est, valid, fallback, np.ones_like(est, bool), truth, np.ones_like(est, bool))
    s = bin_stats(err, X)["0-30"].mean_m
    assert s == pytest.approx((20 * 0.1 + 10 * 2.0) / 30)
    # with no fallback either, "straight ahead" (0) is scored against the truth
    err2 = frame_errors(est, valid, fallback, np.zeros_like(est, bool), _arrays(1.5), np.ones_like(est, bool))
    assert np.nanmax(err2[:, 40]) == pytest.approx(1.5)


def test_truth_gaps_are_left_out_for_everyone():
    truth_valid = np.ones((4, len(X)), bool)
    truth_valid[:, 50:] = False
    err = frame_errors(_arrays(1.0), np.ones((4, len(X)), bool), _arrays(0.0), np.ones((4, len(X)), bool),
                       _arrays(0.0), truth_valid)
    stats = bin_stats(err, X)
    assert stats["30-60"].mean_m == pytest.approx(1.0) and stats["60-100"].n_frames == 0
    assert stats["60-100"].to_dict()["mean"] is None


def test_failure_rate_and_paper_convention():
    truth = _arrays(0.0, n=10)
    err_ok = np.full((10, len(X)), 0.2)
    err_ok[7:] = 3.0  # the three failed frames fell back to a poor digital map
    failed = np.zeros(10, bool)
    failed[7:] = True
    s = method_summary(err_ok, err_ok, X, failed)
    assert s["failure_rate"] == pytest.approx(0.3)
    assert s["error_m"]["0-30"] == pytest.approx(0.2)
    assert s["error_with_fallback_m"]["0-30"] == pytest.approx(0.7 * 0.2 + 0.3 * 3.0)
    assert s["frames"] == 10 and truth.shape == err_ok.shape
