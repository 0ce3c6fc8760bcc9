"""``roadpred train``: train a ``topo-{nl}-{nc}-{nf}`` network as the paper does, on the CPU or a GPU.

Limmer et al. (ITSC 2016), "Training of the CNN":

* **Loss**: multinomial logistic regression (softmax cross-entropy) over class-balanced examples.
* **Examples**: trained *densely on image crops* (not patch by patch). Each step takes
  ``crops_per_step`` crops of ``crop_px x crop_px`` output pixels; each crop is placed around a pixel
  drawn by :class:`~roadpred.perception.data.ClassBalancedSampler` (class uniform, then pixel), so rare
  classes get crops. Inside the batch ``samples_per_class`` pixels of every class present are drawn
  (with replacement) and their counts form the per-pixel loss weights; the weighted dense loss equals
  the mean patch-wise loss over exactly those drawn pixels (``tests/perception/test_data.py`` and
  ``test_train.py``), at a fraction of the cost because neighbouring patches share their
  convolutions (``balance="inverse"`` uses the expectation instead: inverse class frequency
  weights over all crop pixels). See :mod:`roadpred.perception.crops`. The crop's network
  input is cut from the normalized, padded pyramid of the *whole* image, so the local normalization
  sees the same context as at inference; crops are aligned to multiples of ``2**(nl - 1)`` pixels.
* **Optimizer**: SGD with momentum 0.9 and weight decay 5e-4 (the paper is silent; the usual
  cuda-convnet values), learn rate annealed linearly from ``lr`` to ``final_lr_fraction * lr``.
* **Initialization**: Gaussian (:func:`~roadpred.perception.network.init_weights`).
* **Learn rate**: if not given, short mini-trainings (``mini_steps``, same initial weights, same
  batches) for every rate of ``lr_grid``; the one with the best validation MCC (ties: lower balanced
  validation loss) is used for the full training.
* **Bias adjustment**: after training, a coordinate search over the 6 output biases maximizes the
  multi-class MCC on the validation split (:func:`adjust_biases`; never lowers it).

Determinism: one ``seed`` gives the initial weights (``torch.Generator``) and every batch (a numpy
Generator per step from ``SeedSequence(seed, spawn_key=(1, step))``), so a run resumed from a
checkpoint (weights, momentum buffers, step, loss history) ends with the same weights as an
uninterrupted one; ``torch.use_deterministic_algorithms`` is on while training. Bit-identical
results need the same torch thread count (``--threads``); other counts differ by float rounding.
``resume`` with a checkpoint file that does not exist yet starts a fresh run (which writes it).

Device (``--device``, :mod:`roadpred.perception.device`): the network, every batch and the
validation run on it; the batches are drawn and cut on the CPU exactly as before (same numpy
streams), so a CUDA run sees the same examples as a CPU run but its weights differ by float rounding
(cuDNN and cuBLAS sum in other orders; ``warn_only`` determinism), and a run resumed on another
device than it started on continues from the checkpoint (state read onto the CPU, then moved). The
model card records the device. Not yet run on a GPU in this project: the CUDA path is tested for
agreement with the CPU where a GPU is present (``tests/perception/test_device.py``) and skipped
elsewhere.
"""

from __future__ import annotations

import io
import logging
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
from pydantic import Field, model_validator

from roadpred.checked import Integer, NonNegative, NonNegativeInt, Positive, PositiveInt, Real, checked_config
from roadpred.io import write_bytes_atomic
from roadpred.perception.crops import BALANCE_MODES, CropBatch, CropBatches, batch_loss
from roadpred.perception.data import (
    DataError,
    RoadpredDataset,
    check_not_evaluation,
    inverse_frequency_weights,
    weighted_cross_entropy,
)
from roadpred.perception.device import module_device, resolve_device
from roadpred.perception.evaluate import collect_logits, evaluate, frame_logits
from roadpred.perception.metrics import N_CLASSES, mcc
from roadpred.perception.network import MultiScaleCNN, build_network, parse_topology
from roadpred.progress import Progress

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "roadpred.checkpoint"
_INIT, _BATCH, _PROBE, _BIAS = 0, 1, 2, 3  # spawn keys of the random streams


