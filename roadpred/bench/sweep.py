"""``roadpred sweep``: scenario sweeps (weather x markings x traffic x map/GPS quality) on any backend.

A :class:`~roadpred.bench.sweepfile.Sweep` becomes a list of :class:`SweepTask`: one per (point, seed),
running every pipeline over one simulated, rendered drive (``share_simulation = true``, the default:
rendering is most of the cost), or one per (point, seed, pipeline). :func:`run_task` is a pure function
of its task - the resolved scene data, the pipelines, the seed - and gives one result per pipeline,
computed by the bench's own :func:`~roadpred.bench.sequence.run_sequence`, so a sweep point scores
exactly like a ``roadpred bench`` run of the same scene. It runs the same in this process, in a local
process pool or on Ray (:func:`roadpred.parallel.run_tasks`).

Outputs in ``DIR``:

* ``rows.csv`` - one row per (task, pipeline): :data:`META_COLUMNS`, the value of every varied parameter
  (the base scene's where a point leaves it alone), the pipeline and seed, ``status`` (``ok`` or
  ``error``), ``frames``, ``failure_rate``, ``error_m_<bin>`` and ``error_with_fallback_m_<bin>``
  [m], ``error_kind`` and ``error_message`` of a task that raised, then :data:`TIMING_COLUMNS`. After
  each finished task the whole file is rewritten under a temporary name and renamed (rows in task
  order), so an interruption at any moment leaves the complete previous table; CSV (standard
  library, diffable, readable by every tool) rather than Parquet, whose files cannot be appended to;
* ``rows.sha256.json`` - each row's sha256: ``--resume`` recomputes a row that was edited;
* ``sweep.json`` - the plan and its fingerprint, which includes the code's
  (:func:`roadpred.provenance.code_fingerprint`): ``--resume`` refuses a folder of another sweep, or of
  this one made by other code;
* ``timings.json`` - ``{"runs": [...]}``: each invocation's backend, workers, wall time, tasks run,
  skipped and failed (a resumed sweep appends its run);
* ``report.md`` + ``figures/`` (:mod:`roadpred.bench.sweep_report`).

``--resume`` skips every task whose rows are in ``rows.csv`` (a failed task too: its error is
deterministic; ``--retry-errors`` runs those again). A task that raises - a value the scene refuses, a
crash of its worker - gives rows with ``status = error`` and its error; the others go on.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import math
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roadpred import __version__
from roadpred.bench.cache import RecordingCache
from roadpred.bench.metrics import bin_key
from roadpred.bench.sweepfile import Sweep
from roadpred.bench.variant import Variant
from roadpred.errors import RoadpredError
from roadpred.io import write_bytes_atomic, write_json_atomic
from roadpred.parallel import TaskError, check_address, check_backend, run_tasks
from roadpred.progress import Progress
from roadpred.provenance import code_fingerprint

_log = logging.getLogger(__name__)

META_COLUMNS = ("task", "point", "varied")
RESULT_COLUMNS = ("pipeline", "seed", "status", "frames", "failure_rate")
ERROR_COLUMNS = ("error_kind", "error_message")
#: columns that differ between otherwise identical runs (left out when rows are compared)
TIMING_COLUMNS = ("wall_s", "setup_s", "render_ms_per_frame", "pipeline_ms_per_frame", "worker")
ROWS = "rows.csv"
#: per-row checksums of rows.csv (``--resume`` keeps only rows that match)
ROW_SUMS = "rows.sha256.json"


@dataclass(frozen=True)
class SweepTask:
    """One task: everything :func:`run_task` needs, as plain picklable data.

    ``scene`` is the base scene's data with the overrides applied (not yet validated); ``model_paths``
    maps each ``cnn:`` pipeline to its model file (absolute); ``gl`` is the OpenGL backend; ``cache`` the
    recording cache of rendered frames (None: none); ``device`` where the cnn pipelines run (resolved).
    Neither changes :func:`task_key` (the cache never changes a result; the device is in the sweep's
    fingerprint, :func:`open_store`).
    """

    key: str
    point: int
    varied: str
    overrides: tuple[tuple[str, Any], ...]
    seed: int
    pipelines: tuple[Variant, ...]
    scene: dict
    frames: int | None
    distance_bins_m: tuple[tuple[float, float], ...]
    detect_every: int
    model_paths: tuple[tuple[str, str], ...] = ()
    gl: str = "egl"
    cache: RecordingCache | None = None
    device: str = "cpu"


def task_key(overrides: tuple, seed: int, pipelines: tuple[Variant, ...]) -> str:
    """Stable id of a task (12 hex digits) from what it computes, not from its position."""
    doc = json.dumps({"overrides": [list(o) for o in overrides], "seed": seed,
                      "pipelines": [v.name for v in pipelines]}, sort_keys=True)
    return hashlib.sha256(doc.encode()).hexdigest()[:12]


def plan_tasks(sweep: Sweep, gl: str = "egl", cache: RecordingCache | None = None,
               device: str = "cpu") -> list[SweepTask]:
    """Every task of ``sweep`` in order: point by point, seed by seed (then pipeline by pipeline)."""
    models = tuple(sweep.model_paths().items())
    groups = [sweep.pipelines] if sweep.share_simulation else [(p,) for p in sweep.pipelines]
    tasks = []
    for pt in sweep.points():
        for seed in sweep.seeds:
            for pipes in groups:
                tasks.append(SweepTask(
                    key=task_key(pt.overrides, seed, pipes), point=pt.index, varied=pt.varied,
                    overrides=pt.overrides, seed=seed, pipelines=pipes, scene=sweep.scene_data(pt.overrides, seed),
                    frames=sweep.frames, distance_bins_m=sweep.distance_bins_m, detect_every=sweep.detect_every,
                    model_paths=tuple((v, p) for v, p in models if v in {q.name for q in pipes}), gl=gl,
                    cache=cache, device=device))
    return tasks


# ------------------------------------------------------------------------------------------- the task
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    raise TypeError(f"cannot write {v!r} as a TOML value")


def scene_toml(data: dict) -> str:
    """A validated scene's plain data (:meth:`SceneConfig.to_dict`) as TOML that loads back to it."""
    lines = []
    for section, table in data.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items() if not isinstance(v, list | tuple)]
        for k, items in table.items():
            if isinstance(items, list | tuple):  # road.pieces: an array of tables
                for item in items:
                    lines.append(f"[[{section}.{k}]]")
                    lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
        lines.append("")
    return "\n".join(lines)


