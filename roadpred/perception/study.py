"""``roadpred train --all``: train every topology at an equal budget and write the Table I analog.

Limmer et al. (ITSC 2016), "Scene Labeling Results": all 20 topologies ``topo-{nl}-{nc}-{nf}``, each
trained three times, evaluated on held-out images. Here a study is one :class:`StudyTask` per
``(topology, repeat)``, run by the top-level (picklable) :func:`run_study_task` through
:func:`roadpred.parallel.run_tasks` (``--backend sequential | processes | ray``, ``--workers K``).

**Equal budget.** Every task gets the same :class:`~roadpred.perception.train.TrainConfig` apart from
the topology: the same number of SGD steps, the same crops per step, crop size and class-balanced
samples per class, the same learn-rate mini-trainings (``lr_grid`` x ``mini_steps``), the same
validation frames for the bias tuning. Repeat ``k`` uses seed ``seed + k`` for every topology, so the
crop anchors drawn by the class-balanced sampler are the same for all topologies of a repeat (crop
origins differ only by the alignment to ``2**(nl - 1)`` pixels); the initial weights differ.

**Files** (``OUTDIR``): ``<topology>.pt`` for repeat 0 and ``<topology>-r<k>.pt`` for repeat ``k``
(model files with their card, written atomically), ``<model>.json`` (the card plus the evaluation
metrics and wall times), ``<model>.ckpt`` (training checkpoint, removed when the model is done),
``table1.json``, ``table1.md``, ``mcc_vs_levels.png``. A study run again skips every model whose
``.json`` exists (resume); a model file without its ``.json`` is evaluated again; an interrupted
training continues from its checkpoint. The table holds every finished model of ``OUTDIR`` with the
same budget and evaluation data (:func:`compatible_records`), so repeats can be added for a subset.
"""

from __future__ import annotations

import copy
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from roadpred.io import write_atomic, write_bytes_atomic, write_json_atomic
from roadpred.parallel import check_backend, run_tasks
from roadpred.perception.data import DataError, RoadpredDataset
from roadpred.perception.evaluate import evaluate
from roadpred.perception.modelfile import load_model, save_model
from roadpred.perception.network import all_topology_names, parse_topology
from roadpred.perception.table1 import aggregate, levels_summary, plot_mcc_vs_levels, table_markdown
from roadpred.progress import Progress

log = logging.getLogger(__name__)

STUDY_FORMAT = "roadpred.table1"


@dataclass(frozen=True)
class StudyTask:
    """One model of a study: train ``config`` (its topology and seed set), evaluate, write files.

    Attributes
    ----------
    config : dict
        :class:`~roadpred.perception.train.TrainConfig` fields (``TrainConfig(**config)``).
    repeat : int
        Repeat index ``k`` (file suffix ``-r<k>`` for ``k >= 1``).
    data, val_data, eval_data : tuple of str
        Training folders (their ``train`` split), validation folders (all frames; empty: the ``val``
        split of ``data``), evaluation folders (all frames, never trained on).
    resolution : (int, int)
        ``(width_px, height_px)`` of training and evaluation.
    val_frames, eval_frames : int
        At most this many validation / evaluation frames, evenly spaced (0: all).
    outdir : str
    threads : int
        torch CPU threads of the task.
    device : str
        Where the task trains and evaluates (``--device``; :mod:`roadpred.perception.device`).
    """

    config: dict
    repeat: int
    data: tuple[str, ...]
    val_data: tuple[str, ...]
    eval_data: tuple[str, ...]
    resolution: tuple[int, int]
    val_frames: int
    eval_frames: int
    outdir: str
    threads: int = 1
    device: str = "cpu"

    @property
    def name(self) -> str:
        """File stem: ``topo-3-3-16`` for repeat 0, ``topo-3-3-16-r1`` for repeat 1."""
        topology = self.config["topology"]
        return topology if self.repeat == 0 else f"{topology}-r{self.repeat}"


def model_stem(topology: str, repeat: int) -> str:
    """File stem of a study model (see :attr:`StudyTask.name`)."""
    return topology if repeat == 0 else f"{topology}-r{repeat}"


