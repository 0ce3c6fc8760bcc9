"""Device choice: spelling and presence checks everywhere; CPU vs CUDA agreement where a GPU is present.

The ``cuda`` tests need a CUDA build of torch and a GPU (docs/cnn.md, "GPU"); on the CPU build they
are skipped. They check that the same weights give the same logits on both devices (up to float
rounding: cuDNN and MKL sum in other orders) for every inference mode, that the pipeline's CNN stage
runs there, and that a few training steps on the GPU follow the CPU run.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from roadpred.cli import evaluate as evaluate_cli
from roadpred.cli import train as train_cli
from roadpred.perception.dense import dense_logits
from roadpred.perception.device import DeviceError, check_device_spec, module_device, resolve_device
from roadpred.perception.inference import cnn_class_map, segment_batch
from roadpred.perception.modelfile import RoadModel, load_model
from roadpred.perception.network import build_network
from roadpred.perception.strided import strided_logits
from roadpred.pipeline import PipelineConfig, RoadCoursePipeline

needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(),
                                reason="needs a CUDA GPU and the CUDA build of torch (docs/cnn.md, 'GPU')")


@pytest.fixture()
def no_cuda(monkeypatch):
    """Pretend CUDA is absent (the CPU build's behaviour) on any machine."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)


# ------------------------------------------------------------------------ everywhere: the checks
def test_resolve_device_names():
    assert resolve_device("cpu") == torch.device("cpu")
    expected = torch.device("cuda", 0) if torch.cuda.is_available() else torch.device("cpu")
    assert resolve_device("auto") == expected
    for spec in ("auto", "cpu", "cuda", "cuda:0", "cuda:12"):
        assert check_device_spec(spec) == spec


@pytest.mark.parametrize("spec", ["gpu", "CUDA", "cuda:", "cuda:x", "cuda:-1", "", " cpu", "mps", 0, None])
def test_misspelt_devices_are_refused_in_one_line(spec):
    for check in (check_device_spec, resolve_device):
        with pytest.raises(DeviceError, match=r"^device .*: expected 'auto', 'cpu', 'cuda' or 'cuda:N'") as err:
            check(spec)
        assert "\n" not in str(err.value) and isinstance(err.value, ValueError)


def test_cuda_without_cuda_is_refused_and_auto_falls_back(no_cuda):
    for spec in ("cuda", "cuda:0", "cuda:1"):
        with pytest.raises(DeviceError, match=rf"^device '{spec}': CUDA is not available here") as err:
            resolve_device(spec)
        assert "\n" not in str(err.value)
    assert resolve_device("auto") == torch.device("cpu")


def test_a_gpu_index_that_does_not_exist_is_refused(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("cuda") == torch.device("cuda", 0)
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    with pytest.raises(DeviceError, match=r"device 'cuda:2': this machine has 2 CUDA GPU\(s\), indices 0..1"):
        resolve_device("cuda:2")


def test_pipeline_config_checks_the_device_spelling():
    assert PipelineConfig().device == "cpu"
    assert PipelineConfig(device="cuda:1").device == "cuda:1"  # presence is checked when the pipeline is built
    with pytest.raises(ValueError, match=r"PipelineConfig.device = 'gpu': Input should be 'auto', 'cpu'"):
        PipelineConfig(device="gpu")


def test_pipeline_refuses_cuda_without_cuda(no_cuda):
    model = RoadModel(net=build_network("topo-1-1-16", generator=0).eval(), input_size=(80, 60), card={})
    with pytest.raises(DeviceError, match="CUDA is not available"):
        RoadCoursePipeline(PipelineConfig(variant="cnn", device="cuda"), model=model)
    pipe = RoadCoursePipeline(PipelineConfig(variant="cnn", device="auto"), model=model)
    assert pipe.model is model  # already on the CPU: not copied


def test_model_moves_are_copies_and_the_default_model_loads_on_cpu():
    model = load_model(device="cpu")
    assert model.device == torch.device("cpu") and model.to("cpu") is model and model.to("auto").device.type in (
        "cpu", "cuda")
    assert module_device(torch.nn.Identity()) == torch.device("cpu")


@pytest.mark.parametrize("command", ["train", "evaluate"])
@pytest.mark.parametrize(("device", "message"), [("gpu", "expected 'auto', 'cpu', 'cuda' or 'cuda:N'"),
                                                 ("cuda", "CUDA is not available here")])
def test_device_flag_errors_are_one_line(command, device, message, no_cuda, tmp_path, capsys):
    out = tmp_path / "out.pt"
    argv = ["--data", str(tmp_path / "absent"), "--out", str(out), "--device", device]
    main = train_cli.main if command == "train" else evaluate_cli.main
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"error: device '{device}': {message}" in err and err.startswith("roadpred")
    assert "Traceback" not in err and not out.exists()


def test_batched_and_single_frame_class_maps_agree():
    """``segment_batch`` of B frames equals B single-frame class maps (the pipeline's path), every mode."""
    net = build_network("topo-3-1-16", generator=0).eval()
    model = RoadModel(net=net, input_size=(80, 60), card={})
    frames = np.random.default_rng(3).integers(0, 256, size=(3, 120, 160), dtype=np.uint8)
    for mode in ("dense", "dense-nearest", "strided"):
        batch = segment_batch(model, frames, mode)
        assert batch.shape == (3, 60, 80) and batch.dtype == np.uint8
        singles = np.stack([cnn_class_map(model, f, mode) for f in frames])
        assert np.array_equal(batch, singles), mode
        assert np.array_equal(segment_batch(model, list(frames), mode), batch)
    with pytest.raises(ValueError, match="inference must be one of dense, dense-nearest, strided"):
        segment_batch(model, frames, "sparse")
    with pytest.raises(ValueError, match=r"images must be a \(B, H, W\) uint8 array"):
        segment_batch(model, frames[0])


# ------------------------------------------------------------------------------ on a GPU only
@needs_cuda
@pytest.mark.parametrize("name", ["topo-1-1-16", "topo-3-3-16", "topo-5-3-16"])
def test_cpu_and_cuda_logits_agree(name, monkeypatch):
    """Full float32 on the GPU (no TF32 convolutions): logits within float rounding of the CPU's."""
    monkeypatch.setattr(torch.backends.cudnn, "allow_tf32", False)
    net = build_network(name, generator=0).eval()
    image = torch.rand((2, 1, 96, 128), generator=torch.Generator().manual_seed(4))
    gpu = RoadModel(net=net, input_size=(128, 96), card={}).to("cuda").net
    assert module_device(gpu).type == "cuda" and module_device(net).type == "cpu"
    with torch.inference_mode():
        for fn in (lambda n, x: dense_logits(n, x, upscale="linear"), lambda n, x: dense_logits(n, x),
                   strided_logits):
            cpu_logits = fn(net, image)
            cuda_logits = fn(gpu, image.cuda())
            assert cuda_logits.device.type == "cuda"
            scale = float(cpu_logits.abs().max())
            assert torch.allclose(cuda_logits.cpu(), cpu_logits, rtol=1e-3, atol=1e-3 * scale)
            agree = (cuda_logits.argmax(1).cpu() == cpu_logits.argmax(1)).float().mean()
            assert agree > 0.999


@needs_cuda
def test_default_model_class_maps_agree_on_cuda():
    """With torch's default settings (cuDNN may use TF32), as the pipeline runs: class maps nearly equal."""
    cpu = load_model()
    gpu = load_model(device="cuda")
    assert gpu.device.type == "cuda"
    frames = np.random.default_rng(5).integers(0, 256, size=(2, 240, 320), dtype=np.uint8)
    for mode in ("dense", "strided"):
        a, b = segment_batch(cpu, frames, mode), segment_batch(gpu, frames, mode)
        assert (a == b).mean() > 0.995, mode


@needs_cuda
def test_training_steps_on_cuda_follow_the_cpu(tiny_data):
    from roadpred.perception.data import RoadpredDataset
    from roadpred.perception.train import TrainConfig, train

    cfg = TrainConfig(topology="topo-1-1-16", steps=4, lr=0.01, crop_px=16, crops_per_step=2, samples_per_class=32,
                      seed=5, checkpoint_every=4, val_max_frames=2, bias_max_pixels=10**5)
    splits = (RoadpredDataset(tiny_data, split="train", resolution=(80, 60)),
              RoadpredDataset(tiny_data, split="val", resolution=(80, 60)))
    on_cpu = train(cfg, *splits, device="cpu")
    on_gpu = train(cfg, *splits, device="cuda")
    assert module_device(on_gpu.net).type == "cuda" and on_gpu.device.startswith("cuda")
    np.testing.assert_allclose(on_gpu.losses, on_cpu.losses, rtol=1e-3)
