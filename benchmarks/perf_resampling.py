"""Time one low-variance resampling of a particle set (median of many runs).

Usage::

    .venv/bin/python -m benchmarks.perf_resampling [--particles 1000 --repeats 2000] [--json OUT.json]

Weights are drawn once from a seeded generator (seed 0, log-normal, so a few particles dominate as
after a peaked map-matching likelihood); each timed call resamples them with a generator reused
across calls. Reports the median, 10th and 90th percentile per call in microseconds, and the
effective sample size of the weights.

Floor (``versus_floor``): one vectorized numpy pass over the particle arrays that any systematic
resampling makes: ``np.searchsorted(np.cumsum(w), pointers)`` with the N equally spaced pointers
made beforehand, timed the same way on the same weights (median per call); the ratio shows what the
normalization, the checks and the round-off guard cost on top. The machine block (``host``,
:func:`benchmarks.common.machine`) is measured before and after.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from benchmarks.common import (
    floor_line,
    machine,
    machine_after,
    machine_line,
    median_s,
    versus_floor,
    write_json,
)
from roadpred.localization.resampling import effective_sample_size, low_variance_resample

FLOOR = "np.searchsorted of N precomputed pointers in np.cumsum of the weights (one vectorized pass)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=1000, help="number of particles N")
    parser.add_argument("--repeats", type=int, default=2000, help="timed calls after 50 warm-up calls")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    return parser


def bench(particles: int, repeats: int) -> dict[str, float]:
    """Per-call timings [us] of :func:`low_variance_resample` with ``particles`` weights, and its floor."""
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
    pointers = (0.5 + np.arange(particles)) / particles
    floor_s = median_s(lambda: np.searchsorted(np.cumsum(weights), pointers, side="right"), repeats, warmup=50)
    return {
        "median_us": statistics.median(times_us),
        "p10_us": deciles[0],
        "p90_us": deciles[-1],
        "ess": effective_sample_size(weights),
        "versus_floor": versus_floor(1e-6 * statistics.median(times_us), floor_s, FLOOR),
    }


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    host = machine()
    result = bench(args.particles, args.repeats)
    result = {"particles": args.particles, "repeats": args.repeats, **result, "host": machine_after(host)}
    print(
        f"low_variance_resample, N={args.particles}, {args.repeats} calls: median {result['median_us']:.1f} us "
        f"(p10 {result['p10_us']:.1f}, p90 {result['p90_us']:.1f} us); weights' ESS {result['ess']:.0f}"
    )
    print(floor_line("low_variance_resample", result["versus_floor"]))
    print(machine_line(result["host"]))
    if args.json is not None:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