def spaced_subset(dataset: RoadpredDataset, max_frames: int) -> RoadpredDataset:
    """A copy of ``dataset`` with at most ``max_frames`` evenly spaced frames (``0``: all frames).

    Frame ``round(i * n / max_frames)`` for ``i = 0 .. max_frames - 1``, so every drive of a data set
    that lists its drives one after the other contributes in proportion to its frames.
    """
    n = len(dataset)
    if max_frames <= 0 or n <= max_frames:
        return dataset
    picks = sorted({int(round(i * n / max_frames)) for i in range(max_frames)})
    subset = copy.copy(dataset)
    subset.frames = [dataset.frames[i] for i in picks if i < n]
    return subset


def study_tasks(base: dict, *, topologies: Sequence[str], repeats: int, data: Sequence[Path | str],
                val_data: Sequence[Path | str], eval_data: Sequence[Path | str], resolution: tuple[int, int],
                val_frames: int, eval_frames: int, outdir: Path | str, threads: int = 1,
                device: str = "cpu") -> list[StudyTask]:
    """One task per ``(topology, repeat)``, repeat-major (all topologies of repeat 0 first)."""
    if repeats < 1:
        raise DataError(f"--repeats must be >= 1, got {repeats}")
    if not eval_data:
        raise DataError("train --all needs held-out evaluation data: --eval-data DIR [DIR ...]")
    for name in topologies:
        try:
            parse_topology(name, n_pool=int(base.get("n_pool", 2)))
        except ValueError as exc:
            raise DataError(str(exc)) from None
    if len(set(topologies)) != len(topologies):
        raise DataError(f"--topologies names a topology twice: {', '.join(topologies)}")
    return [StudyTask(config=base | {"topology": name, "seed": int(base.get("seed", 0)) + k}, repeat=k,
                      data=tuple(map(str, data)), val_data=tuple(map(str, val_data)),
                      eval_data=tuple(map(str, eval_data)), resolution=tuple(resolution),
                      val_frames=int(val_frames), eval_frames=int(eval_frames), outdir=str(outdir),
                      threads=int(threads), device=str(device))
            for k in range(repeats) for name in topologies]


def _datasets(task: StudyTask) -> tuple[RoadpredDataset, RoadpredDataset, RoadpredDataset]:
    train_data = RoadpredDataset(list(task.data), split="train", resolution=task.resolution)
    if task.val_data:
        val_data = RoadpredDataset(list(task.val_data), split="all", resolution=task.resolution)
    else:
        val_data = RoadpredDataset(list(task.data), split="val", resolution=task.resolution)
    eval_data = RoadpredDataset(list(task.eval_data), split="all", resolution=task.resolution)
    overlap = set(eval_data.seeds) & (set(train_data.seeds) | set(val_data.seeds))
    if overlap:
        raise DataError(f"evaluation data shares drive seeds {sorted(overlap)} with the training/validation data")
    return train_data, spaced_subset(val_data, task.val_frames), spaced_subset(eval_data, task.eval_frames)


