"""Where the CNN runs: ``--device auto|cpu|cuda|cuda:N`` turned into a ``torch.device``.

``"auto"`` is the first CUDA GPU when torch sees one, else the CPU; ``"cpu"`` always the CPU;
``"cuda"`` / ``"cuda:N"`` a GPU, refused with a one-line error when this torch build or machine has
none (``requirements.lock`` pins the CPU build of torch; docs/cnn.md, "GPU", says how to install
the CUDA build). The same weights give the same class maps on either device up to float rounding:
logits agree to ~1e-4 (``tests/perception/test_device.py``, run where a GPU is present), so a
pixel whose two best logits are that close may change class.

:func:`check_device_spec` checks only the spelling (no torch import), for configurations built
before torch is loaded (:class:`roadpred.pipeline.PipelineConfig`); :func:`resolve_device` also
checks that the device exists.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from roadpred.errors import RoadpredError

if TYPE_CHECKING:
    import torch

DEVICE_CHOICES = ("auto", "cpu", "cuda")
"""Device names the command line offers (``cuda:N`` is accepted too)."""
_CUDA_INDEX = re.compile(r"cuda:(\d{1,3})")
#: what a device spec may be (:func:`check_device_spec`)
DEVICE_RULE = "'auto', 'cpu', 'cuda' or 'cuda:N' (N a GPU index)"


class DeviceError(RoadpredError, ValueError):
    """A device that is misspelt or not present on this machine."""


def check_device_spec(spec: object) -> str:
    """``spec`` if it is spelt like a device (:data:`DEVICE_CHOICES` or ``cuda:N``), else :class:`DeviceError`.

    Does not import torch and does not check that the device exists (:func:`resolve_device` does).
    """
    if isinstance(spec, str) and (spec in DEVICE_CHOICES or _CUDA_INDEX.fullmatch(spec)):
        return spec
    raise DeviceError(f"device {spec!r}: expected {DEVICE_RULE}")


def resolve_device(spec: str) -> torch.device:
    """The ``torch.device`` for a device name.

    Parameters
    ----------
    spec : str
        ``"auto"`` (CUDA GPU 0 when available, else CPU), ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.

    Returns
    -------
    torch.device

    Raises
    ------
    DeviceError
        (a ``ValueError``) One line naming the value and what is allowed, or saying that CUDA is not
        available (CPU build of torch, or no GPU) or that GPU ``N`` does not exist.
    """
    import torch

    spec = check_device_spec(spec)
    if spec == "cpu":
        return torch.device("cpu")
    available = torch.cuda.is_available()
    if spec == "auto":
        return torch.device("cuda", 0) if available else torch.device("cpu")
    if not available:
        build = "a CPU-only build of torch" if torch.version.cuda is None else f"torch built for CUDA {torch.version.cuda}"
        raise DeviceError(f"device {spec!r}: CUDA is not available here ({build}, torch {torch.__version__}, "
                          "no usable GPU); use --device cpu or auto, or install the CUDA build (docs/cnn.md, 'GPU')")
    match = _CUDA_INDEX.fullmatch(spec)
    index = int(match.group(1)) if match else 0
    count = torch.cuda.device_count()
    if index >= count:
        raise DeviceError(f"device {spec!r}: this machine has {count} CUDA GPU(s), indices 0..{count - 1}")
    return torch.device("cuda", index)


def module_device(module: torch.nn.Module) -> torch.device:
    """The ``torch.device`` of a module's first parameter (CPU for a module without parameters)."""
    import torch

    for parameter in module.parameters():
        return parameter.device
    return torch.device("cpu")
