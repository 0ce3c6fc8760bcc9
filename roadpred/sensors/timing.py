"""Sensor timing: the bus timestamps a car's software gets, against the true sample times.

What "true time" means per sensor (the truth the sensor measured):

* camera: the exposure mid-point of frame ``f``, i.e. the world's frame tick
  ``world.frame_times_s[f]``; the image is rendered at the truth of that instant;
* odometry (wheel speeds, yaw rate), radar, GPS: the sample time ``k / rate_hz`` of message ``k``;
  its content is the truth at that time (a GPS fix's *time of validity*).

Each message arrives on the vehicle bus, and is stamped there, later by the sensor's latency:
``stamp_k = t_k + L + j_k``, with ``L`` one per-sequence constant drawn uniformly within the cited
range (:class:`~roadpred.scene.sensing.TimingConfig`, docs/realism.md) and ``j_k`` a per-message normal
jitter; a stamp is never earlier than its true time, and the stamps of one sensor never go back
(``np.maximum.accumulate``: a bus log is in arrival order). The estimators read only stamps
(``OdometryTrace.t_s``, ``GnssTrace.t_s``, ``RadarScan.t_s``, ``FrameInput.t_s``). The frame index stays the
link between a frame's estimate and its truth (the bench scores frame ``f`` against the truth at
its exposure). With ``enabled = false`` every stamp is its true time.

Randomness: the scene seed's ``"timing"`` stream, sub-keyed per sensor (:data:`SENSORS` order), so
each sensor's draws are independent of the others' message counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.rng import component_seeds
from roadpred.scene.sensing import TimingConfig

#: the timed sensors, in the order of their sub-streams
SENSORS: tuple[str, ...] = ("camera", "odometry", "radar", "gnss")


@dataclass(frozen=True)
class TimingErrors:
    """The drawn per-sequence latencies [s] of each sensor (truth, never for estimators)."""

    camera_latency_s: float = 0.0
    odometry_latency_s: float = 0.0
    radar_latency_s: float = 0.0
    gnss_latency_s: float = 0.0

    def to_dict(self) -> dict[str, float]:
        return {s: float(getattr(self, f"{s}_latency_s")) for s in SENSORS}


def timing_rng(seed: int, sensor: str) -> np.random.Generator:
    """The generator of ``sensor``'s latency and jitter: the ``"timing"`` stream sub-keyed by sensor."""
    if sensor not in SENSORS:
        raise ValueError(f"sensor must be one of {', '.join(SENSORS)}, got {sensor!r}")
    base = component_seeds(seed)["timing"]
    return np.random.default_rng(np.random.SeedSequence(base.entropy,
                                                        spawn_key=(*base.spawn_key, SENSORS.index(sensor))))


def bus_stamps(t_true_s: np.ndarray, latency_s: float, jitter_s: float, rng: np.random.Generator) -> np.ndarray:
    """Bus timestamps (N,) [s] of messages sampled at ``t_true_s`` (N,) [s], non-decreasing.

    ``t + latency + N(0, jitter)``, never earlier than ``t`` and never before the previous stamp.
    """
    t = np.asarray(t_true_s, dtype=float)
    delay = latency_s + (rng.normal(0.0, jitter_s, size=t.shape) if jitter_s > 0 else 0.0)
    stamps = t + np.maximum(delay, 0.0)
    return np.maximum.accumulate(stamps) if len(stamps) else stamps


def sensor_stamps(cfg: TimingConfig, seed: int, sensor: str, t_true_s: np.ndarray) -> tuple[np.ndarray, float]:
    """``(stamps (N,) [s], latency [s])`` of ``sensor``'s messages at true times ``t_true_s`` (N,).

    Draws the per-sequence latency uniform in ``[<sensor>_latency_min_s, <sensor>_latency_max_s]``,
    then one jitter per message; with ``cfg.enabled`` False the stamps are the true times (latency 0).
    """
    t = np.asarray(t_true_s, dtype=float)
    if not cfg.enabled:
        return t.copy(), 0.0
    rng = timing_rng(seed, sensor)
    latency = float(rng.uniform(getattr(cfg, f"{sensor}_latency_min_s"), getattr(cfg, f"{sensor}_latency_max_s")))
    return bus_stamps(t, latency, float(getattr(cfg, f"{sensor}_jitter_s")), rng), latency