def run_study_task(task: StudyTask) -> dict:
    """Train (or resume), save and evaluate one study model; returns its record (also in ``<name>.json``).

    A model whose record file exists is not touched: the stored record is returned.

    Returns
    -------
    dict
        ``topology``, ``repeat``, ``seed``, ``steps``, ``lr``, ``lr_search``, ``train_wall_s``,
        ``eval_wall_s``, ``resumed`` (training continued from a checkpoint), ``metrics`` (evaluation
        data, all scenes pooled; without ``per_scene``), ``per_scene`` MCC, ``val_mcc_before_bias``,
        ``val_mcc_after_bias``, ``eval_frames``, ``model`` (file name).
    """
    from roadpred.perception.train import TrainConfig, model_card, train

    outdir = Path(task.outdir)
    record_path = outdir / f"{task.name}.json"
    if record_path.is_file():
        return json.loads(record_path.read_text(encoding="utf-8"))
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(max(1, task.threads))
    try:
        cfg = TrainConfig(**{k: tuple(v) if k == "lr_grid" else v for k, v in task.config.items()})
        train_data, val_data, eval_data = _datasets(task)
        model_path, checkpoint = outdir / f"{task.name}.pt", outdir / f"{task.name}.ckpt"
        resumed = checkpoint.is_file()
        if model_path.is_file():  # trained earlier, not yet evaluated
            model = load_model(model_path, topology=cfg.topology, device=task.device)
            card, train_wall = model.card, float(model.card.get("study", {}).get("train_wall_s", float("nan")))
        else:
            start = time.perf_counter()
            result = train(cfg, train_data, val_data, checkpoint=checkpoint, resume=True, device=task.device)
            train_wall = time.perf_counter() - start
            card = model_card(cfg, result, train_data, val_data)
            card["study"] = {"repeat": task.repeat, "train_wall_s": train_wall, "resumed": resumed,
                             "threads": task.threads}
            save_model(model_path, result.net, input_size=train_data.resolution, card=card)
            checkpoint.unlink(missing_ok=True)
            model = load_model(model_path, topology=cfg.topology, device=task.device)
        start = time.perf_counter()
        metrics = evaluate(model, eval_data)
        eval_wall = time.perf_counter() - start
    finally:
        torch.set_num_threads(previous_threads)
    per_scene = {scene: m["mcc"] for scene, m in metrics.pop("per_scene").items()}
    record = {"format": STUDY_FORMAT, "topology": cfg.topology, "repeat": task.repeat, "seed": cfg.seed,
              "steps": card["steps"], "lr": card["lr"], "lr_search": card["lr_search"],
              "train_wall_s": train_wall, "eval_wall_s": eval_wall, "resumed": resumed, "metrics": metrics,
              "per_scene_mcc": per_scene, "val_mcc_before_bias": card.get("val_mcc_before_bias"),
              "val_mcc_after_bias": card.get("val_mcc_after_bias"), "eval_frames": len(eval_data),
              "eval_seeds": eval_data.seeds, "model": model_path.name, "config": cfg.to_dict()}
    write_json_atomic(record_path, _finite(record))
    return _finite(record)


def _finite(value):
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def write_study_outputs(records: Sequence[dict], outdir: Path | str, *, description: dict) -> list[dict]:
    """``table1.json``, ``table1.md`` and ``mcc_vs_levels.png`` of the finished records; returns the rows."""
    outdir = Path(outdir)
    rows = aggregate(records)
    write_json_atomic(outdir / "table1.json", _finite({"format": STUDY_FORMAT, "study": description,
                                                       "rows": rows, "models": list(records)}))
    header = _markdown_header(description, records)
    trend = "\n### MCC against pyramid levels (mean over the families)\n\n" + levels_summary(rows)
    write_bytes_atomic(outdir / "table1.md", (header + table_markdown(rows) + trend).encode("utf-8"))
    scale = f"{description.get('steps')} steps, {len(records)} models, {description.get('resolution')}"
    write_atomic(outdir / "mcc_vs_levels.png",
                 lambda p: plot_mcc_vs_levels(rows, p, title=f"MCC vs pyramid levels ({scale}); dashed: paper"))
    return rows


def _markdown_header(description: dict, records: Sequence[dict]) -> str:
    total = sum(float(r.get("train_wall_s") or 0) + float(r.get("eval_wall_s") or 0) for r in records)
    lines = ["# Table I analog (`roadpred train --all`)", ""]
    lines += [f"* {key}: {value}" for key, value in description.items()]
    lines += [f"* models: {len(records)}; total wall time of training + evaluation {total / 60:.1f} min", "",
              "Ours: MCC etc. on the evaluation data (mean ± half the spread over repeats where there are "
              "several); paper: its Table I (real NIR images, mean of 3 trainings). Bold: our best mean.", ""]
    return "\n".join(lines) + "\n"


