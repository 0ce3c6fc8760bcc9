"""Model files of the road-detection CNN: weights plus everything needed to apply them correctly.

A model file (``torch.save`` of a plain dict, loaded with ``weights_only=True``) holds::

    format "roadpred.cnn", version 1
    topology      "topo-{nl}-{nc}-{nf}"        n_pool   pooling layers per branch
    classes       ["background", "road", ...]   the output channels, docs/frames.md ids 0..5
    input_size    {"width_px", "height_px"}     the image size the network was trained at
    normalization input scaling, pyramid and local-normalization constants
    state_dict    the weights
    card          training data (folders, fingerprints, seeds), steps, learn rate, metrics, seed

:func:`load_model` refuses a file whose format, class list, normalization or weights do not match this
code, and :meth:`RoadModel.logits` refuses images of another size unless ``resize=True`` is asked.
"""

from __future__ import annotations

import copy
import io
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import torch

from roadpred.errors import RoadpredError
from roadpred.io import write_bytes_atomic
from roadpred.perception import network
from roadpred.perception.dense import dense_logits
from roadpred.perception.device import module_device, resolve_device
from roadpred.perception.metrics import CLASS_NAMES
from roadpred.perception.network import MultiScaleCNN, build_network
from roadpred.resources import default_model_path

MODEL_FORMAT = "roadpred.cnn"
MODEL_VERSION = 1
DEFAULT_MODEL = default_model_path()
"""The shipped default model, used when no model is named."""


class ModelError(RoadpredError, ValueError):
    """A model file that does not fit this code or the images it is given."""


def normalization_spec() -> dict:
    """The preprocessing this code applies (stored in and checked against every model file)."""
    return {
        "input": "uint8 / 255",
        "pyramid": "2x2 box average per level, bottom/right reflect padding to a multiple of 2**(nl-1)",
        "local_norm_sigma_px": network.NORM_SIGMA_PX,
        "local_norm_radius_px": network.NORM_RADIUS_PX,
        "local_norm_eps": network.NORM_EPS,
    }


@dataclass(frozen=True)
class RoadModel:
    """A loaded model: the network, its input size ``(width_px, height_px)`` and its card."""

    net: MultiScaleCNN
    input_size: tuple[int, int]
    card: dict

    @property
    def name(self) -> str:
        """Topology name, e.g. ``"topo-4-3-32"``."""
        return self.net.topology.name

    @property
    def device(self) -> torch.device:
        """Where the network's weights live (inputs are moved there)."""
        return module_device(self.net)

    def to(self, device: str | torch.device) -> RoadModel:
        """This model on ``device`` (a name for :func:`~roadpred.perception.device.resolve_device`, or a
        ``torch.device``): itself when already there, else a copy -- the original keeps its device, so
        pipelines sharing one loaded model each get their own."""
        target = resolve_device(device) if isinstance(device, str) else torch.device(device)
        if self.device == target:
            return self
        return replace(self, net=copy.deepcopy(self.net).to(target))

    def prepare(self, image: np.ndarray | torch.Tensor, *, resize: bool = False) -> torch.Tensor:
        """Check (and optionally resize) input images.

        Parameters
        ----------
        image : (H, W) uint8 array, or (B, 1, H, W) float tensor in [0, 1]
        resize : bool
            Resize a ``uint8`` image of another size to :attr:`input_size` (area averaging) instead of
            refusing it.

        Returns
        -------
        (B, 1, H, W) float32 at :attr:`input_size`, on the CPU for an array, on the tensor's device
        for a tensor.
        """
        width, height = self.input_size
        if isinstance(image, np.ndarray):
            if image.ndim != 2 or image.dtype != np.uint8:
                raise ModelError(f"image must be an (H, W) uint8 array, got {image.dtype} {image.shape}")
            if image.shape != (height, width):
                if not resize:
                    raise ModelError(
                        f"{self.name} was trained on {width}x{height} images, got {image.shape[1]}x"
                        f"{image.shape[0]}; resize them (resize=True / --resize) or use a matching model"
                    )
                image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
            return torch.from_numpy(image).float().div_(255.0)[None, None]
        network.check_image(image)
        if tuple(image.shape[-2:]) != (height, width):
            raise ModelError(
                f"{self.name} was trained on {width}x{height} images, got {image.shape[-1]}x{image.shape[-2]}"
                "; resize them or use a matching model"
            )
        return image.float()

    def logits(self, image: np.ndarray | torch.Tensor, *, resize: bool = False, upscale: str = "linear"
               ) -> torch.Tensor:
        """Dense class logits ``(B, 6, H, W)`` at :attr:`input_size` (no gradients), on :attr:`device`.

        ``upscale``: how the lower pyramid levels reach full resolution (``"linear"``, the default for
        inference, or the exact patch-wise ``"nearest"``; :mod:`roadpred.perception.dense`).
        """
        x = self.prepare(image, resize=resize).to(self.device)
        with torch.inference_mode():
            return dense_logits(self.net, x, upscale=upscale)


