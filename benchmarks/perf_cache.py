"""The recording cache, measured: a bench suite without the cache, cold (empty cache) and warm, side by side.

Usage::

    .venv/bin/python -m benchmarks.perf_cache [--suite bench/tiny.toml] [--workers 1] [--json OUT.json]

Runs ``roadpred bench --no-report`` three times in fresh processes (what a user runs): ``--no-cache``,
then with an empty temporary ``--cache-dir`` (cold: every frame rendered and stored), then again with
that folder (warm: every frame read back). It prints per run the wall time [s] and the render (or
cache read) time per frame [ms] from ``timings.json``, checks that the three ``results.json`` are
byte-identical, and reports the cache's size per frame [KB]. It also times what the cache does *not*
store, per frame: drawing the sensor records of a frame from the simulated sensors (odometry window,
GPS fixes, radar scans) on the suite's first scene. The machine's float32 matmul throughput
(:func:`benchmarks.common.matmul_gflops`) is measured before and after, so that figures from different
(or differently loaded) machines can be compared (``host``, :func:`benchmarks.common.machine`: also
CPUs, load, date).

Floor (``versus_floor``): reading the cached files raw -- every cache entry's bytes with one plain
file read each, right after the warm run (so the OS page cache is as warm as it was for that run),
per frame -- against the warm run's cache read time per frame (its ``render_ms_per_frame``): the
ratio is what unpacking, decoding and checking the entries cost on top of the bytes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import ROOT, floor_line, machine, machine_after, machine_line, versus_floor, write_json


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", type=Path, default=ROOT / "bench" / "tiny.toml", help="suite file")
    parser.add_argument("--workers", type=int, default=1, help="roadpred bench --workers (default 1)")
    parser.add_argument("--json", type=Path, default=None, help="write the figures there as JSON")
    return parser


def bench_run(suite: Path, out: Path, workers: int, cache: list[str]) -> dict:
    """One ``roadpred bench`` process: wall time [s], frames, render ms per frame, cache status per sequence."""
    argv = [sys.executable, "-m", "roadpred.cli", "bench", "--suite", str(suite), "--out", str(out), "--no-report",
            "--workers", str(workers), *cache]
    start = time.perf_counter()
    done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"roadpred bench failed ({done.returncode}): {done.stderr.strip()[-400:]}")
    seqs = json.loads((out / "timings.json").read_text())["sequences"]
    frames = json.loads((out / "results.json").read_text())["sequences"]
    n = sum(s["frames"] for s in frames.values())
    render = sum(t["render_ms_per_frame"] * frames[k]["frames"] for k, t in seqs.items()) / max(n, 1)
    return {"wall_s": round(wall, 2), "frames": n, "render_ms_per_frame": round(render, 3),
            "frames_cache": sorted({t.get("frames_cache", "?") for t in seqs.values()})}


def record_ms_per_frame(suite_path: Path, limit: int = 60) -> float:
    """Drawing one frame's sensor records (no image) from the simulated sensors of the suite's first scene [ms]."""
    from roadpred.bench.sources import frames_from_suite
    from roadpred.bench.suite import load_suite
    from roadpred.sensors.suite import simulate_sensors
    from roadpred.world.world import build_world

    entry = load_suite(suite_path).scenes[0]
    world = build_world(entry.load(), entry.seed)
    sensors = simulate_sensors(world)
    start = time.perf_counter()
    n = sum(1 for _ in frames_from_suite(sensors, world, images=False, limit=limit))
    return 1e3 * (time.perf_counter() - start) / max(n, 1)


def main(argv: list[str] | None = None) -> int:
    from roadpred.bench.cache import FORMAT

    args = build_parser().parse_args(argv)
    host = machine()
    with tempfile.TemporaryDirectory(prefix="roadpred-perf-cache-") as tmp:
        tmp = Path(tmp)
        cache = ["--cache-dir", str(tmp / "cache")]
        runs = {"no_cache": bench_run(args.suite, tmp / "none", args.workers, ["--no-cache"]),
                "cold": bench_run(args.suite, tmp / "cold", args.workers, cache),
                "warm": bench_run(args.suite, tmp / "warm", args.workers, cache)}
        same = len({(tmp / d / "results.json").read_bytes() for d in ("none", "cold", "warm")}) == 1
        entries = list((tmp / "cache" / FORMAT).glob("*.zip"))
        size = sum(p.stat().st_size for p in entries)
        start = time.perf_counter()
        raw = sum(len(p.read_bytes()) for p in entries)
        raw_s = time.perf_counter() - start
    records_ms = record_ms_per_frame(args.suite)
    host = machine_after(host)
    gflops_before, gflops_after = host["matmul_gflops_float32"]["before"], host["matmul_gflops_float32"]["after"]
    frames = runs["cold"]["frames"]
    result = {"suite": str(args.suite), "workers": args.workers, "machine": platform.machine(), "cpus": os.cpu_count(),
              "matmul_gflops_float32": host["matmul_gflops_float32"],
              "runs": runs, "results_identical": same, "cache_entries": len(entries),
              "cache_mb": round(size / 1e6, 2), "cache_kb_per_frame": round(size / 1e3 / max(frames, 1), 1),
              "sensor_records_ms_per_frame": round(records_ms, 2),
              "ratio_warm_cold": round(runs["warm"]["wall_s"] / runs["cold"]["wall_s"], 3),
              "ratio_cold_no_cache": round(runs["cold"]["wall_s"] / runs["no_cache"]["wall_s"], 3),
              "raw_read_ms_per_frame": round(1e3 * raw_s / max(frames, 1), 3),
              "versus_floor": versus_floor(1e-3 * runs["warm"]["render_ms_per_frame"], raw_s / max(frames, 1),
                                           f"plain read of the cache entries' bytes ({raw / 1e6:.2f} MB), per frame"),
              "host": host}
    for name, r in runs.items():
        print(f"{name:9s}: {r['wall_s']:7.1f} s wall, {r['frames']} frames, render/read {r['render_ms_per_frame']:6.1f} "
              f"ms per frame, cache {'/'.join(r['frames_cache'])}")
    print(f"results.json identical in all three: {same}; cache {result['cache_mb']} MB in {len(entries)} entries, "
          f"{result['cache_kb_per_frame']} KB per frame; sensor records {records_ms:.1f} ms per frame (not cached)")
    print(f"warm / cold = {result['ratio_warm_cold']}, cold / no cache = {result['ratio_cold_no_cache']}; float32 matmul "
          f"{gflops_before:.1f} GFLOP/s before, {gflops_after:.1f} after")
    print(floor_line("warm cache read per frame", result["versus_floor"]))
    print(machine_line(host))
    if args.json:
        write_json(args.json, result)
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
