"""Time dense CNN inference against patch-wise application, the strided fast mode and the FLOP floor.

Usage::

    .venv/bin/python -m benchmarks.perf_cnn [--height 240 --width 320 --repeats 3 --patch-pixels 256 \\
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
  in the same run (:func:`benchmarks.common.torch_matmul_gflops`: median of 5 products of 2048 x 2048
  matrices with the same thread count).

Targets (issue 6): measured speed-up >= half the MAC ratio, and dense time <= 2x the floor. The FLOP
floor of the dense time is also each row's ``versus_floor`` in the JSON (``--json``), beside the
machine block (``host``, :func:`benchmarks.common.machine`: the torch matmul rate before and after,
CPUs, load at start and end, date).

``--settings FRAMES_DIR`` instead measures the inference settings of one model file (``--model``,
default models/default.pt) on the NIR frames of a data set (``FRAMES_DIR/images/*_nir.png``, resized
to the model's input size), issue 22: dense vs strided, torch threads 1 vs 2, channels_last vs
contiguous weights, float32 vs bfloat16 autocast, batches of B = 1, 2, 4 frames. Each setting's
median ms/frame (settings timed round-robin, so a change of the machine's load hits all alike) is
put beside its FLOP floor (``2 * MACs`` of its mode over the float32 matmul rate) and the ratio; its
class maps on all frames are compared with the float32 / contiguous / 2-thread / B = 1 maps of the
same mode (pixels that differ; MCC of the setting's map against the reference map); the results
are in ``reports/perf/cnn_settings.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
from pathlib import Path

import torch

from benchmarks.common import (
    floor_line,
    machine,
    machine_after,
    timed,
    torch_matmul_gflops,
    versus_floor,
    write_json,
    write_markdown,
)
from roadpred.io import write_json_atomic
from roadpred.perception.dense import dense_logits
from roadpred.perception.macs import dense_macs, patch_macs, strided_macs
from roadpred.perception.network import build_network, extract_patches, normalized_pyramid, pad_levels
from roadpred.perception.strided import strided_logits

DEFAULT_TOPOLOGIES = ("topo-1-1-16", "topo-3-3-32", "topo-4-3-32")
FLOOR = "FLOP floor: 2 x the dense MACs over the float32 matmul rate measured in the same run"
CPU = torch.device("cpu")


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
    parser.add_argument("--json", type=Path, default=None, help="also write the rows, floors and machine block here")
    parser.add_argument("--settings", type=Path, default=None, metavar="FRAMES_DIR",
                        help="instead: measure the inference settings of --model on the frames in "
                        "FRAMES_DIR/images; --markdown gets the table")
    parser.add_argument("--model", type=Path, default=None, help="--settings: model file (default the shipped one)")
    parser.add_argument("--max-frames", type=int, default=20, help="--settings: frames compared (default 20)")
    parser.add_argument("--no-bf16", action="store_true", help="--settings: leave out the bfloat16 rows")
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


def bench_topology(name: str, height: int, width: int, repeats: int, patch_pixels: int, gflops: float,
                   device: torch.device = CPU) -> dict:
    """Timings [ms/frame] on ``device``, MAC counts and the two targets of one topology."""
    net = build_network(name, generator=0).to(device)
    gen = torch.Generator().manual_seed(1)
    image = torch.rand((1, 1, height, width), generator=gen).to(device)
    rows = torch.randint(0, height, (patch_pixels,), generator=gen).to(device)
    cols = torch.randint(0, width, (patch_pixels,), generator=gen).to(device)
    batch = torch.zeros_like(rows)
    size = net.topology.patch_size

    def on_device(fn) -> float:
        return timed(fn, device)

    with torch.inference_mode():
        dense_logits(net, image)  # warm-up
        dense_s = statistics.median(on_device(lambda: dense_logits(net, image)) for _ in range(repeats))
        strided_logits(net, image)
        strided_s = statistics.median(on_device(lambda: strided_logits(net, image)) for _ in range(repeats))

        padded: list[torch.Tensor] = []
        pre_s = on_device(lambda: padded.extend(pad_levels(normalized_pyramid(image, net.topology.n_levels), size)))

        def run_patches() -> None:
            for i in range(0, patch_pixels, 256):
                sl = slice(i, i + 256)
                net(extract_patches(padded, batch[sl], rows[sl], cols[sl], size))

        run_patches()  # warm-up
        patch_s = on_device(run_patches)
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
            "floor_ratio": dense_s / floor_s, "floor_target_met": dense_s <= 2 * floor_s,
            "versus_floor": versus_floor(dense_s, floor_s, FLOOR)}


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


# --- inference settings of one model (--settings) -------------------------------------------------

SETTINGS = (  # name, mode, threads, channels_last, bfloat16, batch; the first of each mode is its reference
    ("dense", "dense", 2, False, False, 1),
    ("dense, 1 thread", "dense", 1, False, False, 1),
    ("dense, channels_last", "dense", 2, True, False, 1),
    ("dense, 1 thread, channels_last", "dense", 1, True, False, 1),
    ("dense, bfloat16 autocast", "dense", 2, False, True, 1),
    ("dense, 1 thread, bfloat16 autocast", "dense", 1, False, True, 1),
    ("dense, B=2", "dense", 2, False, False, 2),
    ("dense, B=4", "dense", 2, False, False, 4),
    ("dense, 1 thread, B=2", "dense", 1, False, False, 2),
    ("dense, 1 thread, B=4", "dense", 1, False, False, 4),
    ("strided", "strided", 2, False, False, 1),
    ("strided, 1 thread", "strided", 1, False, False, 1),
    ("strided, channels_last", "strided", 2, True, False, 1),
    ("strided, 1 thread, channels_last", "strided", 1, True, False, 1),
    ("strided, bfloat16 autocast", "strided", 2, False, True, 1),
    ("strided, 1 thread, bfloat16 autocast", "strided", 1, False, True, 1),
    ("strided, B=2", "strided", 2, False, False, 2),
    ("strided, B=4", "strided", 2, False, False, 4),
    ("strided, 1 thread, B=2", "strided", 1, False, False, 2),
    ("strided, 1 thread, B=4", "strided", 1, False, False, 4),
)


def load_frames(folder: Path, max_frames: int) -> list:
    """Up to ``max_frames`` NIR frames (H, W) uint8 of a data set, evenly spaced over its images."""
    import cv2

    paths = sorted((folder / "images").glob("*_nir.png"))
    if not paths:
        raise SystemExit(f"--settings {folder}: no images/*_nir.png there (a `roadpred generate` folder)")
    picks = sorted({round(i * len(paths) / max_frames) for i in range(min(max_frames, len(paths)))})
    return [cv2.imread(str(paths[i]), cv2.IMREAD_GRAYSCALE) for i in picks]


def _class_maps(nets: dict, x, setting: tuple, batch: int | None = None):
    """Class maps (N, h, w) uint8 of prepared frames ``x`` (N, 1, h, w) under one setting."""
    from contextlib import nullcontext

    from roadpred.perception.inference import frame_batch_logits

    _, mode, threads, channels_last, bf16, b = setting
    b = b if batch is None else batch
    torch.set_num_threads(threads)
    net = nets["channels_last" if channels_last else "contiguous"]
    out = []
    for i in range(0, x.shape[0], b):
        chunk = x[i : i + b]
        if channels_last:
            chunk = chunk.contiguous(memory_format=torch.channels_last)
        with torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else nullcontext():
            logits = frame_batch_logits(net, chunk, mode)
        out.append(logits.float().argmax(1).to(torch.uint8))
    return torch.cat(out).numpy()


def _agreement(pred, ref) -> tuple[int, float]:
    """Pixels that differ and the multi-class MCC of ``pred`` against ``ref`` (both (N, h, w) uint8)."""
    from roadpred.perception.metrics import confusion_matrix, mcc

    return int((pred != ref).sum()), float(mcc(confusion_matrix(ref, pred)))


def run_settings(folder: Path, *, model_path: Path | None, max_frames: int, repeats: int,
                 bf16: bool = True) -> str:
    """Time every entry of :data:`SETTINGS` against its floor and compare its class maps (Markdown).

    ``bf16=False`` leaves out the bfloat16 rows (on a CPU without bfloat16 instructions they take
    most of the run's time).
    """
    settings = [s for s in SETTINGS if bf16 or not s[4]]
    import copy
    import datetime

    from roadpred.perception.inference import prepare_batch
    from roadpred.perception.modelfile import load_model

    model = load_model(model_path)
    frames = load_frames(folder, max_frames)
    x = prepare_batch(model, frames)
    width, height = model.input_size
    nets = {"contiguous": model.net,
            "channels_last": copy.deepcopy(model.net).to(memory_format=torch.channels_last)}
    start_threads = torch.get_num_threads()
    torch.set_num_threads(2)
    gflops = torch_matmul_gflops()
    load_before = os.getloadavg()[0]
    timing_batch = x[:4]
    for setting in settings:  # warm-up
        _class_maps(nets, timing_batch[: setting[5]], setting)
    times: dict[str, list[float]] = {s[0]: [] for s in settings}
    for _ in range(repeats):  # round-robin: load changes hit every setting alike
        for setting in settings:
            b = setting[5]
            seconds = timed(lambda s=setting, b=b: _class_maps(nets, timing_batch[:b], s))
            times[setting[0]].append(seconds / b)
    refs = {mode: _class_maps(nets, x, ("ref", mode, 2, False, False, 1)) for mode in ("dense", "strided")}
    torch.set_num_threads(2)
    gflops_after = torch_matmul_gflops()
    torch.set_num_threads(start_threads)
    macs = {"dense": dense_macs(model.name, height, width), "strided": strided_macs(model.name, height, width)}
    rows = []
    for setting in settings:
        name, mode = setting[0], setting[1]
        pred = refs[mode] if setting[2:] == (2, False, False, 1) else _class_maps(nets, x, setting)
        changed, agreement = _agreement(pred, refs[mode])
        ms = 1e3 * statistics.median(times[name])
        floor_ms = 2e3 * macs[mode] / (gflops * 1e9)
        rows.append(f"| {name} | {ms:.0f} | {macs[mode] / 1e9:.2f} | {floor_ms:.0f} | {ms / floor_ms:.2f} | "
                    f"{changed} | {agreement:.4f} |")
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    header = (f"### {model.name} ({model_path or 'models/default.pt'}), {width}x{height}, {len(frames)} frames of "
              f"{folder}, {stamp}\n\ntorch {torch.__version__}, {platform.processor() or platform.machine()}, "
              f"{os.cpu_count()} CPUs; matmul (float32, 2048^2, 2 threads) {gflops:.0f} GFLOP/s before, "
              f"{gflops_after:.0f} after (floor from the first); load average {load_before:.2f} at start, "
              f"{os.getloadavg()[0]:.2f} at end (a shared machine). Timed on the first 4 frames, median of "
              f"{repeats} round-robin runs after a warm-up; class maps compared on all {len(frames)} frames "
              f"({x.shape[0] * width * height} pixels) with the float32 / contiguous / 2-thread / B=1 maps "
              "of the same mode.")
    titles = ["setting", "ms/frame", "GMAC/frame", "floor ms", "time / floor", "pixels changed",
              "MCC vs reference"]
    lines = [header, "", "| " + " | ".join(titles) + " |", "|" + "|".join(" --- " for _ in titles) + "|", *rows]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.strided_cost is not None:
        print(strided_cost(args.strided_cost), end="")
        return 0
    if args.settings is not None:
        text = run_settings(args.settings, model_path=args.model, max_frames=args.max_frames, repeats=args.repeats,
                            bf16=not args.no_bf16)
        print(text, end="")
        if args.markdown is not None:
            write_markdown(args.markdown, text)
        return 0
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    host = machine(torch_matmul_gflops, f"torch {torch.__version__}, 2048 x 2048, {torch.get_num_threads()} threads, "
                   "median of 5 products")
    gflops = host["matmul_gflops_float32"]["before"]
    results = [bench_topology(name, args.height, args.width, args.repeats, args.patch_pixels, gflops)
               for name in args.topologies]
    host = machine_after(host, torch_matmul_gflops)
    header = (f"### {args.width}x{args.height}, torch {torch.__version__}, {torch.get_num_threads()} threads, "
              f"{host['processor']}, {host['cpus']} CPUs, {host['date_utc']}\n\n"
              f"matmul throughput (float32, 2048^2) {gflops:.0f} GFLOP/s before, "
              f"{host['matmul_gflops_float32']['after']:.0f} after; floor from the first. Load average "
              f"{host['load_avg_1min_start']} at start, {host['load_avg_1min_end']} at end "
              f"(a shared machine). Patch-wise: {args.patch_pixels} pixels timed, extrapolated to "
              f"{args.width * args.height}.")
    text = report(results, header)
    print(text, end="")
    for r in results:
        print(floor_line(f"{r['topology']} dense", r["versus_floor"]))
    if args.markdown is not None:
        write_markdown(args.markdown, text, append=args.append)
    if args.json is not None:
        write_json(args.json, {"size_px": [args.width, args.height], "topologies": results,
                               "versus_floor": {r["topology"]: r["versus_floor"] for r in results}, "host": host})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
