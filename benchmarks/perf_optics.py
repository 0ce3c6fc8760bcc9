"""Cost of the NIR camera's optics (roadpred.sensors.nir.optics): the windscreen and lens PSF per frame.

Applies :meth:`OpticsPsf.apply` (the core Gaussian plus the tails as a sum of Gaussians on a pyramid) to
a ``--width`` x ``--height`` luminance image (default 640x480, the shipped camera, 48 deg wide), and,
side by side on the same image (interleaved, so machine load hits both alike), the exact reference:
one FFT convolution (``scipy.signal.fftconvolve``) with the model PSF sampled over twice the image.
Reports the median ms of each, their ratio, how far the fast result is from the exact one (largest
|difference| relative to the image's mean, and the 99th percentile), and the machine block (``host``,
:func:`benchmarks.common.machine`: float32 matmul GFLOP/s before and after, CPUs, load, date).

Floor (``versus_floor``, of both): the memory floor, ``np.multiply(image, 1, out=buffer)`` -- one read
of the (H, W) float32 image and one write of an image of that size, the least any filter that reads
the image and returns a new one does -- timed in the same interleaved loop (``ms_median.memory_floor``).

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

from benchmarks.common import floor_line, machine, machine_after, machine_line, versus_floor, write_json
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
    host = machine()
    fx = 0.5 * args.width / math.tan(math.radians(0.5 * args.hfov_deg))
    psf = nopt.OpticsPsf(nopt.Optics(), args.width, args.height, fx)
    img = night_image(args.height, args.width)
    buffer = np.empty_like(img)
    fast, ref, _ = psf.apply(img), exact(psf, img), np.multiply(img, np.float32(1.0), out=buffer)  # warm-up
    times: dict[str, list[float]] = {"pyramid": [], "fft_exact": [], "memory_floor": []}
    for _ in range(args.repeats):
        for name, fn in (("pyramid", psf.apply), ("fft_exact", lambda x: exact(psf, x)),
                         ("memory_floor", lambda x: np.multiply(x, np.float32(1.0), out=buffer))):
            t0 = time.perf_counter()
            fn(img)
            times[name].append(1e3 * (time.perf_counter() - t0))
    host = machine_after(host)
    rel = np.abs(fast - ref) / float(img.mean())
    med = {k: round(statistics.median(v), 2) for k, v in times.items()}
    floor_ms = statistics.median(times["memory_floor"])
    what = f"memory floor: np.multiply(image, 1, out=buffer), one read and one write of {args.width}x{args.height} float32"
    result = {
        "image_px": [args.width, args.height], "repeats": args.repeats,
        "optics": {k: getattr(psf.optics, k) for k in psf.optics.__dataclass_fields__},
        "tail_gaussians": len(psf.tail_sigmas_px), "pyramid_levels": psf.n_levels,
        "ms_median": med, "ratio_exact_over_pyramid": round(med["fft_exact"] / med["pyramid"], 2),
        "abs_diff_over_image_mean": {"max": round(float(rel.max()), 4), "p99": round(float(np.percentile(rel, 99)), 4)},
        "energy": {"in": float(img.sum()), "pyramid": float(fast.sum()), "exact": float(ref.sum())},
        "matmul_gflops_float32": host["matmul_gflops_float32"],
        "versus_floor": {k: versus_floor(1e-3 * statistics.median(times[k]), 1e-3 * floor_ms, what)
                         for k in ("pyramid", "fft_exact")},
        "host": host,
    }
    print(json.dumps(result, indent=2))
    for name, vs in result["versus_floor"].items():
        print(floor_line(name, vs))
    print(machine_line(host))
    if args.json is not None:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
