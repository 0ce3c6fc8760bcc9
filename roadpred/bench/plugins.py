"""Your own road-course method in the bench: ``python:package.module:Name`` in a suite's variants.

The protocol (:class:`RoadCourseMethod`) is small: per sequence ``reset(info, lookahead_m)`` with the
once-per-sequence data (:class:`~roadpred.records.recording.SequenceInfo`: camera model, map database, radar
mounting, UTM origin, vehicle geometry) and the look-ahead distances (M,) [m] the bench scores at;
per camera frame ``step(frame)`` with the sensor data (:class:`~roadpred.records.recording.FrameInput`:
time, odometry, GPS fixes, radar scans, and the NIR image when ``needs_images`` is true) returning a
:class:`MethodCourse`: the ego-lane centre's lateral offset (M,) [m] in the ego frame (x forward,
y left) with validity, and ``failed`` when the method had nothing to say this frame. The bench never
hands a method the truth.

``Name`` is a class (built with no arguments, once per suite run) or a zero-argument factory. Scoring
is exactly the built-in variants': where the method's course is invalid the digital map's course
from the bench's own localization (the ``no_optical_map`` course) counts instead, failures give the
failure rate. The module must be importable (installed, or under the current directory, which
:func:`load_method` appends to the *end* of ``sys.path``, so a stray file there such as ``pyrender.py``
never shadows an installed package). A method that raises (at import, when built, in ``reset`` or
``step``) stops the run with one line naming the variant, the frame and the error.
``examples/yaw_rate_course.py`` is a worked example.
"""

from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from roadpred.bench.variant import Variant
from roadpred.errors import ConfigError, RoadpredError, one_line
from roadpred.records.recording import FrameInput, SequenceInfo


@dataclass(frozen=True, eq=False)
class MethodCourse:
    """One frame's output of a method.

    Attributes
    ----------
    lateral_m : (M,) float [m]   ego-lane centre offset at the look-ahead distances (left positive)
    valid : (M,) bool            where ``lateral_m`` holds an estimate
    failed : bool                the method gave no estimate this frame (counts in the failure rate)
    """

    lateral_m: np.ndarray
    valid: np.ndarray
    failed: bool = False


@runtime_checkable
class RoadCourseMethod(Protocol):
    """What a ``python:`` variant implements (module docstring). ``needs_images`` defaults to True."""

    def reset(self, info: SequenceInfo, lookahead_m: np.ndarray) -> None: ...

    def step(self, frame: FrameInput) -> MethodCourse: ...


def check_spec(spec: Variant | str, source: Path | str = "<suite>") -> tuple[str, str]:
    """``"python:pkg.mod:Name"`` -> ``("pkg.mod", "Name")``; anything else raises ConfigError."""
    return _plugin(spec, source).plugin


def _plugin(spec: Variant | str, source: Path | str) -> Variant:
    """A ``python`` variant: ``spec`` itself, or (a string, at the public edge) parsed."""
    try:
        variant = spec if isinstance(spec, Variant) else Variant.parse(spec)
    except ValueError:
        variant = None
    if variant is None or variant.kind != "python":
        raise ConfigError(f"{source}: variant {str(spec)!r}: expected python:<package.module>:<Name>")
    return variant


def load_method(spec: Variant | str, source: Path | str = "<suite>") -> RoadCourseMethod:
    """Import and build the method of a ``python`` variant (``spec``: the :class:`~roadpred.bench.variant.Variant`,
    or its text at the public edge); one-line ConfigError when it cannot be used."""
    variant = _plugin(spec, source)
    (module_name, attr), spec = variant.plugin, variant.name
    cwd = str(Path.cwd())
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)  # last: installed packages always win over files in the working folder
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"{source}: variant {spec!r}: cannot import {module_name} ({exc})") from None
    except Exception as exc:  # noqa: BLE001 - a user's module that fails at import (SyntaxError, raise): one line
        where = f" (line {exc.lineno})" if isinstance(exc, SyntaxError) and exc.lineno else ""
        raise ConfigError(f"{source}: variant {spec!r}: importing {module_name} failed{where} "
                          f"({type(exc).__name__}: {one_line(exc)})") from None
    factory = getattr(module, attr, None)
    if factory is None or not callable(factory):
        raise ConfigError(f"{source}: variant {spec!r}: {module_name} has no class or factory {attr!r}")
    try:
        method = factory()
    except Exception as exc:  # a user's constructor: report it in one line
        raise ConfigError(f"{source}: variant {spec!r}: {attr}() failed ({type(exc).__name__}: {one_line(exc)})") from None
    if not isinstance(method, RoadCourseMethod):
        raise ConfigError(f"{source}: variant {spec!r}: {attr}() has no reset(info, lookahead_m) and "
                          "step(frame) methods (see roadpred.bench.plugins)")
    return method


def call_method(variant: str, what: str, fn, *args):
    """``fn(*args)`` of a user's method; any exception becomes one RoadpredError line naming ``variant``
    and ``what`` (``"step() on frame 12 of A"``), instead of a traceback."""
    try:
        return fn(*args)
    except Exception as exc:  # noqa: BLE001 - a user's code: report it in one line, stop the run
        raise RoadpredError(f"variant {variant}: {what} raised {type(exc).__name__}: {one_line(exc)}") from None


def needs_images(method: object) -> bool:
    return bool(getattr(method, "needs_images", True))


def as_course(out: object, m: int) -> MethodCourse:
    """Validate a method's step output for M distances: a :class:`MethodCourse` or ``(lateral, valid[, failed])``."""
    if not isinstance(out, MethodCourse):
        if not isinstance(out, tuple) or len(out) not in (2, 3):
            raise ValueError(f"a method's step() must return a MethodCourse, got {type(out).__name__}")
        out = MethodCourse(*out)
    y = np.asarray(out.lateral_m, dtype=float)
    ok = np.asarray(out.valid, dtype=bool)
    if y.shape != (m,) or ok.shape != (m,):
        raise ValueError(f"a method's course must have shape ({m},), got {y.shape} and {ok.shape}")
    ok = ok & np.isfinite(y)
    return MethodCourse(np.where(ok, y, np.nan), ok, bool(out.failed) or not ok.any())
