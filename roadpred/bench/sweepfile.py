"""Sweep files: a base scene, the parameters to vary, the pipelines and the seeds (a frozen, validated plan).

A sweep file is TOML::

    [sweep]
    name = "weather"                       # required; letters, digits, '_-.'
    base = "../../scenes/A_regular.toml"   # required; the base scene, relative to the sweep file
    pipelines = ["no_optical_map", "lane_based", "labels", "cnn:models/default.pt"]   # bench variants
    seeds = [1001, 1002]                   # world + pipeline seed of each task (default: the base's seed)
    frames = 150                           # camera frames per task, or "all" (default)
    distance_bins_m = [[0, 30], [30, 60], [60, 100]]
    detect_every = 1
    combine = "each"                       # "each": one parameter at a time, the others at the base
                                           # scene's value; "product": every combination
    sample_seed = 0                        # seed of the random samples (below)
    share_simulation = true                # one task runs all pipelines over one rendered drive
                                           # (false: one task per pipeline; the rows are the same)

    [set]                                  # optional: fixed overrides applied to every task
    "road.length_m" = 600.0

    [vary."weather.rain"]                  # a parameter by its dotted scene key
    values = [0.0, 0.25, 0.5, 0.75, 1.0]   # grid values ...
    [vary."gnss.drift_sigma_m"]
    range = [0.0, 10.0]                    # ... or a range [lo, hi] with lo < hi and
    samples = 5                            #     seeded uniform random samples (sorted), or
    # steps = 5                            #     evenly spaced values lo..hi (steps >= 2)

Parameters are the scene keys ``section.key`` of :class:`roadpred.scene.SceneConfig` (every section
but ``[scene]``, whose seed comes from ``seeds``, and ``road.pieces``); an unknown one is a one-line
:class:`~roadpred.errors.ConfigError` naming the allowed keys. A value the scene refuses (out of range)
is *not* refused here: that task's rows carry the validation error and the rest run. Integer keys get
integer samples. Values, ranges and [set] values must be finite (no nan or inf); a sweep of more than
:data:`MAX_TASKS` tasks is refused, counted from the file before any value is drawn.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from roadpred.bench.suite import _KEY, _bins, _int, _unknown, check_variant, model_path, variant_base
from roadpred.errors import ConfigError
from roadpred.scene import SceneConfig, read_toml, scene_from_dict

SWEEP_KEYS = ("name", "base", "pipelines", "seeds", "frames", "distance_bins_m", "detect_every", "combine",
              "sample_seed", "share_simulation", "description")
VARY_KEYS = ("values", "range", "samples", "steps")
TOP_KEYS = ("sweep", "set", "vary")
COMBINE = ("each", "product")
#: sections of a scene that can be swept (``[scene]`` is not: seeds come from ``seeds``)
SECTIONS = tuple(k for k in SceneConfig.model_fields if k != "scene")
#: ``varied`` of a product point: every parameter moves
ALL = "*"
#: most tasks one sweep may plan (points x seeds, x pipelines without share_simulation); counted
#: from the file before any value is drawn
MAX_TASKS = 10_000


def allowed_keys(section: str) -> tuple[str, ...]:
    """The sweepable keys of one scene section (``road.pieces`` excluded)."""
    model = SceneConfig.model_fields[section].annotation
    return tuple(k for k in model.model_fields if not (section == "road" and k == "pieces"))


def check_key(key: object, source: Path | str) -> str:
    """A dotted scene key ``section.key`` unchanged, else a one-line ConfigError naming what is allowed."""
    if not isinstance(key, str) or key.count(".") != 1:
        raise ConfigError(f"{source}: parameter {key!r}: expected a dotted scene key such as 'weather.rain' "
                          f"(sections: {', '.join(SECTIONS)})")
    section, name = key.split(".")
    if section not in SECTIONS:
        raise ConfigError(f"{source}: unknown parameter {key!r}: no section [{section}] (allowed sections: "
                          f"{', '.join(SECTIONS)})")
    if name not in allowed_keys(section):
        raise ConfigError(f"{source}: unknown parameter {key!r} (allowed in [{section}]: "
                          f"{', '.join(allowed_keys(section))})")
    return key


def _is_int_key(key: str) -> bool:
    section, name = key.split(".")
    return SceneConfig.model_fields[section].annotation.model_fields[name].annotation is int


def _scalar(v: object) -> bool:
    return isinstance(v, bool | int | float | str)


def _number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _not_finite(v: object) -> bool:
    return isinstance(v, float) and not math.isfinite(v)


def _declared_count(spec: object) -> int:
    """How many values a [vary] table asks for, read without drawing them (1 where the table is
    malformed: :func:`_parameter` then refuses it with its own message)."""
    if not isinstance(spec, dict):
        return 1
    if isinstance(spec.get("values"), list):
        return max(1, len(spec["values"]))
    n = spec.get("samples", spec.get("steps"))
    return n if isinstance(n, int) and not isinstance(n, bool) and n >= 1 else 1


def check_task_count(vary: dict, combine: str, n_seeds: int, n_pipelines: int, share: bool, source: Path) -> int:
    """The sweep's task count from its declared value counts; a one-line ConfigError past MAX_TASKS."""
    counts = [_declared_count(spec) for spec in vary.values()]
    points = sum(counts) if combine == "each" else math.prod(counts)
    tasks = points * n_seeds * (1 if share else n_pipelines)
    if tasks > MAX_TASKS:
        how = " + ".join(map(str, counts)) if combine == "each" else " x ".join(map(str, counts))
        per = f" x {n_seeds} seeds" + ("" if share else f" x {n_pipelines} pipelines")
        raise ConfigError(f"{source}: the sweep plans {tasks:,} tasks (({how}) points{per}); allowed: at most "
                          f"{MAX_TASKS:,} (fewer values, samples, steps or seeds)")
    return tasks


