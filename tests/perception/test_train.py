"""Training on a tiny generated data set: crops equal dense, loss falls, determinism, resume, biases, model files."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from roadpred.cli import evaluate as evaluate_cli
from roadpred.cli import train as train_cli
from roadpred.perception.crops import batch_loss, crop_logits, cut_crop
from roadpred.perception.data import DataError, RoadpredDataset
from roadpred.perception.dense import dense_logits
from roadpred.perception.metrics import mcc
from roadpred.perception.modelfile import ModelError, load_model, save_model
from roadpred.perception.network import build_network, normalized_pyramid, pad_levels, patch_logits
from roadpred.perception.train import (
    TrainConfig,
    adjust_biases,
    choose_learning_rate,
    initial_network,
    make_batches,
    train,
)

from .conftest import copy_with_seed
from .tamper import resign

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY = TrainConfig(topology="topo-1-1-16", steps=12, lr=0.01, crop_px=16, crops_per_step=2, samples_per_class=32,
                   seed=5, checkpoint_every=4, val_max_frames=2, bias_max_pixels=10**6)


@pytest.fixture(scope="module")
def splits(tiny_data):
    """Train and validation splits at 80x60 (a quarter of the pixels: cheap)."""
    return (RoadpredDataset(tiny_data, split="train", resolution=(80, 60)),
            RoadpredDataset(tiny_data, split="val", resolution=(80, 60)))


@pytest.fixture(scope="module")
def full_run(one_torch_thread, splits, tmp_path_factory):
    """One uninterrupted tiny training (with checkpoints)."""
    path = tmp_path_factory.mktemp("run") / "a.ckpt"
    return train(TINY, *splits, checkpoint=path)


def test_crop_logits_equal_dense_logits_cropped():
    gen = torch.Generator().manual_seed(1)
    net = build_network("topo-3-1-16", generator=gen)
    image = torch.rand(1, 1, 41, 57, generator=gen)
    levels = pad_levels(normalized_pyramid(image, 3), net.topology.patch_size)
    with torch.no_grad():
        full = dense_logits(net, image)
        for r0, c0 in ((0, 0), (8, 12), (24, 40)):
            crop = crop_logits(net, cut_crop(levels, r0, c0, 16, net.topology.patch_size), 16, 16)
            reference = full[..., r0 : r0 + 16, c0 : c0 + 16]
            assert float((crop - reference).abs().max()) <= 1e-4
            assert float(reference.std()) > 1e-3


def test_crop_batch_loss_equals_patchwise_loss_on_drawn_pixels(splits):
    cfg = dataclasses.replace(TINY, topology="topo-2-1-16")
    source = make_batches(cfg, splits[0])
    batch = source.batch(np.random.default_rng(3))
    net = initial_network(cfg)
    with torch.no_grad():
        dense = float(batch_loss(net, batch))
        total, weight_sum = 0.0, 0.0
        for b in range(len(batch.frames)):
            i, j = np.nonzero(batch.weights[b].numpy())
            image = splits[0][int(batch.frames[b])]["image"][None]
            logits = patch_logits(net, image, torch.from_numpy(i + batch.rows[b]), torch.from_numpy(j + batch.cols[b]))
            ce = F.cross_entropy(logits, batch.labels[b][i, j], reduction="none")
            total += float((ce * batch.weights[b][i, j]).sum())
            weight_sum += float(batch.weights[b][i, j].sum())
    assert dense == pytest.approx(total / weight_sum, rel=1e-5)


def test_tiny_training_lowers_loss_and_bias_adjustment_helps(full_run, splits):
    assert full_run.complete and full_run.steps_done == TINY.steps and len(full_run.losses) == TINY.steps
    assert full_run.probe_loss_end < full_run.probe_loss_start
    assert full_run.val_mcc_after_bias >= full_run.val_mcc_before_bias
    # all validation pixels were used for the search, so the evaluated model shows the adjusted MCC
    assert full_run.val_metrics["mcc"] == pytest.approx(full_run.val_mcc_after_bias, abs=1e-9)


def test_resume_gives_the_same_weights_as_an_uninterrupted_run(full_run, splits, tmp_path):
    path = tmp_path / "b.ckpt"
    part = train(TINY, *splits, checkpoint=path, stop_after=5)
    assert not part.complete and path.exists()
    assert part.losses == full_run.losses[:5]  # deterministic: a second run repeats the first
    resumed = train(TINY, *splits, checkpoint=path, resume=True)
    assert resumed.losses == full_run.losses
    for (name, a), (_, b) in zip(full_run.net.state_dict().items(), resumed.net.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    other = dataclasses.replace(TINY, seed=6)
    with pytest.raises(DataError, match="seed"):
        train(other, *splits, checkpoint=path, resume=True)


def test_learning_rate_is_chosen_by_mini_trainings(splits):
    cfg = dataclasses.replace(TINY, lr=None, lr_grid=(1e-6, 0.01), mini_steps=4)
    lr, records = choose_learning_rate(cfg, make_batches(cfg, splits[0]), splits[1])
    assert lr in cfg.lr_grid and [r["lr"] for r in records] == list(cfg.lr_grid)
    best = max(records, key=lambda r: r["val_mcc"])
    assert lr == best["lr"] or records[0]["val_mcc"] == records[1]["val_mcc"]


def test_adjust_biases_recovers_a_shifted_bias():
    rng = np.random.default_rng(0)
    clean = rng.normal(size=(20000, 6))
    truth = np.argmax(clean + 0.5 * rng.normal(size=clean.shape), axis=1)
    shifted = clean - np.array([0.0, 3.0, 0.0, 0.0, 1.5, 0.0])
    offsets, before, after = adjust_biases(shifted, truth)
    assert after >= before + 0.1
    cm = np.zeros((6, 6), np.int64)
    np.add.at(cm, (truth, np.argmax(shifted + offsets, axis=1)), 1)
    assert mcc(cm) == pytest.approx(after)
    assert offsets[1] - offsets[0] > 1.5


def test_training_refuses_evaluation_seeds(splits, tiny_data, tmp_path):
    bad = RoadpredDataset([resign(copy_with_seed(tiny_data[1], tmp_path / "b_wet", 1002), "frames.jsonl")], split="all")
    with pytest.raises(DataError, match="1002"):
        train(TINY, splits[0], bad)


def test_config_validation():
    with pytest.raises(ValueError, match="multiple"):
        TrainConfig(topology="topo-3-1-16", crop_px=6)
    with pytest.raises(ValueError, match="unknown network topology"):
        TrainConfig(topology="topo-9-1-16")


# --- model files ------------------------------------------------------------------------------------


def test_model_file_round_trip_and_input_checks(full_run, tmp_path):
    path = tmp_path / "m.pt"
    save_model(path, full_run.net, input_size=(160, 120), card={"steps": 12, "seeds": [11]})
    model = load_model(path, topology="topo-1-1-16")
    assert model.input_size == (160, 120) and model.card == {"steps": 12, "seeds": [11]}
    for (name, a), (_, b) in zip(full_run.net.state_dict().items(), model.net.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    image = np.random.default_rng(0).integers(0, 256, size=(120, 160), dtype=np.uint8)
    with torch.no_grad():
        expected = dense_logits(full_run.net, torch.from_numpy(image).float().div(255.0)[None, None])
    assert torch.equal(model.logits(image), expected)
    big = np.zeros((240, 320), np.uint8)
    with pytest.raises(ModelError, match="160x120"):
        model.logits(big)
    assert model.logits(big, resize=True).shape == (1, 6, 120, 160)
    with pytest.raises(ModelError, match="expected topo-3-3-32"):
        load_model(path, topology="topo-3-3-32")


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda p: p.update(format="something"), "not a roadpred model"),
        (lambda p: p.update(version=99), "version"),
        (lambda p: p.update(classes=["background", "road"]), "classes"),
        (lambda p: p["normalization"].update(local_norm_sigma_px=2.0), "normalization"),
        (lambda p: p.update(topology="topo-2-1-16"), "do not fit"),
        (lambda p: p.update(topology="topo-2-2-16"), "unknown network topology"),
        (lambda p: p.update(input_size={}), "input_size"),
    ],
)

def test_mismatching_model_files_are_refused(full_run, tmp_path, edit, match):
    path = tmp_path / "m.pt"
    save_model(path, full_run.net, input_size=(160, 120), card={})
    payload = torch.load(path, weights_only=True)
    edit(payload)
    torch.save(payload, path)
    with pytest.raises(ModelError, match=match):
        load_model(path)


def test_unreadable_model_files_are_refused(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="not a roadpred model"):
        load_model(tmp_path / "junk.pt")


# --- command line -------------------------------------------------------------------------------------


def test_train_and_evaluate_commands(tiny_data, tmp_path, capsys):
    model = tmp_path / "cli.pt"
    rc = train_cli.main(["--data", *map(str, tiny_data), "--resolution", "80x60", "--topology", "topo-1-1-16",
                         "--steps", "3", "--lr", "0.01", "--crop", "16", "--crops-per-step", "2",
                         "--samples-per-class", "16", "--out", str(model)])
    assert rc == 0 and "validation MCC" in capsys.readouterr().out
    card = json.loads(model.with_suffix(".json").read_text())
    assert card["steps"] == 3 and card["data"]["train"]["seeds"] and card["training_mode"] == "dense-crops"
    assert not set(card["data"]["train"]["seeds"]) & set(card["data"]["val"]["seeds"])
    out = tmp_path / "metrics.json"
    rc = evaluate_cli.main(["--data", str(tiny_data[2]), "--model", str(model), "--no-resize", "--out", str(out)])
    assert rc == 2 and "drop --no-resize" in capsys.readouterr().err and not out.exists()
    rc = evaluate_cli.main(["--data", str(tiny_data[2]), "--model", str(model), "--out", str(out)])  # resizes
    assert rc == 0 and json.loads(out.read_text())["resolution"] == {"width_px": 80, "height_px": 60}
    rc = evaluate_cli.main(["--data", str(tiny_data[2]), "--model", str(model), "--resize", "--out", str(out),
                            "--markdown", str(tmp_path / "table.md")])
    assert rc == 0
    result = json.loads(out.read_text())
    for key in ("mcc", "acc", "iu_global", "iu_road", "iu_vehicle", "iu_per_class", "ignored_fraction"):
        assert key in result
    assert result["n_frames"] == 4 and result["resolution"] == {"width_px": 80, "height_px": 60}
    assert "| topo-1-1-16 |" in (tmp_path / "table.md").read_text() and "tiny" in result["per_scene"]
    assert result["inference"] == "dense" and result["upscale"] == "linear"  # the pipeline's inference
    rc = evaluate_cli.main(["--data", str(tiny_data[2]), "--model", str(model), "--resize", "--upscale", "nearest",
                            "--out", str(out)])
    assert rc == 0 and json.loads(out.read_text())["upscale"] == "nearest"
    rc = evaluate_cli.main(["--data", str(tiny_data[2]), "--model", str(model), "--resize", "--strided",
                            "--out", str(out)])
    assert rc == 0 and json.loads(out.read_text())["inference"] == "strided"


def test_out_that_cannot_take_the_model_is_refused_before_training(tiny_data, tmp_path, capsys):
    """A folder as --out (or an unwritable one) used to fail only when saving, after the whole training."""
    common = ["--data", *map(str, tiny_data), "--resolution", "80x60", "--topology", "topo-1-1-16",
              "--steps", "3", "--lr", "0.01", "--crop", "16", "--crops-per-step", "2", "--samples-per-class", "16"]
    folder = tmp_path / "models"
    folder.mkdir()
    rc = train_cli.main([*common, "--out", str(folder)])
    err = capsys.readouterr().err
    assert rc == 2 and "is a folder" in err and str(folder / "model.pt") in err and len(err.strip().splitlines()) == 1
    assert "step " not in err and list(folder.iterdir()) == []  # refused before any step
    blocker = tmp_path / "file"
    blocker.write_text("keep")
    rc = train_cli.main([*common, "--out", str(blocker / "m.pt")])
    err = capsys.readouterr().err
    assert rc == 2 and "not writable" in err and len(err.strip().splitlines()) == 1
    assert blocker.read_text() == "keep"


def test_adjust_biases_leaves_classes_missing_from_validation_alone():
    rng = np.random.default_rng(1)
    logits = rng.normal(size=(5000, 6))
    truth = rng.choice([0, 1, 3], size=5000)
    offsets, before, after = adjust_biases(logits, truth)
    assert after >= before and np.all(offsets[[2, 4, 5]] == 0.0)


def test_warm_start_from_a_model_file(tiny_data, tmp_path, capsys):
    """``--init``: training starts from the given model's weights (a warm start), the card says so, and a
    model of another topology or input size is refused with a one-line error."""
    common = ["--data", *map(str, tiny_data), "--resolution", "80x60", "--lr", "0.01", "--crop", "16",
              "--crops-per-step", "2", "--samples-per-class", "16"]
    first = tmp_path / "first.pt"
    assert train_cli.main([*common, "--topology", "topo-1-1-16", "--steps", "3", "--out", str(first)]) == 0
    warm = tmp_path / "warm.pt"
    assert train_cli.main([*common, "--topology", "topo-1-1-16", "--steps", "2", "--init", str(first),
                           "--out", str(warm)]) == 0
    card = json.loads(warm.with_suffix(".json").read_text())
    assert card["init"]["path"] == str(first) and card["init"]["steps"] == 3 and len(card["init"]["sha256"]) == 64
    # the warm start really starts from the first model's weights (not the Gaussian initialization)
    start = load_model(first).net
    zero = train(dataclasses.replace(TINY, crop_px=16), *(RoadpredDataset(tiny_data, split=s, resolution=(80, 60))
                                                         for s in ("train", "val")), init=start, stop_after=0)
    for (name, a), (_, b) in zip(start.state_dict().items(), zero.net.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    assert not torch.equal(initial_network(TINY).classifier.weight, start.classifier.weight)
    capsys.readouterr()
    for extra, match in ((["--topology", "topo-2-1-16"], "topo-1-1-16"), (["--resolution", "160x120"], "80x60")):
        args = [*common, "--topology", "topo-1-1-16", "--steps", "2", "--init", str(first), "--out",
                str(tmp_path / "bad.pt")]
        for i in range(0, len(extra), 2):
            args[args.index(extra[i]) + 1] = extra[i + 1]
        assert train_cli.main(args) == 2
        err = capsys.readouterr().err
        assert match in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / "bad.pt").exists()
