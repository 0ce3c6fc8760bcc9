"""Cost of the NIR camera's optics (roadpred.sensors.nir.optics): the windscreen and lens PSF per frame.

Applies :meth:`OpticsPsf.apply` (the core Gaussian plus the tails as a sum of Gaussians on a pyramid) to
a ``--width`` x ``--height`` luminance image (default 640x480, the shipped camera, 48 deg wide), and,
side by side on the same image (interleaved, so machine load hits both alike), the exact reference:
one FFT convolution (``scipy.signal.fftconvolve``) with the model PSF sampled over twice the image.
Reports the median ms of each, their ratio, how far the fast result is from the exact one (largest
|difference| relative to the image's mean, and the 99th percentile), and the machine's float32 matmul
GFLOP/s before and after.

    .venv/bin/python -m benchmarks.perf_optics [--repeats 30] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import matmul_gflops, write_json
from roadpred.sensors.nir import optics as nopt


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--hfov-deg", type=float, default=48.0)
    parser.add_argument("--repeats", type=int, default=30, help="timed runs of each")
    parser.add_argument("--json", type=Path, help="also write the results here")
    return parser


def night_image(h: int, w: int) -> np.ndarray:
    """A night-like luminance image [cd m^-2]: dim noisy road below the horizon, a few lamp points."""
    rng = np.random.default_rng(0)
    img = np.zeros((h, w), np.float32)
    img[h // 2:] = rng.uniform(0.5, 3.0, (h - h // 2, w)).astype(np.float32)
    for v, u in rng.integers((h // 3, 0), (h // 2, w), (6, 2)):
        img[v, u] = 5e4
    return img


def exact(psf: nopt.OpticsPsf, img: np.ndarray) -> np.ndarray:
    """The reference: the model PSF sampled on (2H-1, 2W-1) pixels, one FFT convolution, zero border."""
    from scipy.signal import fftconvolve

    h, w = img.shape
    yy, xx = np.mgrid[-(h - 1): h, -(w - 1): w]
    rad = np.hypot(yy, xx)
    core = nopt.gaussian_density(rad, psf.core_sigma_px)
    kernel = (psf.core_weight * core / core.sum() + psf.tail_density(rad)).astype(np.float32)
    return fftconvolve(img, kernel, mode="same").astype(np.float32)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.width < 32 or args.height < 32 or args.repeats < 1:
        print("perf_optics: --width and --height must be >= 32 px and --repeats >= 1", file=sys.stderr)
        return 2
    gflops_before = matmul_gflops()
    fx = 0.5 * args.width / math.tan(math.radians(0.5 * args.hfov_deg))
    psf = nopt.OpticsPsf(nopt.Optics(), args.width, args.height, fx)
    img = night_image(args.height, args.width)
    fast, ref = psf.apply(img), exact(psf, img)  # warm-up
    times: dict[str, list[float]] = {"pyramid": [], "fft_exact": []}
    for _ in range(args.repeats):
        for name, fn in (("pyramid", psf.apply), ("fft_exact", lambda x: exact(psf, x))):
            t0 = time.perf_counter()
            fn(img)
            times[name].append(1e3 * (time.perf_counter() - t0))
    gflops_after = matmul_gflops()
    rel = np.abs(fast - ref) / float(img.mean())
    med = {k: round(statistics.median(v), 2) for k, v in times.items()}
    result = {
        "image_px": [args.width, args.height], "repeats": args.repeats,
        "optics": {k: getattr(psf.optics, k) for k in psf.optics.__dataclass_fields__},
        "tail_gaussians": len(psf.tail_sigmas_px), "pyramid_levels": psf.n_levels,
        "ms_median": med, "ratio_exact_over_pyramid": round(med["fft_exact"] / med["pyramid"], 2),
        "abs_diff_over_image_mean": {"max": round(float(rel.max()), 4), "p99": round(float(np.percentile(rel, 99)), 4)},
        "energy": {"in": float(img.sum()), "pyramid": float(fast.sum()), "exact": float(ref.sum())},
        "matmul_gflops_float32": {"before": round(gflops_before, 1), "after": round(gflops_after, 1)},
    }
    print(json.dumps(result, indent=2))
    if args.json is not None:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
