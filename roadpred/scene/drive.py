"""Scene sections of the drive: traffic, the ego's speed, the driver's lane keeping and the car body.

Part of the scene-file schema (:mod:`roadpred.scene`); every key is listed in docs/scenes.md. Each
error source of a real drive (issue 18) is one section here or in :mod:`roadpred.scene.sensing`;
``enabled = false`` turns it off alone (the error budget, bench/sweeps/error_budget.toml), and
docs/realism.md cites every parameter's range.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_validator

from roadpred.scene.base import SceneSection, check_ordered


class TrafficConfig(SceneSection):
    """Other road users, driven by highway-env."""

    #: oncoming vehicles per km of road
    oncoming_per_km: Annotated[float, Field(ge=0.0, le=30.0)] = 4.0
    #: vehicles ahead of the ego in its own lane
    preceding: Annotated[int, Field(ge=0, le=4)] = 1
    #: desired speed of other vehicles [km/h]
    speed_kmh: Annotated[float, Field(ge=20.0, le=130.0)] = 80.0
    #: pedestrians and cyclists on the shoulder
    vru_per_km: Annotated[float, Field(ge=0.0, le=30.0)] = 1.0


class EgoConfig(SceneSection):
    """The ego vehicle's drive along its lane."""

    #: cruise speed on straights [km/h]; curves are taken slower
    speed_kmh: Annotated[float, Field(ge=10.0, le=130.0)] = 85.0
    #: the speed profile keeps the lateral acceleration below this [m/s^2]
    max_lateral_accel_mps2: Annotated[float, Field(gt=0.0, le=3.0)] = 2.5
    #: largest acceleration of the speed profile [m/s^2]
    max_accel_mps2: Annotated[float, Field(gt=0.0, le=4.0)] = 1.2
    #: largest deceleration of the speed profile [m/s^2]
    max_decel_mps2: Annotated[float, Field(gt=0.0, le=6.0)] = 2.0
    #: arc length along the road where the drive starts [m]
    start_m: Annotated[float, Field(ge=0.0)] = 20.0
    #: road left ahead of the last frame [m], so look-ahead reaches 100 m
    end_margin_m: Annotated[float, Field(ge=0.0)] = 110.0
    #: simulation tick for truth and traffic [s] (rounded so that camera frames fall on ticks)
    tick_s: Annotated[float, Field(ge=0.005, le=0.1)] = 0.02


class DriverConfig(SceneSection):
    """The human driver's lateral position in the lane (roadpred/world/driver.py).

    Each sequence draws one driver: SDLP, curve-cutting gain and oncoming shift uniform within
    ``[..._min, ..._max]`` (docs/realism.md gives the measurements); the time constants are fixed.
    """

    #: stochastic lane keeping, curve cutting and the shift away from oncoming vehicles; off: the
    #: ego drives the exact lane centre
    enabled: bool = True
    #: standard deviation of lateral position on straights (SDLP, slow drift and fine corrections
    #: together), low end of the per-driver draw [m] (alert drivers on the road: 0.15-0.25 m)
    sdlp_min_m: Annotated[float, Field(ge=0.1, le=0.4)] = 0.15
    #: SDLP, high end of the per-driver draw [m]
    sdlp_max_m: Annotated[float, Field(ge=0.1, le=0.4)] = 0.25
    #: standard deviation of the fine corrective motion, part of the SDLP [m]
    correction_sd_m: Annotated[float, Field(ge=0.0, le=0.1)] = 0.03
    #: correlation time (autocorrelation 1/e) of the slow lateral drift [s]
    drift_time_s: Annotated[float, Field(ge=2.0, le=20.0)] = 6.0
    #: correlation time of the fine corrective motion [s]
    correction_time_s: Annotated[float, Field(ge=0.5, le=3.0)] = 1.5
    #: curve cutting: inward offset per lateral acceleration of the lane centre, low end of the
    #: per-driver draw [m per m/s^2] (0.2-0.5 m inward at ~2 m/s^2 in curves below 300 m radius)
    curve_cut_min_s2: Annotated[float, Field(ge=0.0, le=0.3)] = 0.10
    #: curve-cutting gain, high end of the per-driver draw [m per m/s^2]
    curve_cut_max_s2: Annotated[float, Field(ge=0.0, le=0.3)] = 0.20
    #: preview of the curve cutting: the driver cuts to the curvature this far ahead, smoothed over
    #: the same time [s]
    preview_s: Annotated[float, Field(ge=0.3, le=3.0)] = 1.0
    #: shift to the right while an oncoming vehicle passes, low end of the per-driver draw [m]
    oncoming_shift_min_m: Annotated[float, Field(ge=0.0, le=0.5)] = 0.10
    #: oncoming shift, high end of the per-driver draw [m]
    oncoming_shift_max_m: Annotated[float, Field(ge=0.0, le=0.5)] = 0.30
    #: duration of that shift: sigma of its Gaussian time course about the meeting instant [s]
    #: (onset ~2 s before the meeting, back ~2 s after)
    meeting_time_s: Annotated[float, Field(ge=0.3, le=3.0)] = 1.0

    @model_validator(mode="after")
    def _check(self) -> DriverConfig:
        check_ordered(self, ("sdlp_min_m", "sdlp_max_m"), ("curve_cut_min_s2", "curve_cut_max_s2"),
                       ("oncoming_shift_min_m", "oncoming_shift_max_m"))
        if self.correction_sd_m > self.sdlp_min_m:
            raise ValueError(f"correction_sd_m = {self.correction_sd_m} must be <= sdlp_min_m = {self.sdlp_min_m} "
                             "(the fine motion is part of the SDLP)")
        return self


