"""Benchmark suites: which scenes, which pipeline variants, how many frames (a frozen, validated config).

A suite file is TOML::

    [suite]
    name = "tiny"                     # required; names the run in results.json and the report
    seed = 0                          # pipeline seed (particle filter, lane RANSAC), >= 0; default 0
    variants = ["no_optical_map", "labels", "lane_based", "cnn:models/default.pt"]
    frames = "all"                    # camera frames per sequence: an integer >= 1, or "all" (default)
    distance_bins_m = [[0, 30], [30, 60], [60, 100]]   # look-ahead bins [m], increasing, within 0..100
    detect_every = 1                  # road detection on every n-th frame (class-map variants), >= 1
    resolution = "640x480 camera"     # free text: the resolution the run was made at (shown in the report)
    cnn_inference = "dense"           # cnn variants: "dense" (default; lower pyramid levels upscaled
                                      # linearly), "dense-nearest" (exactly the patch-wise network) or
                                      # "strided" (the fast approximate mode)

    [[scene]]
    path = "scenes/tiny_A.toml"       # relative to the suite file
    sequence = "A"                    # optional key in results.json (A..E for the paper's sequences;
                                      # default: the scene's name); unique within the suite
    seed = 7                          # optional: world seed override (default: the scene's own)
    set = { "driver.enabled" = false } # optional: scene keys (dotted, as in sweeps) set for this entry;
                                      # e.g. one error source off (bench/error_budget.toml)

Variants (:mod:`roadpred.bench.variant`, parsed once as the file is read): ``no_optical_map`` (alias
``none``), ``labels``, ``lane_based``, ``cnn:<model file>`` (relative to the current directory, like
``--model``) or ``cnn:<topology>`` (the file ``models/<topology>.pt``), ``python:package.module:Name``
(your own method: :mod:`roadpred.bench.plugins`).

The file is validated by the pydantic models :class:`SuiteFile` (:class:`SuiteTable`,
:class:`SceneTable`; every key in ``docs/suites.md``, generated from them): :func:`load_suite` refuses
unknown keys, wrong types, values out of range, an unknown variant, then a missing scene file, an
invalid scene, duplicate sequence keys, each as one line naming the file and the key.
:func:`preflight` then checks what costs little but would otherwise fail late: every ``cnn`` model
file loads as a roadpred model, the output folder is writable. Both raise
:class:`~roadpred.errors.ConfigError` / :class:`~roadpred.errors.RoadpredError` with one line.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field

from roadpred.bench.plugins import load_method
from roadpred.bench.settings import DEFAULT_BINS_M, BenchVariants, DistanceBins, Frames, SceneKey
from roadpred.bench.variant import Variant, as_variant, model_path
from roadpred.config import Section, validate
from roadpred.errors import PATH_NAME_PATTERN, ConfigError, RoadpredError
from roadpred.io import unwritable_reason
from roadpred.pipeline import CNN_INFERENCE
from roadpred.scene import load_scene, read_toml, scene_from_dict
from roadpred.scene.base import PathName


# ------------------------------------------------------------------------------------------ the file
class SuiteTable(Section):
    """The run: its name, the variants it runs over every scene, and their settings."""

    #: names the run: results.json, the report folder (reports/<name>)
    name: PathName
    #: pipeline seed (particle filter, lane RANSAC); the worlds use their scene's seed
    seed: Annotated[int, Field(ge=0)] = 0
    #: the variants run over every scene, each once: no_optical_map (alias none), labels, lane_based,
    #: cnn:<model file> (relative to the current folder) or cnn:<topology> (models/<topology>.pt),
    #: python:<package.module>:<Name> (your own method)
    variants: BenchVariants
    #: camera frames per sequence: an integer >= 1, or "all"
    frames: Frames = "all"
    #: look-ahead bins [[lo, hi], ...] the errors are averaged over [m], 0 <= lo < hi <= 100
    distance_bins_m: DistanceBins = DEFAULT_BINS_M
    #: road detection on every n-th frame (class-map variants; lane_based detects on every frame)
    detect_every: Annotated[int, Field(ge=1)] = 1
    #: free text shown in the report: the resolution the run was made at
    resolution: str = ""
    #: cnn variants: dense (lower pyramid levels upscaled linearly), dense-nearest (exactly the
    #: patch-wise network) or strided (the fast approximate mode)
    cnn_inference: Literal[CNN_INFERENCE] = "dense"


class SceneTable(Section):
    """One sequence of the suite: a scene file, its key in the results, optional seed and overrides."""

    #: scene file, relative to the suite file
    path: Annotated[str, Field(min_length=1)]
    #: the sequence's key in results.json (A..E for the paper's sequences), unique within the suite;
    #: default: the scene's name
    sequence: str | None = Field(None, min_length=1, max_length=100, pattern=rf"^{PATH_NAME_PATTERN}$")
    #: world seed override (default: the scene's own)
    seed: int | None = Field(None, ge=0)
    #: scene keys ("section.key", as in sweeps) set for this entry over the scene file, e.g.
    #: { "driver.enabled" = false } (one error source off: bench/error_budget.toml)
    set: dict[SceneKey, Any] = Field(default_factory=dict)


class SuiteFile(Section):
    """A suite file has one ``[suite]`` table and one ``[[scene]]`` table per sequence."""

    #: the run's name, variants and settings
    suite: SuiteTable
    #: the sequences, in order (at least one)
    scene: Annotated[list[SceneTable], Field(min_length=1)]


#: the suite file's tables (docs/suites.md)
SUITE_SECTIONS = (("suite file", SuiteFile), ("suite", SuiteTable), ("scene", SceneTable))


# ------------------------------------------------------------------------------------- the value
@dataclass(frozen=True)
class SceneEntry:
    """One sequence of a suite.

    Attributes
    ----------
    path : Path
        Scene file (resolved against the suite file's folder).
    key : str
        Its key in ``results.json`` (``sequence`` if given, else the scene's name).
    seed : int or None
        World seed override.
    overrides : tuple of (dotted scene key, value)
        Scene keys set for this entry (the suite file's ``set`` table), applied over the scene file.
    """

    path: Path
    key: str
    seed: int | None = None
    overrides: tuple[tuple[str, object], ...] = ()

    def load(self):
        """The entry's :class:`~roadpred.scene.SceneConfig`: the scene file with the overrides applied."""
        if not self.overrides:
            return load_scene(self.path)
        data = read_toml(self.path)
        for key, value in self.overrides:
            section, name = key.split(".")
            data.setdefault(section, {})[name] = value
        return scene_from_dict(data, source=f"{self.path} (with {', '.join(k for k, _ in self.overrides)} set)")


@dataclass(frozen=True)
class Suite:
    """A validated suite (module docstring). ``frames`` is None for "all"; ``variants`` are
    :class:`~roadpred.bench.variant.Variant` values (strings are parsed when the suite is built)."""

    name: str
    source: Path
    scenes: tuple[SceneEntry, ...]
    variants: tuple[Variant, ...]
    seed: int = 0
    frames: int | None = None
    distance_bins_m: tuple[tuple[float, float], ...] = DEFAULT_BINS_M
    detect_every: int = 1
    resolution: str = ""
    cnn_inference: str = "dense"

    def __post_init__(self) -> None:
        object.__setattr__(self, "variants", tuple(as_variant(v) for v in self.variants))

    @property
    def needs_images(self) -> bool:
        """Some variant reads the NIR image (``lane_based``, ``cnn``)."""
        return any(v.reads_images for v in self.variants)

    @property
    def needs_labels(self) -> bool:
        """Some variant reads the exact label image (``labels``)."""
        return any(v.kind == "labels" for v in self.variants)

    def to_dict(self) -> dict:
        """JSON-ready config (paths as written relative to the suite folder when possible)."""
        def rel(p: Path) -> str:
            try:
                return os.path.relpath(p, self.source.parent)
            except ValueError:
                return str(p)
        return {"name": self.name, "source": str(self.source), "seed": self.seed,
                "variants": [v.name for v in self.variants],
                "frames": "all" if self.frames is None else self.frames,
                "distance_bins_m": [list(b) for b in self.distance_bins_m], "detect_every": self.detect_every,
                "resolution": self.resolution, "cnn_inference": self.cnn_inference,
                "scenes": [{"path": rel(s.path), "sequence": s.key, "seed": s.seed}
                           | ({"set": dict(s.overrides)} if s.overrides else {}) for s in self.scenes]}


def _entries(rows: list[SceneTable], source: Path) -> tuple[SceneEntry, ...]:
    """The suite's sequences: scene files found (relative to the suite file) and valid with their
    overrides, sequence keys unique."""
    out, keys = [], set()
    for i, row in enumerate(rows):
        path = (source.parent / row.path).resolve()
        if not path.is_file():
            raise ConfigError(f"{source}: scene.{i}.path = {row.path!r}: no such file ({path})")
        overrides = tuple(sorted(row.set.items()))
        try:
            scene = SceneEntry(path=path, key="-", overrides=overrides).load()  # an invalid scene stops here
        except ConfigError as exc:
            raise ConfigError(f"{source}: scene.{i}: {exc}") from None
        key = scene.name if row.sequence is None else row.sequence
        if key in keys:
            raise ConfigError(f"{source}: scene.{i}.sequence: the key {key!r} is used twice")
        keys.add(key)
        out.append(SceneEntry(path=path, key=key, seed=row.seed, overrides=overrides))
    return tuple(out)


def suite_from_dict(data: dict, source: Path) -> Suite:
    """Validate plain data read from ``source`` (module docstring); scene paths resolve against its folder."""
    source = Path(source)
    file = validate(SuiteFile, data, str(source))
    head = file.suite
    return Suite(name=head.name, source=source, scenes=_entries(file.scene, source), variants=tuple(head.variants),
                 seed=head.seed, frames=None if head.frames == "all" else head.frames,
                 distance_bins_m=head.distance_bins_m, detect_every=head.detect_every, resolution=head.resolution,
                 cnn_inference=head.cnn_inference)


def load_suite(path: str | Path) -> Suite:
    """Read and validate a suite file (module docstring)."""
    path = Path(path)
    return suite_from_dict(read_toml(path, kind="suite file"), path)


# --------------------------------------------------------------------------------------- preflight
def load_models(suite: Suite, model_override: Path | None = None, models_dir: Path = Path("models")) -> dict:
    """``{variant name: RoadModel}`` for every ``cnn`` variant (``cnn:<topology>`` from ``models_dir``); a
    missing or wrong file raises one line."""
    cnn = [v for v in suite.variants if v.kind == "cnn"]
    if not cnn:
        return {}
    from roadpred.perception.modelfile import load_model

    out = {}
    for v in cnn:
        topology = v.topology if model_override is None else None
        try:
            out[v.name] = load_model(model_path(v, model_override, models_dir), topology=topology)
        except RoadpredError as exc:
            raise RoadpredError(f"{suite.source}: variant {v.name!r}: {exc}") from None
    return out


def load_methods(suite: Suite) -> dict:
    """``{variant name: method}`` for every ``python`` variant (:func:`roadpred.bench.plugins.load_method`)."""
    return {v.name: load_method(v, suite.source) for v in suite.variants if v.kind == "python"}


def check_out_dir(out: Path) -> Path:
    """Create ``out`` if needed and make sure a file can be written in it (one-line error otherwise)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RoadpredError(f"--out {out}: exists and is not a folder")
    reason = unwritable_reason(out)
    if reason is not None:
        raise RoadpredError(f"--out {out}: not writable ({reason})")
    return out


def preflight(suite: Suite, out: Path, model_override: Path | None = None, models_dir: Path = Path("models")) -> dict:
    """All cheap checks before a run: the output folder, then the models; returns :func:`load_models`."""
    check_out_dir(out)
    return load_models(suite, model_override, models_dir)
