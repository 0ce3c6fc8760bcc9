"""Run a benchmark suite: each scene once, every variant over it, each frame scored against the truth.

Per sequence of a :class:`~roadpred.bench.suite.Suite`: build the world (scene seed, or the suite's
override), simulate the sensors, open **one** renderer (only if a variant needs images or labels;
none when the recording cache, :mod:`roadpred.bench.cache`, holds the sequence's frames), and step
one :class:`~roadpred.pipeline.RoadCoursePipeline` per variant in lockstep over the first ``frames``
camera frames, each frame rendered (or read from the cache) once. Every estimate's ego-lane centre is scored with
:mod:`roadpred.bench.metrics` against the true trajectory and the true lane centre (the digital map's
course is the fallback where the estimate is invalid).

The pipeline reads only sensor records; ``camera_transform`` changes the camera model *handed to the
pipeline* (not the one the renderer used), which is how a calibration error is injected (the gate's
regression test: a 0.5 deg pitch error).

Outputs in ``DIR`` (all deterministic except ``timings.json``):

* ``results.json`` - :func:`results_document` (schema in ``docs/bench.md``); ``segmentation`` holds
  the Table I measures of each ``cnn`` variant's class map against the label image on every
  :data:`roadpred.bench.sequence.SEGMENTATION_EVERY`-th frame (label resized to the model's input size, nearest);
* ``curves.json`` - mean error [m] per look-ahead distance, per sequence and variant: ``error_m`` against
  the true trajectory, ``error_lane_centre_m`` against the true ego-lane centre;
* ``overlays/<key>.png`` + ``overlays/<key>.json`` - the NIR image of one frame (the middle one) and
  each variant's estimated lane centre there plus the true camera (the report draws the AR overlay);
* ``config.json`` - the suite as run; ``timings.json`` - ms per frame per stage, render (or cache read),
  wall time, and per sequence ``frames_cache``: ``hit``, ``miss``, ``off`` (no cache) or ``none``
  (nothing rendered);
* ``sequences/<key>.json`` - each finished sequence with a fingerprint, for ``--resume``
  (:mod:`roadpred.bench.resume`).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from roadpred import __version__
from roadpred.bench.cache import RecordingCache
from roadpred.bench.metrics import bin_key
from roadpred.bench.resume import (
    SequenceRun,
    curve_list,
    load_sequence,
    model_ids,
    png,
    save_sequence,
    sequence_fingerprint,
    source_sha,
)
from roadpred.bench.sequence import CameraTransform, run_sequence
from roadpred.bench.suite import Suite, load_methods, preflight
from roadpred.bench.variant import Variant
from roadpred.errors import RoadpredError, positive_int
from roadpred.io import write_bytes_atomic, write_json_atomic
from roadpred.parallel import TaskProgress
from roadpred.progress import Progress

log = logging.getLogger(__name__)




def pitch_error(delta_deg: float) -> CameraTransform:
    """A calibration error: the pipeline's camera pitched by ``delta_deg`` [deg] more than the real one."""
    return lambda cam: replace(cam, pitch_deg=cam.pitch_deg + float(delta_deg))


def segmentation_results(runs: list[SequenceRun]) -> dict:
    """``{cnn variant: mcc, acc, iu_global, iu_road, iu_vehicle, frames, n_pixels}`` over every sequence
    (confusions summed; frames = the scored ones, every :data:`SEGMENTATION_EVERY`-th)."""
    from roadpred.perception.metrics import segmentation_metrics

    total: dict = {}
    for r in runs:
        for v, c in r.confusion.items():
            total[v] = total.get(v, 0) + np.asarray(c, np.int64)
    out = {}
    for v, c in total.items():
        m = segmentation_metrics(c)
        out[v] = {k: (None if m[k] is None else round(float(m[k]), 6))
                  for k in ("mcc", "acc", "iu_global", "iu_road", "iu_vehicle")} | {"n_pixels": m["n_pixels"]}
    return out


def results_document(suite: Suite, runs: list[SequenceRun], topologies: dict | None = None) -> dict:
    """The deterministic ``results.json`` content (no timings); ``topologies``: ``{cnn variant's name:
    topology name}`` of the models (the report compares each with the paper's figures of that topology)."""
    return {"suite": suite.name, "roadpred_version": __version__, "seed": suite.seed,
            "topologies": dict(sorted((topologies or {}).items())),
            "distance_bins_m": [list(b) for b in suite.distance_bins_m],
            "sequences": {r.key: {"scene": r.scene, "frames": r.frames, "world_seed": r.world_seed} for r in runs},
            "road_course": {r.key: r.summaries for r in runs},
            "segmentation": segmentation_results(runs),
            "image": {r.key: r.image for r in runs if r.image}}


