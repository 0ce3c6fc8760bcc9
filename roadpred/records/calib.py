"""calib.json: the camera model as a file, read back with validation.

The content is the format name and version, the conventions (frames, pixel centres, pitch sign), the
image size, intrinsics (with K) and extrinsics (with R and t, ego -> camera). Loading refuses unknown or
missing keys, another format or version, changed conventions, and K/R/t that disagree with the
parameters, with a :class:`~roadpred.errors.ConfigError` that names the file.
"""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np

from roadpred.errors import ConfigError
from roadpred.records.camera import (
    CameraModel,
    ego_to_camera_rotation,
    ego_to_camera_translation,
    intrinsic_matrix,
)

CALIB_FORMAT = "roadpred.calib"
CALIB_VERSION = 1

#: The conventions written into calib.json; a file stating other conventions is refused on load.
CALIB_CONVENTIONS: dict[str, str] = {
    "ego_frame": "origin at the rear axle on the ground; x forward, y left, z up; metres",
    "camera_frame": "OpenCV: x right, y down, z forward (optical axis); metres",
    "pixels": "u right, v down; the centre of the top-left pixel is (0, 0)",
    "rotation": "camera axes in ego axes = Rz(yaw) Ry(pitch) Rx(roll) B, B: cam z = ego x, cam x = -ego y, cam y = -ego z",
    "angles": "degrees, right-handed: pitch > 0 looks down, yaw > 0 looks left, roll > 0 right side down",
    "projection": "p_cam = R_ego_to_camera p_ego + t_ego_to_camera_m; [u, v, 1] ~ K p_cam",
}

# The zero-angle mounting B: columns are the camera x, y, z axes in ego coordinates.

_INTRINSIC_KEYS = ("fx", "fy", "cx", "cy")
_EXTRINSIC_KEYS = ("mount_x_m", "mount_y_m", "mount_height_m", "pitch_deg", "yaw_deg", "roll_deg")


def camera_to_dict(camera: CameraModel) -> dict:
    """The calib.json content: format, conventions, image size, intrinsics, extrinsics.

    The matrices ``K``, ``R_ego_to_camera`` and ``t_ego_to_camera_m`` are written for other tools; on
    load they are checked against the parameters, which are the source of truth.
    """
    params = asdict(camera)
    return {
        "format": CALIB_FORMAT,
        "version": CALIB_VERSION,
        "conventions": dict(CALIB_CONVENTIONS),
        "image_size": {"width_px": camera.width_px, "height_px": camera.height_px},
        "intrinsics": {**{k: params[k] for k in _INTRINSIC_KEYS}, "K": intrinsic_matrix(camera).tolist()},
        "extrinsics": {
            **{k: params[k] for k in _EXTRINSIC_KEYS},
            "R_ego_to_camera": ego_to_camera_rotation(camera).tolist(),
            "t_ego_to_camera_m": ego_to_camera_translation(camera).tolist(),
        },
    }


def _section(data: dict, key: str, source: str, required: tuple[str, ...], optional: tuple[str, ...]) -> dict:
    section = data.get(key)
    if not isinstance(section, dict):
        raise ConfigError(f"{source}: '{key}' must be an object with keys {', '.join(required)}")
    unknown = sorted(set(section) - set(required) - set(optional))
    if unknown:
        raise ConfigError(f"{source}: unknown key '{key}.{unknown[0]}'; allowed: {', '.join(required + optional)}")
    missing = [k for k in required if k not in section]
    if missing:
        raise ConfigError(f"{source}: missing key '{key}.{missing[0]}'")
    return section


def camera_from_dict(data: object, source: str = "calib.json") -> CameraModel:
    """Build a camera from calib.json content (see :func:`camera_to_dict`), validating everything.

    Raises :class:`~roadpred.errors.ConfigError` (a ``ValueError``) naming ``source`` and the key for
    an unknown, missing or bad key, another format or version, other conventions, or matrices that
    disagree with the parameters.
    """
    top = ("format", "version", "conventions", "image_size", "intrinsics", "extrinsics")
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: must hold a JSON object with keys {', '.join(top)}")
    unknown = sorted(set(data) - set(top))
    if unknown:
        raise ConfigError(f"{source}: unknown key '{unknown[0]}'; allowed: {', '.join(top)}")
    if data.get("format") != CALIB_FORMAT:
        raise ConfigError(f"{source}: 'format' must be {CALIB_FORMAT!r}, got {data.get('format')!r}")
    if data.get("version") != CALIB_VERSION:
        raise ConfigError(f"{source}: 'version' must be {CALIB_VERSION}, got {data.get('version')!r}")
    conventions = _section(data, "conventions", source, tuple(CALIB_CONVENTIONS), ())
    for key, text in CALIB_CONVENTIONS.items():
        if conventions[key] != text:
            raise ConfigError(f"{source}: 'conventions.{key}' must be {text!r}, got {conventions[key]!r}")
    size = _section(data, "image_size", source, ("width_px", "height_px"), ())
    intrinsics = _section(data, "intrinsics", source, _INTRINSIC_KEYS, ("K",))
    extrinsics = _section(data, "extrinsics", source, _EXTRINSIC_KEYS, ("R_ego_to_camera", "t_ego_to_camera_m"))
    try:
        camera = CameraModel(
            **size, **{k: intrinsics[k] for k in _INTRINSIC_KEYS}, **{k: extrinsics[k] for k in _EXTRINSIC_KEYS}
        )
    except ValueError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    derived = {
        "intrinsics.K": (intrinsics.get("K"), intrinsic_matrix(camera)),
        "extrinsics.R_ego_to_camera": (extrinsics.get("R_ego_to_camera"), ego_to_camera_rotation(camera)),
        "extrinsics.t_ego_to_camera_m": (extrinsics.get("t_ego_to_camera_m"), ego_to_camera_translation(camera)),
    }
    for key, (stored, expected) in derived.items():
        if stored is None:
            continue
        try:
            array = np.asarray(stored, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"{source}: '{key}' must be a numeric array of shape {expected.shape}") from None
        if array.shape != expected.shape or not np.allclose(array, expected, rtol=1e-9, atol=1e-9):
            raise ConfigError(f"{source}: '{key}' disagrees with the camera parameters; remove it or fix them")
    return camera


def camera_to_json(camera: CameraModel) -> str:
    """The calib.json text of ``camera``; see :func:`camera_to_dict`."""
    return json.dumps(camera_to_dict(camera), indent=2) + "\n"


def camera_from_json(text: str, source: str = "calib.json") -> CameraModel:
    """Read calib.json text; see :func:`camera_from_dict`. ``source`` names the file in errors."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{source}: not valid JSON ({exc})") from None
    return camera_from_dict(data, source)
