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

The file is validated by the pydantic models :class:`SweepFile` (:class:`SweepTable`,
:class:`VaryTable`; every key in ``docs/suites.md``, generated from them). Parameters are the dotted
scene keys ``section.key`` of :class:`roadpred.scene.SceneConfig` (:data:`roadpred.bench.settings.SceneKey`:
every section but ``[scene]``, whose seed comes from ``seeds``, and ``road.pieces``); an unknown one is
a one-line :class:`~roadpred.errors.ConfigError` naming the allowed keys. A value the scene refuses (out
of range) is *not* refused here: that task's rows carry the validation error and the rest run. Integer
keys get integer samples. Values, ranges and [set] values must be finite (no nan or inf); a sweep of
more than :data:`MAX_TASKS` tasks is refused, counted from the file before any value is drawn.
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
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, PlainValidator, field_validator, model_validator

from roadpred.bench.settings import (
    DEFAULT_BINS_M,
    BenchVariants,
    DistanceBins,
    Frames,
    SceneKey,
    each_once,
    is_int_key,
)
from roadpred.bench.variant import Variant, as_variant, model_path
from roadpred.config import Section, validate
from roadpred.errors import ConfigError
from roadpred.scene import read_toml, scene_from_dict
from roadpred.scene.base import PathName

COMBINE = ("each", "product")
#: ``varied`` of a product point: every parameter moves
ALL = "*"
#: most tasks one sweep may plan (points x seeds, x pipelines without share_simulation); counted
#: from the file before any value is drawn
MAX_TASKS = 10_000


def _scalar(value: object) -> bool | int | float | str:
    if isinstance(value, bool | int | str) or (isinstance(value, float) and math.isfinite(value)):
        return value
    raise ValueError("expected a finite number, string or boolean")


#: a value a scene key is set to: a finite number, a string or a boolean
Scalar = Annotated[bool | int | float | str, PlainValidator(_scalar, json_schema_input_type=bool | int | float | str)]


# ------------------------------------------------------------------------------------------ the file
class SweepTable(Section):
    """The sweep: its base scene, the pipelines run at every point, the seeds and the run settings."""

    #: names the sweep (sweep.json, the report)
    name: PathName
    #: the base scene file, relative to the sweep file
    base: Annotated[str, Field(min_length=1)]
    #: the bench variants run at every point, each once (as a suite's variants: no_optical_map,
    #: labels, lane_based, cnn:<model file or topology>, python:<package.module>:<Name>)
    pipelines: BenchVariants
    #: world and pipeline seed of each task, each once (default: the base scene's seed)
    seeds: list[Annotated[int, Field(ge=0)]] | None = Field(None, min_length=1)
    #: camera frames per task: an integer >= 1, or "all"
    frames: Frames = "all"
    #: look-ahead bins [[lo, hi], ...] the errors are averaged over [m], 0 <= lo < hi <= 100
    distance_bins_m: DistanceBins = DEFAULT_BINS_M
    #: road detection on every n-th frame (class-map pipelines)
    detect_every: Annotated[int, Field(ge=1)] = 1
    #: each: one parameter at a time, the others at the base scene's value; product: every combination
    combine: Literal[COMBINE] = "each"
    #: seed of the random samples (range with samples)
    sample_seed: Annotated[int, Field(ge=0)] = 0
    #: true: one task runs all pipelines over one rendered drive; false: one task per pipeline (the
    #: rows are the same)
    share_simulation: bool = True
    #: free text for the report
    description: str = ""

    @field_validator("seeds")
    @classmethod
    def _seeds_once(cls, seeds: list[int] | None) -> list[int] | None:
        return None if seeds is None else list(each_once(seeds))


