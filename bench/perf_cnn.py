"""Time dense CNN inference against patch-wise application, the strided fast mode and the FLOP floor.

Usage::

    .venv/bin/python bench/perf_cnn.py [--height 240 --width 320 --repeats 3 --patch-pixels 256 \\
        --threads 2 --markdown reports/cnn/perf_cnn.md]

For each topology, on one random frame of ``--width x --height`` (the bench resolution 320x240 by
default) with random weights (seed 0; timing does not depend on their values):

* **dense** (:func:`roadpred.perception.dense.dense_logits`): median of ``--repeats`` runs after one
  warm-up;
* **strided** fast mode (:func:`roadpred.perception.strided.strided_logits`): likewise;
* **patch-wise**: the strided network on ``--patch-pixels`` random pixels of the same frame (patch
  extraction plus the network, batches of 256 patches), **extrapolated linearly** to all ``H * W``
  pixels; the pyramid preprocessing, needed once per frame, is timed separately and added once;
* **MACs** counted analytically (:mod:`roadpred.perception.macs`): dense (exactly what the dense code
  computes, borders and fragmentation included), patch-wise (``H * W`` patches) and strided; the
  **MAC ratio** patch-wise / dense is the speed-up dense inference can give;
* the **floor**: ``2 * dense MACs`` FLOPs divided by this machine's float32 matmul throughput, measured
  in the same run (median of 5 products of 2048 x 2048 matrices with the same thread count).

Targets (issue 6): measured speed-up >= half the MAC ratio, and dense time <= 2x the floor.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch

from roadpred.io import write_json_atomic
from roadpred.perception.dense import dense_logits
from roadpred.perception.macs import dense_macs, patch_macs, strided_macs
from roadpred.perception.network import build_network, extract_patches, normalized_pyramid, pad_levels
from roadpred.perception.strided import strided_logits

DEFAULT_TOPOLOGIES = ("topo-1-1-16", "topo-3-3-32", "topo-4-3-32")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--topologies", nargs="+", default=list(DEFAULT_TOPOLOGIES))
    parser.add_argument("--height", type=int, default=240, help="frame height [px] (bench resolution 240)")
    parser.add_argument("--width", type=int, default=320, help="frame width [px] (bench resolution 320)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs after one warm-up")
    parser.add_argument("--patch-pixels", type=int, default=256, help="pixels timed patch-wise")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--markdown", type=Path, default=None, help="also write the report here (appends "
                        "if --append)")
    parser.add_argument("--append", action="store_true", help="append to --markdown instead of replacing it")
    parser.add_argument("--strided-cost", type=Path, default=None, metavar="DIR",
                        help="instead of timing: compare DIR/eval_<set>.json (dense) with DIR/strided_eval_<set>.json "
                        "(`roadpred evaluate --strided`) and write DIR/strided_cost.{json,md}")
    return parser


def strided_cost(folder: Path) -> str:
    """Accuracy cost of the strided fast mode: dense vs strided metrics per evaluation set (Markdown)."""
    keys = (("mcc", "MCC"), ("acc", "ACC"), ("iu_global", "IU_global"), ("iu_road", "IU_road"),
            ("iu_vehicle", "IU_veh"))
    rows = {}
    for strided_path in sorted(folder.glob("strided_eval_*.json")):
        name = strided_path.stem.removeprefix("strided_")
        dense_path = folder / f"{name}.json"
        if not dense_path.is_file():
            continue
        dense, fast = (json.loads(p.read_text(encoding="utf-8")) for p in (dense_path, strided_path))
        if dense.get("inference", "dense") != "dense" or fast.get("inference") != "strided":
            raise SystemExit(f"{dense_path} / {strided_path}: expected a dense and a strided evaluation")
        rows[name.removeprefix("eval_")] = {
            "n_frames": fast["n_frames"], "model": fast["model"]["topology"],
            **{k: {"dense": dense[k], "strided": fast[k],
                   "delta": None if dense[k] is None or fast[k] is None else fast[k] - dense[k]} for k, _ in keys}}
    write_json_atomic(folder / "strided_cost.json", rows)
    lines = ["| data | frames | " + " | ".join(f"{t} dense / strided (delta)" for _, t in keys) + " |",
             "|" + " --- |" * (2 + len(keys))]
    for name, row in rows.items():
        cells = [name, str(row["n_frames"])]
        for k, _ in keys:
            r = row[k]
            cells.append("-" if r["delta"] is None else f"{r['dense']:.3f} / {r['strided']:.3f} ({r['delta']:+.3f})")
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    (folder / "strided_cost.md").write_text(text, encoding="utf-8")
    return text


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def matmul_gflops(n: int = 2048, repeats: int = 5) -> float:
    """Measured float32 matmul throughput [GFLOP/s] (``2 n**3`` FLOPs per product, median run)."""
    gen = torch.Generator().manual_seed(2)
    a, b = torch.randn(n, n, generator=gen), torch.randn(n, n, generator=gen)
    a @ b  # warm-up
    seconds = statistics.median(_timed(lambda: a @ b) for _ in range(repeats))
    return 2.0 * n**3 / seconds / 1e9


def bench_topology(name: str, height: int, width: int, repeats: int, patch_pixels: int, gflops: float) -> dict:
    """Timings [ms/frame], MAC counts and the two targets of one topology."""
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
        strided_logits(net, image)
        strided_s = statistics.median(_timed(lambda: strided_logits(net, image)) for _ in range(repeats))

        padded: list[torch.Tensor] = []
        pre_s = _timed(lambda: padded.extend(pad_levels(normalized_pyramid(image, net.topology.n_levels), size)))

        def run_patches() -> None:
            for i in range(0, patch_pixels, 256):
                sl = slice(i, i + 256)
                net(extract_patches(padded, batch[sl], rows[sl], cols[sl], size))

        run_patches()  # warm-up
        patch_s = _timed(run_patches)
    patch_frame_s = pre_s + patch_s * (height * width) / patch_pixels
    macs_dense = dense_macs(name, height, width)
    macs_patch = height * width * patch_macs(name)
    mac_ratio = macs_patch / macs_dense
    speedup = patch_frame_s / dense_s
    floor_s = 2.0 * macs_dense / (gflops * 1e9)
    return {"topology": name, "dense_ms": 1e3 * dense_s, "strided_ms": 1e3 * strided_s,
            "patch_ms": 1e3 * patch_frame_s, "dense_gmac": macs_dense / 1e9, "patch_gmac": macs_patch / 1e9,
            "strided_gmac": strided_macs(name, height, width) / 1e9, "mac_ratio": mac_ratio, "speedup": speedup,
            "speedup_target_met": speedup >= mac_ratio / 2, "floor_ms": 1e3 * floor_s,
            "floor_ratio": dense_s / floor_s, "floor_target_met": dense_s <= 2 * floor_s}


def report(results: list[dict], header: str) -> str:
    """The Markdown report: a header line and one table row per topology."""
    titles = ["topology", "dense ms/frame", "strided ms/frame", "patch-wise ms/frame*", "dense GMAC",
              "patch-wise GMAC", "strided GMAC", "MAC ratio", "measured speed-up", ">= ratio/2?",
              "floor ms", "dense / floor", "<= 2x floor?"]
    lines = [header, "", "| " + " | ".join(titles) + " |", "|" + "|".join(" --- " for _ in titles) + "|"]
    for r in results:
        lines.append("| " + " | ".join([
            r["topology"], f"{r['dense_ms']:.0f}", f"{r['strided_ms']:.0f}", f"{r['patch_ms']:.0f}",
            f"{r['dense_gmac']:.1f}", f"{r['patch_gmac']:.0f}", f"{r['strided_gmac']:.1f}", f"{r['mac_ratio']:.0f}x",
            f"{r['speedup']:.0f}x", "yes" if r["speedup_target_met"] else "NO", f"{r['floor_ms']:.0f}",
            f"{r['floor_ratio']:.2f}", "yes" if r["floor_target_met"] else "NO"]) + " |")
    lines.append("")
    lines.append("\\* patch-wise timed on a sample of pixels and extrapolated linearly to the frame.")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.strided_cost is not None:
        print(strided_cost(args.strided_cost), end="")
        return 0
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    load_before = os.getloadavg()[0]
    gflops = matmul_gflops()
    results = [bench_topology(name, args.height, args.width, args.repeats, args.patch_pixels, gflops)
               for name in args.topologies]
    gflops_after = matmul_gflops()
    header = (f"### {args.width}x{args.height}, torch {torch.__version__}, {torch.get_num_threads()} threads, "
              f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs\n\n"
              f"matmul throughput (float32, 2048^2) {gflops:.0f} GFLOP/s before, {gflops_after:.0f} after; "
              f"floor from the first. Load average {load_before:.2f} at start, {os.getloadavg()[0]:.2f} at end "
              f"(a shared machine). Patch-wise: {args.patch_pixels} pixels timed, extrapolated to "
              f"{args.width * args.height}.")
    text = report(results, header)
    print(text, end="")
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        old = args.markdown.read_text(encoding="utf-8") + "\n" if args.append and args.markdown.exists() else ""
        args.markdown.write_text(old + text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
