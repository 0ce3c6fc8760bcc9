"""Frames per second of `roadpred generate` (all sensors, 640x480 NIR + labels + depth), 1 and 2 workers.

Runs the real command in subprocesses, side by side in one run, on fresh output folders; the time
includes world building, sensor simulation, rendering, PNG encoding, records and checksums.

    .venv/bin/python bench/perf_generate.py [--scene scenes/A_regular.toml] [--frames 120]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, default=ROOT / "scenes/A_regular.toml")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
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
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