def _overrides_text(overrides: tuple) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in overrides) or "base scene"


def run_task(task: SweepTask) -> list[dict]:
    """Simulate the task's scene once, run its pipelines over it, score them: one dict per pipeline with
    ``pipeline``, ``frames``, ``failure_rate``, ``error_m`` and ``error_with_fallback_m`` ({bin: m}) and
    the timings. A scene the validation refuses raises :class:`~roadpred.errors.ConfigError`."""
    from roadpred.bench.plugins import load_method
    from roadpred.bench.sequence import run_sequence
    from roadpred.bench.suite import Suite
    from roadpred.scene import scene_from_dict

    t0 = time.perf_counter()
    source = f"scene with {_overrides_text(task.overrides)}"
    scene = scene_from_dict(task.scene, source=source)
    suite = Suite(name="sweep", source=Path(source), scenes=(), variants=task.pipelines, seed=task.seed,
                  frames=task.frames, distance_bins_m=task.distance_bins_m, detect_every=task.detect_every)
    models = {}
    if task.model_paths:
        from roadpred.perception.modelfile import load_model

        models = {v: load_model(p) for v, p in task.model_paths}
    methods = {v.name: load_method(v, source) for v in task.pipelines if v.kind == "python"}
    run = run_sequence(scene, suite, models, key=task.key, seed=task.seed, methods=methods, backend=task.gl,
                       cache=task.cache, device=task.device)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    out = []
    for v in task.pipelines:
        s = run.summaries[v.name]
        stage = run.timings["stage_ms_per_frame"].get(v.name, {})
        out.append({"pipeline": v.name, "frames": s["frames"], "failure_rate": s["failure_rate"],
                    "error_m": s["error_m"], "error_with_fallback_m": s["error_with_fallback_m"],
                    "wall_s": round(time.perf_counter() - t0, 3), "setup_s": run.timings["setup_s"],
                    "render_ms_per_frame": run.timings["render_ms_per_frame"],
                    "pipeline_ms_per_frame": round(sum(stage.values()), 3), "worker": worker})
    return out


# ----------------------------------------------------------------------------------------------- rows
def columns(sweep: Sweep) -> list[str]:
    """The header of ``rows.csv``."""
    bins = [bin_key(*b) for b in sweep.distance_bins_m]
    return [*META_COLUMNS, *sweep.keys, *RESULT_COLUMNS, *(f"error_m_{b}" for b in bins),
            *(f"error_with_fallback_m_{b}" for b in bins), *ERROR_COLUMNS, *TIMING_COLUMNS]


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def task_rows(sweep: Sweep, task: SweepTask, result: list[dict] | TaskError, base: dict) -> list[dict[str, str]]:
    """The rows of one finished task (one per pipeline), every cell a string."""
    values = base | dict(task.overrides)
    head = {"task": task.key, "point": task.point, "varied": task.varied} | {k: values[k] for k in sweep.keys}
    rows = []
    if isinstance(result, TaskError):
        for v in task.pipelines:
            rows.append(head | {"pipeline": v.name, "seed": task.seed, "status": "error", "error_kind": result.kind,
                                "error_message": result.message})
    else:
        for r in result:
            row = head | {"pipeline": r["pipeline"], "seed": task.seed, "status": "ok", "frames": r["frames"],
                          "failure_rate": r["failure_rate"]}
            for name in ("error_m", "error_with_fallback_m"):
                row |= {f"{name}_{b}": e for b, e in r[name].items()}
            row |= {k: r[k] for k in TIMING_COLUMNS}
            rows.append(row)
    return [{c: _cell(r.get(c)) for c in columns(sweep)} for r in rows]


