"""``roadpred evaluate``: score a model on a data set with the measures of the paper's Table I.

Every frame is labelled densely (or, with ``--strided``, by the fast approximate mode) at the model's input
resolution (:func:`dense_logits`, argmax of the logits; ``--upscale linear``, the default, as the pipeline
uses it, or ``nearest``, exactly the patch-wise network); the confusion matrix over all frames gives MCC, ACC, IU_global, IU_road, IU_veh and IU per
class (:mod:`roadpred.perception.metrics`), with the fraction of ignored (255) pixels beside them.
Frames are also scored per scene name (e.g. ``A_regular`` or ``train_mix.snow``), which is the
per-weather breakdown.
"""

from __future__ import annotations

import logging

import numpy as np
import torch

from roadpred.perception.data import DataError, RoadpredDataset
from roadpred.perception.dense import dense_logits
from roadpred.perception.device import module_device
from roadpred.perception.metrics import (
    N_CLASSES,
    confusion_matrix,
    count_ignored,
    markdown_table,
    segmentation_metrics,
)
from roadpred.perception.modelfile import RoadModel
from roadpred.perception.network import MultiScaleCNN
from roadpred.perception.strided import strided_logits
from roadpred.progress import Progress

log = logging.getLogger(__name__)


def frame_logits(net: MultiScaleCNN, dataset: RoadpredDataset, index: int, *, strided: bool = False,
                 upscale: str = "nearest") -> torch.Tensor:
    """``(6, H, W)`` float32 logits of one frame (no gradients), on the CPU: dense, or the strided fast mode.

    The network runs on its own device (the frame is moved there). ``upscale`` (dense only):
    ``"nearest"`` (exact patch-wise network; training's validation uses it) or ``"linear"``
    (:mod:`roadpred.perception.dense`).
    """
    image = dataset[index]["image"][None].to(module_device(net))
    with torch.inference_mode():
        if strided:
            return strided_logits(net, image)[0].cpu()
        return dense_logits(net, image, upscale=upscale)[0].cpu()


def dataset_confusion(
    net: MultiScaleCNN, dataset: RoadpredDataset, *, strided: bool = False, upscale: str = "nearest"
) -> dict[str, tuple[np.ndarray, int]]:
    """Confusion matrices per scene name, plus ``"all"`` (``strided``: the fast approximate mode).

    Returns
    -------
    dict
        ``{scene or "all": (confusion (6, 6) int64, ignored pixel count)}``.
    """
    out: dict[str, tuple[np.ndarray, int]] = {"all": (np.zeros((N_CLASSES, N_CLASSES), np.int64), 0)}
    with Progress("evaluate", len(dataset.frames), "frame", logger=log) as progress:
        for i, frame in enumerate(dataset.frames):
            truth = dataset.load_label(i)
            pred = frame_logits(net, dataset, i, strided=strided, upscale=upscale).argmax(0).numpy()
            cm, ignored = confusion_matrix(truth, pred), count_ignored(truth)
            for key in ("all", frame.scene):
                total, n_ign = out.get(key, (np.zeros_like(cm), 0))
                out[key] = (total + cm, n_ign + ignored)
            progress.update()
    return out


def collect_logits(
    net: MultiScaleCNN, dataset: RoadpredDataset, *, max_pixels: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Logits and truth of (a uniform subsample of) the labelled pixels of a data set.

    Returns
    -------
    logits : (N, 6) float32
    truth : (N,) int64
        ``N <= max_pixels``; ignored pixels are left out.
    """
    per_frame = max(1, -(-max_pixels // max(len(dataset), 1)))
    logits, truth = [], []
    for i in range(len(dataset)):
        label = dataset.load_label(i).ravel()
        valid = np.flatnonzero(label != 255)
        if valid.size > per_frame:
            valid = np.sort(rng.choice(valid, size=per_frame, replace=False))
        frame = frame_logits(net, dataset, i).reshape(N_CLASSES, -1).numpy()
        logits.append(frame[:, valid].T)
        truth.append(label[valid].astype(np.int64))
    if not logits:
        return np.zeros((0, N_CLASSES), np.float32), np.zeros(0, np.int64)
    return np.concatenate(logits).astype(np.float32), np.concatenate(truth)


def evaluate(model: RoadModel | MultiScaleCNN, dataset: RoadpredDataset, *, strided: bool = False,
             upscale: str = "nearest") -> dict:
    """Table I metrics of a model on a data set (at the data set's resolution).

    ``strided`` scores the fast approximate mode (:mod:`roadpred.perception.strided`) instead of the
    full-resolution dense inference; ``upscale`` is the dense inference's upscaling of the lower
    pyramid levels (``"nearest"``: exact, as in training and the Table I study; ``"linear"``: what
    the pipeline uses; ``roadpred evaluate`` defaults to it).

    Returns
    -------
    dict
        :func:`~roadpred.perception.metrics.segmentation_metrics` of all frames plus ``n_frames``,
        ``resolution`` and ``per_scene`` {scene: metrics}.
    """
    net = model.net if isinstance(model, RoadModel) else model
    if isinstance(model, RoadModel) and tuple(dataset.resolution) != tuple(model.input_size):
        raise DataError(
            f"data set resolution {dataset.resolution} differs from the model's input size {model.input_size}"
        )
    if len(dataset) == 0:
        raise DataError(f"no frames to evaluate in the {dataset.split!r} split")
    was_training = net.training
    net.eval()
    try:
        groups = dataset_confusion(net, dataset, strided=strided, upscale=upscale)
    finally:
        net.train(was_training)
    cm, ignored = groups.pop("all")
    result = segmentation_metrics(cm, ignored)
    result["n_frames"] = len(dataset)
    result["inference"] = "strided" if strided else "dense"
    if not strided:
        result["upscale"] = upscale
    result["resolution"] = {"width_px": dataset.resolution[0], "height_px": dataset.resolution[1]}
    result["per_scene"] = {scene: segmentation_metrics(c, n) for scene, (c, n) in sorted(groups.items())}
    return result


def results_table(name: str, result: dict) -> str:
    """Markdown table: the overall row ``name`` followed by one row per scene."""
    rows = [(name, result)] + [(f"{name} / {scene}", m) for scene, m in result.get("per_scene", {}).items()]
    return markdown_table(rows, label="model / scene")
