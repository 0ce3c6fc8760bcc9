"""Wheel speeds and yaw rate as the vehicle bus reports them.

Model (all drawn from the ``odometry`` stream):

* wheel speeds from the exact kinematics of the ego (no slip): rear wheels at the rear axle,
  ``v -+ omega b / 2``; front wheels ``sqrt((v -+ omega b/2)^2 + (omega L)^2)`` (track ``b``, wheelbase
  ``L``); each times ``1 + e_i`` with a per-wheel tyre-radius error ``e_i ~ N(0, wheel_scale_sigma)``
  drawn once, plus white noise, quantized to the bus resolution;
* yaw rate: truth plus a constant bias drawn once, white noise, quantization.

Each reading measures the truth at its sample time ``k / rate_hz``; with a ``timing`` config it is
stamped later by the bus latency (:mod:`roadpred.sensors.timing`: ECU filtering and CAN transfer), and
``OdometryTrace.t_s`` holds those stamps.

The output is what an estimator may read; the drawn bias, scale errors and latency are truth (for tests only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.records.streams import OdometryTrace
from roadpred.scene.sensing import OdometryConfig, TimingConfig
from roadpred.sensors.timing import sensor_stamps
from roadpred.sensors.truth import ego_at, sample_times
from roadpred.world.world import World


@dataclass(frozen=True)
class OdometryErrors:
    """The drawn error parameters (truth, never for estimators)."""

    wheel_scale: tuple[float, float, float, float]
    yaw_rate_bias_rps: float
    #: the drawn bus latency [s] (0 without timing errors)
    latency_s: float = 0.0


def wheel_speeds_from_motion(speed_mps, yaw_rate_rps, track_width_m: float, wheelbase_m: float) -> np.ndarray:
    """Exact no-slip wheel speeds (N, 4) [m/s] (FL, FR, RL, RR) for rear-axle speed and yaw rate (N,)."""
    v = np.asarray(speed_mps, dtype=float)
    w = np.asarray(yaw_rate_rps, dtype=float)
    rl = v - 0.5 * w * track_width_m
    rr = v + 0.5 * w * track_width_m
    fl = np.sqrt(rl**2 + (w * wheelbase_m) ** 2)
    fr = np.sqrt(rr**2 + (w * wheelbase_m) ** 2)
    return np.stack([fl, fr, rl, rr], axis=-1)


def _quantize(x: np.ndarray, q: float) -> np.ndarray:
    return np.round(x / q) * q if q > 0 else x


@dataclass(frozen=True, eq=False)
class OdometryNoise:
    """Everything the odometry draws for one sequence (truth, never for estimators): the per-wheel
    scale errors (4,), the yaw-rate bias [rad/s], and the white noise of each sample, wheels (N, 4)
    [m/s] and yaw rate (N,) [rad/s], sample ``k`` at true time ``k / rate_hz``."""

    wheel_scale: np.ndarray
    yaw_rate_bias_rps: float
    wheel_noise_mps: np.ndarray
    yaw_noise_rps: np.ndarray


def draw_odometry_noise(n: int, cfg: OdometryConfig, rng: np.random.Generator) -> OdometryNoise:
    """Draw the errors of ``n`` samples from the ``odometry`` stream (scale, bias, then the white noise)."""
    scale = rng.normal(0.0, cfg.wheel_scale_sigma, size=4)
    bias = float(rng.normal(0.0, cfg.yaw_rate_bias_sigma_rps))
    wheel = rng.normal(0.0, cfg.wheel_speed_sigma_mps, size=(n, 4))
    yaw = rng.normal(0.0, cfg.yaw_rate_sigma_rps, size=n)
    return OdometryNoise(wheel_scale=scale, yaw_rate_bias_rps=bias, wheel_noise_mps=wheel, yaw_noise_rps=yaw)


def odometry_readings(speed_mps: np.ndarray, yaw_rate_rps: np.ndarray, noise: OdometryNoise, index: np.ndarray,
                      cfg: OdometryConfig) -> tuple[np.ndarray, np.ndarray]:
    """The bus readings of samples ``index`` (M,) given the true rear-axle speed and yaw rate there (M,).

    Returns wheel speeds (M, 4) [m/s] (FL, FR, RL, RR) and yaw rate (M,) [rad/s]: the per-tick sensor
    model that the batch export (:func:`simulate_odometry`) and the environment (``roadpred.env``) share.
    """
    k = np.asarray(index, dtype=np.int64)
    wheels = wheel_speeds_from_motion(speed_mps, yaw_rate_rps, cfg.track_width_m, cfg.wheelbase_m)
    wheels = wheels * (1.0 + noise.wheel_scale) + noise.wheel_noise_mps[k]
    wheels = np.maximum(_quantize(wheels, cfg.wheel_speed_quantum_mps), 0.0)
    yaw = np.asarray(yaw_rate_rps, dtype=float) + noise.yaw_rate_bias_rps + noise.yaw_noise_rps[k]
    return wheels, _quantize(yaw, cfg.yaw_rate_quantum_rps)


def simulate_odometry(world: World, cfg: OdometryConfig, rng: np.random.Generator,
                      timing: TimingConfig | None = None) -> tuple[OdometryTrace, OdometryErrors]:
    """Odometry over the whole drive at ``cfg.rate_hz``, stamped per ``timing`` (None: at the true times)."""
    t = sample_times(world.ego.duration_s, cfg.rate_hz)
    noise = draw_odometry_noise(len(t), cfg, rng)
    truth = ego_at(world, t)
    wheels, yaw = odometry_readings(truth.speed_mps, truth.yaw_rate_rps, noise, np.arange(len(t)), cfg)
    stamps, latency = (t, 0.0) if timing is None else sensor_stamps(timing, world.seed, "odometry", t)
    trace = OdometryTrace(t_s=stamps, wheel_speeds_mps=wheels, yaw_rate_rps=yaw, track_width_m=cfg.track_width_m,
                          wheelbase_m=cfg.wheelbase_m)
    return trace, OdometryErrors(wheel_scale=tuple(float(v) for v in noise.wheel_scale),
                                 yaw_rate_bias_rps=noise.yaw_rate_bias_rps, latency_s=latency)