def rows_csv(header: list[str], rows: list[dict[str, str]]) -> bytes:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=header, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue().encode("utf-8")


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """Header and rows of a ``rows.csv`` (all cells strings)."""
    with open(path, encoding="utf-8", newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def row_sha(row: dict[str, str]) -> str:
    """sha256 of one row's cells (canonical JSON): what ``rows.sha256.json`` records per row."""
    return hashlib.sha256(json.dumps(row, sort_keys=True).encode("utf-8")).hexdigest()


def verified_rows(out: Path, rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """The rows of ``rows.csv`` whose checksum in ``rows.sha256.json`` matches: an edited or forged row
    (or one written just before an interruption, without its checksum) is dropped and recomputed."""
    try:
        sums = json.loads((out / ROW_SUMS).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        sums = {}
    if not isinstance(sums, dict):
        sums = {}
    return [r for r in rows if sums.get(f"{r.get('task')}\t{r.get('pipeline')}") == row_sha(r)]


class RowStore:
    """The rows of a sweep, rewritten atomically to ``DIR/rows.csv`` after every finished task, with each
    row's checksum in ``DIR/rows.sha256.json`` (written after the rows)."""

    def __init__(self, out: Path, sweep: Sweep, tasks: list[SweepTask], rows: list[dict[str, str]]):
        self.path = out / ROWS
        self.sums_path = out / ROW_SUMS
        self.header = columns(sweep)
        self.order = {(t.key, p.name): (i, j) for i, t in enumerate(tasks) for j, p in enumerate(t.pipelines)}
        self.rows = {(r["task"], r["pipeline"]): r for r in rows if (r["task"], r["pipeline"]) in self.order}

    def add(self, rows: list[dict[str, str]]) -> None:
        self.rows.update({(r["task"], r["pipeline"]): r for r in rows})
        ordered = [self.rows[k] for k in sorted(self.rows, key=self.order.__getitem__)]
        write_bytes_atomic(self.path, rows_csv(self.header, ordered))
        write_json_atomic(self.sums_path, {f"{t}\t{p}": row_sha(r) for (t, p), r in self.rows.items()})

    def finished(self, task: SweepTask) -> bool:
        return all((task.key, p.name) in self.rows for p in task.pipelines)


def open_store(out: Path, sweep: Sweep, tasks: list[SweepTask], resume: bool, retry_errors: bool,
               device: str = "cpu") -> RowStore:
    """Check ``out`` against the sweep (module docstring) and load what ``--resume`` keeps; ``device`` (the
    resolved one of the cnn pipelines) is part of the sweep's fingerprint when it is not the CPU."""
    from roadpred.bench.suite import check_out_dir

    check_out_dir(out)
    code = code_fingerprint()
    fp = hashlib.sha256((f"{sweep.fingerprint()}:{code}" + ("" if device == "cpu" else f":{device}")).encode()
                        ).hexdigest()
    meta, rows_path = out / "sweep.json", out / ROWS
    rows: list[dict[str, str]] = []
    if meta.exists() or rows_path.exists():
        try:
            stored = json.loads(meta.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            stored = None
        if not isinstance(stored, dict) or stored.get("fingerprint") is None:
            raise RoadpredError(f"--out {out}: holds a {ROWS} of no known sweep; choose another folder")
        if stored["fingerprint"] != fp and stored.get("code_fingerprint") not in (None, code):
            raise RoadpredError(f"--out {out}: holds results made by other roadpred code (code fingerprint "
                                f"{str(stored.get('code_fingerprint'))[:12]}, now {code[:12]}); they would be stale: "
                                "choose another folder")
        if stored["fingerprint"] != fp:
            raise RoadpredError(f"--out {out}: holds the results of another sweep ({stored.get('plan', {}).get('name')},"
                                " or this one with other settings, scene or models); choose another folder")
        if rows_path.exists():
            if not resume:
                raise RoadpredError(f"--out {out}: already holds results of this sweep; add --resume to continue")
            header, rows = read_rows(rows_path)
            if header != columns(sweep):
                raise RoadpredError(f"--out {out}/{ROWS}: unexpected columns; choose another folder")
            rows = verified_rows(out, rows)
            if retry_errors:
                rows = [r for r in rows if r["status"] != "error"]
    write_json_atomic(meta, {"fingerprint": fp, "code_fingerprint": code, "roadpred_version": __version__,
                             "plan": sweep.to_dict(),
                             "columns": columns(sweep), "tasks": len(tasks)})
    return RowStore(out, sweep, tasks, rows)


def preflight(sweep: Sweep, backend: str, address: str | None) -> None:
    """The cheap checks before any task: backend, address, model files, plugins (one line each)."""
    from roadpred.bench.plugins import load_method
    from roadpred.perception.modelfile import load_model

    check_backend(backend)
    if address is not None:
        if backend != "ray":
            raise RoadpredError(f"--address {address}: only --backend ray joins a cluster")
        check_address(address)
    for v, p in sweep.model_paths().items():
        try:
            load_model(p)
        except RoadpredError as exc:
            raise RoadpredError(f"{sweep.source}: pipeline {v!r}: {exc}") from None
    for v in sweep.pipelines:
        if v.kind == "python":
            load_method(v, sweep.source)


def run_sweep(sweep: Sweep, out: Path, *, backend: str = "processes", workers: int = 1, address: str | None = None,
              threads_per_worker: int = 1, max_tasks_per_worker: int = 1, resume: bool = False,
              retry_errors: bool = False, gl: str = "egl", log=None, cache: RecordingCache | None = None,
              device: str = "cpu") -> dict:
    """Run every unfinished task of ``sweep`` into ``out`` (module docstring); returns the timings document.

    Progress: a bar or periodic log lines per finished task (:class:`~roadpred.progress.Progress`), each
    task's outcome a DEBUG record (a failed one a WARNING). ``log``: also hand each task's line to this
    callable (e.g. ``print``), or None; ``cache``: the
    recording cache of rendered frames (:mod:`roadpred.bench.cache`), shared by every worker on this
    machine (a Ray worker elsewhere needs the folder at the same path, else it warns and renders);
    ``device``: where the cnn pipelines run (``auto``, ``cpu``, ``cuda``, ``cuda:N``; resolved here).
    """
    from roadpred.bench.runner import device_for

    out = Path(out)
    preflight(sweep, backend, address)
    device = device_for(sweep.pipelines, device)
    tasks = plan_tasks(sweep, gl, cache, device)
    store = open_store(out, sweep, tasks, resume, retry_errors, device)
    base = sweep.base_values()
    todo = [t for t in tasks if not store.finished(t)]
    count = [0]
    progress = Progress("sweep", len(todo), "task", logger=_log)

    def on_result(i: int, result) -> None:
        task = todo[i]
        store.add(task_rows(sweep, task, result, base))
        count[0] += 1
        failed = isinstance(result, TaskError)
        state = f"error {result.kind}: {result.message}" if failed else f"ok in {result[0]['wall_s']:.1f} s"
        line = f"[{count[0]}/{len(todo)}] {_overrides_text(task.overrides)} seed {task.seed}: {state}"
        _log.log(logging.WARNING if failed else logging.DEBUG, line)
        if log is not None:
            log(line + "\n")
        progress.update()

    t0 = time.perf_counter()
    with progress:
        results = run_tasks(run_task, todo, backend=backend, workers=workers, address=address,
                            threads_per_worker=threads_per_worker, max_tasks_per_worker=max_tasks_per_worker,
                            on_result=on_result)
    timings = {"backend": backend, "workers": workers, "threads_per_worker": threads_per_worker,
               "address": address, "tasks": len(tasks), "tasks_run": len(todo),
               "tasks_skipped": len(tasks) - len(todo),
               "tasks_failed": sum(isinstance(r, TaskError) for r in results),
               "wall_s": round(time.perf_counter() - t0, 3)}
    write_json_atomic(out / "timings.json", {"runs": [*previous_runs(out), timings]})
    return timings


def previous_runs(out: Path) -> list[dict]:
    """The runs ``DIR/timings.json`` already records (a resumed sweep adds its own)."""
    try:
        doc = json.loads((Path(out) / "timings.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    if isinstance(doc, dict) and isinstance(doc.get("runs"), list):
        return doc["runs"]
    return [doc] if isinstance(doc, dict) else []


# ------------------------------------------------------------------------------------------------ CLI
__all__ = ["ROWS", "TIMING_COLUMNS", "RowStore", "SweepTask", "columns", "plan_tasks",
           "read_rows", "run_sweep", "run_task", "scene_toml", "task_key", "task_rows"]
