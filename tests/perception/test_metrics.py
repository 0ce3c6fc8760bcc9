"""Table I metrics: MCC against scikit-learn, IU / ACC known values, ignore handling, table."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sklearn.metrics import matthews_corrcoef

from roadpred.perception.metrics import (
    CLASS_NAMES,
    IGNORE_LABEL,
    accuracy,
    confusion_matrix,
    count_ignored,
    iu_global,
    iu_per_class,
    markdown_table,
    mcc,
    segmentation_metrics,
)


def _label_map(rng, shape=(48, 64), probs=(0.4, 0.3, 0.1, 0.12, 0.03, 0.05)):
    return rng.choice(6, size=shape, p=probs).astype(np.uint8)


def _sk_mcc(truth, pred):
    valid = truth != IGNORE_LABEL
    return matthews_corrcoef(truth[valid].ravel(), pred[valid].ravel())


@pytest.mark.parametrize("changed", [0.0, 0.05, 0.3, 0.9])
def test_mcc_matches_sklearn_on_correlated_maps(changed):
    rng = np.random.default_rng(1)
    truth = _label_map(rng)
    pred = truth.copy()
    flip = rng.random(truth.shape) < changed
    pred[flip] = rng.integers(0, 6, size=int(flip.sum()))
    assert mcc(confusion_matrix(truth, pred)) == pytest.approx(_sk_mcc(truth, pred), abs=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_mcc_matches_sklearn_on_random_maps_with_ignore(seed):
    rng = np.random.default_rng(seed)
    truth = _label_map(rng, shape=(3, 20, 30))
    truth[rng.random(truth.shape) < 0.1] = IGNORE_LABEL
    pred = _label_map(rng, shape=(3, 20, 30), probs=(0.2, 0.2, 0.2, 0.2, 0.1, 0.1))
    assert mcc(confusion_matrix(truth, pred)) == pytest.approx(_sk_mcc(truth, pred), abs=1e-9)


@pytest.mark.filterwarnings("ignore:A single label was found")
@pytest.mark.parametrize(
    "truth, pred",
    [
        (np.zeros((4, 4), np.uint8), np.zeros((4, 4), np.uint8)),  # one class everywhere
        (np.zeros((4, 4), np.uint8), np.full((4, 4), 3, np.uint8)),  # constant, wrong
        (np.array([[0, 1], [1, 0]], np.uint8), np.zeros((2, 2), np.uint8)),  # constant prediction
        (np.array([[0, 1], [2, 5]], np.uint8), np.array([[0, 1], [2, 5]], np.uint8)),  # perfect
        (np.array([[0, 1], [0, 1]], np.uint8), np.array([[1, 0], [1, 0]], np.uint8)),  # inverted
        (np.array([[4]], np.uint8), np.array([[2]], np.uint8)),  # single pixel
    ],
)
def test_mcc_matches_sklearn_on_degenerate_maps(truth, pred):
    assert mcc(confusion_matrix(truth, pred)) == pytest.approx(_sk_mcc(truth, pred), abs=1e-9)


def test_mcc_of_empty_confusion_is_zero():
    assert mcc(np.zeros((6, 6), np.int64)) == 0.0


def test_iu_and_accuracy_known_values():
    # truth:  0 0 1 1 2 ; pred: 0 1 1 1 0
    truth = np.array([0, 0, 1, 1, 2], np.uint8)
    pred = np.array([0, 1, 1, 1, 0], np.uint8)
    cm = confusion_matrix(truth, pred)
    assert cm[0, 0] == 1 and cm[0, 1] == 1 and cm[1, 1] == 2 and cm[2, 0] == 1 and cm.sum() == 5
    iu = iu_per_class(cm)
    assert iu[0] == pytest.approx(1 / 3)  # TP 1, FP 1 (the 2 predicted as 0), FN 1
    assert iu[1] == pytest.approx(2 / 3)  # TP 2, FP 1
    assert iu[2] == 0.0
    assert all(math.isnan(v) for v in iu[3:])
    assert iu_global(cm) == pytest.approx((1 / 3 + 2 / 3 + 0) / 3)
    assert accuracy(cm) == pytest.approx(3 / 5)


def test_segmentation_metrics_keys_and_ignored_fraction():
    truth = np.array([[1, 1, 255, 2], [0, 3, 255, 255]], np.uint8)
    pred = np.array([[1, 1, 0, 2], [0, 3, 5, 5]], np.uint8)
    cm = confusion_matrix(truth, pred)
    m = segmentation_metrics(cm, count_ignored(truth))
    assert m["ignored_fraction"] == pytest.approx(3 / 8)
    assert m["n_pixels"] == 5 and m["n_ignored"] == 3
    assert m["acc"] == 1.0 and m["mcc"] == pytest.approx(1.0)
    assert m["iu_road"] == 1.0 and m["iu_vehicle"] == 1.0
    assert set(m["iu_per_class"]) == set(CLASS_NAMES)
    assert m["iu_per_class"]["vru"] is None  # absent in truth and prediction
    assert m["iu_global"] == 1.0  # mean over the 4 classes present


@pytest.mark.parametrize(
    "truth, pred, match",
    [
        (np.array([7], np.uint8), np.array([0], np.uint8), "class id 7"),
        (np.array([0], np.uint8), np.array([255], np.uint8), "class id 255"),
        (np.array([0, 1], np.uint8), np.array([0], np.uint8), "same shape"),
        (np.array([0.0]), np.array([0], np.uint8), "integer"),
    ],
)
def test_bad_labels_raise(truth, pred, match):
    with pytest.raises(ValueError, match=match):
        confusion_matrix(truth, pred)


def test_markdown_table_rows():
    rng = np.random.default_rng(3)
    truth = _label_map(rng)
    m = segmentation_metrics(confusion_matrix(truth, truth))
    text = markdown_table([("topo-1-1-16", m), ("empty", {})])
    lines = text.strip().splitlines()
    assert lines[0].startswith("| topology | MCC | ACC | IU_global | IU_road | IU_veh |")
    assert lines[2].startswith("| topo-1-1-16 | 1.00 | 1.00 | 1.00 | 1.00 | 1.00 | 0.000 |")
    assert lines[3] == "| empty | - | - | - | - | - | - |"
