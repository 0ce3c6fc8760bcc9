"""Exact truth sampled at any sensor time (the simulation's D-GPS + IMU), for the sensor models.

Sensors run at their own rates on the one clock; truth between simulation ticks is interpolated
linearly (at 50 Hz ticks the error on a curved path is below 0.2 mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.records.camera import EgoPose
from roadpred.world.world import World


@dataclass(frozen=True)
class EgoState:
    """Ego truth at sample times (all (N,)): rear-axle position [m], heading [rad], speed [m/s], yaw rate."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    speed_mps: np.ndarray
    yaw_rate_rps: np.ndarray


def sample_times(duration_s: float, rate_hz: float) -> np.ndarray:
    """``k / rate_hz`` for all k with time <= duration_s (+1 ns)."""
    n = int(np.floor(duration_s * rate_hz + 1e-9)) + 1
    return np.arange(n) / rate_hz


def ego_at(world: World, t_s: np.ndarray) -> EgoState:
    e = world.ego
    t = np.asarray(t_s, dtype=float)
    f = lambda a: np.interp(t, e.t_s, a)  # noqa: E731
    return EgoState(t_s=t, x_m=f(e.x_m), y_m=f(e.y_m), heading_rad=f(e.heading_rad), speed_mps=f(e.speed_mps),
                    yaw_rate_rps=f(e.yaw_rate_rps))


def body_pose_at(world: World, t_s: float) -> EgoPose:
    """The exact 6-DoF pose of the car body (the frame camera and radar are mounted in) at ``t_s``.

    Position of the body frame's origin, heading, pitch (> 0 nose down) and roll (> 0 right side
    down) in the convention of docs/frames.md, linearly interpolated between ticks (heading unwrapped).
    Pitch and roll are the road grade's plus the sprung mass's motion on its suspension
    (roadpred/world/body.py: pitch about the wheelbase midpoint, roll about the ego path, both at
    ground level); ``z_m`` is the origin's height with the body's heave, so a mount offset in the
    body frame maps to its exact world position (``x_m, y_m``: the rear axle's ground track; the
    origin's horizontal displacement by body motion, below 3 mm, is left out).
    """
    e = world.ego
    t = float(t_s)
    f = lambda a: float(np.interp(t, e.t_s, a))  # noqa: E731
    return EgoPose(f(e.x_m), f(e.y_m), f(e.z_m), f(e.heading_rad), f(e.pitch_rad), f(e.roll_rad))


def agents_at(world: World, t_s: float):
    """Active agents at time ``t_s``: (indices (K,), x (K,), y (K,), heading (K,), speed (K,))."""
    tr = world.traffic
    if tr.n_agents == 0:
        z = np.zeros(0)
        return np.zeros(0, dtype=np.int64), z, z, z, z
    k = float(np.interp(t_s, world.ego.t_s, np.arange(len(world.ego.t_s))))
    k0 = int(np.floor(k))
    k1 = min(k0 + 1, len(world.ego.t_s) - 1)
    w = k - k0
    on = tr.active[k0] & tr.active[k1]
    idx = np.nonzero(on)[0]

    def lerp(a: np.ndarray) -> np.ndarray:
        return (1 - w) * a[k0, idx] + w * a[k1, idx]

    dh = np.angle(np.exp(1j * (tr.heading_rad[k1, idx] - tr.heading_rad[k0, idx])))
    return idx, lerp(tr.x_m), lerp(tr.y_m), tr.heading_rad[k0, idx] + w * dh, lerp(tr.speed_mps)
