"""What the benchmarks share: the machine's matmul throughput, torch-synchronized timing, writing results.

Every timing is reported beside the machine's float32 matmul throughput measured in the same run, so
that figures from different (or differently loaded) machines can be compared: with numpy
(:func:`matmul_gflops`, 1024 x 1024) for the numpy / OpenGL code, with torch on a device
(:func:`torch_matmul_gflops`, 2048 x 2048 by default) for the CNN.
"""

from __future__ import annotations

import json
import statistics
import time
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
    a @ b  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - start)
    return 2.0 * n**3 / statistics.median(times) / 1e9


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


def write_json(path: Path, data, indent: int = 2) -> None:
    """Write ``data`` as indented JSON with a final newline, creating the folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=indent) + "\n", encoding="utf-8")


def write_markdown(path: Path, text: str, append: bool = False) -> None:
    """Write ``text`` to ``path``, creating the folder; ``append``: after the file's text and a blank line."""
    path.parent.mkdir(parents=True, exist_ok=True)
    old = path.read_text(encoding="utf-8") + "\n" if append and path.exists() else ""
    path.write_text(old + text, encoding="utf-8")
