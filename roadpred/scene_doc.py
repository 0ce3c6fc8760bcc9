"""The scene-file reference (docs/scenes.md), generated from the validated configs in :mod:`roadpred.scene`.

Every key of every section with its type, unit, allowed range, default and the comment written above
it in ``scene.py`` -- one source of truth, so the reference cannot drift from what the loader accepts
(``tests/test_scene_doc.py`` fails when docs/scenes.md is stale; regenerate it with
``.venv/bin/python -m roadpred.cli.scene_doc > docs/scenes.md``).
"""

from __future__ import annotations

import inspect
import re

from annotated_types import Ge, Gt, Le, Lt

from roadpred import scene as sc

#: unit of a key, from its suffix (longest first)
UNITS = (("_deg_per_g", "deg/g"), ("_m3", "m^3"), ("_mps2", "m/s^2"), ("_per_km", "1/km"), ("_per_m", "1/m"),
         ("_per_min", "1/min"), ("_kmh", "km/h"), ("_mps", "m/s"),
         ("_rps", "rad/s"), ("_deg", "deg"), ("_hz", "Hz"), ("_mcd", "mcd m^-2 lx^-1"), ("_px", "px"),
         ("_m", "m"), ("_s", "s"))

SECTIONS = (("scene", sc.SceneMeta), ("road", sc.RoadConfig), ("road.pieces", sc.PieceConfig),
            ("markings", sc.MarkingsConfig), ("roadside", sc.RoadsideConfig), ("surface", sc.SurfaceConfig), ("traffic", sc.TrafficConfig),
            ("ego", sc.EgoConfig), ("camera", sc.CameraConfig), ("weather", sc.WeatherConfig),
            ("gnss", sc.GnssConfig), ("odometry", sc.OdometryConfig), ("radar", sc.RadarConfig),
            ("map", sc.MapConfig), ("driver", sc.DriverConfig), ("body", sc.BodyConfig),
            ("calibration", sc.CalibrationConfig), ("timing", sc.TimingConfig), ("junctions", sc.JunctionsConfig),
            ("junctions.placed", sc.JunctionPlaceConfig))


def _comments(cls) -> dict[str, str]:
    """``{field: text}`` of the ``#:`` comment lines directly above each field in the class source."""
    out, pending = {}, []
    for line in inspect.getsource(cls).splitlines():
        s = line.strip()
        if s.startswith("#:"):
            pending.append(s[2:].strip())
            continue
        m = re.match(r"^([a-z_][a-z0-9_]*)\s*:", s)
        if m and pending:
            out[m.group(1)] = " ".join(pending)
        pending = [] if not s.startswith("#") else pending
    return out


def _unit(name: str) -> str:
    return next((u for suffix, u in UNITS if name.endswith(suffix)), "")


def _range(info) -> str:
    lo = hi = ""
    for meta in info.metadata:
        if isinstance(meta, Ge):
            lo = f">= {meta.ge:g}"
        elif isinstance(meta, Gt):
            lo = f"> {meta.gt:g}"
        elif isinstance(meta, Le):
            hi = f"<= {meta.le:g}"
        elif isinstance(meta, Lt):
            hi = f"< {meta.lt:g}"
    ann = info.annotation
    args = getattr(ann, "__args__", ())
    if getattr(ann, "__origin__", None) is not None and all(isinstance(a, str) for a in args):
        return " \\| ".join(f"`{a}`" for a in args)  # a Literal
    return ", ".join(p for p in (lo, hi) if p)


def _type(info) -> str:
    ann = info.annotation
    if all(isinstance(a, str) for a in getattr(ann, "__args__", (None,))):
        return "str"
    text = getattr(ann, "__name__", None) or str(ann)
    text = text.replace("typing.", "").replace("roadpred.scene.", "").replace("Optional", "optional")
    return text.replace(" | None", ", optional").replace("|", "or")


def _default(info) -> str:
    if info.is_required():
        return "required"
    value = info.get_default(call_default_factory=True)
    if value is None:
        return "none"
    if isinstance(value, sc._Section):
        return "section defaults"
    if isinstance(value, float):
        return f"{value:g}"
    return f"`{value}`" if isinstance(value, str) else str(value)


def scene_reference_markdown() -> str:
    """docs/scenes.md: one table per section."""
    lines = ["# Scene files: every key", "",
             "Generated from `roadpred/scene.py` by `python -m roadpred.cli.scene_doc` (a test keeps it current).",
             "A scene file is TOML with the sections below; every key but `[scene] name` and `seed` is optional",
             "and takes the default shown. Unknown keys, wrong types and values outside the range are refused",
             "with one line naming the file, the key, the value and what is allowed. Ranges are inclusive",
             "unless written `>` / `<`. Units follow from the key's suffix (`_m` metres, `_kmh`, `_deg`, ...).",
             "The shipped sequences A-E are frozen (`tests/test_scene_freeze.py`).", ""]
    for section, cls in SECTIONS:
        doc = (inspect.getdoc(cls) or "").splitlines()
        lines += [f"## `[{section}]`" if section != "road.pieces" else "## `[[road.pieces]]` (explicit layout)", ""]
        if doc and cls is not sc.SceneMeta:
            lines += [doc[0], ""]
        lines += ["| key | type | unit | range | default | meaning |", "| --- | --- | --- | --- | --- | --- |"]
        notes = _comments(cls)
        for name, info in cls.model_fields.items():
            lines.append(f"| `{name}` | {_type(info)} | {_unit(name)} | {_range(info)} | {_default(info)} | "
                         f"{notes.get(name, '').replace('|', '/')} |")
        lines.append("")
    return "\n".join(lines)
