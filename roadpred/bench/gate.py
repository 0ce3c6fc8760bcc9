"""Regression gate: compare a run's ``results.json`` with committed baseline figures and tolerances.

A baseline file (JSON) holds the figures it guards and how far each may get *worse*::

    {"suite": "tiny",
     "tolerances": {"error_m": {"abs": 0.03, "rel": 0.15}, "error_lane_centre_m": {...},
                    "error_with_fallback_m": {...}, "failure_rate": {"abs": 0.05}},
     "road_course": {"A": {"labels": {"error_m": {"0-30": 0.05, ...}, "failure_rate": 0.0, ...}, ...}}}

A figure regresses when ``new > base + max(abs, rel * base)`` (errors [m]; failure rate as a share),
when it is NaN or not a number, or when it is missing from the run (a sequence, a variant, a bin, or
a null where the baseline has a number). A baseline that cannot guard anything (no or empty
tolerances, a NaN or non-number figure or tolerance: :func:`check_baseline`) is refused when it is
loaded, before any run. Improvements never fail the gate; refresh the baseline with
:func:`make_baseline` to lock them in. ``roadpred gate RESULTS BASELINE`` (or ``python -m
roadpred.bench.gate``) exits 1 listing every regression.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from roadpred.errors import RoadpredError

#: metrics the gate knows and the default tolerances of :func:`make_baseline`
DEFAULT_TOLERANCES = {
    "error_m": {"abs": 0.03, "rel": 0.15},
    "error_with_fallback_m": {"abs": 0.03, "rel": 0.15},
    "error_lane_centre_m": {"abs": 0.03, "rel": 0.15},
    "failure_rate": {"abs": 0.05, "rel": 0.0},
}


def _limit(base: float, tol: dict) -> float:
    return base + max(float(tol.get("abs", 0.0)), float(tol.get("rel", 0.0)) * abs(base))


def _is_number(value: object) -> bool:
    """A finite int or float (not a bool): what a figure or a tolerance must be."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _compare(name: str, new, base, tol: dict) -> str | None:
    if base is None:
        return None
    if new is None:
        return f"{name}: missing (baseline {base:g})"
    if not _is_number(new):  # NaN, inf or not a number at all can never pass a limit
        return f"{name}: {new!r} is not a finite number (baseline {float(base):.4g})"
    limit = _limit(float(base), tol)
    if float(new) > limit:
        return f"{name}: {float(new):.4g} > {limit:.4g} (baseline {float(base):.4g})"
    return None


def check(results: dict, baseline: dict) -> list[str]:
    """Every regression of ``results`` against ``baseline`` as one line (empty: none).

    Each line names the sequence, variant, metric and bin, the new value, the limit and the baseline.
    """
    check_baseline(baseline)
    tolerances = baseline["tolerances"]
    out = []
    got_rc = results.get("road_course", {}) if isinstance(results, dict) else {}
    if not isinstance(got_rc, dict):
        return ["results: road_course is not an object"]
    for key, variants in baseline.get("road_course", {}).items():
        if key not in got_rc:
            out.append(f"{key}: sequence missing from the run")
            continue
        for variant, figures in variants.items():
            got = got_rc[key].get(variant) if isinstance(got_rc[key], dict) else None
            if not isinstance(got, dict):
                out.append(f"{key}/{variant}: variant missing from the run")
                continue
            for metric, tol in tolerances.items():
                if metric not in figures:
                    continue
                base = figures[metric]
                if isinstance(base, dict):
                    new = got.get(metric) or {}
                    if not isinstance(new, dict):
                        out.append(f"{key}/{variant} {metric}: {new!r} is not an object of bins")
                        continue
                    for b, bv in base.items():
                        line = _compare(f"{key}/{variant} {metric}[{b}]", new.get(b), bv, tol)
                        if line:
                            out.append(line)
                else:
                    line = _compare(f"{key}/{variant} {metric}", got.get(metric), base, tol)
                    if line:
                        out.append(line)
    return out


