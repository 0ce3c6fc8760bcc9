"""``roadpred run``: the road-course pipeline on a recorded data set (simulated or converted from a drive).

The data set is a folder in the layout ``roadpred generate`` writes (``docs/dataset.md``, "The data set
as an input format"), read with :mod:`roadpred.records.recording`, which never reads the ``truth`` entries.
For every sequence of the folder (or the one named with ``--sequence``) it writes

* ``OUT/courses.jsonl``: one JSON object per frame, in order: ``sequence``, ``frame`` (the record's
  frame number), then the pipeline's :meth:`~roadpred.road_course.FrameEstimate.to_dict` (look-ahead
  distances ``lookahead_m`` [m], ``centre`` / ``left`` / ``right`` lateral offsets [m] in the ego frame
  with ``valid`` flags, ``pose``, ``failed``, faults); for a ``python:`` method its ``centre`` and
  ``failed`` (and the digital-map fallback it is scored with);
* ``OUT/metrics.json``, only when every frame record of a sequence carries ``truth.road_course``: per
  sequence the bench's own figures (:func:`roadpred.bench.metrics.method_summary`: mean error per
  distance bin against the true trajectory, with the fallback, against the lane centre, median/p95,
  failure rate), scored exactly as ``roadpred bench`` scores.

The scoring reads the truth here, after the pipeline has produced each frame's course; the pipeline
itself sees only :class:`~roadpred.records.recording.FrameInput` records.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from roadpred.bench.variant import Variant
from roadpred.errors import RoadpredError, one_line
from roadpred.io import write_bytes_atomic, write_json_atomic
from roadpred.pipeline import PipelineConfig, RoadCoursePipeline
from roadpred.records.recording import (
    RecordingError,
    dataset_sequences,
    frames_from_dataset,
    sequence_info_from_dataset,
)

VARIANTS_HELP = "cnn, cnn:MODEL.pt, labels, lane_based, no_optical_map, python:PKG.MODULE:CLASS"
TRUTH_KEYS = ("trajectory", "ego_lane_centre")


@dataclass
class _Scored:
    """Per-frame arrays of one sequence collected for scoring (F frames, M distances)."""

    est: list = field(default_factory=list)
    est_ok: list = field(default_factory=list)
    fb: list = field(default_factory=list)
    fb_ok: list = field(default_factory=list)
    failed: list = field(default_factory=list)
    truth: dict = field(default_factory=lambda: {k: ([], []) for k in TRUTH_KEYS})
    has_truth: bool = True


def _records(root: Path, sequence: int) -> list[tuple[int, dict | None]]:
    """``(frame number, truth.road_course or None)`` of each record of ``sequence``, in file order."""
    source = root / "frames.jsonl"
    out = []
    for n, line in enumerate(source.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            if rec.get("sequence") != sequence:
                continue
            truth = rec.get("truth")
            out.append((int(rec["frame"]), truth.get("road_course") if isinstance(truth, dict) else None))
        except (json.JSONDecodeError, AttributeError, KeyError, TypeError, ValueError):
            raise RecordingError(f"{source}: line {n}: not a frame record (a JSON object with integer "
                                 "'frame' and 'sequence')") from None
    return out


def _truth_arrays(course: dict | None, x_m: np.ndarray, where: str) -> dict | None:
    """``{name: ((M,) lateral [m], (M,) valid)}`` of one frame's truth on the pipeline's grid ``x_m``."""
    if course is None:
        return None
    try:
        grid = np.asarray(course["x_m"], dtype=float)
        out = {}
        for k in TRUTH_KEYS:
            raw = [np.nan if v is None else float(v) for v in course[k]]
            y = np.asarray(raw, dtype=float)
            if y.shape != grid.shape:
                raise ValueError(f"{k} has {y.size} values for {grid.size} distances")
            ok = np.isfinite(y)
            if grid.shape != x_m.shape or not np.allclose(grid, x_m):
                # another grid: interpolate inside the valid span of the truth
                yi = np.interp(x_m, grid[ok], y[ok]) if ok.any() else np.full(x_m.shape, np.nan)
                inside = (x_m >= grid[ok].min()) & (x_m <= grid[ok].max()) if ok.any() else np.zeros(x_m.shape, bool)
                y, ok = np.where(inside, yi, np.nan), inside
            out[k] = (np.where(ok, y, 0.0), ok)
        return out
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(f"{where}: bad truth.road_course ({one_line(exc)}); expected x_m and "
                             f"{', '.join(TRUTH_KEYS)} as equal-length lists (null: no truth there)") from None


def parse_run_variant(text: Variant | str) -> Variant:
    """The ``--variant`` of ``roadpred run`` parsed (:meth:`~roadpred.bench.variant.Variant.parse`; a bare
    ``cnn`` is the shipped default model); a bad one is a one-line RoadpredError."""
    if isinstance(text, Variant):
        return text
    try:
        return Variant.parse(text)
    except ValueError as exc:
        reason = str(exc) if str(text).startswith("python:") else f"unknown variant; allowed: {VARIANTS_HELP}"
        raise RoadpredError(f"--variant {text}: {reason}") from None


def build_runner(variant: Variant, *, model: Path | None = None, seed: int = 0, detect_every: int = 1,
                 cnn_inference: str = "dense", device: str = "cpu"):
    """``(pipeline, method)`` for a variant: the pipeline (for a ``python:`` method: the camera-free
    ``no_optical_map`` pipeline its invalid points fall back on) and the method (None for built-ins).

    ``cnn`` runs the shipped default model; ``cnn:PATH`` (or ``model``) another model file.
    """
    method, kind = None, variant.kind
    if kind == "python":
        from roadpred.bench.plugins import load_method

        method, kind = load_method(variant, "--variant"), "none"
    net = None
    if kind == "cnn":
        from roadpred.perception.modelfile import load_model

        net = load_model(model if model is not None else variant.model)
    config = PipelineConfig(variant=kind, seed=seed, detect_every=detect_every, cnn_inference=cnn_inference,
                            device=device)
    return RoadCoursePipeline(config, model=net), method


def _method_record(variant: Variant, method, frame, x_m: np.ndarray, est) -> tuple[dict, tuple]:
    """A ``python:`` method's step on ``frame``: its JSON record and ``(y, ok, failed)``."""
    from roadpred.bench.plugins import as_course, call_method, needs_images

    given = replace(frame, image=frame.image if needs_images(method) else None, class_map=None, reference_pose=None)
    mc = call_method(variant.name, f"step() on frame {frame.index}", lambda f: as_course(method.step(f), len(x_m)), given)
    fb = est.to_dict()
    rec = {"index": frame.index, "t_s": round(float(frame.t_s), 6), "variant": variant.name,
           "lookahead_m": fb["lookahead_m"], "failed": bool(mc.failed),
           "centre": {"lateral_m": [round(float(v), 6) if k and np.isfinite(v) else None
                                    for v, k in zip(mc.lateral_m, mc.valid, strict=True)],
                      "valid": np.asarray(mc.valid, bool).astype(int).tolist()},
           "fallback_centre": fb["centre"]}
    return rec, (np.asarray(mc.lateral_m, float), np.asarray(mc.valid, bool), bool(mc.failed))