@checked_config
class TrainConfig:
    """Settings of one training run (see the module docstring).

    Checked when built (:mod:`roadpred.checked`): a bad value raises a one-line
    :class:`~roadpred.errors.ConfigError` (a ``ValueError``) naming the field.
    """

    #: the network, "topo-{nl}-{nc}-{nf}" (roadpred.perception.network.parse_topology)
    topology: str = "topo-1-1-16"
    #: 2x2 max-pooling layers of each branch (np of the paper), 0..4
    n_pool: Annotated[Integer, Field(ge=0, le=4)] = 2
    #: SGD steps of the full training
    steps: PositiveInt = 1000
    #: learn rate; None: chosen from lr_grid by mini-trainings
    lr: Positive | None = None
    #: learn rates the mini-trainings try (each > 0)
    lr_grid: Annotated[tuple[Positive, ...], Field(min_length=1)] = (0.003, 0.01, 0.03)
    #: steps of each mini-training
    mini_steps: PositiveInt = 100
    #: SGD momentum, in [0, 1)
    momentum: Annotated[Real, Field(ge=0.0, lt=1.0)] = 0.9
    #: SGD weight decay
    weight_decay: NonNegative = 5e-4
    #: the learn rate is annealed linearly from lr to final_lr_fraction x lr, in [0, 1]
    final_lr_fraction: Annotated[Real, Field(ge=0.0, le=1.0)] = 0.0
    #: side of a training crop [output pixels]: a positive multiple of 2**(nl - 1)
    crop_px: PositiveInt = 32
    #: crops per SGD step
    crops_per_step: PositiveInt = 8
    #: pixels of every class present drawn per batch (their counts are the loss weights)
    samples_per_class: PositiveInt = 256
    #: loss weights: "sample" (counts of a class-balanced pixel draw) or "inverse" (inverse class frequency)
    balance: Literal[BALANCE_MODES] = "sample"
    #: seed of the initial weights and of every batch
    seed: NonNegativeInt = 0
    #: steps between two checkpoint writes
    checkpoint_every: PositiveInt = 100
    #: validation frames scored per mini-training and after training
    val_max_frames: PositiveInt = 16
    #: most validation pixels the output-bias adjustment uses
    bias_max_pixels: PositiveInt = 500_000
    #: how the network is trained (not settable: dense on class-balanced crops)
    mode: str = field(default="dense-crops", init=False)

    @model_validator(mode="after")
    def _check_across_fields(self) -> TrainConfig:
        topo = parse_topology(self.topology, n_pool=self.n_pool)
        align = 2 ** (topo.n_levels - 1)
        if self.crop_px % align:
            raise ValueError(f"crop_px must be a positive multiple of 2**(nl-1) = {align}, got {self.crop_px}")
        return self

    def to_dict(self) -> dict:
        """The fields as a JSON-ready dict (``lr_grid`` a list)."""
        d = asdict(self)
        d["lr_grid"] = list(self.lr_grid)
        return d


#: the checked configs of this module, (section name, class), for a reference table
CONFIG_SECTIONS = (("training", TrainConfig),)


