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

Variants (:data:`BUILTIN_VARIANTS`): ``no_optical_map`` (alias ``none``), ``labels``, ``lane_based``,
``cnn:<model file>`` (relative to the current directory, like ``--model``) or ``cnn:<topology>`` (the
file ``models/<topology>.pt``), ``python:package.module:Name`` (your own method:
:mod:`roadpred.bench.plugins`).

:func:`load_suite` refuses unknown keys (naming the key and the file), a missing scene file, an invalid
scene, an unknown variant, duplicate sequence keys. :func:`preflight` then checks what costs little but
would otherwise fail late: every ``cnn`` model file loads as a roadpred model, the output folder is
writable. Both raise :class:`~roadpred.errors.ConfigError` / :class:`~roadpred.errors.RoadpredError`
with one line.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from roadpred.bench.plugins import check_spec, is_plugin, load_method
from roadpred.errors import PATH_NAME_PATTERN, PATH_NAME_RULE, ConfigError, RoadpredError
from roadpred.io import unwritable_reason
from roadpred.pipeline import CNN_INFERENCE, parse_variant
from roadpred.resources import shipped_fallback
from roadpred.scene import read_toml

BUILTIN_VARIANTS = ("no_optical_map", "labels", "lane_based", "cnn:<model file or topology>",
                    "python:<package.module>:<Name>")
SUITE_KEYS = ("name", "seed", "variants", "frames", "distance_bins_m", "detect_every", "resolution", "cnn_inference")
SCENE_KEYS = ("path", "sequence", "seed", "set")
TOP_KEYS = ("suite", "scene")
_TOPOLOGY = re.compile(r"^topo-\d+-\d+-\d+$")
#: names that become file or folder names (suite name -> reports/<name>, sequence key -> sequences/<key>.json):
#: the rule of :func:`roadpred.errors.check_path_name` (no ``.``, ``..``, separators or leading dot/dash)
_KEY = re.compile(f"^{PATH_NAME_PATTERN}$")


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
        from roadpred.scene import load_scene, read_toml, scene_from_dict

        if not self.overrides:
            return load_scene(self.path)
        data = read_toml(self.path)
        for key, value in self.overrides:
            section, name = key.split(".")
            data.setdefault(section, {})[name] = value
        return scene_from_dict(data, source=f"{self.path} (with {', '.join(k for k, _ in self.overrides)} set)")


@dataclass(frozen=True)
class Suite:
    """A validated suite (module docstring). ``frames`` is None for "all"."""

    name: str
    source: Path
    scenes: tuple[SceneEntry, ...]
    variants: tuple[str, ...]
    seed: int = 0
    frames: int | None = None
    distance_bins_m: tuple[tuple[float, float], ...] = ((0.0, 30.0), (30.0, 60.0), (60.0, 100.0))
    detect_every: int = 1
    resolution: str = ""
    cnn_inference: str = "dense"

    @property
    def needs_images(self) -> bool:
        """Some variant reads the NIR image (``lane_based``, ``cnn``)."""
        return any(variant_base(v) in ("lane_based", "cnn") for v in self.variants)

    @property
    def needs_labels(self) -> bool:
        """Some variant reads the exact label image (``labels``)."""
        return any(variant_base(v) == "labels" for v in self.variants)

    def to_dict(self) -> dict:
        """JSON-ready config (paths as written relative to the suite folder when possible)."""
        def rel(p: Path) -> str:
            try:
                return os.path.relpath(p, self.source.parent)
            except ValueError:
                return str(p)
        return {"name": self.name, "source": str(self.source), "seed": self.seed, "variants": list(self.variants),
                "frames": "all" if self.frames is None else self.frames,
                "distance_bins_m": [list(b) for b in self.distance_bins_m], "detect_every": self.detect_every,
                "resolution": self.resolution, "cnn_inference": self.cnn_inference,
                "scenes": [{"path": rel(s.path), "sequence": s.key, "seed": s.seed}
                           | ({"set": dict(s.overrides)} if s.overrides else {}) for s in self.scenes]}


# ------------------------------------------------------------------------------------------ checks
def variant_base(variant: str) -> str:
    """``"python"`` for a plugin, else the pipeline variant (``"none"``, ``"labels"``, ``"cnn"``, ...)."""
    return "python" if is_plugin(variant) else parse_variant(variant)[0]