@dataclass(frozen=True)
class Parameter:
    """One varied scene key and its resolved values (grid, evenly spaced, or sorted random samples)."""

    key: str
    values: tuple


@dataclass(frozen=True)
class Point:
    """One point of the sweep: which parameter it varies (:data:`ALL` for a product point) and the
    overrides ``((key, value), ...)`` it applies to the base scene."""

    index: int
    varied: str
    overrides: tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Sweep:
    """A validated sweep (module docstring)."""

    name: str
    source: Path
    base_path: Path
    base_data: dict  # the base scene file as read (plain TOML data)
    parameters: tuple[Parameter, ...]
    pipelines: tuple[str, ...]
    seeds: tuple[int, ...]
    frames: int | None = None
    distance_bins_m: tuple[tuple[float, float], ...] = ((0.0, 30.0), (30.0, 60.0), (60.0, 100.0))
    detect_every: int = 1
    combine: str = "each"
    sample_seed: int = 0
    share_simulation: bool = True
    fixed: tuple[tuple[str, Any], ...] = ()
    description: str = ""

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.parameters)

    def points(self) -> list[Point]:
        """Every point, in file order (``each``: parameter by parameter; ``product``: row-major)."""
        if self.combine == "each":
            pts = [(p.key, ((p.key, v),)) for p in self.parameters for v in p.values]
        else:
            pts = [(ALL, tuple(zip(self.keys, combo, strict=True)))
                   for combo in itertools.product(*(p.values for p in self.parameters))]
        return [Point(i, varied, ov) for i, (varied, ov) in enumerate(pts)]

    def scene_data(self, overrides: tuple[tuple[str, Any], ...], seed: int) -> dict:
        """The base scene's data with :attr:`fixed`, then ``overrides`` applied and the seed set (not
        validated: a task validates it, so a bad value becomes that task's error)."""
        data = copy.deepcopy(self.base_data)
        for key, value in (*self.fixed, *overrides):
            section, name = key.split(".")
            data.setdefault(section, {})[name] = value
        data.setdefault("scene", {})["seed"] = int(seed)
        return data

    def base_values(self) -> dict[str, Any]:
        """The value of every varied key in the base scene (with :attr:`fixed`): the columns of the rows
        of parameters that a point leaves alone."""
        scene = scene_from_dict(self.scene_data((), self.seeds[0]), source=str(self.base_path))
        return {k: getattr(getattr(scene, k.split(".")[0]), k.split(".")[1]) for k in self.keys}

    def model_paths(self) -> dict[str, str]:
        """``{cnn pipeline: absolute model file}`` (resolved against the current folder, like ``bench``)."""
        return {v: str(model_path(v).resolve()) for v in self.pipelines if variant_base(v) == "cnn"}

    def fingerprint(self) -> str:
        """sha256 over what decides the rows: the plan, the base scene as resolved (its defaults included,
        so a changed default is another sweep), the model files' bytes."""
        models = {v: hashlib.sha256(Path(p).read_bytes()).hexdigest() if Path(p).is_file() else None
                  for v, p in self.model_paths().items()}
        plan = {k: v for k, v in self.to_dict().items() if k != "source"}  # resumable from another folder
        base = scene_from_dict(self.scene_data((), self.seeds[0]), source=str(self.base_path)).to_dict()
        return hashlib.sha256(json.dumps({"plan": plan, "base": base, "models": models},
                                         sort_keys=True, default=str).encode()).hexdigest()

    def to_dict(self) -> dict:
        """JSON-ready plan (what ``DIR/sweep.json`` records)."""
        return {"name": self.name, "source": str(self.source),
                "base": os.path.relpath(self.base_path, self.source.resolve().parent),
                "pipelines": list(self.pipelines), "seeds": list(self.seeds),
                "frames": "all" if self.frames is None else self.frames,
                "distance_bins_m": [list(b) for b in self.distance_bins_m], "detect_every": self.detect_every,
                "combine": self.combine, "sample_seed": self.sample_seed,
                "share_simulation": self.share_simulation, "set": dict(self.fixed),
                "vary": {p.key: list(p.values) for p in self.parameters}, "description": self.description}