def _stream(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def initial_network(cfg: TrainConfig) -> MultiScaleCNN:
    """The Gaussian-initialized network of a run (a function of ``cfg.seed`` only)."""
    torch_seed = int(np.random.SeedSequence(cfg.seed, spawn_key=(_INIT,)).generate_state(1)[0])
    return build_network(cfg.topology, generator=torch.Generator().manual_seed(torch_seed), n_pool=cfg.n_pool)


@contextmanager
def deterministic_torch():
    """Turn on ``torch.use_deterministic_algorithms`` for the block, restoring the previous setting."""
    previous, warn = torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(previous, warn_only=warn)


def make_batches(cfg: TrainConfig, dataset: RoadpredDataset) -> CropBatches:
    """The crop batch source of a run."""
    return CropBatches(dataset, parse_topology(cfg.topology, n_pool=cfg.n_pool), crop_px=cfg.crop_px,
                       crops_per_step=cfg.crops_per_step, samples_per_class=cfg.samples_per_class,
                       balance=cfg.balance)


def learn_rate(lr: float, step: int, total_steps: int, final_fraction: float) -> float:
    """Linear annealing: ``lr`` at step 0 to ``final_fraction * lr`` at ``total_steps``."""
    return lr * (1.0 - (1.0 - final_fraction) * step / total_steps)


def make_optimizer(net: MultiScaleCNN, cfg: TrainConfig, lr: float) -> torch.optim.SGD:
    return torch.optim.SGD(net.parameters(), lr=lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)


def batch_to(batch: CropBatch, device: torch.device) -> CropBatch:
    """The batch's tensors (crops, labels, weights) on ``device``; itself when already there."""
    if batch.labels.device == device:
        return batch
    return CropBatch(crops=[c.to(device) for c in batch.crops], labels=batch.labels.to(device),
                     weights=batch.weights.to(device), frames=batch.frames, rows=batch.rows, cols=batch.cols)


def run_steps(net, optimizer, source: CropBatches, cfg: TrainConfig, lr: float, *, total: int, start: int,
              stop: int, losses: list[float], on_step: Callable[[int], None] | None = None) -> None:
    """SGD steps ``start .. stop - 1`` of a run of ``total`` steps; appends each step's loss.

    Batches are drawn on the CPU and moved to the network's device.
    """
    device = module_device(net)
    for step in range(start, stop):
        for group in optimizer.param_groups:
            group["lr"] = learn_rate(lr, step, total, cfg.final_lr_fraction)
        batch = batch_to(source.batch(_stream(cfg.seed, _BATCH, step)), device)
        optimizer.zero_grad(set_to_none=True)
        loss = batch_loss(net, batch)
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
        if on_step is not None:
            on_step(step)


def validation_scores(net: MultiScaleCNN, val_data: RoadpredDataset, max_frames: int) -> tuple[float, float]:
    """``(MCC, class-balanced cross-entropy)`` on the first ``max_frames`` validation frames."""
    cm = np.zeros((N_CLASSES, N_CLASSES), np.int64)
    loss_sum = 0.0
    n = min(len(val_data), max_frames)
    for i in range(n):
        logits = frame_logits(net, val_data, i)
        label = val_data.load_label(i)
        pred = logits.argmax(0).numpy()  # frame_logits returns CPU tensors on any device
        valid = label != 255
        cm += np.bincount(label[valid].astype(np.int64) * N_CLASSES + pred[valid],
                          minlength=N_CLASSES * N_CLASSES).reshape(N_CLASSES, N_CLASSES)
        w = torch.from_numpy(inverse_frequency_weights(label[None]))
        if float(w.sum()) > 0:
            loss_sum += float(weighted_cross_entropy(logits[None], torch.from_numpy(label[None].astype(np.int64)), w))
    return mcc(cm), loss_sum / max(n, 1)


def choose_learning_rate(cfg: TrainConfig, source: CropBatches, val_data: RoadpredDataset,
                         device: torch.device | None = None, progress: Progress | None = None) -> tuple[float, list[dict]]:
    """Mini-trainings over ``cfg.lr_grid`` on ``device`` (default CPU); returns the chosen rate and one
    record per rate. ``progress`` counts their steps (:class:`~roadpred.progress.Progress`)."""
    device = torch.device("cpu") if device is None else device
    records = []
    for i, lr in enumerate(cfg.lr_grid):
        net = initial_network(cfg).to(device)
        losses: list[float] = []
        if progress is not None:
            progress.detail(f"learn-rate search {i + 1}/{len(cfg.lr_grid)} (lr {lr:g})")
        run_steps(net, make_optimizer(net, cfg, lr), source, cfg, lr, total=cfg.mini_steps, start=0,
                  stop=cfg.mini_steps, losses=losses, on_step=None if progress is None else lambda _s: progress.update())
        log.debug("learn-rate search: lr %g, final training loss %.4f", lr, losses[-1])
        score, val_loss = validation_scores(net, val_data, cfg.val_max_frames)
        finite = bool(np.isfinite(losses).all()) and np.isfinite(val_loss)
        records.append({"lr": lr, "val_mcc": score if finite else -1.0, "val_loss": val_loss if finite else None,
                        "final_train_loss": losses[-1] if finite else None})
    best = max(records, key=lambda r: (r["val_mcc"], -(r["val_loss"] if r["val_loss"] is not None else np.inf)))
    return float(best["lr"]), records


def adjust_biases(logits: np.ndarray, truth: np.ndarray, *, step_sizes=(2.0, 1.0, 0.5, 0.25, 0.1),
                  span: int = 4, max_rounds: int = 4) -> tuple[np.ndarray, float, float]:
    """Coordinate search for output-bias offsets maximizing the multi-class MCC.

    Parameters
    ----------
    logits : (N, 6) float
        Validation logits.
    truth : (N,) int
        True classes 0..5.
    step_sizes : sequence of float
        Offsets tried per class are ``+-1..span`` times each step size, coarse to fine [logit units].
        Only the biases of classes present in ``truth`` move: a class missing from the validation data
        would otherwise be pushed down without bound, which says nothing about its real frequency.

    Returns
    -------
    offsets : (6,) float64
        To add to the output biases; zeros if nothing improves.
    mcc_before, mcc_after : float
        ``mcc_after >= mcc_before`` always.
    """
    logits = np.asarray(logits, np.float64)
    truth = np.asarray(truth, np.int64)

    def score(offsets: np.ndarray) -> float:
        pred = np.argmax(logits + offsets, axis=1)
        return mcc(np.bincount(truth * N_CLASSES + pred, minlength=N_CLASSES**2).reshape(N_CLASSES, N_CLASSES))

    offsets = np.zeros(N_CLASSES)
    before = best = score(offsets)
    for size in step_sizes:
        for _ in range(max_rounds):
            improved = False
            for k in np.unique(truth):
                for m in [i for j in range(1, span + 1) for i in (j, -j)]:
                    cand = offsets.copy()
                    cand[k] += m * size
                    value = score(cand)
                    if value > best + 1e-12:
                        best, offsets, improved = value, cand, True
            if not improved:
                break
    return offsets, before, best


@dataclass
class TrainResult:
    """Outcome of :func:`train`; ``complete`` is False when stopped early by ``stop_after``."""

    net: MultiScaleCNN
    lr: float
    lr_search: list[dict]
    losses: list[float]
    steps_done: int
    complete: bool
    probe_loss_start: float = float("nan")
    probe_loss_end: float = float("nan")
    bias_offsets: list[float] = field(default_factory=list)
    val_mcc_before_bias: float | None = None
    val_mcc_after_bias: float | None = None
    val_metrics: dict | None = None
    device: str = "cpu"


def _save_checkpoint(path: Path, cfg: TrainConfig, lr: float, lr_search, net, optimizer, step: int,
                     losses: list[float]) -> None:
    buffer = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "config": cfg.to_dict(), "lr": lr, "lr_search": lr_search,
                "step": step, "model": net.state_dict(), "optimizer": optimizer.state_dict(),
                "losses": list(losses)}, buffer)
    write_bytes_atomic(path, buffer.getvalue())


