"""Bad input to the CNN commands: one line naming the problem, exit status 2, no traceback (issue 6)."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
import torch

from roadpred.cli import main as roadpred_main
from roadpred.perception.modelfile import ModelError, load_model

from .tamper import resign

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _one_line_error(capsys, argv, needle):
    assert roadpred_main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err, err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_unknown_topology_is_one_line(tiny_data, tmp_path, capsys):
    _one_line_error(capsys, ["train", "--data", str(tiny_data[0]), "--topology", "topo-9-1-16",
                             "--out", str(tmp_path / "m.pt")], "unknown network topology 'topo-9-1-16'")
    _one_line_error(capsys, ["train", "--data", str(tiny_data[0]), "--topology", "topo-2-2-16",
                             "--out", str(tmp_path / "m.pt")], "nc in [1, 3]")
    assert not (tmp_path / "m.pt").exists()


def test_data_set_without_labels_is_one_line(tiny_data, tmp_path, capsys):
    no_labels = tmp_path / "no_labels"
    shutil.copytree(tiny_data[0], no_labels)
    shutil.rmtree(no_labels / "labels")
    _one_line_error(capsys, ["evaluate", "--data", str(no_labels), "--resize", "--out", str(tmp_path / "e.json")],
                    "has no labels")
    _one_line_error(capsys, ["train", "--data", str(no_labels), "--val-data", str(tiny_data[1]),
                             "--out", str(tmp_path / "m.pt")], "has no labels")


def test_wrong_image_files_are_one_line(tiny_data, tmp_path, capsys):
    rgb = tmp_path / "rgb"
    shutil.copytree(tiny_data[0], rgb)
    first = sorted((rgb / "images").glob("*_nir.png"))[0]
    cv2.imwrite(str(first), np.zeros((120, 160, 3), np.uint8))  # a colour image where NIR is 8-bit grey
    resign(rgb, str(first.relative_to(rgb)))  # only the format check can catch it
    _one_line_error(capsys, ["evaluate", "--data", str(rgb), "--resize", "--out", str(tmp_path / "e.json")],
                    "expected an 8-bit single-channel PNG")


@pytest.mark.parametrize("image, needle", [
    (np.zeros((240, 320, 3), np.uint8), "(H, W) uint8 array"),
    (np.zeros((240, 320), np.float32), "(H, W) uint8 array"),
    (np.zeros((120, 160), np.uint8), "was trained on 320x240 images, got 160x120"),
    (torch.zeros(1, 3, 240, 320), "(B, 1, H, W) float tensor"),
    (torch.zeros(1, 1, 240, 320, dtype=torch.uint8), "floating point"),
])
def test_default_model_refuses_wrong_image_shape_and_dtype(image, needle):
    model = load_model()
    with pytest.raises((ModelError, ValueError)) as info:
        model.logits(image)
    assert needle in str(info.value) and "\n" not in str(info.value)
