"""Time dense CNN inference against patch-wise application, side by side in one run.

Usage::

    .venv/bin/python bench/perf_cnn.py [--height 480 --width 640 --repeats 3 --patch-pixels 512]

For each topology the dense path (:func:`roadpred.perception.dense.dense_logits`) is timed on whole
frames (one warm-up, then the median of ``--repeats`` runs). The patch-wise path is timed on
``--patch-pixels`` random pixels of the same frame (patch extraction plus the strided network, in
chunks of 256) and **extrapolated linearly** to all ``H * W`` pixels; the pyramid preprocessing,
which patch-wise application needs only once per frame, is timed separately and added once. The
speed-up is extrapolated patch-wise time over measured dense time. Weights are random (seed 0):
the timing does not depend on their values.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from roadpred.perception.dense import dense_logits
from roadpred.perception.network import (
    build_network,
    extract_patches,
    normalized_pyramid,
    pad_levels,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--topologies", nargs="+", default=["topo-1-1-16", "topo-3-3-32"])
    parser.add_argument("--height", type=int, default=480, help="frame height [px]")
    parser.add_argument("--width", type=int, default=640, help="frame width [px]")
    parser.add_argument("--repeats", type=int, default=3, help="timed dense runs after one warm-up")
    parser.add_argument("--patch-pixels", type=int, default=512, help="pixels timed patch-wise")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    return parser


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def bench_topology(name: str, height: int, width: int, repeats: int, patch_pixels: int) -> dict[str, float]:
    """Dense ms/frame, extrapolated patch-wise ms/frame and their ratio for one topology."""
    net = build_network(name, generator=0)
    gen = torch.Generator().manual_seed(1)
    image = torch.rand((1, 1, height, width), generator=gen)
    rows = torch.randint(0, height, (patch_pixels,), generator=gen)
    cols = torch.randint(0, width, (patch_pixels,), generator=gen)
    batch = torch.zeros_like(rows)
    size = net.topology.patch_size
    with torch.inference_mode():
        dense_logits(net, image)  # warm-up
        dense_s = statistics.median(_timed(lambda: dense_logits(net, image)) for _ in range(repeats))

        padded: list[torch.Tensor] = []
        pre_s = _timed(
            lambda: padded.extend(pad_levels(normalized_pyramid(image, net.topology.n_levels), size))
        )

        def run_patches() -> None:
            for i in range(0, patch_pixels, 256):
                sl = slice(i, i + 256)
                net(extract_patches(padded, batch[sl], rows[sl], cols[sl], size))

        run_patches()  # warm-up
        patch_s = _timed(run_patches)
    patch_frame_s = pre_s + patch_s * (height * width) / patch_pixels
    return {
        "dense_ms": 1e3 * dense_s,
        "patch_us_per_px": 1e6 * patch_s / patch_pixels,
        "patch_ms_extrapolated": 1e3 * patch_frame_s,
        "speedup": patch_frame_s / dense_s,
    }


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, frame {args.width} x {args.height}, "
        f"patch-wise timed on {args.patch_pixels} pixels and extrapolated to {args.width * args.height}"
    )
    print(
        f"{'topology':<12} {'dense ms/frame':>15} {'patch us/px':>12} {'patch ms/frame*':>16} {'speed-up':>9}"
    )
    for name in args.topologies:
        r = bench_topology(name, args.height, args.width, args.repeats, args.patch_pixels)
        print(
            f"{name:<12} {r['dense_ms']:>15.1f} {r['patch_us_per_px']:>12.1f} "
            f"{r['patch_ms_extrapolated']:>16.0f} {r['speedup']:>8.0f}x"
        )
    print("* extrapolated linearly from the timed subset")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
