"""What the benchmarks share: the machine block, the measured floor, torch-synchronized timing, writing results.

Every benchmark reports, in what it prints and in its JSON (``--json``):

* ``host`` (:func:`machine` at the start, :func:`machine_after` after the timed work): the date
  [UTC], the platform, the CPU count, the 1-minute load average at the start and at the end, and
  the machine's float32 matmul throughput before and after the timed work, so that figures from
  different (or differently loaded) machines can be compared and a load change during the run
  shows: with numpy (:func:`matmul_gflops`, 1024 x 1024) for the numpy / OpenGL code, with torch
  on a device (:func:`torch_matmul_gflops`, 2048 x 2048 by default) for the CNN;
* ``versus_floor`` (:func:`versus_floor`): a timing beside a **measured floor** -- the cheapest pass
  that does the unavoidable part of the same work on the same input, timed in the same run (or, for
  the CNN, the FLOP count over the matmul rate) -- the ratio measured / floor and what the floor is,
  in words. One such dict, or a mapping of names to them where a benchmark times several things.
"""

from __future__ import annotations

import datetime
import json
import math
import numbers
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch

#: the repository root (the benchmarks run from a source tree)
ROOT = Path(__file__).resolve().parents[1]


def matmul_gflops(n: int = 1024, repeats: int = 5) -> float:
    """Measured float32 matmul throughput with numpy [GFLOP/s] (``2 n**3`` FLOPs per product, median run)."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, n), dtype=np.float32)
    b = rng.standard_normal((n, n), dtype=np.float32)
    return 2.0 * n**3 / median_s(lambda: a @ b, repeats) / 1e9  # one warm-up product, then the median


def sync(device: torch.device | None) -> None:
    """Wait for the device's queued work (CUDA runs asynchronously; a no-op on the CPU and for None)."""
    if device is not None and device.type == "cuda":
        import torch

        torch.cuda.synchronize(device)


def timed(fn, device: torch.device | None = None) -> float:
    """Wall time [s] of ``fn()``, the device synchronized before and after (``None``: the CPU)."""
    sync(device)
    start = time.perf_counter()
    fn()
    sync(device)
    return time.perf_counter() - start


def torch_matmul_gflops(n: int = 2048, repeats: int = 5, device: torch.device | None = None) -> float:
    """Measured float32 matmul throughput with torch [GFLOP/s] on ``device`` (``None``: the CPU), with
    torch's current thread count (``2 n**3`` FLOPs per product, median run)."""
    import torch

    device = torch.device("cpu") if device is None else device
    gen = torch.Generator().manual_seed(2)
    a, b = torch.randn(n, n, generator=gen).to(device), torch.randn(n, n, generator=gen).to(device)
    a @ b  # warm-up
    seconds = statistics.median(timed(lambda: a @ b, device) for _ in range(repeats))
    return 2.0 * n**3 / seconds / 1e9


#: what :func:`machine` measures by default
NUMPY_MATMUL = "numpy, 1024 x 1024, median of 5 products"


def machine(gflops: Callable[[], float] = matmul_gflops, matmul: str = NUMPY_MATMUL) -> dict:
    """The machine block at a benchmark's start (JSON key ``host``; :func:`machine_after` completes it).

    Parameters
    ----------
    gflops : callable () -> float [GFLOP/s]
        Measures the float32 matmul throughput (default :func:`matmul_gflops`; the CNN benchmarks
        pass :func:`torch_matmul_gflops` bound to their device and thread count).
    matmul : str
        What ``gflops`` measures, in words.

    Returns
    -------
    dict
        ``date_utc`` (ISO 8601, seconds), ``platform``, ``processor``, ``cpus`` (``os.cpu_count()``),
        ``usable_cpus`` (this process's affinity where the OS tells it, else ``cpus``),
        ``load_avg_1min_start``, ``matmul`` (the words) and ``matmul_gflops_float32`` ``{"before": ...,
        "after": None}`` [GFLOP/s].
    """
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"date_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "usable_cpus": usable, "load_avg_1min_start": _load_1min(), "matmul": matmul,
            "matmul_gflops_float32": {"before": round(gflops(), 1), "after": None}}


def machine_after(host: dict, gflops: Callable[[], float] = matmul_gflops) -> dict:
    """``host`` (from :func:`machine`, the same ``gflops``) with the throughput after the timed work and the
    1-minute load average at the end (``load_avg_1min_end``) filled in; returns a new dict."""
    out = {**host, "matmul_gflops_float32": {**host["matmul_gflops_float32"], "after": round(gflops(), 1)}}
    out["load_avg_1min_end"] = _load_1min()
    return out


def _load_1min() -> float | None:
    """The 1-minute load average (None where the OS has none)."""
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        return None


def machine_line(host: dict) -> str:
    """One printed line of a :func:`machine_after` block."""
    g = host["matmul_gflops_float32"]
    after = "-" if g["after"] is None else f"{g['after']:.1f}"
    return (f"machine: {host['date_utc']}, {host['processor']}, {host['cpus']} CPUs ({host['usable_cpus']} usable), "
            f"load {host['load_avg_1min_start']} at start, {host.get('load_avg_1min_end', '-')} at end; "
            f"float32 matmul ({host['matmul']}) {g['before']:.1f} GFLOP/s before, {after} after")


def _sig(x: float, digits: int = 4) -> float:
    return float(f"{float(x):.{digits}g}")


def versus_floor(measured_s: float, floor_s: float, what: str) -> dict:
    """A timing beside its measured floor (module docstring).

    Parameters
    ----------
    measured_s, floor_s : float [s]
        The timing and its floor (same unit of work: per frame, per call, per run), both finite, > 0.
    what : str
        What the floor is, in words (it goes into the JSON).

    Returns
    -------
    dict
        ``measured_ms``, ``floor_ms`` [ms] and ``ratio`` = measured / floor (4 significant digits),
        ``floor`` (``what``).

    Raises
    ------
    ValueError
        A timing that is not a finite positive number, or an empty ``what``.
    """
    for name, value in (("measured_s", measured_s), ("floor_s", floor_s)):
        if isinstance(value, bool) or not (isinstance(value, numbers.Real) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite time > 0 [s], got {value!r}")
    if not what:
        raise ValueError("what must say what the floor is")
    return {"measured_ms": _sig(1e3 * measured_s), "floor_ms": _sig(1e3 * floor_s),
            "ratio": _sig(measured_s / floor_s), "floor": what}


def floor_line(name: str, vs: dict) -> str:
    """One printed line of a :func:`versus_floor` dict."""
    return (f"{name}: {vs['measured_ms']:.4g} ms, floor {vs['floor_ms']:.4g} ms ({vs['floor']}), "
            f"ratio {vs['ratio']:.3g}")


def median_s(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Median wall time [s] of ``fn()`` over ``repeats`` calls after ``warmup`` untimed ones (CPU work)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def write_json(path: Path, data, indent: int = 2) -> None:
    """Write ``data`` as indented JSON with a final newline, creating the folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=indent) + "\n", encoding="utf-8")


def write_markdown(path: Path, text: str, append: bool = False) -> None:
    """Write ``text`` to ``path``, creating the folder; ``append``: after the file's text and a blank line."""
    path.parent.mkdir(parents=True, exist_ok=True)
    old = path.read_text(encoding="utf-8") + "\n" if append and path.exists() else ""
    path.write_text(old + text, encoding="utf-8")