def make_baseline(results: dict, tolerances: dict | None = None) -> dict:
    """A baseline document from a run: its figures of the gated metrics plus the tolerances."""
    tol = DEFAULT_TOLERANCES if tolerances is None else tolerances
    return {"suite": results.get("suite"), "roadpred_version": results.get("roadpred_version"),
            "seed": results.get("seed"), "tolerances": tol,
            "road_course": {k: {v: {m: s[m] for m in tol if m in s} for v, s in vs.items()}
                            for k, vs in results.get("road_course", {}).items()}}


def load_json(path: Path, what: str) -> dict:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RoadpredError(f"{path}: no such {what} file") from None
    except (OSError, ValueError) as exc:  # UnicodeDecodeError is a ValueError
        raise RoadpredError(f"{path}: not a readable JSON {what} file ({' '.join(str(exc).split())})") from None
    if not isinstance(data, dict) or "road_course" not in data:
        raise RoadpredError(f"{path}: not a {what} file (no 'road_course')")
    return data


def check_baseline(data: dict, source: Path | str = "baseline") -> dict:
    """``data`` unchanged if it can guard something, else a one-line RoadpredError naming the entry.

    A baseline guards only what it states: ``tolerances`` a non-empty object of known metrics, each with
    ``abs`` and/or ``rel`` finite numbers >= 0; ``road_course`` a non-empty object of sequences ->
    variants -> metric -> a finite number, ``null`` (no figure: nothing to guard) or an object of bins
    holding those; every metric of a figure has a tolerance, and at least one figure is a number. A NaN
    tolerance, a NaN figure or ``"tolerances": {}`` would let every run pass, so they are refused.
    """
    tolerances = data.get("tolerances")
    if not isinstance(tolerances, dict) or not tolerances:
        raise RoadpredError(f"{source}: tolerances: expected a non-empty object of metrics "
                            f"({', '.join(DEFAULT_TOLERANCES)}), got {tolerances!r}")
    for metric, tol in tolerances.items():
        if (metric not in DEFAULT_TOLERANCES or not isinstance(tol, dict) or not tol
                or set(tol) - {"abs", "rel"}):
            raise RoadpredError(f"{source}: tolerances.{metric}: expected one of {', '.join(DEFAULT_TOLERANCES)} "
                                "with keys 'abs' and/or 'rel'")
        for k, v in tol.items():
            if not _is_number(v) or v < 0:
                raise RoadpredError(f"{source}: tolerances.{metric}.{k} = {v!r}: expected a finite number >= 0")
    road_course = data.get("road_course")
    if not isinstance(road_course, dict) or not road_course:
        raise RoadpredError(f"{source}: road_course: expected a non-empty object of sequences")
    guarded = 0
    for key, variants in road_course.items():
        if not isinstance(variants, dict) or not variants:
            raise RoadpredError(f"{source}: road_course.{key}: expected a non-empty object of variants")
        for variant, figures in variants.items():
            if not isinstance(figures, dict):
                raise RoadpredError(f"{source}: road_course.{key}.{variant}: expected an object of metrics")
            for metric, value in figures.items():
                where = f"{source}: road_course.{key}.{variant}.{metric}"
                if metric not in tolerances:
                    raise RoadpredError(f"{where}: no tolerance for this metric (tolerances has "
                                        f"{', '.join(tolerances)})")
                values = value.items() if isinstance(value, dict) else [("", value)]
                for b, v in values:
                    if v is not None and not _is_number(v):
                        raise RoadpredError(f"{where}{f'[{b}]' if b else ''} = {v!r}: expected a finite number "
                                            "or null")
                    guarded += v is not None
    if guarded == 0:
        raise RoadpredError(f"{source}: guards no figure (every figure is null)")
    return data


def load_baseline(path: Path | str) -> dict:
    """Read a baseline file; a missing, malformed or unguarding one (:func:`check_baseline`) raises one line."""
    return check_baseline(load_json(Path(path), "baseline"), path)
