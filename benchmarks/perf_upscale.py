"""Time dense CNN inference with nearest against linear upscaling of the lower pyramid levels.

Usage::

    .venv/bin/python -m benchmarks.perf_upscale [--topologies topo-3-3-16 topo-5-3-16] [--pairs 10] \\
        [--threads 1] [--markdown reports/cnn/perf_upscale.md]

For each topology (random weights, seed 0; timing does not depend on them) on one random frame at the
bench resolution 320x240: one warm-up of each mode, then ``--pairs`` interleaved runs (nearest, linear,
nearest, ...) so that the machine's drift falls on both alike; medians and the ratio linear / nearest
are reported. Linear upscaling adds two gathers and a weighted sum per lower level on a 6-channel map:
the ratio should stay within the run-to-run spread of this shared machine.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import torch

from benchmarks.common import write_markdown
from roadpred.perception.dense import dense_logits
from roadpred.perception.network import build_network


def time_pairs(name: str, height: int, width: int, pairs: int) -> dict:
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
    return {"topology": name, "nearest_ms": 1e3 * near, "linear_ms": 1e3 * lin, "ratio": lin / near,
            "spread_nearest_ms": 1e3 * (max(times["nearest"]) - min(times["nearest"]))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--topologies", nargs="+", default=["topo-3-3-16", "topo-5-3-16"])
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--pairs", type=int, default=10)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--markdown", type=Path, default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    rows = [time_pairs(n, args.height, args.width, args.pairs) for n in args.topologies]
    lines = [f"Dense inference at {args.width}x{args.height}, {args.threads} thread(s), {args.pairs} interleaved "
             f"pairs, medians ({platform.processor() or platform.machine()}, torch {torch.__version__}; "
             "`python -m benchmarks.perf_upscale`):", "",
             "| topology | nearest ms | linear ms | linear / nearest | nearest's max - min ms |",
             "| --- | --- | --- | --- | --- |"]
    lines += [f"| {r['topology']} | {r['nearest_ms']:.1f} | {r['linear_ms']:.1f} | {r['ratio']:.3f} | "
              f"{r['spread_nearest_ms']:.1f} |" for r in rows]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.markdown is not None:
        write_markdown(args.markdown, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
