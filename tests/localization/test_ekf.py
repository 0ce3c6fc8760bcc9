"""Tests of the CTRV ego-motion EKF against independent references (scipy ODE solver, finite
differences, a simulated drive with exact truth)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid, solve_ivp

from roadpred.localization import ekf

YAW_RATES = [0.0, 1e-9, -1e-9, 1e-5, 0.0399, 0.0401, 0.3, -1.2, 3.0]


def _ctrv_ode(_t, s):
    return [s[3] * np.cos(s[2]), s[3] * np.sin(s[2]), s[4], 0.0, 0.0]


@pytest.mark.parametrize("yaw_rate_rps", YAW_RATES)
def test_transition_matches_numerical_integration(yaw_rate_rps):
    x0 = np.array([3.0, -2.0, 2.9, 13.0, yaw_rate_rps])
    dt_s = 2.0
    ref = solve_ivp(_ctrv_ode, (0.0, dt_s), x0, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    got = ekf.ctrv_transition(x0, dt_s)
    np.testing.assert_allclose(got[:2], ref[:2], rtol=0.0, atol=1e-8)
    assert abs(float(ekf.wrap_angle(got[2] - ref[2]))) < 1e-10
    assert -np.pi <= got[2] < np.pi
    np.testing.assert_array_equal(got[3:], x0[3:])


def test_transition_straight_limit_is_exact_and_continuous():
    x0 = np.array([1.0, 2.0, 0.4, 20.0, 0.0])
    got = ekf.ctrv_transition(x0, 0.5)
    np.testing.assert_allclose(got[:2], [1.0 + 10.0 * np.cos(0.4), 2.0 + 10.0 * np.sin(0.4)], atol=1e-12)
    tiny = ekf.ctrv_transition(x0 + [0, 0, 0, 0, 1e-12], 0.5)
    np.testing.assert_allclose(tiny[:2], got[:2], atol=1e-10)
    # the optional gyro-bias element is carried unchanged
    x6 = np.r_[x0, 0.003]
    np.testing.assert_array_equal(ekf.ctrv_transition(x6, 0.5), np.r_[got, 0.003])


def _finite_difference_jacobian(x, dt_s, step=1e-6):
    F = np.zeros((x.size, x.size))
    for j in range(x.size):
        e = np.zeros(x.size)
        e[j] = step
        diff = ekf.ctrv_transition(x + e, dt_s) - ekf.ctrv_transition(x - e, dt_s)
        diff[2] = ekf.wrap_angle(diff[2])
        F[:, j] = diff / (2.0 * step)
    return F


@pytest.mark.parametrize("yaw_rate_rps", YAW_RATES)
@pytest.mark.parametrize("size", [5, 6])
def test_jacobian_matches_finite_differences(yaw_rate_rps, size):
    x = np.array([3.0, -2.0, 0.7, 13.0, yaw_rate_rps, 0.01])[:size]
    F = ekf.ctrv_jacobian(x, 2.0)
    np.testing.assert_allclose(F, _finite_difference_jacobian(x, 2.0), rtol=1e-6, atol=1e-6)


def test_process_noise_is_symmetric_psd():
    x = np.array([0.0, 0.0, 1.0, 10.0, 0.2, 0.0])
    Q = ekf.ctrv_process_noise(x, 0.1, 2.0, 0.05, 1e-6)
    np.testing.assert_array_equal(Q, Q.T)
    assert np.linalg.eigvalsh(Q).min() > -1e-15
    assert Q[3, 3] == pytest.approx(0.2) and Q[5, 5] == pytest.approx(1e-7)


def test_covariance_stays_symmetric_positive_definite_10000_steps():
    rng = np.random.default_rng(7)
    x = np.array([0.0, 0.0, 0.0, 10.0, 0.0])
    P = ekf.DEFAULT_P0.copy()
    dt_s = 0.01
    for k in range(10_000):
        Q = ekf.ctrv_process_noise(x, dt_s, 1.0, 0.01)
        x, P = ekf.predict(x, P, dt_s, Q)
        x, P = ekf.update(x, P, 10.0 + rng.normal(0.0, 0.05), ekf.H_SPEED, 0.05**2)
        if k % 3 == 0:
            x, P = ekf.update(x, P, 0.2 * np.sin(k / 500) + rng.normal(0.0, 0.01), ekf.H_YAW_RATE, 1e-4)
        if k % 50 == 0 or k == 9_999:
            np.testing.assert_array_equal(P, P.T)
            np.linalg.cholesky(P)  # raises unless positive definite
    assert np.all(np.isfinite(x))


def _simulated_drive(rng, duration_s=40.0, dt_s=0.02, substeps=10):
    """Straight -> circle (0.1 rad/s) -> straight with a speed change; exact truth on a fine grid."""
    t = np.arange(0.0, duration_s + 1e-9, dt_s / substeps)
    yaw_rate = np.where((t >= 5.0) & (t < 25.0), 0.1, 0.0)
    ramp = np.ones(substeps * 50) / (substeps * 50)  # 1 s smoothing of the yaw-rate steps
    yaw_rate = np.convolve(yaw_rate, ramp, mode="same")
    speed = 15.0 + 3.0 * np.tanh((t - 20.0) / 5.0)
    heading = cumulative_trapezoid(yaw_rate, t, initial=0.0)
    x = cumulative_trapezoid(speed * np.cos(heading), t, initial=0.0)
    y = cumulative_trapezoid(speed * np.sin(heading), t, initial=0.0)
    return t[::substeps], np.column_stack([x, y, heading, speed, yaw_rate])[::substeps]


# Sensor simulation: rear wheels with 0.02 m/s white noise, track 1.6 m; gyro with 0.003 rad/s
# noise and a 0.004 rad/s (0.23 deg/s) bias.
TRACK_M, WHEEL_STD, GYRO_STD, GYRO_BIAS = 1.6, 0.02, 0.003, 0.004


def _run_drive(seed):
    rng = np.random.default_rng(seed)
    t, truth = _simulated_drive(rng)
    n = t.size
    rear_left = truth[:, 3] - 0.5 * TRACK_M * truth[:, 4] + rng.normal(0.0, WHEEL_STD, n)
    rear_right = truth[:, 3] + 0.5 * TRACK_M * truth[:, 4] + rng.normal(0.0, WHEEL_STD, n)
    gyro = truth[:, 4] + GYRO_BIAS + rng.normal(0.0, GYRO_STD, n)

    dead_reckoning = np.zeros((n, 5))
    for k in range(1, n):  # raw rear-axle speed and raw gyro, integrated exactly
        raw = np.r_[dead_reckoning[k - 1, :3], 0.5 * (rear_left[k - 1] + rear_right[k - 1]), gyro[k - 1]]
        dead_reckoning[k] = ekf.ctrv_transition(raw, t[k] - t[k - 1])

    results = {}
    # plain 5-state CTRV: the gyro std carries a bias allowance; 6-state: bias is estimated
    for bias_state, gyro_std in ((False, 0.02), (True, GYRO_STD)):
        noise = ekf.EgoMotionNoise(yaw_rate_std_rps=gyro_std, wheel_speed_std_mps=WHEEL_STD)
        x0 = np.zeros(5 + bias_state)  # initialized from the first wheel speeds
        x0[3:5] = 0.5 * (rear_left[0] + rear_right[0]), (rear_right[0] - rear_left[0]) / TRACK_M
        f = ekf.EgoMotionEKF(
            noise, x0=x0, track_width_m=TRACK_M, estimate_gyro_bias=bias_state, history_size=4096
        )
        est = np.zeros((n, 5 + bias_state))
        est[0] = f.x
        for k in range(1, n):
            f.predict(t[k] - t[k - 1])
            f.update_wheel_speeds([rear_left[k], rear_right[k]])
            f.update_yaw_rate(gyro[k])
            est[k] = f.x
        results[bias_state] = (f, est)
    return t, truth, dead_reckoning, results


@pytest.fixture(scope="module", params=[11, 12])
def drive(request):
    return _run_drive(request.param)


def _position_error(a, b):
    return np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])


def test_filter_beats_dead_reckoning_on_noisy_drive(drive):
    t, truth, dead_reckoning, results = drive
    distance_m = np.sum(np.hypot(*np.diff(truth[:, :2], axis=0).T))  # about 600 m
    err_dr = _position_error(dead_reckoning, truth).max()
    err_5 = _position_error(results[False][1], truth).max()
    err_6 = _position_error(results[True][1], truth).max()
    # Stated accuracy over the 40 s / ~600 m drive. Measured on seeds 10..17: raw dead reckoning
    # 46-49 m, 5-state CTRV 16-25 m, 6-state (gyro bias estimated) 1.5-9.3 m maximum error.
    assert err_5 < 0.05 * distance_m
    assert err_6 < 0.025 * distance_m
    assert err_5 < 0.6 * err_dr and err_6 < 0.25 * err_dr
    heading_err_dr = abs(ekf.wrap_angle(dead_reckoning[-1, 2] - truth[-1, 2]))
    assert abs(ekf.wrap_angle(results[True][1][-1, 2] - truth[-1, 2])) < 0.3 * heading_err_dr
    # speed within the wheel-speed noise (the default process noise follows the measurements
    # closely at 50 Hz), and the gyro bias is found
    assert np.sqrt(np.mean((results[True][1][:, 3] - truth[:, 3]) ** 2)) < WHEEL_STD
    assert results[True][1][-1, 5] == pytest.approx(GYRO_BIAS, abs=1.5e-3)


def test_relative_motion_over_one_second_windows(drive):
    t, truth, _, results = drive
    f = results[True][0]
    errors = []
    for t_from in np.arange(2.0, 38.0, 1.0):
        i, j = np.searchsorted(t, [t_from, t_from + 1.0])
        got = np.array(f.relative_motion(t[i], t[j]))
        ref = np.array(ekf.relative_pose(truth[i, :3], truth[j, :3]))
        errors.append(got - ref)
    errors = np.abs(np.array(errors))
    # measured on seeds 10..17: <= 2.3 cm and <= 2.2 mrad over ~15-18 m of travel
    assert errors[:, :2].max() < 0.05
    assert errors[:, 2].max() < 0.005


def test_wheel_speed_measurement_inverts_kinematics():
    speed, yaw_rate, track, base = 12.0, 0.3, 1.6, 2.7
    front = [np.hypot(speed - s * 0.5 * track * yaw_rate, yaw_rate * base) for s in (1, -1)]
    rear = [speed - 0.5 * track * yaw_rate, speed + 0.5 * track * yaw_rate]
    z, H, R = ekf.wheel_speed_measurement(front + rear, track, 0.02, wheelbase_m=base)
    np.testing.assert_allclose(z, [speed, yaw_rate], atol=1e-12)
    np.testing.assert_array_equal(H, ekf.H_SPEED_YAW_RATE)
    np.testing.assert_allclose(np.diag(R), [0.02**2 / 4, 2 * 0.02**2 / track**2])
    z2, _, R2 = ekf.wheel_speed_measurement(rear, track, 0.02)
    np.testing.assert_allclose(z2, [speed, yaw_rate], atol=1e-12)
    assert R2[0, 0] == pytest.approx(0.02**2 / 2)


def test_relative_pose_known_value():
    dx, dy, dh = ekf.relative_pose([10.0, 5.0, np.pi / 2], [10.0, 8.0, np.pi])
    assert (dx, dy, dh) == pytest.approx((3.0, 0.0, np.pi / 2))
    dx, dy, dh = ekf.relative_pose([0.0, 0.0, 3.1], [0.0, 0.0, -3.1])
    assert dh == pytest.approx(2 * np.pi - 6.2)


def test_class_noise_free_circle_relative_motion():
    f = ekf.EgoMotionEKF(x0=[0.0, 0.0, 0.0, 10.0, 0.1])
    for _ in range(100):
        f.predict(0.01)
        f.update_speed(10.0)
        f.update_yaw_rate(0.1)
    dx, dy, dh = f.relative_motion(0.0, 1.0)
    assert (dx, dy, dh) == pytest.approx((100 * np.sin(0.1), 100 * (1 - np.cos(0.1)), 0.1), abs=1e-9)
    mid = f.pose_at(0.505)
    assert mid[2] == pytest.approx(0.0505, abs=1e-9)
    with pytest.raises(ValueError, match="outside the stored pose history"):
        f.relative_motion(-1.0, 0.5)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: ekf.ctrv_transition(np.zeros(4), 0.1), r"x must have shape \(5,\)"),
        (lambda: ekf.ctrv_transition(np.zeros((5, 1)), 0.1), "x must have shape"),
        (lambda: ekf.ctrv_transition(np.zeros(5), -0.1), "dt_s must be finite and >= 0"),
        (lambda: ekf.ctrv_transition(np.zeros(5), np.nan), "dt_s must be finite"),
        (lambda: ekf.ctrv_transition(np.zeros(5), [0.1, 0.2]), "dt_s must be a scalar"),
        (lambda: ekf.ctrv_jacobian([0, 0, np.nan, 1, 0], 0.1), "x must be finite"),
        (lambda: ekf.predict(np.zeros(5), np.eye(4), 0.1, np.eye(5)), r"P must have shape \(5, 5\)"),
        (lambda: ekf.predict(np.zeros(5), np.eye(5), 0.1, np.full((5, 5), np.inf)), "Q must be finite"),
        (lambda: ekf.predict(np.zeros(5), np.triu(np.ones((5, 5))), 0.1, np.eye(5)), "P must be symmetric"),
        (
            lambda: ekf.update(np.zeros(5), np.eye(5), [1.0], np.ones((2, 5)), 1.0),
            r"H must have shape \(1, 5\)",
        ),
        (lambda: ekf.update(np.zeros(5), np.eye(5), [np.nan], ekf.H_SPEED, 1.0), "z must be finite"),
        (lambda: ekf.update(np.zeros(5), np.zeros((5, 5)), [1.0], ekf.H_SPEED, 0.0), "not positive definite"),
        (
            lambda: ekf.ctrv_process_noise(np.zeros(5), 0.1, -1.0, 0.1),
            "accel_psd_m2ps3 must be finite and >= 0",
        ),
        (lambda: ekf.wheel_speed_measurement([1.0, 2.0, 3.0], 1.6, 0.02), r"shape \(2,\) or \(4,\)"),
        (lambda: ekf.wheel_speed_measurement([1.0] * 4, 1.6, 0.02), "need a finite wheelbase_m"),
        (lambda: ekf.wheel_speed_measurement([1.0, 1.0], 0.0, 0.02), "track_width_m must be finite and > 0"),
        (
            lambda: ekf.EgoMotionNoise(speed_std_mps=0.0),
            r"EgoMotionNoise.speed_std_mps = 0.0: Input should be greater than 0",
        ),
        (lambda: ekf.EgoMotionEKF(x0=np.zeros(5), estimate_gyro_bias=True), r"x0 must have shape \(6,\)"),
        (lambda: ekf.EgoMotionEKF().predict(-1.0), "dt_s must be finite and >= 0"),
        (lambda: ekf.EgoMotionEKF().update_speed(np.inf), "z must be finite"),
    ],
)
def test_bad_input_raises_value_error(call, message):
    with pytest.raises(ValueError, match=message):
        call()
