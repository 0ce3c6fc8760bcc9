"""Time the bench with its sequences one after another in one process against parallel worker processes.

Usage::

    .venv/bin/python -m benchmarks.perf_workers [--suite bench/quick.toml] [--sequences A B] [--frames 100] \\
        [--workers K [K ...]] [--markdown reports/quick/perf_workers.md]

Runs a cut of ``--suite`` (the named sequences, ``--frames`` camera frames each, every variant) twice
or more in this one invocation, on the same machine, back to back: ``run_suite(..., workers=1)`` (this
process, torch's default thread count), then ``run_suite(..., workers=K)`` for each K given (K spawned
workers, max(1, CPUs // K) threads each), into temporary folders. Reports the wall times, each one's
speed-up over the one-process run, the per-frame render and CNN times each run recorded, and whether
all ``results.json`` are byte-identical (they must be).

Floor (``versus_floor``, per worker count K): ideal linear scaling, the one-process wall time over
min(K, usable CPUs, sequences) -- K workers cannot beat it with fewer cores or fewer sequences --
against the K-worker wall time; the ratio is the inverse of the parallel efficiency (1 = perfect;
below 1 on runs so short that the first, one-process run's one-off costs -- imports, first renders --
dominate). The machine block (``host``, :func:`benchmarks.common.machine`) is measured before and after.
``--json`` writes the rows, the floors and the machine block.

Why this exists: on this 2-core machine the dense CNN gains only ~1.3x from a second torch thread and
the llvmpipe rasterizer little more, so two sequences side by side, one thread each, use the cores
better than one sequence on two threads. With 5 equal sequences and 2 workers the last round runs one
sequence alone while the other core idles; more workers than CPUs (time-shared cores) remove that
round: ``--sequences A B C D E --workers 2 5`` measures it.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from benchmarks.common import (
    floor_line,
    machine,
    machine_after,
    machine_line,
    versus_floor,
    write_json,
    write_markdown,
)
from roadpred.bench.runner import run_suite
from roadpred.bench.suite import load_suite
from roadpred.parallel import default_workers, usable_cpus


def _stage_ms(timings: dict) -> tuple[float, float]:
    """Mean render and CNN-detection ms per frame over the sequences of one timings.json."""
    seqs = timings["sequences"].values()
    render = [s["render_ms_per_frame"] for s in seqs]
    cnn = [v["detection"] for s in seqs for k, v in s["stage_ms_per_frame"].items() if k.startswith("cnn:")]
    return sum(render) / len(render), (sum(cnn) / len(cnn) if cnn else float("nan"))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", type=Path, default=Path("bench/quick.toml"))
    p.add_argument("--sequences", nargs="+", default=["A", "B"])
    p.add_argument("--frames", type=int, default=100)
    p.add_argument("--workers", type=int, nargs="+", default=None,
                   help="worker counts to time (default: the bench's own default for these sequences)")
    p.add_argument("--markdown", type=Path, default=None)
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args(argv)
    if args.workers is None:
        args.workers = [default_workers(len(args.sequences))]
    suite = load_suite(args.suite)
    scenes = tuple(e for e in suite.scenes if e.key in args.sequences)
    if len(scenes) != len(args.sequences):
        raise SystemExit(f"--sequences {args.sequences}: the suite has {[e.key for e in suite.scenes]}")
    suite = replace(suite, scenes=scenes, frames=args.frames)
    host = machine()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, *args.workers):
            out = Path(tmp) / f"w{workers}"
            start = time.perf_counter()
            run_suite(suite, out, show_progress=False, workers=workers)
            wall = time.perf_counter() - start
            render, cnn = _stage_ms(json.loads((out / "timings.json").read_text()))
            rows.append({"workers": workers, "wall_s": wall, "render_ms": render, "cnn_ms": cnn,
                         "results": (out / "results.json").read_bytes()})
    host = machine_after(host)
    one = rows[0]
    identical = all(r["results"] == one["results"] for r in rows)
    floors = {}
    for r in rows[1:]:
        ideal = min(r["workers"], usable_cpus(), len(args.sequences))
        floors[f"workers_{r['workers']}"] = versus_floor(
            r["wall_s"], one["wall_s"] / ideal,
            f"ideal linear scaling: the one-process wall time / min(workers, usable CPUs, sequences) = {ideal}")
    lines = [f"`python -m benchmarks.perf_workers`: {args.suite}, sequences {' '.join(args.sequences)}, {args.frames} frames each, "
             f"all its variants; {usable_cpus()} CPUs ({platform.machine()}), one invocation, runs back to back.", "",
             "| workers | threads each | wall s | speed-up | render ms/frame | CNN ms/frame |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        threads = "torch default" if r["workers"] == 1 else str(max(1, usable_cpus() // r["workers"]))
        lines.append(f"| {r['workers']} | {threads} | {r['wall_s']:.1f} | {one['wall_s'] / r['wall_s']:.2f}x "
                     f"| {r['render_ms']:.0f} | {r['cnn_ms']:.0f} |")
    lines += ["", f"results.json byte-identical in all runs: {'yes' if identical else 'NO'}.", ""]
    lines += [floor_line(name, vs) + "." for name, vs in floors.items()]
    lines += ["", machine_line(host) + "."]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.markdown is not None:
        write_markdown(args.markdown, text)
    if args.json is not None:
        write_json(args.json, {"suite": str(args.suite), "sequences": args.sequences, "frames": args.frames,
                               "rows": [{k: v for k, v in r.items() if k != "results"} for r in rows],
                               "results_identical": identical, "versus_floor": floors, "host": host})
    return 0 if identical else 1


if __name__ == "__main__":
    raise SystemExit(main())
