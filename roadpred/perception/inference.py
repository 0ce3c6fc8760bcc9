"""Class maps of whole frames, one or several at a time, on the model's device.

One code path for the pipeline (:func:`cnn_class_map`, one frame), the bench and
batched use (:func:`segment_batch`, ``B`` frames in one pass): the frames are checked and resized to
the model's input size (:meth:`~roadpred.perception.modelfile.RoadModel.prepare`), stacked, moved to
the device the network lives on (:attr:`~roadpred.perception.modelfile.RoadModel.device`), labelled
by one of :data:`INFERENCE_MODES` and the argmax brought back as numpy.

Modes (``PipelineConfig.cnn_inference``):

* ``"dense"``: full-resolution dense inference, lower pyramid levels upscaled linearly
  (:func:`~roadpred.perception.dense.dense_logits`, ``upscale="linear"``);
* ``"dense-nearest"``: the same with nearest upscaling, exactly the patch-wise network as trained;
* ``"strided"``: the fast approximate mode (:func:`~roadpred.perception.strided.strided_logits`).

Every frame of a batch is processed independently (the pyramid, the normalization and each
convolution act per image), so a batch gives the class maps of the frames one by one; on the CPU
they are bit-identical (``tests/perception/test_inference.py``). float32 throughout: the settings
measured against the FLOP floor (``reports/perf/cnn_settings.md``) -- threads, memory format,
bfloat16 autocast, batch size -- are chosen there, and only those that were faster with the same
class maps are defaults.
"""

from __future__ import annotations

import numpy as np
import torch

from roadpred.perception.dense import dense_logits
from roadpred.perception.network import MultiScaleCNN
from roadpred.perception.strided import strided_logits

INFERENCE_MODES = ("dense", "dense-nearest", "strided")
"""Whole-frame inference modes (the pipeline's ``CNN_INFERENCE``)."""


def frame_batch_logits(net: MultiScaleCNN, x: torch.Tensor, inference: str = "dense") -> torch.Tensor:
    """Logits of a batch of prepared frames (no gradients).

    Parameters
    ----------
    net : MultiScaleCNN
    x : (B, 1, H, W) float
        Intensities in [0, 1] on the network's device.
    inference : str
        One of :data:`INFERENCE_MODES`.

    Returns
    -------
    (B, 6, H, W) float on the network's device.
    """
    if inference not in INFERENCE_MODES:
        raise ValueError(f"inference must be one of {', '.join(INFERENCE_MODES)}, got {inference!r}")
    with torch.inference_mode():
        if inference == "strided":
            return strided_logits(net, x)
        return dense_logits(net, x, upscale="nearest" if inference == "dense-nearest" else "linear")


def prepare_batch(model, images: np.ndarray | list[np.ndarray], *, resize: bool = True) -> torch.Tensor:
    """Frames as the network's input on its device.

    Parameters
    ----------
    model : RoadModel
        Anything with ``prepare(image (H, W) uint8, resize=...) -> (1, 1, h, w)`` and ``device``.
    images : (B, H, W) uint8 array, or a list of B (H, W) uint8 arrays
    resize : bool
        Resize frames of another size to the model's input size (area averaging) instead of refusing.

    Returns
    -------
    (B, 1, h, w) float32 at the model's input size ``(w, h)``.
    """
    frames = list(images) if isinstance(images, list | tuple) else images
    if isinstance(frames, np.ndarray) and frames.ndim != 3:
        raise ValueError(f"images must be a (B, H, W) uint8 array or a list of (H, W) uint8 arrays, "
                         f"got shape {frames.shape}")
    if len(frames) == 0:
        raise ValueError("images must hold at least one frame")
    x = torch.cat([model.prepare(np.asarray(image), resize=resize) for image in frames])
    return x.to(getattr(model, "device", torch.device("cpu")))


def segment_batch(model, images: np.ndarray | list[np.ndarray], inference: str = "dense", *,
                  resize: bool = True) -> np.ndarray:
    """Class maps of ``B`` frames in one pass.

    Parameters
    ----------
    model : RoadModel
        The network, its input size and device (:class:`~roadpred.perception.modelfile.RoadModel`).
    images : (B, H, W) uint8 array, or a list of B (H, W) uint8 arrays
        NIR frames, any size when ``resize``.
    inference : str
        One of :data:`INFERENCE_MODES`.

    Returns
    -------
    (B, h, w) uint8
        Class ids 0..5 at the model's input size ``(w, h)``.
    """
    if inference not in INFERENCE_MODES:
        raise ValueError(f"inference must be one of {', '.join(INFERENCE_MODES)}, got {inference!r}")
    logits = frame_batch_logits(model.net, prepare_batch(model, images, resize=resize), inference)
    return class_argmax(logits).cpu().numpy()


def cnn_class_map(model, image: np.ndarray, inference: str = "dense") -> np.ndarray:
    """Class map (h, w) uint8 at the model's input size ``(w, h)`` from an NIR image (H, W) uint8.

    ``model``: a :class:`~roadpred.perception.modelfile.RoadModel` (or anything with its ``prepare``,
    ``net`` and ``device``); ``inference``: one of :data:`INFERENCE_MODES` (the pipeline's
    ``cnn_inference``). Runs on the device the model's network lives on; one frame of
    :func:`segment_batch` (the same code path as batches, which checks ``inference``).
    """
    return segment_batch(model, image[None], inference, resize=True)[0]


def class_argmax(logits: torch.Tensor) -> torch.Tensor:
    """``logits.argmax(dim=1)`` as uint8 (B, H, W): the first of equal maxima, as torch's.

    The classes are few (6) and the pixels many, so a pass per class (compare, select) is an order of
    magnitude faster on the CPU than torch's reduction over a strided dimension. Logits that are not all
    finite (NaN ranks differently) go to torch's argmax.
    """
    best = logits[:, 0].clone()
    index = torch.zeros(best.shape, dtype=torch.uint8, device=logits.device)
    for k in range(1, logits.shape[1]):
        higher = logits[:, k] > best
        index.masked_fill_(higher, k)
        torch.maximum(best, logits[:, k], out=best)
    if not bool(torch.isfinite(best).all()):
        return logits.argmax(dim=1).to(torch.uint8)
    return index