def _parameter(key: str, spec: object, source: Path, rng: np.random.Generator) -> Parameter:
    where = f"{source}: vary.{key!r}"
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: expected a table with values = [...] or range = [lo, hi] and samples/steps")
    _unknown(spec, VARY_KEYS, f"vary.{key}.", source)
    if "values" in spec:
        if len(spec) != 1:
            raise ConfigError(f"{where}: give either values or range (with samples or steps), not both")
        values = spec["values"]
        if not isinstance(values, list) or not all(_scalar(v) for v in values):
            raise ConfigError(f"{where}: values = {values!r}: expected a list of numbers, strings or booleans")
        if not values:
            raise ConfigError(f"{where}: values = []: empty; give at least one value")
        if any(_not_finite(v) for v in values):
            raise ConfigError(f"{where}: values = {values!r}: nan and inf are not values; give finite numbers")
        if len(set(map(repr, values))) != len(values):
            raise ConfigError(f"{where}: values = {values!r}: a value is listed twice")
        return Parameter(key, tuple(values))
    rng_ = spec.get("range")
    if rng_ is None:
        raise ConfigError(f"{where}: expected values = [...] or range = [lo, hi] with samples = N or steps = N")
    if not isinstance(rng_, list) or len(rng_) != 2 or not all(_number(v) for v in rng_):
        raise ConfigError(f"{where}: range = {rng_!r}: expected [lo, hi], two numbers")
    lo, hi = float(rng_[0]), float(rng_[1])
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ConfigError(f"{where}: range = {rng_!r}: expected finite numbers (no nan or inf)")
    if not lo < hi:
        raise ConfigError(f"{where}: range = {rng_!r}: empty range; expected lo < hi")
    if ("samples" in spec) == ("steps" in spec):
        raise ConfigError(f"{where}: a range needs exactly one of samples = N (seeded random) or steps = N (even)")
    as_int = _is_int_key(key)
    if "samples" in spec:
        n = _int(spec["samples"], f"vary.{key}.samples", source, 1)
        raw = np.sort(rng.integers(int(np.ceil(lo)), int(np.floor(hi)) + 1, n) if as_int else rng.uniform(lo, hi, n))
    else:
        n = _int(spec["steps"], f"vary.{key}.steps", source, 2)
        raw = np.linspace(lo, hi, n)
    values = tuple(int(round(v)) for v in raw) if as_int else tuple(round(float(v), 6) for v in raw)
    if as_int and not values:
        raise ConfigError(f"{where}: range = {rng_!r}: holds no integer")
    return Parameter(key, tuple(dict.fromkeys(values)))  # duplicates (integer rounding) once