def save_model(path: Path | str, net: MultiScaleCNN, *, input_size: tuple[int, int], card: dict) -> None:
    """Write a model file atomically (see module docstring); ``card`` must be JSON-like."""
    path = Path(path)
    payload = {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "topology": net.topology.name,
        "n_pool": net.topology.n_pool,
        "classes": list(CLASS_NAMES),
        "input_size": {"width_px": int(input_size[0]), "height_px": int(input_size[1])},
        "normalization": normalization_spec(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
        "card": card,
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    write_bytes_atomic(path, buffer.getvalue())


def load_model(path: Path | str | None = None, *, topology: str | None = None, device: str = "cpu") -> RoadModel:
    """Load a model file (default :data:`DEFAULT_MODEL`), refusing anything that does not match.

    Parameters
    ----------
    path : path, optional
    topology : str, optional
        Also refuse a file of another topology.
    device : str
        Where the network is placed: ``"cpu"`` (default), ``"auto"``, ``"cuda"`` or ``"cuda:N"``
        (:func:`~roadpred.perception.device.resolve_device`; a one-line
        :class:`~roadpred.perception.device.DeviceError` when that device is not here). The file is
        always read onto the CPU first.
    """
    target = resolve_device(device)  # before reading the file: a bad --device fails at once
    path = DEFAULT_MODEL if path is None else Path(path)
    if not path.is_file():
        hint = " (no default model is shipped yet; pass --model)" if path == DEFAULT_MODEL else ""
        raise ModelError(f"model file {path} not found{hint}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a file that is not a model
        raise ModelError(f"{path}: not a roadpred model file ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != MODEL_FORMAT:
        raise ModelError(f"{path}: not a roadpred model file (format {MODEL_FORMAT!r} expected)")
    if payload.get("version") != MODEL_VERSION:
        raise ModelError(f"{path}: model file version {payload.get('version')}, this code reads {MODEL_VERSION}")
    if not isinstance(payload.get("classes"), list | tuple) or list(payload["classes"]) != list(CLASS_NAMES):
        raise ModelError(f"{path}: classes {payload.get('classes')} differ from this code's {list(CLASS_NAMES)}")
    if payload.get("normalization") != normalization_spec():
        raise ModelError(
            f"{path}: trained with normalization {payload.get('normalization')}, this code applies "
            f"{normalization_spec()}"
        )
    name, n_pool, state, card, input_size = _checked_fields(path, payload)
    if topology is not None and name != topology:
        raise ModelError(f"{path}: holds {name}, expected {topology}")
    try:
        net = build_network(name, generator=0, n_pool=n_pool)
    except ValueError as exc:
        raise ModelError(f"{path}: {exc}") from None
    try:
        net.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError, TypeError, ValueError, AttributeError) as exc:
        msg = " ".join(str(exc).split())
        raise ModelError(f"{path}: weights do not fit {name} (n_pool {net.topology.n_pool}): {msg}") from None
    net.eval()
    return RoadModel(net=net.to(target), input_size=input_size, card=card)


def _checked_fields(path: Path, payload: dict) -> tuple[str, int, dict, dict, tuple[int, int]]:
    """``(topology, n_pool, state_dict, card, input_size)`` of a model file, each of the right type."""
    name = payload.get("topology")
    if not isinstance(name, str):
        raise ModelError(f"{path}: 'topology' must be a name like 'topo-3-3-32', got {name!r}")
    n_pool = payload.get("n_pool", 2)
    if isinstance(n_pool, bool) or not isinstance(n_pool, int):
        raise ModelError(f"{path}: 'n_pool' must be an integer (pooling layers per branch), got {n_pool!r}")
    state = payload.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise ModelError(f"{path}: 'state_dict' must map parameter names to tensors, got {type(state).__name__}")
    card = payload.get("card", {})
    if not isinstance(card, dict):
        raise ModelError(f"{path}: 'card' must be a dict (the model card), got {type(card).__name__}")
    size = payload.get("input_size", {})
    try:
        input_size = (size["width_px"], size["height_px"])
    except (KeyError, TypeError, IndexError):
        raise ModelError(f"{path}: no valid input_size {size!r}; expected {{width_px, height_px}}") from None
    if any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in input_size):
        raise ModelError(f"{path}: no valid input_size {size!r}; width_px and height_px must be integers >= 1")
    return name, n_pool, state, dict(card), input_size
