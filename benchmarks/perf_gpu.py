"""The CNN benchmark of ``benchmarks/perf_cnn.py`` on a CUDA GPU: same figures, the floor from the GPU's matmul rate.

Usage::

    .venv/bin/python -m benchmarks.perf_gpu [--device cuda|cuda:N|auto] [--height 240 --width 320 --repeats 5 \\
        --patch-pixels 4096 --batches 1 4 16 --markdown reports/perf/perf_gpu.md]

Needs the CUDA build of torch and a GPU (docs/cnn.md, "GPU"); without one it exits with a one-line
message (status 2). Per topology, on ``--device``: dense, strided and (extrapolated) patch-wise
ms/frame, the MAC counts, the patch-wise / dense MAC ratio and measured speed-up, and the floor:
``2 * dense MACs`` over this GPU's float32 matmul rate (8192 x 8192 products, TF32 off as torch's
default for matmul) measured in the same run, with dense time / floor. Every timing synchronizes
the device before and after (CUDA queues work asynchronously). Then the default model's class maps
of B = 1, 4, 16 random frames per call (``segment_batch``), ms/frame: a GPU is fed best in batches.

The machine block (``host``, :func:`benchmarks.common.machine`, with the GPU's name as ``device``: the GPU's
matmul rate before and after, the host's CPUs, load at start and end, date) and each row's
``versus_floor`` (dense time against the FLOP floor) go into the JSON (``--json``).

Note: cuDNN convolutions may use TF32 on Ampere and newer GPUs (torch's default
``torch.backends.cudnn.allow_tf32 = True``), so the conv throughput can exceed the float32 matmul
floor; the header states the setting. Not yet run in this project (no GPU was lent when it was
written): its first run's figures go into the README status table with the date and GPU.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
from pathlib import Path

import numpy as np
import torch

from benchmarks.common import (
    floor_line,
    machine,
    machine_after,
    timed,
    torch_matmul_gflops,
    write_json,
    write_markdown,
)
from benchmarks.perf_cnn import DEFAULT_TOPOLOGIES, bench_topology, report
from roadpred.errors import RoadpredError
from roadpred.perception.device import resolve_device
from roadpred.perception.inference import segment_batch
from roadpred.perception.modelfile import load_model


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda", help="cuda (default), cuda:N or auto (must resolve to a GPU)")
    parser.add_argument("--topologies", nargs="+", default=list(DEFAULT_TOPOLOGIES))
    parser.add_argument("--height", type=int, default=240, help="frame height [px] (bench resolution 240)")
    parser.add_argument("--width", type=int, default=320, help="frame width [px] (bench resolution 320)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs after one warm-up")
    parser.add_argument("--patch-pixels", type=int, default=4096, help="pixels timed patch-wise")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16], help="frames per call, default model")
    parser.add_argument("--markdown", type=Path, default=None, help="also write the report here")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows, floors and machine block here")
    return parser


def batch_timings(device: torch.device, batches: list[int], repeats: int) -> list[str]:
    """Markdown rows: ms/frame of the default model's dense and strided class maps per batch size."""
    model = load_model(device=str(device))
    rows = []
    for b in batches:
        frames = np.random.default_rng(b).integers(0, 256, size=(b, *model.input_size[::-1]), dtype=np.uint8)
        for mode in ("dense", "strided"):
            segment_batch(model, frames, mode)  # warm-up (cuDNN picks its algorithms)
            s = statistics.median(timed(lambda m=mode, f=frames: segment_batch(model, f, m), device)
                                  for _ in range(repeats))
            rows.append(f"| {model.name} | {mode} | {b} | {1e3 * s / b:.1f} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        device = resolve_device(args.device)
    except RoadpredError as exc:
        sys.stderr.write(f"perf_gpu: {exc}\n")
        return 2
    if device.type != "cuda":
        sys.stderr.write(f"perf_gpu: --device {args.device} resolved to {device}: no CUDA GPU here "
                         "(benchmarks/perf_cnn.py measures the CPU)\n")
        return 2

    def gpu_gflops() -> float:
        return torch_matmul_gflops(n=8192, repeats=5, device=device)

    props = torch.cuda.get_device_properties(device)
    host = machine(gpu_gflops, f"torch {torch.__version__} on {props.name}, 8192 x 8192, "
                   f"cuda.matmul.allow_tf32 = {torch.backends.cuda.matmul.allow_tf32}, median of 5 products")
    host["device"] = props.name
    gflops = host["matmul_gflops_float32"]["before"]
    results = [bench_topology(name, args.height, args.width, args.repeats, args.patch_pixels, gflops, device)
               for name in args.topologies]
    host = machine_after(host, gpu_gflops)
    gflops_after = host["matmul_gflops_float32"]["after"]
    header = (f"### {args.width}x{args.height}, torch {torch.__version__} (CUDA {torch.version.cuda}), "
              f"{props.name} ({props.total_memory / 2**30:.0f} GiB), host {platform.processor() or platform.machine()} "
              f"with {os.cpu_count()} CPUs, {host['date_utc']}, load average {host['load_avg_1min_start']} at start, "
              f"{host['load_avg_1min_end']} at end\n\n"
              f"matmul throughput (float32, 8192^2, on the GPU) {gflops:.0f} GFLOP/s before, {gflops_after:.0f} after; "
              f"floor from the first. cudnn.allow_tf32 = {torch.backends.cudnn.allow_tf32}, "
              f"cuda.matmul.allow_tf32 = {torch.backends.cuda.matmul.allow_tf32}. Patch-wise: {args.patch_pixels} "
              f"pixels timed, extrapolated to {args.width * args.height}.")
    text = report(results, header)
    text += ("\n| model | mode | frames per call | ms/frame |\n| --- | --- | --- | --- |\n"
             + "\n".join(batch_timings(device, args.batches, args.repeats)) + "\n")
    print(text, end="")
    for r in results:
        print(floor_line(f"{r['topology']} dense", r["versus_floor"]))
    if args.markdown is not None:
        write_markdown(args.markdown, text)
    if args.json is not None:
        write_json(args.json, {"size_px": [args.width, args.height], "topologies": results,
                               "versus_floor": {r["topology"]: r["versus_floor"] for r in results}, "host": host})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