def sweep_from_dict(data: dict, source: Path) -> Sweep:
    """Validate plain data read from ``source`` (module docstring); the base resolves against its folder."""
    source = Path(source)
    _unknown(data, TOP_KEYS, "", source)
    head = data.get("sweep")
    if not isinstance(head, dict):
        raise ConfigError(f"{source}: missing table [sweep] (keys: {', '.join(SWEEP_KEYS)})")
    _unknown(head, SWEEP_KEYS, "sweep.", source)
    name = head.get("name")
    if not isinstance(name, str) or not _KEY.match(name):
        raise ConfigError(f"{source}: sweep.name = {name!r}: expected a name of letters, digits, '_', '-', '.'")
    if not isinstance(head.get("base"), str):
        raise ConfigError(f"{source}: sweep.base: missing (the base scene file, relative to the sweep file)")
    base_path = (source.parent / head["base"]).resolve()
    if not base_path.is_file():
        raise ConfigError(f"{source}: sweep.base = {head['base']!r}: no such file ({base_path})")
    base_data = read_toml(base_path, kind="scene file")
    if "mix" in base_data:
        raise ConfigError(f"{source}: sweep.base = {head['base']!r}: a training mix; a scene file is needed")
    base_scene = scene_from_dict(base_data, source=str(base_path))  # a bad base stops here, before any task
    pipelines = head.get("pipelines")
    if not isinstance(pipelines, list) or not pipelines:
        raise ConfigError(f"{source}: sweep.pipelines: expected a non-empty list of bench variants "
                          "(no_optical_map, labels, lane_based, cnn:<model file>, python:<module>:<Name>)")
    pipelines = tuple(check_variant(v, source) for v in pipelines)
    if len(set(pipelines)) != len(pipelines):
        raise ConfigError(f"{source}: sweep.pipelines lists a pipeline twice: {list(pipelines)}")
    seeds = head.get("seeds", [base_scene.seed])
    if not isinstance(seeds, list) or not seeds:
        raise ConfigError(f"{source}: sweep.seeds = {seeds!r}: expected a non-empty list of integers >= 0")
    seeds = tuple(_int(s, "sweep.seeds[]", source, 0) for s in seeds)
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"{source}: sweep.seeds lists a seed twice: {list(seeds)}")
    frames = head.get("frames", "all")
    frames = None if frames == "all" else _int(frames, "sweep.frames", source, 1)
    combine = head.get("combine", "each")
    if combine not in COMBINE:
        raise ConfigError(f"{source}: sweep.combine = {combine!r}: allowed: {', '.join(COMBINE)}")
    share = head.get("share_simulation", True)
    if not isinstance(share, bool):
        raise ConfigError(f"{source}: sweep.share_simulation = {share!r}: expected true or false")
    description = head.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{source}: sweep.description = {description!r}: expected a string")
    fixed_t = data.get("set", {})
    if not isinstance(fixed_t, dict):
        raise ConfigError(f"{source}: [set] must be a table of dotted scene keys, e.g. \"road.length_m\" = 600.0")
    fixed = tuple((check_key(k, source), v) for k, v in fixed_t.items())
    for k, v in fixed:
        if not _scalar(v) or _not_finite(v):
            raise ConfigError(f"{source}: set.{k!r} = {v!r}: expected a finite number, string or boolean")
    vary = data.get("vary")
    if not isinstance(vary, dict) or not vary:
        raise ConfigError(f"{source}: expected at least one [vary.\"section.key\"] table (e.g. [vary.\"weather.rain\"])")
    sample_seed = _int(head.get("sample_seed", 0), "sweep.sample_seed", source, 0)
    check_task_count(vary, combine, len(seeds), len(pipelines), share, source)  # before any value is drawn
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(sample_seed).spawn(len(vary))]
    params = tuple(_parameter(check_key(k, source), spec, source, r)
                   for (k, spec), r in zip(vary.items(), rngs, strict=True))
    dup = sorted({k for k, _ in fixed} & {p.key for p in params})
    if dup:
        raise ConfigError(f"{source}: {dup[0]!r} is both in [set] and in [vary]")
    return Sweep(name=name, source=source, base_path=base_path, base_data=base_data, parameters=params,
                 pipelines=pipelines, seeds=seeds, frames=frames,
                 distance_bins_m=_bins(head.get("distance_bins_m", [[0, 30], [30, 60], [60, 100]]), source),
                 detect_every=_int(head.get("detect_every", 1), "sweep.detect_every", source, 1),
                 combine=combine, sample_seed=sample_seed, share_simulation=share, fixed=fixed,
                 description=description)


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file (module docstring)."""
    path = Path(path)
    return sweep_from_dict(read_toml(path, kind="sweep file"), path)


__all__ = ["ALL", "COMBINE", "MAX_TASKS", "Parameter", "Point", "SECTIONS", "Sweep", "allowed_keys", "check_key", "check_task_count", "load_sweep",
           "sweep_from_dict"]
