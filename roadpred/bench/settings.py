"""What suite and sweep files share: the field types of their run settings and the dotted scene keys.

Pydantic field types (used in :mod:`roadpred.bench.suite` and :mod:`roadpred.bench.sweepfile`), each with
a one-line message for a bad value (:func:`roadpred.config.format_errors` adds the file and the key):

* :data:`BenchVariants`: a non-empty list of variants, each once, parsed into
  :class:`~roadpred.bench.variant.Variant` values as the file is read (a bare ``cnn`` needs a model here);
* :data:`Frames`: camera frames per sequence, an integer >= 1 or ``"all"``;
* :data:`DistanceBins`: look-ahead bins ``[[lo, hi], ...]`` [m], ``0 <= lo < hi <= 100``;
* :data:`SceneKey`: a dotted scene key ``section.key`` that a suite entry's ``set`` or a sweep may name:
  any key of a section of :class:`~roadpred.scene.SceneConfig` but ``[scene]`` (seeds come from the
  suite or the sweep) and ``road.pieces``.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AfterValidator, Field, PlainValidator, ValidationError, WrapValidator

from roadpred.bench.variant import Variant
from roadpred.scene import SceneConfig

#: the look-ahead bins of a suite or sweep that names none [m]
DEFAULT_BINS_M = ((0.0, 30.0), (30.0, 60.0), (60.0, 100.0))
#: sections of a scene whose keys a suite entry's ``set`` or a sweep may name
SCENE_SECTIONS = tuple(k for k in SceneConfig.model_fields if k != "scene")


def _bench_variant(value: object) -> Variant:
    variant = Variant.parse(value)
    if variant.kind == "cnn" and variant.model is None:
        raise ValueError("'cnn' needs a model: cnn:<model file> or cnn:<topology>")
    return variant


def each_once(items: list) -> tuple:
    """``items`` as a tuple if none is listed twice, else ``ValueError`` naming the first repeated one."""
    seen = set()
    for item in items:
        if item in seen:
            raise ValueError(f"{getattr(item, 'name', item)!r} is listed twice")
        seen.add(item)
    return tuple(items)


#: one bench variant as written (the string), parsed into a :class:`~roadpred.bench.variant.Variant`
BenchVariant = Annotated[Variant, PlainValidator(_bench_variant, json_schema_input_type=str)]
#: the variants of a suite or sweep, in order, each once
BenchVariants = Annotated[list[BenchVariant], Field(min_length=1), AfterValidator(each_once)]


def _one_message(message: str):
    """A wrap validator that replaces every error of the wrapped type by one ``message``."""
    def check(value, handler):
        try:
            return handler(value)
        except ValidationError:
            raise ValueError(message) from None
    return check


def _increasing(pair: tuple[float, float]) -> tuple[float, float]:
    if not pair[0] < pair[1]:
        raise ValueError("lo < hi")
    return pair


_BIN_M = Annotated[float, Field(ge=0.0, le=100.0)]
#: look-ahead bins [m]: a non-empty list of [lo, hi] pairs, 0 <= lo < hi <= 100
DistanceBins = Annotated[
    tuple[Annotated[tuple[_BIN_M, _BIN_M], Field(strict=False), AfterValidator(_increasing)], ...],
    Field(strict=False, min_length=1),
    WrapValidator(_one_message("expected a list of [lo, hi] pairs [m], 0 <= lo < hi <= 100"))]
#: camera frames per sequence: an integer >= 1, or "all"
Frames = Annotated[Annotated[int, Field(ge=1)] | Literal["all"],
                   WrapValidator(_one_message('expected an integer >= 1, or "all"'))]


def scene_keys(section: str) -> tuple[str, ...]:
    """The keys of one scene section that a suite entry or a sweep may set (``road.pieces`` excluded)."""
    model = SceneConfig.model_fields[section].annotation
    return tuple(k for k in model.model_fields if not (section == "road" and k == "pieces"))


def check_scene_key(key: str) -> str:
    """``key`` if it is a dotted scene key (module docstring), else ``ValueError`` naming what is allowed."""
    if key.count(".") != 1:
        raise ValueError(f"{key!r} is not a scene key: expected 'section.key' such as 'weather.rain' "
                         f"(sections: {', '.join(SCENE_SECTIONS)})")
    section, name = key.split(".")
    if section not in SCENE_SECTIONS:
        raise ValueError(f"{key!r} is not a scene key: no section [{section}] (allowed sections: "
                         f"{', '.join(SCENE_SECTIONS)})")
    if name not in scene_keys(section):
        raise ValueError(f"{key!r} is not a scene key (allowed in [{section}]: {', '.join(scene_keys(section))})")
    return key


def is_int_key(key: str) -> bool:
    """The scene key ``section.key`` takes an integer."""
    section, name = key.split(".")
    return SceneConfig.model_fields[section].annotation.model_fields[name].annotation is int


#: a dotted scene key ``section.key`` (module docstring)
SceneKey = Annotated[str, AfterValidator(check_scene_key)]

