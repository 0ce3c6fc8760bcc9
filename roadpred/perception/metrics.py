"""Segmentation metrics of the paper's Table I: MCC, ACC, IU (global, road, vehicle, per class).

Limmer et al. (ITSC 2016), "Scene Labeling Results". Everything is computed from one confusion matrix
``C`` (rows: truth, columns: prediction) accumulated over all evaluated pixels; pixels labelled
:data:`IGNORE_LABEL` (255) are left out of ``C`` and reported as the ignored fraction beside it.

* **MCC**: the multi-class Matthews correlation coefficient of Gorodkin (2004), the ``R_K`` of
  Jurman et al. (2012) that the paper cites::

      MCC = (c * s - sum_k p_k t_k) / sqrt((s**2 - sum_k p_k**2) * (s**2 - sum_k t_k**2))

  with ``s`` the number of pixels, ``c`` the correctly classified ones (trace of ``C``), ``t_k`` the
  pixels of true class ``k`` and ``p_k`` those predicted as ``k``. Where a factor of the denominator
  is zero (all truth or all predictions in one class) MCC is defined as 0, as in scikit-learn.
* **ACC**: ``c / s``.
* **IU** of class ``k``: ``TP / (TP + FP + FN)`` (the paper's "TP over TP u FP u FN"); NaN for a
  class that is neither in the truth nor in the prediction.
* **IU global**: the mean IU over the classes present (truth or prediction, i.e. ``TP + FP + FN > 0``);
  ``IU_road`` and ``IU_veh`` are the IU of classes 1 and 2.

Pure numpy (no scikit-learn; the tests compare against it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

CLASS_NAMES: tuple[str, ...] = ("background", "road", "vehicle", "sky", "vru", "infrastructure")
"""Class ids 0..5 of docs/frames.md, in order."""
N_CLASSES = len(CLASS_NAMES)
IGNORE_LABEL = 255
"""Label value of pixels that are not scored."""
ROAD, VEHICLE = 1, 2

TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("mcc", "MCC"),
    ("acc", "ACC"),
    ("iu_global", "IU_global"),
    ("iu_road", "IU_road"),
    ("iu_vehicle", "IU_veh"),
    ("ignored_fraction", "ignored"),
)
"""``(metrics key, column title)`` of a Table I row, plus the ignored-pixel fraction."""


def _check_labels(name: str, labels: np.ndarray, n_classes: int, allow_ignore: bool) -> np.ndarray:
    arr = np.asarray(labels)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer class ids, got dtype {arr.dtype}")
    bad = (arr < 0) | (arr >= n_classes)
    if allow_ignore:
        bad &= arr != IGNORE_LABEL
    if bad.any():
        allowed = f"0..{n_classes - 1}" + (f" or {IGNORE_LABEL} (ignore)" if allow_ignore else "")
        raise ValueError(f"{name} holds class id {int(arr[bad].flat[0])}; allowed are {allowed}")
    return arr


def confusion_matrix(truth: np.ndarray, pred: np.ndarray, *, n_classes: int = N_CLASSES) -> np.ndarray:
    """Confusion matrix of a label map pair, ignoring ``truth == 255``.

    Parameters
    ----------
    truth : (...) int
        True class ids in ``0..n_classes-1`` or 255 (ignore), e.g. ``(H, W)`` or ``(B, H, W)``.
    pred : (...) int
        Predicted class ids in ``0..n_classes-1``, same shape.

    Returns
    -------
    (n_classes, n_classes) int64
        ``C[i, j]`` = pixels of true class ``i`` predicted as ``j``.
    """
    truth = _check_labels("truth", truth, n_classes, allow_ignore=True)
    pred = _check_labels("pred", pred, n_classes, allow_ignore=False)
    if truth.shape != pred.shape:
        raise ValueError(f"truth and pred must have the same shape, got {truth.shape} and {pred.shape}")
    valid = truth != IGNORE_LABEL
    codes = truth[valid].astype(np.int64) * n_classes + pred[valid].astype(np.int64)
    return np.bincount(codes, minlength=n_classes * n_classes).reshape(n_classes, n_classes)


def count_ignored(truth: np.ndarray) -> int:
    """Number of pixels labelled 255 in ``truth`` (any shape)."""
    return int(np.count_nonzero(np.asarray(truth) == IGNORE_LABEL))


def _check_confusion(confusion: np.ndarray) -> np.ndarray:
    cm = np.asarray(confusion)
    if cm.ndim != 2 or cm.shape[0] != cm.shape[1] or (cm < 0).any():
        raise ValueError(f"confusion must be a square matrix of non-negative counts, got shape {cm.shape}")
    return cm.astype(np.float64)


def mcc(confusion: np.ndarray) -> float:
    """Multi-class MCC (Gorodkin ``R_K``) of a ``(K, K)`` confusion matrix; 0 where undefined."""
    cm = _check_confusion(confusion)
    t = cm.sum(axis=1)
    p = cm.sum(axis=0)
    s = cm.sum()
    c = np.trace(cm)
    cov_tp = c * s - float(t @ p)
    cov_pp = s * s - float(p @ p)
    cov_tt = s * s - float(t @ t)
    if cov_pp <= 0.0 or cov_tt <= 0.0:
        return 0.0
    return float(cov_tp / math.sqrt(cov_pp * cov_tt))


def accuracy(confusion: np.ndarray) -> float:
    """Overall pixel accuracy ``trace / total``; NaN for an empty matrix."""
    cm = _check_confusion(confusion)
    total = cm.sum()
    return float(np.trace(cm) / total) if total > 0 else math.nan


def iu_per_class(confusion: np.ndarray) -> np.ndarray:
    """``(K,)`` float64 IU ``TP / (TP + FP + FN)`` per class; NaN where ``TP + FP + FN = 0``."""
    cm = _check_confusion(confusion)
    tp = np.diag(cm)
    union = cm.sum(axis=0) + cm.sum(axis=1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / np.where(union > 0, union, 1.0), np.nan)


def iu_global(confusion: np.ndarray) -> float:
    """Mean IU over the classes present in truth or prediction; NaN if none is."""
    iu = iu_per_class(confusion)
    present = ~np.isnan(iu)
    return float(iu[present].mean()) if present.any() else math.nan


def segmentation_metrics(
    confusion: np.ndarray, n_ignored: int = 0, *, class_names: Sequence[str] = CLASS_NAMES
) -> dict:
    """The Table I measures of one confusion matrix, JSON-ready.

    Parameters
    ----------
    confusion : (K, K) int
        From :func:`confusion_matrix` (summed over frames).
    n_ignored : int
        Pixels labelled 255 left out of ``confusion``.

    Returns
    -------
    dict
        ``mcc``, ``acc``, ``iu_global``, ``iu_road``, ``iu_vehicle`` (float, NaN -> None),
        ``iu_per_class`` {class name: float or None}, ``ignored_fraction`` (of all pixels, scored plus
        ignored), ``n_pixels`` (scored), ``n_ignored``, ``confusion`` (nested lists, rows = truth).
    """
    cm = np.asarray(confusion, dtype=np.int64)
    if len(class_names) != cm.shape[0]:
        raise ValueError(f"need {cm.shape[0]} class names, got {len(class_names)}")
    iu = iu_per_class(cm)
    n_scored = int(cm.sum())
    total = n_scored + int(n_ignored)

    def clean(value: float) -> float | None:
        return None if math.isnan(value) else float(value)

    return {
        "mcc": mcc(cm),
        "acc": clean(accuracy(cm)),
        "iu_global": clean(iu_global(cm)),
        "iu_road": clean(float(iu[ROAD])) if cm.shape[0] > ROAD else None,
        "iu_vehicle": clean(float(iu[VEHICLE])) if cm.shape[0] > VEHICLE else None,
        "iu_per_class": {name: clean(float(v)) for name, v in zip(class_names, iu, strict=True)},
        "ignored_fraction": (int(n_ignored) / total) if total > 0 else 0.0,
        "n_pixels": n_scored,
        "n_ignored": int(n_ignored),
        "confusion": cm.tolist(),
    }


def markdown_table(rows: Sequence[tuple[str, Mapping]], *, label: str = "topology", digits: int = 2) -> str:
    """A Markdown table of Table I rows.

    Parameters
    ----------
    rows : sequence of (name, metrics)
        ``metrics`` as returned by :func:`segmentation_metrics` (missing or None values print "-").
    label : str
        Title of the first column.
    digits : int
        Decimals of the printed values (the ignored fraction gets one more).

    Returns
    -------
    str
        Header, separator and one line per row, newline-terminated.
    """
    titles = [label] + [title for _, title in TABLE_COLUMNS]
    lines = ["| " + " | ".join(titles) + " |", "|" + "|".join(" --- " for _ in titles) + "|"]
    for name, metrics in rows:
        cells = [str(name)]
        for key, _ in TABLE_COLUMNS:
            value = metrics.get(key)
            places = digits + 1 if key == "ignored_fraction" else digits
            cells.append("-" if value is None or math.isnan(value) else f"{value:.{places}f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
