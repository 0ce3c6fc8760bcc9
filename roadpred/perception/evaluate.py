"""``roadpred evaluate``: score a model on a data set with the measures of the paper's Table I.

Every frame is labelled densely (or, with ``--strided``, by the fast approximate mode) at the model's input
resolution (:func:`dense_logits`, argmax of the logits; ``--upscale linear``, the default, as the pipeline
uses it, or ``nearest``, exactly the patch-wise network); the confusion matrix over all frames gives MCC, ACC, IU_global, IU_road, IU_veh and IU per
class (:mod:`roadpred.perception.metrics`), with the fraction of ignored (255) pixels beside them.
Frames are also scored per scene name (e.g. ``A_regular`` or ``train_mix.snow``), which is the
per-weather breakdown.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np
import torch

from roadpred.errors import RoadpredError
from roadpred.io import unwritable_reason, write_atomic, write_json_atomic
from roadpred.logs import add_verbosity_arguments, cli_logging
from roadpred.perception.data import DataError, RoadpredDataset
from roadpred.perception.dense import UPSCALE_MODES, dense_logits
from roadpred.perception.device import DEVICE_CHOICES, module_device
from roadpred.perception.metrics import (
    N_CLASSES,
    confusion_matrix,
    count_ignored,
    markdown_table,
    segmentation_metrics,
)
from roadpred.perception.modelfile import RoadModel, load_model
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


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``roadpred evaluate``."""
    p = argparse.ArgumentParser(
        prog="roadpred evaluate",
        description="Label every frame of a data set with a CNN model and write MCC, ACC, IU_global, IU_road, "
        "IU_vehicle, IU per class and the ignored-pixel fraction (overall and per scene) as JSON.",
    )
    p.add_argument("--data", type=Path, nargs="+", required=True, metavar="DIR", help="data-set folder(s)")
    p.add_argument("--model", type=Path, default=None, metavar="PATH", help="model file (default: the shipped one)")
    p.add_argument("--split", choices=("all", "train", "val", "eval"), default="all",
                   help="which drives of the data to score (default all)")
    p.add_argument("--no-resize", action="store_true",
                   help="refuse frames of another size than the model's input instead of resizing them (the "
                   "default resizes, as the pipeline does)")
    p.add_argument("--resize", action="store_true", help="the default (kept for old command lines)")
    p.add_argument("--strided", action="store_true",
                   help="score the strided fast mode (ordinary pooling, upsampled logits) instead of dense inference")
    p.add_argument("--upscale", choices=UPSCALE_MODES, default="linear",
                   help="dense inference: upscaling of the lower pyramid levels (default linear, as the pipeline; "
                   "nearest = exactly the patch-wise network, as in training and the Table I study)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE.json")
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="torch CPU threads (default torch's choice; 1 is much faster on a busy shared machine)")
    p.add_argument("--device", default="cpu", metavar="|".join(DEVICE_CHOICES),
                   help="where the network runs: cpu (default), auto (a CUDA GPU if torch sees one, else cpu), "
                   "cuda or cuda:N; a GPU needs the CUDA build of torch (docs/cnn.md, 'GPU')")
    p.add_argument("--markdown", type=Path, default=None, metavar="FILE.md", help="also write the table here")
    p.add_argument("--no-verify", action="store_true",
                   help="do not check the data sets' files against their manifest sha256 checksums")
    add_verbosity_arguments(p)
    return p


def check_out_file(path: Path, option: str) -> Path:
    """Refuse, before any evaluation, an output file that cannot be written (one-line error).

    A folder in its place, or a folder that cannot be written, would otherwise be found only after
    the whole evaluation.
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(f"{option} {path}: is a folder; give the file to write, e.g. {path / 'metrics.json'}")
    reason = unwritable_reason(path.parent)
    if reason is not None:
        raise DataError(f"{option} {path}: its folder is not writable ({reason})")
    return path


def run(args: argparse.Namespace) -> tuple[dict, str]:
    """Execute parsed arguments; returns the metrics and the Markdown table (files are written)."""
    if getattr(args, "threads", None) is not None:  # the command-line edge sets torch's thread count
        torch.set_num_threads(max(1, args.threads))
    check_out_file(args.out, "--out")
    if args.markdown is not None:
        check_out_file(args.markdown, "--markdown")
    verify = not getattr(args, "no_verify", False)
    if not verify:
        log.warning("roadpred evaluate: --no-verify: the data sets' checksums are not checked")
    model = load_model(args.model, device=getattr(args, "device", "cpu"))
    native = RoadpredDataset(args.data, split=args.split, verify=verify) if getattr(args, "no_resize", False) else None
    if native is not None and native.resolution != model.input_size:
        raise DataError(
            f"{model.name} expects {model.input_size[0]}x{model.input_size[1]} images, the data set has "
            f"{native.resolution[0]}x{native.resolution[1]}; drop --no-resize or use a matching model"
        )
    dataset = RoadpredDataset(args.data, split=args.split, resolution=model.input_size, verify=verify)
    dataset.verify_files()
    result = evaluate(model, dataset, strided=args.strided, upscale=getattr(args, "upscale", "linear"))
    result["model"] = {"path": str(args.model) if args.model else "default", "topology": model.name,
                       "card": model.card}
    result["device"] = str(model.device)
    result["data"] = {"folders": [str(d) for d in args.data], "split": args.split, "seeds": dataset.seeds,
                      "verified": verify}
    table = results_table(model.name, result)
    write_json_atomic(args.out, result)
    if args.markdown is not None:
        write_atomic(args.markdown, lambda p: p.write_text(table, encoding="utf-8"))
    return result, table


def main(argv: list[str] | None = None) -> int:
    """Command-line entry: writes ``--out`` and the table to stdout; returns the exit status."""
    args = build_parser().parse_args(argv)
    with cli_logging(args.log_level):
        try:
            _, table = run(args)
        except RoadpredError as exc:
            sys.stderr.write(f"roadpred: error: {exc}\n")
            return 2
        sys.stdout.write(table)
        return 0
