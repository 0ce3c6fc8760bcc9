"""Odometry: exact kinematics, and dead-reckoning drift over 1 km as the error model predicts."""

from __future__ import annotations

import numpy as np
import pytest

from roadpred.rng import component_rngs
from roadpred.sensors.odometry import simulate_odometry, wheel_speeds_from_motion
from roadpred.world.world import build_world
from tests.conftest import make_scene


def test_wheel_kinematics():
    w = wheel_speeds_from_motion(np.array([10.0]), np.array([0.5]), 1.6, 2.8)[0]
    assert w[2] == pytest.approx(10.0 - 0.4) and w[3] == pytest.approx(10.0 + 0.4)
    assert w[0] == pytest.approx(np.hypot(9.6, 1.4)) and w[1] == pytest.approx(np.hypot(10.4, 1.4))


@pytest.fixture(scope="module")
def drive():
    world = build_world(make_scene(seed=8, road={"length_m": 1200.0, "min_radius_m": 150.0},
                                   traffic={"oncoming_per_km": 0.0, "preceding": 0}))
    trace, err = simulate_odometry(world, world.scene.odometry, component_rngs(world.seed)["odometry"])
    return world, trace, err


def test_integrated_odometry_drifts_as_the_model_predicts(drive):
    world, trace, err = drive
    cfg = world.scene.odometry
    dt = 1.0 / cfg.rate_hz
    v = 0.5 * (trace.wheel_speeds_mps[:, 2] + trace.wheel_speeds_mps[:, 3])
    dist = np.sum(0.5 * (v[1:] + v[:-1]) * dt)
    true_dist = float(world.ego.sigma_m[-1] - world.ego.sigma_m[0])
    assert true_dist > 900.0
    # distance: scale error of the rear wheels; the white noise averages out (quantization too)
    predicted_scale = 0.5 * (err.wheel_scale[2] + err.wheel_scale[3])
    noise_dist = cfg.wheel_speed_sigma_mps / np.sqrt(2) * dt * np.sqrt(len(v))
    assert dist / true_dist - 1 == pytest.approx(predicted_scale, abs=5 * noise_dist / true_dist + 1e-4)
    # heading: yaw-rate bias times time, plus a random walk of the white noise
    heading = np.sum(0.5 * (trace.yaw_rate_rps[1:] + trace.yaw_rate_rps[:-1]) * dt)
    true_heading = float(world.ego.heading_rad[-1] - world.ego.heading_rad[0])
    duration = trace.t_s[-1] - trace.t_s[0]
    walk = cfg.yaw_rate_sigma_rps * dt * np.sqrt(len(v))
    assert heading - true_heading == pytest.approx(err.yaw_rate_bias_rps * duration, abs=5 * walk + 1e-4)


def test_quantization_and_rates(drive):
    world, trace, _ = drive
    q = world.scene.odometry.wheel_speed_quantum_mps
    assert np.allclose(trace.wheel_speeds_mps / q, np.round(trace.wheel_speeds_mps / q))
    assert np.allclose(np.diff(trace.t_s), 1.0 / world.scene.odometry.rate_hz)
    assert trace.wheel_speeds_mps.shape == (len(trace.t_s), 4)
