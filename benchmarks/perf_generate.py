"""Frames per second of `roadpred generate` (all sensors, 640x480 NIR + labels + depth), 1 and 2 workers.

Runs the real command in subprocesses, side by side in one run, on fresh output folders; the time
includes world building, sensor simulation, rendering, PNG encoding, records and checksums.

    .venv/bin/python -m benchmarks.perf_generate [--scene scenes/A_regular.toml] [--frames 120] [--json OUT.json]

Floor (``versus_floor``, per frame): encoding and writing the frame's files, the part of the export no
renderer can skip: the one-worker run's PNGs (NIR, label, depth) read back, then timed
``cv2.imencode`` (PNG, compression 6, as ``roadpred generate``) of each and one plain write of its
bytes, summed over a frame (median over the frames); for two workers that floor divided by
min(2, usable CPUs). The ratio is what world building, simulation, rendering, records and process
start cost on top (the renderer's own share is not separable from outside the command). The
machine block (``host``, :func:`benchmarks.common.machine`) is measured before and after.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

from benchmarks.common import ROOT, floor_line, machine, machine_after, machine_line, versus_floor, write_json

FOLDERS = ("images", "labels", "depth")


def encode_write_s(dataset: Path, scratch: Path) -> float:
    """Median over frames of the time [s] to PNG-encode and write a frame's images of ``dataset``."""
    scratch.mkdir(parents=True, exist_ok=True)
    per_frame: dict[str, float] = {}
    for folder in FOLDERS:
        for path in sorted((dataset / folder).glob("*.png")):
            image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            start = time.perf_counter()
            ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 6])
            (scratch / path.name).write_bytes(buf.tobytes())
            frame = path.name.split("_")[0]
            per_frame[frame] = per_frame.get(frame, 0.0) + time.perf_counter() - start
            if not ok:
                raise SystemExit(f"perf_generate: PNG encoding of {path} failed")
    if not per_frame:
        raise SystemExit(f"perf_generate: no PNG files under {dataset}")
    return statistics.median(per_frame.values())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, default=ROOT / "scenes/A_regular.toml")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    host = machine()
    results: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            out = Path(tmp) / f"w{workers}"
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "roadpred.cli", "generate", "--scene", str(args.scene), "--frames",
                            str(args.frames), "--out", str(out), "--workers", str(workers)], cwd=ROOT, check=True,
                           stdout=subprocess.DEVNULL)
            dt = time.perf_counter() - t0
            results[f"workers_{workers}"] = {"seconds": round(dt, 2), "fps": round(args.frames / dt, 2)}
            print(f"workers={workers}: {args.frames} frames in {dt:.1f} s -> {args.frames / dt:.2f} frames/s")
        floor_s = encode_write_s(Path(tmp) / "w1", Path(tmp) / "encoded")
    parallel = min(2, host["usable_cpus"] or 1)
    what = "cv2.imencode (PNG) + plain write of the frame's NIR, label and depth images"
    results["encode_write_ms_per_frame"] = round(1e3 * floor_s, 3)
    results["versus_floor"] = {
        "workers_1": versus_floor(results["workers_1"]["seconds"] / args.frames, floor_s, what),
        "workers_2": versus_floor(results["workers_2"]["seconds"] / args.frames, floor_s / parallel,
                                  f"{what}, over min(2, usable CPUs) = {parallel}")}
    results["host"] = machine_after(host)
    for name, vs in results["versus_floor"].items():
        print(floor_line(f"{name} per frame", vs))
    print(machine_line(results["host"]))
    if args.json:
        write_json(args.json, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