def run_sequence(root: Path, sequence: int, variant: Variant, pipeline: RoadCoursePipeline, method,
                 lines: list[bytes]) -> _Scored:
    """Run one sequence, appending its JSON lines to ``lines``; the arrays to score it with."""
    info = sequence_info_from_dataset(root, sequence)
    cfg = pipeline.config
    images = cfg.variant in ("cnn", "lane_based") or (method is not None and getattr(method, "needs_images", True))
    x_m = cfg.lookahead_m
    pipeline.reset(info)
    if method is not None:
        from roadpred.bench.plugins import call_method

        call_method(variant.name, "reset()", method.reset, info, x_m.copy())
    records = _records(root, sequence)
    frame_numbers = [f for f, _ in records]
    truths = [t for _, t in records]
    scored = _Scored()
    for frame in frames_from_dataset(root, sequence, images=images, labels=cfg.variant == "labels"):
        est = pipeline.step(replace(frame, image=frame.image if cfg.variant in ("lane_based", "cnn") else None))
        if method is None:
            rec, (y, ok, failed) = est.to_dict(), (est.centre.lateral_m, est.centre.valid, est.diagnostics.failed)
        else:
            rec, (y, ok, failed) = _method_record(variant, method, frame, x_m, est)
        lines.append(json.dumps({"sequence": sequence, "frame": frame_numbers[frame.index]} | rec,
                                sort_keys=True, separators=(",", ":")).encode() + b"\n")
        truth = _truth_arrays(truths[frame.index] if frame.index < len(truths) else None, x_m,
                              f"{root / 'frames.jsonl'}: frame {frame_numbers[frame.index]}")
        scored.has_truth &= truth is not None
        for name, arr in (("est", y), ("est_ok", ok), ("fb", est.digital["centre"][0]),
                          ("fb_ok", est.digital["centre"][1])):
            getattr(scored, name).append(np.asarray(arr))
        scored.failed.append(bool(failed))
        if truth is not None:
            for k in TRUTH_KEYS:
                scored.truth[k][0].append(truth[k][0])
                scored.truth[k][1].append(truth[k][1])
    return scored


