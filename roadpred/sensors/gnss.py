"""Consumer GPS: slowly wandering error, white noise, outages.

Error model per horizontal axis: a first-order Gauss-Markov process ``e_k+1 = phi e_k + sqrt(1-phi^2)
sigma w_k`` with ``phi = exp(-dt / tau)`` (stationary: std ``drift_sigma_m``, correlation time
``drift_tau_s``; it starts from its stationary distribution), plus white noise ``white_sigma_m``.
Outages arrive as a Poisson process (``outages_per_min``) and last 3..15 s; during an outage there is
no fix. The antenna is at the rear axle (the ego-frame origin). Fixes are reported in UTM.

Fix ``k`` holds the position at its time of validity ``k / rate_hz``; with a ``timing`` config it
reaches the bus later by the receiver's output latency (:mod:`roadpred.sensors.timing`), and
``GnssTrace.t_s`` holds those arrival stamps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.geo import local_to_utm
from roadpred.records.streams import GnssTrace
from roadpred.scene.sensing import GnssConfig, MapConfig, TimingConfig
from roadpred.sensors.timing import sensor_stamps
from roadpred.sensors.truth import ego_at, sample_times
from roadpred.world.world import World


@dataclass(frozen=True, eq=False)
class GnssErrors:
    """Truth of the drawn errors (tests only): drift (N, 2) [m], white (N, 2) [m], outage intervals
    (in true time), each fix's time of validity (N,) [s] and the drawn output latency [s]."""

    drift_m: np.ndarray
    white_m: np.ndarray
    outages_s: tuple[tuple[float, float], ...]
    t_valid_s: np.ndarray | None = None
    latency_s: float = 0.0


def gauss_markov(n: int, dt_s: float, sigma: float, tau_s: float, rng: np.random.Generator, dims: int = 2) -> np.ndarray:
    """Stationary first-order Gauss-Markov sequence (n, dims) with std ``sigma`` and time constant ``tau_s``."""
    phi = np.exp(-dt_s / tau_s)
    drive = rng.normal(0.0, 1.0, size=(n, dims))
    out = np.empty((n, dims))
    if n == 0:
        return out
    out[0] = sigma * drive[0]
    q = sigma * np.sqrt(1.0 - phi * phi)
    for k in range(1, n):
        out[k] = phi * out[k - 1] + q * drive[k]
    return out


def draw_outages(duration_s: float, per_min: float, rng: np.random.Generator) -> tuple[tuple[float, float], ...]:
    """Outage intervals ``(start, end)`` [s] of a Poisson process with 3..15 s durations."""
    outages = []
    if per_min <= 0:
        return ()
    t = float(rng.exponential(60.0 / per_min))
    while t < duration_s:
        length = float(rng.uniform(3.0, 15.0))
        outages.append((t, t + length))
        t += length + float(rng.exponential(60.0 / per_min))
    return tuple(outages)


def fix_position(x_m, y_m, drift_m: np.ndarray, white_m: np.ndarray, map_cfg: MapConfig):
    """UTM ``(easting, northing)`` [m] of fixes of an antenna at local ``(x_m, y_m)`` (M,) with drift and
    white errors (M, 2) [m]: the per-fix model the batch export and the environment share."""
    return local_to_utm(x_m + drift_m[..., 0] + white_m[..., 0], y_m + drift_m[..., 1] + white_m[..., 1],
                        map_cfg.utm_origin_easting_m, map_cfg.utm_origin_northing_m)


def simulate_gnss(world: World, cfg: GnssConfig, map_cfg: MapConfig, rng: np.random.Generator,
                  timing: TimingConfig | None = None) -> tuple[GnssTrace, GnssErrors]:
    """GPS fixes over the whole drive at ``cfg.rate_hz``, stamped per ``timing`` (None: at their time of validity)."""
    t = sample_times(world.ego.duration_s, cfg.rate_hz)
    drift = gauss_markov(len(t), 1.0 / cfg.rate_hz, cfg.drift_sigma_m, cfg.drift_tau_s, rng)
    white = rng.normal(0.0, cfg.white_sigma_m, size=(len(t), 2))
    outages = draw_outages(float(t[-1]), cfg.outages_per_min, rng)
    valid = np.ones(len(t), bool)
    for a, b in outages:
        valid &= ~((t >= a) & (t < b))
    truth = ego_at(world, t)
    e, n = fix_position(truth.x_m, truth.y_m, drift, white, map_cfg)
    e = np.where(valid, e, np.nan)
    n = np.where(valid, n, np.nan)
    sigma = float(np.hypot(cfg.drift_sigma_m, cfg.white_sigma_m))
    stamps, latency = (t, 0.0) if timing is None else sensor_stamps(timing, world.seed, "gnss", t)
    return (GnssTrace(t_s=stamps, easting_m=e, northing_m=n, valid=valid, sigma_m=sigma),
            GnssErrors(drift, white, outages, t_valid_s=t, latency_s=latency))
