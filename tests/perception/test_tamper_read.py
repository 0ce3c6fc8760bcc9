"""Readers of data sets (RoadpredDataset, evaluate, train, the recording reader) cannot be lied to,
escaped or crashed: paths stay inside the folder, checksums are verified, image sizes and label
values are checked, and every refusal is one line naming the file."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from roadpred.cli import evaluate as evaluate_cli
from roadpred.cli import train as train_cli
from roadpred.perception.data import DataError, RoadpredDataset
from roadpred.perception.modelfile import ModelError, load_model, save_model
from roadpred.perception.network import build_network
from roadpred.records.recording import RecordingError, frames_from_dataset

from .tamper import copy, records, resign, write_png, write_records

pytestmark = pytest.mark.usefixtures("one_torch_thread")
LABEL = "labels/000001_label.png"


def _one_line(exc_info, *needles):
    msg = str(exc_info.value)
    assert "\n" not in msg and all(n in msg for n in needles), msg


def _read_all(root, **kw):
    ds = RoadpredDataset(root, **kw)
    for i in range(len(ds)):
        ds.load_image(i), ds.load_label(i)
    return ds


@pytest.mark.parametrize("where", ["absolute", "dotdot"])
def test_paths_outside_the_data_set_are_refused(tiny_data, tmp_path, where):
    outside = tmp_path / "outside_nir.png"
    outside.write_bytes((tiny_data[0] / "images/000000_nir.png").read_bytes())
    root = copy(tiny_data[0], tmp_path / "ds")
    recs = records(root)
    recs[1]["files"]["nir"] = str(outside) if where == "absolute" else "../outside_nir.png"
    write_records(root, recs)
    with pytest.raises(DataError) as info:
        RoadpredDataset(root, verify=False)
    _one_line(info, "frames.jsonl", "frame 1", "leaves the data set folder", "outside_nir.png")
    with pytest.raises(RecordingError) as info:
        list(frames_from_dataset(root))
    _one_line(info, "frames.jsonl", "frame 1", "leaves the data set folder")


def test_changed_label_fails_its_checksum_unless_no_verify(tiny_data, tmp_path):
    root = copy(tiny_data[0], tmp_path / "ds")
    data = bytearray((root / LABEL).read_bytes())
    data[len(data) // 2] ^= 0x01  # a flipped byte
    (root / LABEL).write_bytes(bytes(data))
    with pytest.raises(DataError) as info:
        _read_all(root)
    _one_line(info, LABEL, "sha256")
    good = copy(tiny_data[0], tmp_path / "ds2")  # a valid PNG with other content
    label = cv2.imread(str(good / LABEL), cv2.IMREAD_UNCHANGED)
    write_png(good, LABEL, np.where(label == 1, 0, label).astype(np.uint8), sign=False)
    with pytest.raises(DataError, match="sha256"):
        RoadpredDataset(good).verify_files()
    assert _read_all(good, verify=False).verify_files() == 0


def test_checksums_cover_the_records(tiny_data, tmp_path):
    root = copy(tiny_data[0], tmp_path / "ds")
    write_records(root, records(root)[:-1], sign=False)  # a frame silently dropped
    with pytest.raises(DataError) as info:
        RoadpredDataset(root)
    _one_line(info, "frames.jsonl", "sha256")
    assert len(RoadpredDataset(root, verify=False)) == 3


@pytest.mark.parametrize("rel, shape", [(LABEL, (77, 100)), ("images/000001_nir.png", (60, 80))])
def test_images_of_another_size_are_refused(tiny_data, tmp_path, rel, shape):
    root = write_png(copy(tiny_data[0], tmp_path / "ds"), rel, np.zeros(shape, np.uint8))
    with pytest.raises(DataError) as info:
        _read_all(root, resolution=(80, 60))  # not resized silently, whatever the requested size
    _one_line(info, rel, f"{shape[1]}x{shape[0]}", "160x120")
    kind = {"labels": {"labels": True, "images": False}, "images": {}}[rel.split("/")[0]]
    with pytest.raises(RecordingError) as info:
        list(frames_from_dataset(root, **kind))
    _one_line(info, rel, f"{shape[1]}x{shape[0]}", "160x120")


def test_unknown_class_id_is_refused(tiny_data, tmp_path):
    root = copy(tiny_data[0], tmp_path / "ds")
    label = cv2.imread(str(root / LABEL), cv2.IMREAD_UNCHANGED)
    label[5, 7] = 9
    write_png(root, LABEL, label)
    with pytest.raises(DataError) as info:
        _read_all(root)
    _one_line(info, LABEL, "label value 9", "0..5")
    with pytest.raises(RecordingError) as info:
        list(frames_from_dataset(root, images=False, labels=True))
    _one_line(info, LABEL, "label value 9")


@pytest.mark.parametrize("edit, needle", [
    (lambda recs: recs[:1] + [[1, 2, 3]] + recs[2:], "not list"),
    (lambda recs: recs[:1] + [{k: v for k, v in recs[1].items() if k != "frame"}] + recs[2:], "'frame'"),
    (lambda recs: recs[:1] + [recs[1] | {"files": "images/x.png"}] + recs[2:], "files"),
])
def test_bad_records_are_one_line(tiny_data, tmp_path, edit, needle):
    root = copy(tiny_data[0], tmp_path / "ds")
    write_records(root, edit(records(root)))
    with pytest.raises(DataError) as info:
        RoadpredDataset(root)
    _one_line(info, "frames.jsonl", "line 2" if needle != "files" else "frame 1")
    with pytest.raises(RecordingError) as info:
        list(frames_from_dataset(root, images=False))
    _one_line(info, "frames.jsonl")


def test_calibration_without_image_size_is_one_line(tiny_data, tmp_path):
    root = copy(tiny_data[0], tmp_path / "ds")
    calib = json.loads((root / "calib.json").read_text())
    del calib["image_size"]
    (root / "calib.json").write_text(json.dumps(calib))
    resign(root, "calib.json")
    with pytest.raises(DataError) as info:
        RoadpredDataset(root)
    _one_line(info, "calib.json", "image_size")
    with pytest.raises(RecordingError, match="calib.json"):
        (root / "calib.json").unlink()
        list(frames_from_dataset(root))


def test_readers_do_not_refuse_data_sets_of_other_code(tiny_data, tmp_path):
    root = copy(tiny_data[0], tmp_path / "ds")
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["code_fingerprint"] = "0" * 64
    (root / "manifest.json").write_text(json.dumps(manifest))
    assert len(_read_all(root)) == 4 and len(list(frames_from_dataset(root, images=False))) == 4


# --- the commands -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "m.pt"
    save_model(path, build_network("topo-1-1-16", generator=0), input_size=(160, 120), card={})
    return path


def _run(capsys, main, argv):
    rc = main(argv)
    return rc, capsys.readouterr().err


def test_evaluate_verifies_checksums_and_no_verify_says_so(tiny_data, tiny_model, tmp_path, capsys):
    root = copy(tiny_data[0], tmp_path / "ds")
    label = cv2.imread(str(root / LABEL), cv2.IMREAD_UNCHANGED)
    write_png(root, LABEL, np.where(label == 1, 0, label).astype(np.uint8), sign=False)
    out = tmp_path / "m.json"
    rc, err = _run(capsys, evaluate_cli.main, ["--data", str(root), "--model", str(tiny_model), "--out", str(out)])
    assert rc == 2 and LABEL in err and "sha256" in err and len(err.strip().splitlines()) == 1 and not out.exists()
    rc, err = _run(capsys, evaluate_cli.main, ["--data", str(root), "--model", str(tiny_model), "--out", str(out),
                                               "--no-verify", "--markdown", str(tmp_path / "t.md")])
    assert rc == 0 and "--no-verify" in err and out.exists() and (tmp_path / "t.md").read_text().startswith("|")
    assert json.loads(out.read_text())["data"]["verified"] is False


def test_evaluate_refuses_unwritable_outputs_before_evaluating(tiny_data, tiny_model, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(evaluate_cli, "evaluate", lambda *a, **k: pytest.fail("evaluated before checking --out"))
    folder = tmp_path / "folder"
    folder.mkdir()
    blocker = tmp_path / "file"
    blocker.write_text("keep")
    common = ["--data", str(tiny_data[0]), "--model", str(tiny_model)]
    for extra, needle in ((["--out", str(folder)], "is a folder"), (["--out", str(blocker / "m.json")], "not writable"),
                          (["--out", str(tmp_path / "m.json"), "--markdown", str(folder)], "--markdown")):
        rc, err = _run(capsys, evaluate_cli.main, common + extra)
        assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert blocker.read_text() == "keep" and list(folder.iterdir()) == []


def test_train_verifies_checksums_up_front(tiny_data, tmp_path, capsys):
    bad = copy(tiny_data[0], tmp_path / "ds")
    label = cv2.imread(str(bad / LABEL), cv2.IMREAD_UNCHANGED)
    write_png(bad, LABEL, np.where(label == 1, 0, label).astype(np.uint8), sign=False)
    common = ["--data", str(bad), "--val-data", str(tiny_data[1]), "--resolution", "80x60", "--topology",
              "topo-1-1-16", "--steps", "1", "--lr", "0.01", "--crop", "16", "--crops-per-step", "1",
              "--samples-per-class", "4", "--out", str(tmp_path / "m.pt")]
    rc, err = _run(capsys, train_cli.main, common)
    assert rc == 2 and LABEL in err and "sha256" in err and "step " not in err and len(err.strip().splitlines()) == 1
    rc, err = _run(capsys, train_cli.main, [*common, "--no-verify"])
    assert rc == 0 and "--no-verify" in err and (tmp_path / "m.pt").exists()


@pytest.mark.parametrize("edit, needle", [
    (lambda p: p.update(n_pool=None), "'n_pool' must be an integer"),
    (lambda p: p.update(card=[1, 2]), "'card' must be a dict"),
    (lambda p: p.update(state_dict="weights"), "'state_dict' must map"),
    (lambda p: p.update(topology=5), "'topology' must be a name"),
    (lambda p: p.update(classes=None), "classes"),
    (lambda p: p.update(input_size=[160, 120]), "input_size"),
    (lambda p: p["state_dict"].popitem(), "weights do not fit"),
])
def test_model_files_with_wrong_types_are_one_line(tiny_model, tmp_path, edit, needle):
    payload = torch.load(tiny_model, weights_only=True)
    edit(payload)
    path = tmp_path / "bad.pt"
    torch.save(payload, path)
    with pytest.raises(ModelError) as info:
        load_model(path)
    _one_line(info, str(path), needle)