class VaryTable(Section):
    """One varied parameter, by its dotted scene key: grid values, or a range with samples or steps.

    Exactly one of ``values`` or ``range``; a range with exactly one of ``samples`` (seeded uniform
    random values, sorted) or ``steps`` (evenly spaced)."""

    #: grid values: finite numbers, strings or booleans, each once
    values: list[Scalar] | None = None
    #: [lo, hi], finite, lo < hi: where samples or steps lie
    range: list[float] | None = None
    #: that many seeded uniform random values in the range, sorted (integers for integer keys)
    samples: int | None = Field(None, ge=1)
    #: that many evenly spaced values lo..hi
    steps: int | None = Field(None, ge=2)

    @field_validator("values")
    @classmethod
    def _check_values(cls, values: list | None) -> list | None:
        if values is not None and not values:
            raise ValueError("empty; give at least one value")
        if values is not None and len(set(map(repr, values))) != len(values):
            raise ValueError("a value is listed twice")
        return values

    @field_validator("range")
    @classmethod
    def _check_range(cls, pair: list | None) -> list | None:
        if pair is None:
            return None
        if len(pair) != 2:
            raise ValueError("expected [lo, hi], two numbers")
        if not all(math.isfinite(v) for v in pair):
            raise ValueError("expected finite numbers (no nan or inf)")
        if not pair[0] < pair[1]:
            raise ValueError("empty range; expected lo < hi")
        return pair

    @model_validator(mode="after")
    def _one_kind(self) -> VaryTable:
        if self.values is not None and (self.range, self.samples, self.steps) != (None, None, None):
            raise ValueError("give either values or range (with samples or steps), not both")
        if self.values is None and self.range is None:
            raise ValueError("expected values = [...] or range = [lo, hi] with samples = N or steps = N")
        if self.range is not None and (self.samples is None) == (self.steps is None):
            raise ValueError("a range needs exactly one of samples = N (seeded random) or steps = N (even)")
        return self

    @property
    def count(self) -> int:
        """How many values the table asks for, known without drawing them."""
        return len(self.values) if self.values is not None else self.samples or self.steps


class SweepFile(Section):
    """A sweep file has one ``[sweep]`` table, an optional ``[set]`` and one ``[vary."key"]`` per parameter."""

    #: the base scene, the pipelines, the seeds and the run settings
    sweep: SweepTable
    #: fixed overrides of the base scene for every task: dotted scene keys, finite values (not also varied)
    set: dict[SceneKey, Scalar] = Field(default_factory=dict)
    #: the varied parameters by dotted scene key, in order (at least one)
    vary: Annotated[dict[SceneKey, VaryTable], Field(min_length=1)]

    @model_validator(mode="after")
    def _set_or_vary(self) -> SweepFile:
        both = sorted(self.set.keys() & self.vary.keys())
        if both:
            raise ValueError(f"{both[0]!r} is both in [set] and in [vary]")
        return self


#: the sweep file's tables (docs/suites.md)
SWEEP_SECTIONS = (("sweep file", SweepFile), ("sweep", SweepTable), ("vary", VaryTable))


def check_task_count(counts: list[int], combine: str, n_seeds: int, n_pipelines: int, share: bool,
                     source: Path) -> int:
    """The sweep's task count from the value count of each parameter; a one-line ConfigError past MAX_TASKS."""
    points = sum(counts) if combine == "each" else math.prod(counts)
    tasks = points * n_seeds * (1 if share else n_pipelines)
    if tasks > MAX_TASKS:
        how = " + ".join(map(str, counts)) if combine == "each" else " x ".join(map(str, counts))
        per = f" x {n_seeds} seeds" + ("" if share else f" x {n_pipelines} pipelines")
        raise ConfigError(f"{source}: the sweep plans {tasks:,} tasks (({how}) points{per}); allowed: at most "
                          f"{MAX_TASKS:,} (fewer values, samples, steps or seeds)")
    return tasks