def run_study(tasks: Sequence[StudyTask], outdir: Path | str, *, description: dict, backend: str = "sequential",
              workers: int = 1, address: str | None = None,
              on_result: Callable[[int, dict], None] | None = None) -> tuple[list[dict], list]:
    """Run the tasks (skipping finished ones), then write the table and figure of the finished models.

    Returns
    -------
    rows : list of dict
        :func:`~roadpred.perception.table1.aggregate` rows.
    failures : list of roadpred.parallel.TaskError
        The tasks that failed; the finished ones are still tabled.
    """
    check_backend(backend)
    if tasks:  # bad data (no labels, shared seeds, evaluation seeds) is one error before any training
        _datasets(tasks[0])
    Path(outdir).mkdir(parents=True, exist_ok=True)
    threads = tasks[0].threads if tasks else 1
    with Progress("study", len(tasks), "model", logger=log) as progress:

        def finished(index: int, result) -> None:
            progress.update()
            if on_result is not None:
                on_result(index, result)

        results = run_tasks(run_study_task, list(tasks), backend=backend, workers=workers, address=address,
                            threads_per_worker=threads, on_result=finished)
    records = [r for r in results if isinstance(r, dict)]
    failures = [r for r in results if not isinstance(r, dict)]
    if not records:
        raise DataError(f"no model of the study finished ({len(failures)} failed: {failures[:1]})")
    records = compatible_records(outdir, records)
    per_topology = sorted({sum(r["topology"] == t for r in records) for t in {r["topology"] for r in records}})
    description = description | {  # what is tabled, which may be more than this run trained
        "topologies": len({r["topology"] for r in records}),
        "repeats": per_topology[0] if len(per_topology) == 1 else f"{per_topology[0]}-{per_topology[-1]} per topology"}
    return write_study_outputs(records, outdir, description=description), failures


def _budget(record: dict) -> tuple:
    config = {k: v for k, v in record["config"].items() if k not in ("topology", "seed", "mode")}
    return json.dumps(config, sort_keys=True), tuple(record.get("eval_seeds") or ()), record.get("eval_frames")


def compatible_records(outdir: Path | str, records: Sequence[dict]) -> list[dict]:
    """``records`` plus every other finished model in ``outdir`` trained and evaluated exactly alike.

    So a study can add repeats for a subset (``--topologies ... --repeats 3``) and still table all
    topologies. Alike: the same config but topology and seed, the same evaluation seeds and frame
    count as the first of ``records``. Ordered by model file name.
    """
    reference = _budget(records[0])
    by_name = {r["model"]: r for r in records}
    for path in sorted(Path(outdir).glob("*.json")):
        if path.name.startswith("table1"):
            continue
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(record, dict) and record.get("format") == STUDY_FORMAT and "config" in record \
                and _budget(record) == reference:
            by_name.setdefault(record["model"], record)
    return [by_name[name] for name in sorted(by_name)]


def describe(base: dict, *, topologies: Sequence[str], repeats: int, resolution: tuple[int, int],
             data: Sequence, eval_data: Sequence, val_frames: int, eval_frames: int, threads: int,
             device: str = "cpu") -> dict:
    """The budget and data of a study, as written into ``table1.json`` / ``table1.md``."""
    cfg = dict(base)
    return {"topologies": len(topologies), "repeats": repeats,
            "resolution": f"{resolution[0]}x{resolution[1]}", "steps": cfg["steps"],
            "crop": f"{cfg['crop_px']}x{cfg['crop_px']} px, {cfg['crops_per_step']} crops per step, "
                    f"{cfg['samples_per_class']} samples per class per step ({cfg['balance']})",
            "learn_rate": (f"fixed {cfg['lr']}" if cfg.get("lr") is not None else
                           f"best of {list(cfg['lr_grid'])} by {cfg['mini_steps']}-step mini-trainings"),
            "seeds": f"{cfg['seed']} + repeat", "validation_frames": val_frames or "all",
            "training_data": [str(d) for d in data], "evaluation_data": [str(d) for d in eval_data],
            "evaluation_frames": eval_frames or "all", "torch_threads_per_model": threads, "device": device}


def default_topologies() -> tuple[str, ...]:
    """All 20 topologies of the paper."""
    return all_topology_names()


def base_config(cfg) -> dict:
    """TrainConfig fields (JSON-ready) shared by every task; ``topology`` and ``seed`` are set per task."""
    d = replace(cfg).to_dict()
    d.pop("mode", None)
    return d