def summary_table(results: dict) -> str:
    """Plain-text table: sequence, variant, mean error per bin [m] (successful frames), failure rate."""
    bins = [bin_key(*b) for b in results["distance_bins_m"]]
    width = max([7] + [len(v) for seq in results["road_course"].values() for v in seq])
    head = f"{'seq':6s} {'variant':{width}s} " + " ".join(f"{b + ' m':>9s}" for b in bins) + f" {'failure':>8s}"
    lines = [head, "-" * len(head)]
    for key, variants in results["road_course"].items():
        for v, s in variants.items():
            errs = " ".join("        -" if s["error_m"][b] is None else f"{s['error_m'][b]:9.3f}" for b in bins)
            fr = "-" if s["failure_rate"] is None else f"{100 * s['failure_rate']:.0f} %"
            lines.append(f"{key:6s} {v:{width}s} {errs} {fr:>8s}")
    return "\n".join(lines)



@dataclass(frozen=True)
class _SequenceTask:
    """One sequence for a worker process (:func:`_run_sequence_task`): everything picklable."""

    entry: object
    suite: Suite
    models: dict
    backend: str
    cache: RecordingCache | None = None
    device: str = "cpu"


def _run_sequence_task(task: _SequenceTask) -> SequenceRun:
    """Worker side of ``run_suite(..., workers > 1)``: load the suite's plugins here, run one sequence."""
    return run_sequence(task.entry.load(), task.suite, task.models, key=task.entry.key, seed=task.entry.seed,
                        methods=load_methods(task.suite), backend=task.backend, cache=task.cache, device=task.device,
                        progress=TaskProgress())


def check_workers(workers: object) -> int:
    """``workers`` if it is an integer >= 1, else a one-line RoadpredError naming ``--workers``."""
    return positive_int("--workers", workers, "sequences run in parallel")