# ------------------------------------------------------------------------------------- the value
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
    pipelines: tuple[Variant, ...]
    seeds: tuple[int, ...]
    frames: int | None = None
    distance_bins_m: tuple[tuple[float, float], ...] = DEFAULT_BINS_M
    detect_every: int = 1
    combine: str = "each"
    sample_seed: int = 0
    share_simulation: bool = True
    fixed: tuple[tuple[str, Any], ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "pipelines", tuple(as_variant(v) for v in self.pipelines))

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
        """``{cnn pipeline's name: absolute model file}`` (resolved against the current folder, like ``bench``)."""
        return {v.name: str(model_path(v).resolve()) for v in self.pipelines if v.kind == "cnn"}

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
                "pipelines": [v.name for v in self.pipelines], "seeds": list(self.seeds),
                "frames": "all" if self.frames is None else self.frames,
                "distance_bins_m": [list(b) for b in self.distance_bins_m], "detect_every": self.detect_every,
                "combine": self.combine, "sample_seed": self.sample_seed,
                "share_simulation": self.share_simulation, "set": dict(self.fixed),
                "vary": {p.key: list(p.values) for p in self.parameters}, "description": self.description}


def _parameter(key: str, spec: VaryTable, rng: np.random.Generator, source: Path) -> Parameter:
    """The values of one validated [vary] table: as listed, or drawn / spaced in its range."""
    if spec.values is not None:
        return Parameter(key, tuple(spec.values))
    lo, hi = spec.range
    as_int = is_int_key(key)
    if spec.samples is not None:
        if as_int and math.ceil(lo) > math.floor(hi):
            raise ConfigError(f"{source}: vary.\"{key}\".range = {spec.range!r}: holds no integer to sample "
                              f"({key} takes integers)")
        n = spec.samples
        raw = np.sort(rng.integers(int(np.ceil(lo)), int(np.floor(hi)) + 1, n) if as_int else rng.uniform(lo, hi, n))
    else:
        raw = np.linspace(lo, hi, spec.steps)
    values = tuple(int(round(v)) for v in raw) if as_int else tuple(round(float(v), 6) for v in raw)
    return Parameter(key, tuple(dict.fromkeys(values)))  # duplicates (integer rounding) once


def _base(file: SweepFile, source: Path) -> tuple[Path, dict, int]:
    """The base scene file (relative to the sweep file), its data as read and its seed; a missing file,
    a training mix or an invalid scene stops here, before any task."""
    base_path = (source.parent / file.sweep.base).resolve()
    where = f"{source}: sweep.base = {file.sweep.base!r}"
    if not base_path.is_file():
        raise ConfigError(f"{where}: no such file ({base_path})")
    base_data = read_toml(base_path, kind="scene file")
    if "mix" in base_data:
        raise ConfigError(f"{where}: a training mix; a scene file is needed")
    return base_path, base_data, scene_from_dict(base_data, source=str(base_path)).seed


def sweep_from_dict(data: dict, source: Path) -> Sweep:
    """Validate plain data read from ``source`` (module docstring); the base resolves against its folder."""
    source = Path(source)
    file = validate(SweepFile, data, str(source))
    head = file.sweep
    base_path, base_data, base_seed = _base(file, source)
    seeds = tuple(head.seeds) if head.seeds is not None else (base_seed,)
    check_task_count([spec.count for spec in file.vary.values()], head.combine, len(seeds), len(head.pipelines),
                     head.share_simulation, source)  # before any value is drawn
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(head.sample_seed).spawn(len(file.vary))]
    params = tuple(_parameter(k, spec, r, source) for (k, spec), r in zip(file.vary.items(), rngs, strict=True))
    return Sweep(name=head.name, source=source, base_path=base_path, base_data=base_data, parameters=params,
                 pipelines=tuple(head.pipelines), seeds=seeds, frames=None if head.frames == "all" else head.frames,
                 distance_bins_m=head.distance_bins_m, detect_every=head.detect_every, combine=head.combine,
                 sample_seed=head.sample_seed, share_simulation=head.share_simulation, fixed=tuple(file.set.items()),
                 description=head.description)


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file (module docstring)."""
    path = Path(path)
    return sweep_from_dict(read_toml(path, kind="sweep file"), path)