def score(scored: _Scored, x_m: np.ndarray, bins_m=None) -> dict:
    """The bench's ``results.json`` entry (:func:`~roadpred.bench.metrics.method_summary`) of one sequence."""
    from roadpred.bench.metrics import DEFAULT_BINS_M, frame_errors, method_summary

    m = len(x_m)
    a = {k: np.array(getattr(scored, k), dtype=bool if k.endswith("_ok") else float).reshape(-1, m)
         for k in ("est", "est_ok", "fb", "fb_ok")}
    t = {k: (np.array(ys, float).reshape(-1, m), np.array(oks, bool).reshape(-1, m))
         for k, (ys, oks) in scored.truth.items()}
    errs = {k: frame_errors(a["est"], a["est_ok"], a["fb"], a["fb_ok"], *t[k]) for k in TRUTH_KEYS}
    return method_summary(errs["trajectory"], errs["ego_lane_centre"], x_m, failed=np.array(scored.failed, bool),
                          bins_m=DEFAULT_BINS_M if bins_m is None else bins_m)


def run_dataset(data: Path | str, variant: Variant | str, out: Path | str, *, sequence: int | None = None,
                model: Path | None = None, seed: int = 0, detect_every: int = 1, cnn_inference: str = "dense",
                device: str = "cpu") -> dict:
    """Run ``variant`` over a data set; write ``out/courses.jsonl`` and (with truth) ``out/metrics.json``.

    ``variant``: a :class:`~roadpred.bench.variant.Variant`, or its text (:func:`parse_run_variant`).
    Returns the metrics document (``{"variant", "data", "sequences": {"<n>": summary | None}}``; None
    for a sequence without truth). Same data, variant and seed: byte-identical files.
    """
    variant = parse_run_variant(variant)
    root, out = Path(data), Path(out)
    if not (root / "frames.jsonl").is_file():
        raise RoadpredError(f"--data {root}: no frames.jsonl (not a data set folder; layout: docs/dataset.md)")
    seqs = dataset_sequences(root)
    if sequence is not None:
        if sequence not in seqs:
            raise RoadpredError(f"--sequence {sequence}: {root} holds sequences {seqs}")
        seqs = [sequence]
    pipeline, method = build_runner(variant, model=model, seed=seed, detect_every=detect_every,
                                    cnn_inference=cnn_inference, device=device)
    lines: list[bytes] = []
    doc = {"variant": variant.name, "data": str(root), "seed": seed, "sequences": {}}
    for s in seqs:
        scored = run_sequence(root, s, variant, pipeline, method, lines)
        doc["sequences"][str(s)] = (score(scored, pipeline.config.lookahead_m)
                                    if scored.has_truth and scored.failed else None)
    out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out / "courses.jsonl", b"".join(lines))
    if any(v is not None for v in doc["sequences"].values()):
        write_json_atomic(out / "metrics.json", doc)
    else:
        (out / "metrics.json").unlink(missing_ok=True)  # not a previous run's figures beside these courses
    return doc
