"""Time one low-variance resampling of a particle set (median of many runs).

Usage::

    .venv/bin/python -m benchmarks.perf_resampling [--particles 1000 --repeats 2000]

Weights are drawn once from a seeded generator (seed 0, log-normal, so a few particles dominate as
after a peaked map-matching likelihood); each timed call resamples them with a generator reused
across calls. Reports the median, 10th and 90th percentile per call in microseconds, and the
effective sample size of the weights.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from roadpred.localization.resampling import effective_sample_size, low_variance_resample


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=1000, help="number of particles N")
    parser.add_argument("--repeats", type=int, default=2000, help="timed calls after 50 warm-up calls")
    return parser


def bench(particles: int, repeats: int) -> dict[str, float]:
    """Per-call timings [us] of :func:`low_variance_resample` with ``particles`` weights."""
    rng = np.random.default_rng(0)
    weights = rng.lognormal(0.0, 2.0, particles)
    for _ in range(50):  # warm-up
        low_variance_resample(weights, rng)
    times_us = []
    for _ in range(repeats):
        start = time.perf_counter()
        low_variance_resample(weights, rng)
        times_us.append(1e6 * (time.perf_counter() - start))
    deciles = statistics.quantiles(times_us, n=10)
    return {
        "median_us": statistics.median(times_us),
        "p10_us": deciles[0],
        "p90_us": deciles[-1],
        "ess": effective_sample_size(weights),
    }


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    result = bench(args.particles, args.repeats)
    print(
        f"low_variance_resample, N={args.particles}, {args.repeats} calls: median {result['median_us']:.1f} us "
        f"(p10 {result['p10_us']:.1f}, p90 {result['p90_us']:.1f} us); weights' ESS {result['ess']:.0f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