def _unknown(table: dict, allowed: tuple[str, ...], where: str, source: Path) -> None:
    for key in table:
        if key not in allowed:
            raise ConfigError(f"{source}: unknown key '{where}{key}' (allowed here: {', '.join(allowed)})")


def _int(value: object, key: str, source: Path, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{source}: {key} = {value!r}: expected an integer >= {low}")
    return value


def check_variant(name: object, source: Path | str = "<suite>") -> str:
    """Validate one variant name; returns it unchanged. Raises ConfigError naming the allowed ones."""
    if not isinstance(name, str):
        raise ConfigError(f"{source}: variant {name!r} is not a string")
    if is_plugin(name):
        check_spec(name, source)
        return name
    try:
        parse_variant(name)
    except ValueError:
        raise ConfigError(f"{source}: unknown variant {name!r}; allowed: {', '.join(BUILTIN_VARIANTS)}") from None
    if name == "cnn":
        raise ConfigError(f"{source}: variant 'cnn' needs a model: cnn:<model file> or cnn:<topology>")
    return name


def _bins(value: object, source: Path) -> tuple[tuple[float, float], ...]:
    msg = f"{source}: distance_bins_m = {value!r}: expected a list of [lo, hi] pairs [m], 0 <= lo < hi <= 100"
    if not isinstance(value, list) or not value:
        raise ConfigError(msg)
    out = []
    for pair in value:
        if (not isinstance(pair, list) or len(pair) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in pair)):
            raise ConfigError(msg)
        lo, hi = float(pair[0]), float(pair[1])
        if not 0.0 <= lo < hi <= 100.0:
            raise ConfigError(msg)
        out.append((lo, hi))
    return tuple(out)


def suite_from_dict(data: dict, source: Path) -> Suite:
    """Validate plain data read from ``source`` (module docstring); scene paths resolve against its folder."""

    source = Path(source)
    _unknown(data, TOP_KEYS, "", source)
    head = data.get("suite")
    if not isinstance(head, dict):
        raise ConfigError(f"{source}: missing table [suite] (keys: {', '.join(SUITE_KEYS)})")
    _unknown(head, SUITE_KEYS, "suite.", source)
    name = head.get("name")
    if not isinstance(name, str) or not _KEY.match(name):
        raise ConfigError(f"{source}: suite.name = {name!r}: not usable as a folder name; allowed: {PATH_NAME_RULE}")
    variants = head.get("variants")
    if not isinstance(variants, list) or not variants:
        raise ConfigError(f"{source}: suite.variants: expected a non-empty list of {', '.join(BUILTIN_VARIANTS)}")
    variants = tuple(check_variant(v, source) for v in variants)
    if len(set(variants)) != len(variants):
        raise ConfigError(f"{source}: suite.variants lists a variant twice: {list(variants)}")
    frames = head.get("frames", "all")
    frames = None if frames == "all" else _int(frames, "suite.frames", source, 1)
    resolution = head.get("resolution", "")
    if not isinstance(resolution, str):
        raise ConfigError(f"{source}: suite.resolution = {resolution!r}: expected a string")
    cnn_inference = head.get("cnn_inference", "dense")
    if cnn_inference not in CNN_INFERENCE:
        raise ConfigError(f"{source}: suite.cnn_inference = {cnn_inference!r}: expected one of "
                          f"{', '.join(CNN_INFERENCE)}")
    rows = data.get("scene")
    if not isinstance(rows, list) or not rows:
        raise ConfigError(f"{source}: expected at least one [[scene]] table with a path")
    scenes, keys = [], set()
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise ConfigError(f"{source}: scene[{i}] must be a table")
        _unknown(row, SCENE_KEYS, f"scene[{i}].", source)
        if not isinstance(row.get("path"), str):
            raise ConfigError(f"{source}: scene[{i}].path: missing (a scene file relative to the suite file)")
        path = (source.parent / row["path"]).resolve()
        if not path.is_file():
            raise ConfigError(f"{source}: scene[{i}].path = {row['path']!r}: no such file ({path})")
        overrides = _overrides(row.get("set", {}), f"scene[{i}].set", source)
        scene = SceneEntry(path=path, key="-", overrides=overrides).load()
        key = row.get("sequence", scene.name)
        if not isinstance(key, str) or not _KEY.match(key):
            raise ConfigError(f"{source}: scene[{i}].sequence = {key!r}: expected a short key such as 'A' "
                              f"({PATH_NAME_RULE})")
        if key in keys:
            raise ConfigError(f"{source}: scene[{i}]: sequence key {key!r} used twice")
        keys.add(key)
        seed = row.get("seed")
        seed = None if seed is None else _int(seed, f"scene[{i}].seed", source, 0)
        scenes.append(SceneEntry(path=path, key=key, seed=seed, overrides=overrides))
    return Suite(name=name, source=source, scenes=tuple(scenes), variants=variants,
                 seed=_int(head.get("seed", 0), "suite.seed", source, 0), frames=frames,
                 distance_bins_m=_bins(head.get("distance_bins_m", [[0, 30], [30, 60], [60, 100]]), source),
                 detect_every=_int(head.get("detect_every", 1), "suite.detect_every", source, 1),
                 resolution=resolution, cnn_inference=cnn_inference)