def run_suite(suite: Suite, out: Path, *, models: dict | None = None, model_override: Path | None = None,
              models_dir: Path = Path("models"),
              camera_transform: CameraTransform | None = None, show_progress: bool | None = None,
              backend: str = "egl", resume: bool = False, workers: int = 1, cache: RecordingCache | None = None,
              device: str = "cpu") -> dict:
    """Run ``suite`` into ``out`` (module docstring); returns the results document.

    ``models_dir``: where ``cnn:<topology>`` variants find ``<topology>.pt``. ``models`` (``{variant name:
    RoadModel}``) skips :func:`~roadpred.bench.suite.preflight`'s loading;
    ``show_progress``: None, a bar on a terminal and a log line every ~30 s elsewhere, nothing when this
    module's logger is not enabled for INFO (:class:`~roadpred.progress.Progress`); True a bar; False
    nothing. Progress counts frames, across the workers too; it never changes the results. Each finished sequence is saved under
    ``out/sequences/``; with ``resume`` a saved sequence whose :func:`sequence_fingerprint` matches is
    reloaded instead of rerun (the results are identical either way). A ``camera_transform`` run
    never saves or resumes.

    ``workers > 1`` runs the sequences in that many spawned worker processes
    (:func:`roadpred.parallel.run_tasks`), each pinned to ``max(1, cpus // workers)`` threads (torch, OpenCV,
    llvmpipe) with its own renderer; each worker reports its frames to this process. The results are the
    same as with one process (tested); a ``camera_transform`` run always stays in this process.

    ``cache``: the recording cache of rendered frames (:mod:`roadpred.bench.cache`; None: render every
    frame); the results are byte-identical with and without it (tested). ``device``: where the cnn
    variants run (``"auto"``, ``"cpu"``, ``"cuda"``, ``"cuda:N"``); resolved here, part of the resume
    fingerprint when it is not the CPU.
    """
    out = Path(out)
    check_workers(workers)
    device = device_for(suite.variants, device)
    loaded = preflight(suite, out, model_override, models_dir) if models is None else models
    methods = load_methods(suite)
    t0 = time.perf_counter()
    keep = camera_transform is None  # saved for --resume
    ids = model_ids(loaded, suite, model_override, from_files=models is None, models_dir=models_dir) if keep else {}
    ids |= {v: source_sha(m) for v, m in methods.items()}
    fps = {entry.key: sequence_fingerprint(suite, entry, ids, device) if keep else "" for entry in suite.scenes}
    done: dict[str, SequenceRun] = {}
    if keep and resume:
        for entry in suite.scenes:
            run = load_sequence(out, entry.key, fps[entry.key])
            if run is not None:
                done[entry.key] = run
    todo = [entry for entry in suite.scenes if entry.key not in done]
    used_workers = 1
    with Progress(f"bench {suite.name}", unit="frame", logger=log, show=show_progress, parts=len(todo)) as bar:
        bar.detail(f"0 of {len(todo)} sequences")
        if workers > 1 and len(todo) > 1 and camera_transform is None:
            tasks = [_SequenceTask(entry, suite, loaded, backend, cache, device) for entry in todo]
            used_workers = _run_parallel(tasks, out, fps, done, workers=workers, bar=bar, keep=keep)
        else:
            for i, entry in enumerate(todo):
                bar.detail(f"{i} of {len(todo)} sequences, running {entry.key}")
                run = run_sequence(entry.load(), suite, loaded, key=entry.key, seed=entry.seed, methods=methods,
                                   camera_transform=camera_transform, progress=bar, backend=backend, cache=cache,
                                   device=device)
                if keep:
                    save_sequence(out, run, fps[entry.key])
                done[entry.key] = run
            bar.detail(f"{len(todo)} of {len(todo)} sequences")
    runs = [done[entry.key] for entry in suite.scenes]
    results = results_document(suite, runs, {v: getattr(m, "name", "") for v, m in loaded.items()})
    write_json_atomic(out / "config.json", suite.to_dict() | {"camera_transform": camera_transform is not None})
    write_json_atomic(out / "curves.json", {
        "lookahead_m": runs[0].lookahead_m.tolist() if runs else [],
        "error_m": {r.key: {v: curve_list(c) for v, c in r.curves_m.items()} for r in runs},
        "error_lane_centre_m": {r.key: {v: curve_list(c) for v, c in r.curves_lane_m.items()} for r in runs}})
    for r in runs:
        write_json_atomic(out / "overlays" / f"{r.key}.json", r.overlay)
        if r.overlay_image is not None and not keep:
            write_bytes_atomic(out / "overlays" / f"{r.key}.png", png(r.overlay_image))
    write_json_atomic(out / "timings.json", {"total_s": round(time.perf_counter() - t0, 3),
                                             "workers": used_workers,
                                             "sequences": {r.key: r.timings for r in runs}})
    write_json_atomic(out / "results.json", results)
    return results


def device_for(variants: tuple[Variant, ...], device: str) -> str:
    """The device the cnn ``variants`` run on, resolved (``"cpu"``, ``"cuda:0"``); ``"cpu"`` when there is no
    cnn variant. A bad or absent ``device`` raises a one-line error naming ``--device``, before any work."""
    from roadpred.perception.device import check_device_spec

    try:
        check_device_spec(device)
        if not any(v.kind == "cnn" for v in variants):
            return "cpu"
        from roadpred.perception.device import resolve_device

        return str(resolve_device(device))
    except ValueError as exc:
        raise RoadpredError(f"--{exc}") from None


def _run_parallel(tasks: list[_SequenceTask], out: Path, fps: dict, done: dict, *, workers: int,
                  bar: Progress, keep: bool) -> int:
    """Run the sequences of ``tasks`` in worker processes; each is saved (``keep``) as soon as it finishes.
    The workers report their frames to ``bar``.

    Returns the number of workers used (at most one per sequence)."""
    from roadpred.parallel import TaskError, run_tasks, usable_cpus

    cpus = usable_cpus()
    workers = min(workers, len(tasks))
    failed: list[str] = []
    finished_keys: list[str] = []

    def progress(_index: int, kind: str, n: int) -> None:
        (bar.add_total if kind == "total" else bar.update)(n)

    def finished(index: int, result) -> None:
        key = tasks[index].entry.key
        if isinstance(result, TaskError):
            failed.append(f"sequence {key}: {result.kind}: {result.message}")
        else:
            if keep:
                save_sequence(out, result, fps[key])
            done[key] = result
        finished_keys.append(key)
        bar.detail(f"{len(finished_keys)} of {len(tasks)} sequences ({workers} workers)")
        log.debug("sequence %s finished", key)

    run_tasks(_run_sequence_task, tasks, backend="processes", workers=workers,
              threads_per_worker=max(1, cpus // workers), on_result=finished, on_progress=progress)
    if failed:
        raise RoadpredError("; ".join(failed))
    return workers
