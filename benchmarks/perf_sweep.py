"""Scaling of `roadpred sweep`: wall time of a weather-sweep subset with 1 and 2 local workers, on the
``processes`` and ``ray`` backends, each worker pinned to one thread (torch, BLAS, OpenCV, llvmpipe).

The subset: every point of ``bench/sweeps/weather.toml`` (rain and snow, 10 tasks), its first seed,
``--frames`` frames per task and the pipelines ``--pipelines`` (default: the three without the CNN, so
that a run takes about a minute). The four runs go side by side in this one process, in fresh folders,
and must give identical rows (timing columns aside). The wall time includes starting the workers (and
the local Ray instance). Other users of the machine make the numbers noisy: run it on an idle machine
to measure, and read the speed-up against the number of free cores: for ``processes`` the script
also gives the CPU seconds its workers got and so how many cores they had on average.

    .venv/bin/python -m benchmarks.perf_sweep [--frames 20] [--json reports/sweeps/scaling.json]

``--sweep``, ``--pipelines`` and ``--backends`` (comma-separated) pick another sweep file, pipelines and
backends (``--backends processes`` where Ray is not installed).

Floor (``versus_floor``, per backend): ideal linear scaling, the one-worker wall time over
min(2, usable CPUs, tasks) -- two workers cannot beat it on fewer cores -- against the two-worker wall time;
the ratio is the inverse of the parallel efficiency (1 = perfect). The machine block (``host``,
:func:`benchmarks.common.machine`) is measured before and after.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
from dataclasses import replace
from pathlib import Path

from benchmarks.common import ROOT, floor_line, machine, machine_after, machine_line, versus_floor, write_json


def main(argv: list[str] | None = None) -> int:
    from roadpred.bench.sweep import ROWS, TIMING_COLUMNS, read_rows, run_sweep
    from roadpred.bench.sweepfile import load_sweep

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", type=Path, default=ROOT / "bench/sweeps/weather.toml")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--pipelines", default="no_optical_map,lane_based,labels")
    ap.add_argument("--backends", default="processes,ray")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    os.chdir(ROOT)
    host = machine()
    full = load_sweep(args.sweep)
    sweep = replace(full, frames=args.frames, seeds=full.seeds[:1], pipelines=tuple(args.pipelines.split(",")))
    n_tasks = len(sweep.points()) * len(sweep.seeds)
    parallel = max(1, min(2, host["usable_cpus"] or 1, n_tasks))
    results: dict = {"sweep": str(args.sweep.relative_to(ROOT) if args.sweep.is_relative_to(ROOT) else args.sweep),
                     "tasks": n_tasks, "frames_per_task": args.frames, "pipelines": [v.name for v in sweep.pipelines],
                     "threads_per_worker": 1, "cpu_count": os.cpu_count(), "load_avg_before": os.getloadavg(),
                     "runs": {}, "versus_floor": {}}
    tables = {}
    with tempfile.TemporaryDirectory() as tmp:
        for backend in args.backends.split(","):
            for workers in (1, 2):
                out = Path(tmp) / f"{backend}_{workers}"
                cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t = run_sweep(sweep, out, backend=backend, workers=workers, threads_per_worker=1)
                cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                # CPU seconds of the (reaped) worker processes; Ray's workers are not our children
                cpu_s = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
                _, rows = read_rows(out / ROWS)
                tables[(backend, workers)] = [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]
                run = {"wall_s": t["wall_s"], "tasks_failed": t["tasks_failed"]}
                if backend == "processes":
                    run |= {"worker_cpu_s": round(cpu_s, 1), "cores_obtained": round(cpu_s / t["wall_s"], 2)}
                results["runs"][f"{backend}_{workers}"] = run
                extra = f" (workers got {run['cores_obtained']:.2f} cores)" if "cores_obtained" in run else ""
                print(f"{backend:9s} workers={workers}: {n_tasks} tasks x {args.frames} frames in {t['wall_s']:.1f} s"
                      + extra, flush=True)
            w1, w2 = (results["runs"][f"{backend}_{w}"]["wall_s"] for w in (1, 2))
            results["runs"][f"{backend}_speedup"] = round(w1 / w2, 2)
            results["versus_floor"][backend] = versus_floor(
                w2, w1 / parallel, f"ideal linear scaling: the 1-worker wall time / min(2, usable CPUs, tasks) = {parallel}")
            print(f"{backend:9s} speed-up 1 -> 2 workers: {w1 / w2:.2f}x", flush=True)
    first = next(iter(tables.values()))
    results["rows_identical"] = all(t == first for t in tables.values())
    results["load_avg_after"] = os.getloadavg()
    results["host"] = machine_after(host)
    print(f"rows identical across runs: {results['rows_identical']}; load average before/after: "
          f"{results['load_avg_before'][0]:.2f} / {results['load_avg_after'][0]:.2f}")
    for backend, vs in results["versus_floor"].items():
        print(floor_line(f"{backend} 2 workers", vs))
    print(machine_line(results["host"]))
    if args.json:
        write_json(args.json, results)
    return 0 if results["rows_identical"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
