"""The camera's extrinsic calibration error: the actual mounting against the nominal one.

A production car knows its front camera's extrinsics from an end-of-line (target) calibration and
an online self-calibration; what they leave is a small per-car error. The estimators use the
*nominal* camera (``calib.json``, :attr:`SensorSuite.camera`, ``SequenceInfo.camera``); the
renderer images the world through the *actual* one (:attr:`SensorSuite.camera_actual`) riding on
the true body pose (:func:`roadpred.sensors.truth.body_pose_at`).

Model (:class:`~roadpred.scene.sensing.CalibrationConfig`, docs/realism.md for the figures): per sequence,
independent zero-mean normal errors of pitch, yaw and roll [deg] (camera.py's signs: pitch > 0 looks
down, yaw > 0 looks left, roll > 0 right side down), of the camera height [m] and of the lateral and
longitudinal mount position [m], drawn from the ``"calibration"`` stream of the scene seed
(:mod:`roadpred.rng`) in the order of :class:`CalibrationErrors`' fields. ``actual = nominal + error``.
With ``enabled = false`` every error is 0 and the actual camera is the nominal one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from roadpred.records.camera import CameraModel
from roadpred.scene.sensing import CalibrationConfig


@dataclass(frozen=True)
class CalibrationErrors:
    """The drawn extrinsic errors, actual minus nominal (truth, never for estimators).

    pitch_deg, yaw_deg, roll_deg : float [deg]
    height_m, lateral_m, longitudinal_m : float [m]   camera height, mount y (left) and mount x (forward)
    """

    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    roll_deg: float = 0.0
    height_m: float = 0.0
    lateral_m: float = 0.0
    longitudinal_m: float = 0.0

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def sample_calibration_errors(cfg: CalibrationConfig, rng: np.random.Generator) -> CalibrationErrors:
    """Draw one sequence's extrinsic errors (all 0 when ``cfg.enabled`` is False; nothing is drawn then).

    Parameters
    ----------
    cfg : CalibrationConfig
    rng : numpy.random.Generator
        The scene seed's ``"calibration"`` stream.
    """
    if not cfg.enabled:
        return CalibrationErrors()
    sigmas = (cfg.pitch_sigma_deg, cfg.yaw_sigma_deg, cfg.roll_sigma_deg, cfg.height_sigma_m,
              cfg.position_sigma_m, cfg.position_sigma_m)
    draws = rng.standard_normal(len(fields(CalibrationErrors)))
    return CalibrationErrors(*(float(s * d) for s, d in zip(sigmas, draws, strict=True)))


def apply_calibration_errors(nominal: CameraModel, errors: CalibrationErrors) -> CameraModel:
    """The actual camera: ``nominal`` with ``errors`` added to its extrinsics (intrinsics unchanged)."""
    return replace(nominal, pitch_deg=nominal.pitch_deg + errors.pitch_deg, yaw_deg=nominal.yaw_deg + errors.yaw_deg,
                   roll_deg=nominal.roll_deg + errors.roll_deg,
                   mount_height_m=nominal.mount_height_m + errors.height_m,
                   mount_y_m=nominal.mount_y_m + errors.lateral_m,
                   mount_x_m=nominal.mount_x_m + errors.longitudinal_m)


def extrinsics_dict(camera: CameraModel) -> dict[str, float]:
    """The extrinsic parameters of ``camera`` as calib.json names them (for the truth records)."""
    return {k: float(getattr(camera, k)) for k in ("mount_x_m", "mount_y_m", "mount_height_m", "pitch_deg",
                                                     "yaw_deg", "roll_deg")}
