"""Frames per second of `roadpred generate` (all sensors, 640x480 NIR + labels + depth), 1 and 2 workers.

Runs the real command in subprocesses, side by side in one run, on fresh output folders; the time
includes world building, sensor simulation, rendering, PNG encoding, records and checksums.

    .venv/bin/python -m benchmarks.perf_generate [--scene scenes/A_regular.toml] [--frames 120] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import ROOT, write_json


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, default=ROOT / "scenes/A_regular.toml")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    results = {}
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
    if args.json:
        write_json(args.json, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