class BodyConfig(SceneSection):
    """Motion of the car body (sprung mass) on its suspension (roadpred/world/body.py).

    Each ``*_min`` / ``*_max`` pair is the range one value is drawn from per sequence (uniform; the
    roughness level log-uniform); the validated bounds are the cited ranges (docs/realism.md).
    """

    #: pitch and roll from acceleration, braking, cornering and road roughness; off: the body
    #: follows the road plane exactly
    enabled: bool = True
    #: body bounce (heave) natural frequency, lowest draw [Hz]; passenger cars 1-1.5 Hz (Gillespie
    #: 1992 ch. 5), 1.75 Hz measured on cars over a bumpy road (TRL SR12)
    bounce_freq_min_hz: Annotated[float, Field(ge=1.0, le=1.75)] = 1.0
    #: body bounce natural frequency, highest draw [Hz]
    bounce_freq_max_hz: Annotated[float, Field(ge=1.0, le=1.75)] = 1.5
    #: body pitch natural frequency, lowest draw [Hz]; close to the bounce frequency (Gillespie 1992 ch. 5)
    pitch_freq_min_hz: Annotated[float, Field(ge=1.0, le=1.75)] = 1.0
    #: body pitch natural frequency, highest draw [Hz]
    pitch_freq_max_hz: Annotated[float, Field(ge=1.0, le=1.75)] = 1.5
    #: body roll natural frequency, lowest draw [Hz]; 1.3-2.0 Hz from the roll gradients below with a
    #: sprung-mass roll inertia of a mid-size car (derived, see docs/realism.md)
    roll_freq_min_hz: Annotated[float, Field(ge=1.0, le=2.5)] = 1.3
    #: body roll natural frequency, highest draw [Hz]
    roll_freq_max_hz: Annotated[float, Field(ge=1.0, le=2.5)] = 2.0
    #: damping ratio of each body mode, lowest draw; passenger cars 0.2-0.4 (Gillespie 1992 ch. 5),
    #: 0.2-0.6 (NVIDIA DriveWorks suspension model)
    damping_ratio_min: Annotated[float, Field(ge=0.2, le=0.6)] = 0.2
    #: damping ratio of each body mode, highest draw
    damping_ratio_max: Annotated[float, Field(ge=0.2, le=0.6)] = 0.4
    #: steady-state body pitch per g of longitudinal specific force, lowest draw [deg/g] (braking
    #: nose down, accelerating and uphill nose up); load transfer over 1-1.5 Hz suspensions with
    #: 0-50 % anti-dive (derived, see docs/realism.md)
    pitch_gradient_min_deg_per_g: Annotated[float, Field(ge=0.5, le=4.0)] = 1.0
    #: steady-state body pitch per g, highest draw [deg/g]
    pitch_gradient_max_deg_per_g: Annotated[float, Field(ge=0.5, le=4.0)] = 2.5
    #: steady-state body roll per g of lateral acceleration (outwards), lowest draw [deg/g];
    #: passenger cars 3-7 deg/g (Gillespie 1992 ch. 8)
    roll_gradient_min_deg_per_g: Annotated[float, Field(ge=3.0, le=7.0)] = 3.0
    #: steady-state body roll per g, highest draw [deg/g]
    roll_gradient_max_deg_per_g: Annotated[float, Field(ge=3.0, le=7.0)] = 7.0
    #: road roughness: ISO 8608 displacement PSD level Gd(n0) at n0 = 0.1 cycles/m (waviness 2),
    #: lowest draw [m^3]; 16e-6 is the class A mean, classes A-C span up to 512e-6
    roughness_gd_n0_min_m3: Annotated[float, Field(ge=1e-6, le=512e-6)] = 16e-6
    #: ISO 8608 roughness level, highest draw [m^3]; 64e-6 is the class B mean
    roughness_gd_n0_max_m3: Annotated[float, Field(ge=1e-6, le=512e-6)] = 64e-6

    @model_validator(mode="after")
    def _check(self) -> BodyConfig:
        check_ordered(self, ("bounce_freq_min_hz", "bounce_freq_max_hz"), ("pitch_freq_min_hz", "pitch_freq_max_hz"),
                       ("roll_freq_min_hz", "roll_freq_max_hz"), ("damping_ratio_min", "damping_ratio_max"),
                       ("pitch_gradient_min_deg_per_g", "pitch_gradient_max_deg_per_g"),
                       ("roll_gradient_min_deg_per_g", "roll_gradient_max_deg_per_g"),
                       ("roughness_gd_n0_min_m3", "roughness_gd_n0_max_m3"))
        return self