def _load_checkpoint(path: Path, cfg: TrainConfig) -> dict:
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise DataError(f"{path}: not a readable training checkpoint ({type(exc).__name__})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise DataError(f"{path}: not a roadpred training checkpoint")
    if state["config"] != cfg.to_dict():
        diff = sorted(k for k, v in cfg.to_dict().items() if state["config"].get(k) != v)
        raise DataError(f"{path}: checkpoint of a run with other settings ({', '.join(diff)}); cannot resume")
    return state


def _start(cfg: TrainConfig, state: dict | None, net: MultiScaleCNN, source: CropBatches,
           val_data: RoadpredDataset, target: torch.device, progress: Progress) -> tuple:
    """``(lr, lr_search, optimizer, start step, losses)`` of a fresh run (learn-rate search unless
    ``cfg.lr``) or of a resumed checkpoint ``state`` (loaded into ``net``)."""
    if state is None:
        lr, lr_search = (cfg.lr, []) if cfg.lr is not None else choose_learning_rate(cfg, source, val_data, target,
                                                                                     progress)
        return lr, lr_search, make_optimizer(net, cfg, lr), 0, []
    lr = float(state["lr"])
    net.load_state_dict(state["model"])
    optimizer = make_optimizer(net, cfg, lr)
    optimizer.load_state_dict(state["optimizer"])
    return lr, list(state["lr_search"]), optimizer, int(state["step"]), list(state["losses"])


def train(cfg: TrainConfig, train_data: RoadpredDataset, val_data: RoadpredDataset, *,
          checkpoint: Path | None = None, resume: bool = False, stop_after: int | None = None,
          on_step: Callable[[int, float], None] | None = None, init: MultiScaleCNN | None = None,
          device: str | torch.device = "cpu") -> TrainResult:
    """Train, optionally resuming from / writing ``checkpoint``; see the module docstring.

    ``device``: where the network, the batches and the validation run (a name for
    :func:`~roadpred.perception.device.resolve_device`, or a ``torch.device``); the returned network
    lives there.

    ``init``: start from this network's weights instead of the Gaussian initialization (a warm start,
    e.g. more training of a shipped model; same topology and pooling). A resumed checkpoint wins.

    ``stop_after`` ends the run after that many total steps (a checkpoint is written) without the
    bias adjustment, as an interrupted run would. ``on_step(step, loss)`` reports progress.
    """
    check_not_evaluation(train_data.seeds, purpose="training")
    check_not_evaluation(val_data.seeds, purpose="validation")
    if len(val_data) == 0:
        raise DataError("the validation split holds no frames (use more drives, or pass separate validation data)")
    target = resolve_device(device) if isinstance(device, str) else torch.device(device)
    with deterministic_torch():
        source = make_batches(cfg, train_data)
        state = _load_checkpoint(Path(checkpoint), cfg) if resume and checkpoint and Path(checkpoint).exists() else None
        net = initial_network(cfg)
        if init is not None:
            if init.topology.name != cfg.topology or init.topology.n_pool != cfg.n_pool:
                raise DataError(f"--init model is {init.topology.name} with n_pool {init.topology.n_pool}; this run trains "
                                f"{cfg.topology} with n_pool {cfg.n_pool}")
            net.load_state_dict(init.state_dict())
        net = net.to(target)
        probe = batch_to(source.batch(_stream(cfg.seed, _PROBE)), target)
        with torch.no_grad():
            probe_start = float(batch_loss(net, probe))
        stop = cfg.steps if stop_after is None else min(cfg.steps, stop_after)
        searching = state is None and cfg.lr is None
        first = 0 if state is None else int(state["step"])
        total = len(cfg.lr_grid) * cfg.mini_steps * searching + max(0, stop - first)
        with Progress("train", total, "step", logger=log) as progress:
            lr, lr_search, optimizer, start, losses = _start(cfg, state, net, source, val_data, target, progress)
            progress.detail(f"training, lr {lr:g}")

            def after_step(step: int) -> None:
                progress.update()
                if on_step is not None:
                    on_step(step, losses[-1])
                done = step + 1
                if checkpoint is not None and (done % cfg.checkpoint_every == 0 or done == stop):
                    _save_checkpoint(Path(checkpoint), cfg, lr, lr_search, net, optimizer, done, losses)

            run_steps(net, optimizer, source, cfg, lr, total=cfg.steps, start=start, stop=stop, losses=losses,
                      on_step=after_step)
            result = TrainResult(net=net, lr=lr, lr_search=lr_search, losses=losses, steps_done=max(stop, start),
                                 complete=stop >= cfg.steps, probe_loss_start=probe_start, device=str(target))
            with torch.no_grad():
                result.probe_loss_end = float(batch_loss(net, probe))
            if not result.complete:
                return result
            progress.detail("bias tuning on the validation frames")
            logits, truth = collect_logits(net, val_data, max_pixels=cfg.bias_max_pixels, rng=_stream(cfg.seed, _BIAS))
            offsets, before, after = adjust_biases(logits, truth)
            log.debug("bias tuning: validation MCC %.4f -> %.4f", before, after)
        with torch.no_grad():
            net.classifier.bias += torch.as_tensor(offsets, dtype=net.classifier.bias.dtype, device=target)
        result.bias_offsets = [float(v) for v in offsets]
        result.val_mcc_before_bias, result.val_mcc_after_bias = before, after
        result.val_metrics = evaluate(net, val_data)
    return result


def data_summary(dataset: RoadpredDataset) -> dict:
    """What a model card records about a split: folders, fingerprints, drives, seeds, frame count."""
    return {"folders": [str(r) for r in dataset.manifests],
            "fingerprints": [m.get("fingerprint") for m in dataset.manifests.values()],
            "split": dataset.split, "n_frames": len(dataset), "seeds": dataset.seeds,
            "drives": [list(d) for d in dataset.drives]}


def model_card(cfg: TrainConfig, result: TrainResult, train_data: RoadpredDataset, val_data: RoadpredDataset) -> dict:
    """The card stored in the model file (JSON-ready)."""
    metrics = None
    if result.val_metrics is not None:
        metrics = {k: v for k, v in result.val_metrics.items() if k not in ("confusion", "per_scene")}
    return _json_safe({"config": cfg.to_dict(), "training_mode": cfg.mode, "seed": cfg.seed, "steps": result.steps_done,
            "lr": result.lr, "lr_search": result.lr_search,
            "probe_loss": [result.probe_loss_start, result.probe_loss_end],
            "device": result.device,
            "bias_offsets": result.bias_offsets, "val_mcc_before_bias": result.val_mcc_before_bias,
            "val_mcc_after_bias": result.val_mcc_after_bias, "val_metrics": metrics,
            "data": {"train": data_summary(train_data), "val": data_summary(val_data)}})


def _json_safe(value):
    """Replace non-finite floats (a diverged run) by None, recursively, so the card is valid JSON."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value
