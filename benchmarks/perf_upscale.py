"""Time dense CNN inference with nearest against linear upscaling of the lower pyramid levels.

Usage::

    .venv/bin/python -m benchmarks.perf_upscale [--topologies topo-3-3-16 topo-5-3-16] [--pairs 10] \\
        [--threads 1] [--markdown reports/cnn/perf_upscale.md] [--json OUT.json]

For each topology (random weights, seed 0; timing does not depend on them) on one random frame at the
bench resolution 320x240: one warm-up of each mode, then ``--pairs`` interleaved runs (nearest, linear,
nearest, ...) so that the machine's drift falls on both alike; medians and the ratio linear / nearest
are reported. Linear upscaling adds two gathers and a weighted sum per lower level on a 6-channel map:
the ratio should stay within the run-to-run spread of this shared machine.

Floor (``versus_floor``, per topology and mode): the FLOP floor of :mod:`benchmarks.perf_cnn`, ``2 x``
the dense MACs (:func:`roadpred.perception.macs.dense_macs`) over the float32 matmul rate measured in
the same run with the same thread count. The issue suggested a memory floor (a plain copy over the
arrays the operation reads and writes); it is not used because the timed work is the whole dense
inference, convolutions for the most part: a copy of the frame and the logits takes microseconds
against hundreds of milliseconds, a ratio that says nothing, while the FLOP floor is what the
convolutions cannot go below. The machine block (``host``, :func:`benchmarks.common.machine`: the
torch matmul rate before and after, CPUs, load, date) is in the report and the JSON.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from benchmarks.common import (
    floor_line,
    machine,
    machine_after,
    machine_line,
    torch_matmul_gflops,
    versus_floor,
    write_json,
    write_markdown,
)
from roadpred.perception.dense import dense_logits
from roadpred.perception.macs import dense_macs
from roadpred.perception.network import build_network

FLOOR = "FLOP floor: 2 x the dense MACs over the float32 matmul rate measured in the same run"


def time_pairs(name: str, height: int, width: int, pairs: int, gflops: float) -> dict:
    """Median ms of each mode (interleaved pairs), their ratio, and each against the FLOP floor (``gflops``
    [GFLOP/s])."""
    net = build_network(name, generator=0).eval()
    image = torch.rand((1, 1, height, width), generator=torch.Generator().manual_seed(0))
    times: dict[str, list[float]] = {"nearest": [], "linear": []}
    with torch.inference_mode():
        for mode in times:
            dense_logits(net, image, upscale=mode)
        for _ in range(pairs):
            for mode in times:
                start = time.perf_counter()
                dense_logits(net, image, upscale=mode)
                times[mode].append(time.perf_counter() - start)
    near, lin = statistics.median(times["nearest"]), statistics.median(times["linear"])
    floor_s = 2.0 * dense_macs(name, height, width) / (gflops * 1e9)
    return {"topology": name, "nearest_ms": 1e3 * near, "linear_ms": 1e3 * lin, "ratio": lin / near,
            "spread_nearest_ms": 1e3 * (max(times["nearest"]) - min(times["nearest"])),
            "versus_floor": {"nearest": versus_floor(near, floor_s, FLOOR), "linear": versus_floor(lin, floor_s, FLOOR)}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--topologies", nargs="+", default=["topo-3-3-16", "topo-5-3-16"])
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--pairs", type=int, default=10)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--markdown", type=Path, default=None)
    p.add_argument("--json", type=Path, default=None, help="also write the rows, floors and machine block here")
    args = p.parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    host = machine(torch_matmul_gflops, f"torch {torch.__version__}, 2048 x 2048, {torch.get_num_threads()} "
                   "threads, median of 5 products")
    rows = [time_pairs(n, args.height, args.width, args.pairs, host["matmul_gflops_float32"]["before"])
            for n in args.topologies]
    host = machine_after(host, torch_matmul_gflops)
    lines = [f"Dense inference at {args.width}x{args.height}, {args.threads} thread(s), {args.pairs} interleaved "
             f"pairs, medians ({host['processor']}, torch {torch.__version__}; "
             "`python -m benchmarks.perf_upscale`):", "",
             "| topology | nearest ms | linear ms | linear / nearest | nearest's max - min ms |",
             "| --- | --- | --- | --- | --- |"]
    lines += [f"| {r['topology']} | {r['nearest_ms']:.1f} | {r['linear_ms']:.1f} | {r['ratio']:.3f} | "
              f"{r['spread_nearest_ms']:.1f} |" for r in rows]
    lines += ["", *(floor_line(f"{r['topology']} {mode}", vs) + "." for r in rows for mode, vs in r["versus_floor"].items()),
              "", machine_line(host) + "."]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.markdown is not None:
        write_markdown(args.markdown, text)
    if args.json is not None:
        write_json(args.json, {"size_px": [args.width, args.height], "threads": args.threads, "pairs": args.pairs,
                               "topologies": rows, "versus_floor": {r["topology"]: r["versus_floor"] for r in rows},
                               "host": host})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