def _overrides(table: object, where: str, source: Path) -> tuple[tuple[str, object], ...]:
    """A ``set`` table as sorted ``(dotted key, value)`` pairs; keys must name a scene section's key."""
    from roadpred.scene import SceneConfig

    if not isinstance(table, dict):
        raise ConfigError(f"{source}: {where} must be a table of dotted scene keys, e.g. {{ \"driver.enabled\" = false }}")
    sections = [k for k in SceneConfig.model_fields if k != "scene"]
    out = []
    for key, value in table.items():
        section, _, name = str(key).partition(".")
        fields = getattr(SceneConfig.model_fields.get(section).annotation, "model_fields", {}) \
            if section in sections else {}
        if name not in fields or (section == "road" and name == "pieces"):
            raise ConfigError(f"{source}: {where}: {key!r} is not a scene key; expected 'section.key' with a "
                              f"section of {', '.join(sections)}")
        out.append((str(key), value))
    return tuple(sorted(out))


def load_suite(path: str | Path) -> Suite:
    """Read and validate a suite file (module docstring)."""
    path = Path(path)
    return suite_from_dict(read_toml(path, kind="suite file"), path)


# --------------------------------------------------------------------------------------- preflight
def model_path(variant: str, model_override: Path | None = None, models_dir: Path = Path("models")) -> Path:
    """The model file of a ``cnn:`` variant: the override, ``models/<topology>.pt``, or the named file
    (relative to the working folder, else the shipped file of that path: ``models/default.pt``)."""
    _, arg = parse_variant(variant)
    if model_override is not None:
        return Path(model_override)
    return models_dir / f"{arg}.pt" if _TOPOLOGY.match(arg or "") else shipped_fallback(arg)


def load_models(suite: Suite, model_override: Path | None = None) -> dict:
    """``{variant: RoadModel}`` for every ``cnn:`` variant; a missing or wrong file raises one line."""
    cnn = [v for v in suite.variants if variant_base(v) == "cnn"]
    if not cnn:
        return {}
    from roadpred.perception.modelfile import load_model

    out = {}
    for v in cnn:
        arg = parse_variant(v)[1]
        path = model_path(v, model_override)
        topology = arg if _TOPOLOGY.match(arg or "") and model_override is None else None
        try:
            out[v] = load_model(path, topology=topology)
        except RoadpredError as exc:
            raise RoadpredError(f"{suite.source}: variant {v!r}: {exc}") from None
    return out


def load_methods(suite: Suite) -> dict:
    """``{variant: method}`` for every ``python:`` variant (:func:`roadpred.bench.plugins.load_method`)."""
    return {v: load_method(v, suite.source) for v in suite.variants if is_plugin(v)}


def check_out_dir(out: Path) -> Path:
    """Create ``out`` if needed and make sure a file can be written in it (one-line error otherwise)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RoadpredError(f"--out {out}: exists and is not a folder")
    reason = unwritable_reason(out)
    if reason is not None:
        raise RoadpredError(f"--out {out}: not writable ({reason})")
    return out


def preflight(suite: Suite, out: Path, model_override: Path | None = None) -> dict:
    """All cheap checks before a run: the output folder, then the models; returns :func:`load_models`."""
    check_out_dir(out)
    return load_models(suite, model_override)
