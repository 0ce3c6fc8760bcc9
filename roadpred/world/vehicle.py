"""Closed-loop ego dynamics for interactive use (the gymnasium environment).

The batch simulation (:mod:`roadpred.world.traffic`) scripts the ego exactly along its path. An agent
that acts needs dynamics instead: a kinematic bicycle model at the rear axle,

``x' = v cos(psi)``, ``y' = v sin(psi)``, ``psi' = v tan(delta) / L``, ``v' = a``,

driven by a lane-following controller (:func:`lane_following`): pure pursuit on the ego-lane centre
with a look-ahead of ``max(6 m, 0.8 s * v)``, and a proportional speed
controller towards the curve-limited speed profile. The agent's action is added to the controller's
steering angle and acceleration, so a zero action follows the lane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.world.ego import EgoPath

WHEELBASE_M = 2.8
MAX_STEER_RAD = 0.6
SPEED_GAIN_PER_S = 0.8


@dataclass(frozen=True)
class BicycleState:
    """Rear-axle pose and speed: ``x_m, y_m`` [m], ``heading_rad``, ``speed_mps``."""

    x_m: float
    y_m: float
    heading_rad: float
    speed_mps: float


def bicycle_step(state: BicycleState, steer_rad: float, accel_mps2: float, dt_s: float,
                 wheelbase_m: float = WHEELBASE_M) -> tuple[BicycleState, float]:
    """Exact-arc step of the kinematic bicycle; returns the new state and the yaw rate [rad/s]."""
    steer = float(np.clip(steer_rad, -MAX_STEER_RAD, MAX_STEER_RAD))
    v0 = state.speed_mps
    v1 = max(0.0, v0 + accel_mps2 * dt_s)
    v = 0.5 * (v0 + v1)
    kappa = np.tan(steer) / wheelbase_m
    dpsi = v * kappa * dt_s
    dist = v * dt_s
    # chord form of the arc: no division by the curvature
    half = 0.5 * dpsi
    chord = dist * (np.sinc(half / np.pi))
    x = state.x_m + chord * np.cos(state.heading_rad + half)
    y = state.y_m + chord * np.sin(state.heading_rad + half)
    return BicycleState(float(x), float(y), float(state.heading_rad + dpsi), float(v1)), float(v * kappa)


def lane_following(state: BicycleState, path: EgoPath, sigma_hint_m: float, speed_profile_mps: np.ndarray,
                   wheelbase_m: float = WHEELBASE_M) -> tuple[float, float, float]:
    """Steering [rad] and acceleration [m/s^2] that follow the ego-lane path, and the path station [m].

    ``sigma_hint_m`` is the previous station (the search for the nearest path point starts there).
    """
    lo = np.searchsorted(path.sigma, sigma_hint_m - 20.0)
    hi = np.searchsorted(path.sigma, sigma_hint_m + 60.0)
    px, py = path.x[lo:hi], path.y[lo:hi]
    j = lo + int(np.argmin((px - state.x_m) ** 2 + (py - state.y_m) ** 2))
    sigma = float(path.sigma[j])
    lookahead = max(6.0, 0.8 * state.speed_mps)
    k = min(len(path.sigma) - 1, int(np.searchsorted(path.sigma, sigma + lookahead)))
    dx, dy = path.x[k] - state.x_m, path.y[k] - state.y_m
    c, s = np.cos(state.heading_rad), np.sin(state.heading_rad)
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    dist2 = max(lx * lx + ly * ly, 1e-6)
    kappa = 2.0 * ly / dist2  # pure pursuit
    steer = float(np.arctan(wheelbase_m * kappa))
    v_ref = float(path.interp(sigma + state.speed_mps * 1.0, speed_profile_mps))
    accel = float(np.clip(SPEED_GAIN_PER_S * (v_ref - state.speed_mps), -4.0, 2.0))
    return steer, accel, sigma
