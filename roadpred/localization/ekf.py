"""Ego-motion extended Kalman filter with the CTRV model (paper, section "Grid Mapping").

The grid map needs the motion of the ego vehicle between radar scans. Following the paper, an
extended Kalman filter with the CTRV model (constant turn rate and velocity, Schubert et al. 2008)
fuses wheel speeds and the yaw-rate sensor.

Frames and state
----------------
The state lives in a local *odometry frame*: a right-handed x/y plane [m] fixed to the ground, whose
origin and axes are the ego pose at filter start (by default). The ego reference point is the rear
axle centre (docs/frames.md body frame), which moves along the vehicle's longitudinal axis for a
front-steered car, so the CTRV velocity vector points along the heading.

Symbols (used only inside this module)
--------------------------------------
x : (n,) float, n = 5 or 6
    state ``[x_m, y_m, heading_rad, speed_mps, yaw_rate_rps]``: rear-axle position in the odometry
    frame [m], heading counter-clockwise from the odometry x axis [rad, wrapped to [-pi, pi)],
    longitudinal speed [m/s], yaw rate [rad/s]. Optionally (n = 6) ``gyro_bias_rps`` appended: the
    additive offset of the yaw-rate sensor [rad/s], a random walk (an extension beyond the paper's
    CTRV state, off by default; see :class:`EgoMotionEKF`).
P : (n, n) float
    state covariance [units of x squared, e.g. m^2, rad^2, (m/s)^2].
F : (n, n) float
    Jacobian d f(x) / d x of the CTRV transition f over one step ``dt_s``.
Q : (n, n) float
    process-noise covariance added over one step (:func:`ctrv_process_noise`).
z : (M,) float
    measurement vector.
H : (M, n) float
    measurement matrix; all measurements here are linear in x, so no measurement Jacobian is needed.
R : (M, M) float
    measurement-noise covariance [units of z squared].
K : (n, M) float
    Kalman gain ``P H^T S^-1`` with innovation covariance ``S = H P H^T + R``.

Measurement models (H for n = 5; with n = 6 a zero column is appended except where noted)
-----------------------------------------------------------------------------------------
* rear-axle speed (or any speed sensor at the rear axle): ``z = [speed_mps]``,
  ``H = [[0, 0, 0, 1, 0]]``, ``R = [[speed_std_mps^2]]`` (:data:`H_SPEED`).
* yaw-rate sensor (gyro): ``z = [yaw_rate_rps]``, ``H = [[0, 0, 0, 0, 1]]``,
  ``R = [[yaw_rate_std_rps^2]]`` (:data:`H_YAW_RATE`); with the bias state
  ``H = [[0, 0, 0, 0, 1, 1]]`` (:data:`H_YAW_RATE_WITH_BIAS`). Without the bias state a gyro bias
  is unmodelled: give the gyro a standard deviation that includes an allowance for it; the
  bias-free wheel-speed yaw rate then pulls the estimate part of the way back.
* wheel speeds (:func:`wheel_speed_measurement`): ``z = [speed_mps, yaw_rate_rps]`` with
  ``H = [[0, 0, 0, 1, 0], [0, 0, 0, 0, 1]]`` and diagonal ``R``. Rear wheels at body positions
  ``(0, +-b/2)`` move at ``v -+ w b/2``, so ``v = (v_rl + v_rr)/2`` and ``w = (v_rr - v_rl)/b``
  (track width ``b``); their noises are uncorrelated for independent, equal wheel noise.

Process model: CTRV with white-noise longitudinal acceleration and yaw acceleration, and a
random-walk gyro bias when present (:func:`ctrv_process_noise`).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from roadpred.checked import NonNegative, Positive, checked_config

STATE_SIZE = 5
H_SPEED = np.array([[0.0, 0.0, 0.0, 1.0, 0.0]])
"""(1, 5) measurement matrix of a rear-axle speed measurement."""
H_YAW_RATE = np.array([[0.0, 0.0, 0.0, 0.0, 1.0]])
"""(1, 5) measurement matrix of a yaw-rate measurement."""
H_SPEED_YAW_RATE = np.vstack([H_SPEED, H_YAW_RATE])
"""(2, 5) measurement matrix of a combined ``[speed_mps, yaw_rate_rps]`` measurement."""
H_YAW_RATE_WITH_BIAS = np.array([[0.0, 0.0, 0.0, 0.0, 1.0, 1.0]])
"""(1, 6) measurement matrix of a yaw-rate-sensor reading when the gyro bias is a state."""


def pad_measurement_matrix(H, state_size: int) -> np.ndarray:
    """Append zero columns to a 5-state ``H`` (M, 5) for a state of ``state_size`` elements."""
    H = np.atleast_2d(np.asarray(H, dtype=float))
    if state_size < H.shape[1]:
        raise ValueError(f"state_size={state_size} is smaller than H's {H.shape[1]} columns")
    return np.hstack([H, np.zeros((H.shape[0], state_size - H.shape[1]))])


# Below this |u| = |yaw_rate * dt / 2| [rad] the derivative of sin(u)/u uses its Taylor series; the
# first neglected term is u^7/45360 < 1e-18, the closed form would lose ~eps/u^2 relative digits.
_SERIES_LIMIT = 1e-2


def wrap_angle(angle_rad):
    """Wrap angles [rad] to [-pi, pi). Works on floats and arrays of any shape."""
    return (np.asarray(angle_rad, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def _finite_array(value, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite (no NaN or inf), got {arr!r}")
    return arr


def _check_state(value, name: str = "x") -> np.ndarray:
    arr = _finite_array(value, name)
    if arr.shape not in ((STATE_SIZE,), (STATE_SIZE + 1,)):
        raise ValueError(
            f"{name} must have shape (5,) [x_m, y_m, heading_rad, speed_mps, yaw_rate_rps] or (6,) with "
            f"gyro_bias_rps appended, got {arr.shape}"
        )
    return arr


def _check_dt(dt_s) -> float:
    if isinstance(dt_s, bool | str | bytes) or np.ndim(dt_s) != 0:
        raise ValueError(f"dt_s must be a scalar number of seconds, got {dt_s!r}")
    dt = float(dt_s)
    if not np.isfinite(dt) or dt < 0.0:
        raise ValueError(f"dt_s must be finite and >= 0 s, got {dt_s!r}")
    return dt


def _check_covariance(value, name: str, size: int) -> np.ndarray:
    cov = _finite_array(value, name, (size, size))
    if np.max(np.abs(cov - cov.T)) > 1e-9 * max(1.0, np.max(np.abs(cov))):
        raise ValueError(f"{name} must be symmetric")
    if np.min(np.diagonal(cov)) < 0.0:
        raise ValueError(f"{name} must have a non-negative diagonal, got {np.diag(cov)!r}")
    return cov


def _sinc_half(theta: np.ndarray) -> np.ndarray:
    """``sin(theta/2) / (theta/2)``, exact 1 at 0 (numpy's normalized sinc, no division by zero)."""
    return np.sinc(theta / (2.0 * np.pi))


def _sinc_half_derivative(theta: float) -> float:
    """``d/dtheta [sin(theta/2) / (theta/2)]``, Taylor series near 0 to avoid cancellation."""
    u = 0.5 * theta
    if abs(u) < _SERIES_LIMIT:
        u2 = u * u
        dc_du = -u / 3.0 + u * u2 / 30.0 - u * u2 * u2 / 840.0
    else:
        dc_du = (u * np.cos(u) - np.sin(u)) / (u * u)
    return 0.5 * dc_du


def ctrv_transition(x, dt_s) -> np.ndarray:
    """Propagate a CTRV state exactly along its arc for ``dt_s`` seconds.

    The displacement is written in chord form, ``L * c(theta) * (cos phi, sin phi)`` with travelled
    distance ``L = v dt``, turn ``theta = w dt``, chord direction ``phi = heading + theta/2`` and
    ``c(theta) = sin(theta/2)/(theta/2)``. This equals the textbook
    ``v/w (sin(heading + theta) - sin(heading), ...)`` but has no division by the yaw rate: the
    straight-line limit ``w -> 0`` is the same formula with ``c = 1``.

    Parameters
    ----------
    x : (5,) or (6,) float
        ``[x_m, y_m, heading_rad, speed_mps, yaw_rate_rps(, gyro_bias_rps)]``.
    dt_s : float
        Step length [s], >= 0.

    Returns
    -------
    (5,) or (6,) float
        New state; heading wrapped to [-pi, pi), speed, yaw rate (and gyro bias) unchanged.
    """
    x = _check_state(x)
    dt = _check_dt(dt_s)
    heading, speed, yaw_rate = x[2], x[3], x[4]
    theta = yaw_rate * dt
    chord = speed * dt * _sinc_half(theta)
    phi = heading + 0.5 * theta
    x_new = x.copy()
    x_new[0] += chord * np.cos(phi)
    x_new[1] += chord * np.sin(phi)
    x_new[2] = wrap_angle(heading + theta)
    return x_new


def ctrv_jacobian(x, dt_s) -> np.ndarray:
    """Analytic Jacobian ``F = d ctrv_transition(x, dt) / d x``, (5, 5) or (6, 6) like ``x``.

    Derived from the chord form of :func:`ctrv_transition`; the yaw-rate column uses the derivative
    of ``sin(u)/u`` with a Taylor series for small ``u``, so it is exact and smooth through w = 0.
    """
    x = _check_state(x)
    dt = _check_dt(dt_s)
    heading, speed, yaw_rate = x[2], x[3], x[4]
    theta = yaw_rate * dt
    c = float(_sinc_half(theta))
    dc = _sinc_half_derivative(theta)
    phi = heading + 0.5 * theta
    cos_phi, sin_phi = np.cos(phi), np.sin(phi)
    travel = speed * dt
    F = np.eye(x.shape[0])
    F[0, 2] = -travel * c * sin_phi
    F[1, 2] = travel * c * cos_phi
    F[0, 3] = dt * c * cos_phi
    F[1, 3] = dt * c * sin_phi
    F[0, 4] = travel * dt * (dc * cos_phi - 0.5 * c * sin_phi)
    F[1, 4] = travel * dt * (dc * sin_phi + 0.5 * c * cos_phi)
    F[2, 4] = dt
    return F


def ctrv_process_noise(
    x, dt_s, accel_psd_m2ps3: float, yaw_accel_psd_rad2ps3: float, gyro_bias_psd_rad2ps3: float = 0.0
) -> np.ndarray:
    """Process-noise covariance Q (n, n) of one CTRV step, n = len(x).

    Speed and yaw rate are driven by continuous white noise: longitudinal acceleration with spectral
    density ``accel_psd_m2ps3`` [(m/s^2)^2/Hz = m^2/s^3] and yaw acceleration with density
    ``yaw_accel_psd_rad2ps3`` [rad^2/s^3]. Integrated over ``dt`` each gives the standard
    continuous-white-noise block ``q [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` for (position along the
    chord direction, speed) and for (heading, yaw rate). The turn within one step is neglected in
    the noise (standard linearization); the lateral position receives uncertainty through F. With a
    gyro-bias state, the bias is a random walk: ``Q[5, 5] = gyro_bias_psd_rad2ps3 * dt``.

    Parameters
    ----------
    x : (5,) or (6,) float
        State at the start of the step (heading, yaw rate give the chord direction).
    dt_s : float
        Step length [s], >= 0.
    accel_psd_m2ps3, yaw_accel_psd_rad2ps3, gyro_bias_psd_rad2ps3 : float
        Non-negative spectral densities [m^2/s^3], [rad^2/s^3], [rad^2/s^3] (the last is used only
        for a 6-element state).
    """
    x = _check_state(x)
    dt = _check_dt(dt_s)
    densities = (
        ("accel_psd_m2ps3", accel_psd_m2ps3),
        ("yaw_accel_psd_rad2ps3", yaw_accel_psd_rad2ps3),
        ("gyro_bias_psd_rad2ps3", gyro_bias_psd_rad2ps3),
    )
    for name, value in densities:
        if not np.isfinite(value) or value < 0.0:
            raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    phi = x[2] + 0.5 * x[4] * dt
    u = np.array([np.cos(phi), np.sin(phi)])
    dt2, dt3 = dt * dt, dt * dt * dt
    qa, qw = float(accel_psd_m2ps3), float(yaw_accel_psd_rad2ps3)
    Q = np.zeros((x.shape[0], x.shape[0]))
    Q[0:2, 0:2] = qa * dt3 / 3.0 * np.outer(u, u)
    Q[0:2, 3] = Q[3, 0:2] = qa * dt2 / 2.0 * u
    Q[3, 3] = qa * dt
    Q[2, 2] = qw * dt3 / 3.0
    Q[2, 4] = Q[4, 2] = qw * dt2 / 2.0
    Q[4, 4] = qw * dt
    if x.shape[0] > STATE_SIZE:
        Q[5, 5] = float(gyro_bias_psd_rad2ps3) * dt
    return Q


def predict(x, P, dt_s, Q) -> tuple[np.ndarray, np.ndarray]:
    """EKF prediction: ``x' = f(x)``, ``P' = F P F^T + Q``.

    Parameters
    ----------
    x : (n,) float, n = 5 or 6
        State (module docstring).
    P : (n, n) float
        State covariance.
    dt_s : float
        Step length [s], >= 0.
    Q : (n, n) float
        Process noise over this step, e.g. from :func:`ctrv_process_noise`.

    Returns
    -------
    x : (n,) float, P : (n, n) float
        Predicted state and covariance (P symmetrized).
    """
    x = _check_state(x)
    P = _check_covariance(P, "P", x.shape[0])
    Q = _check_covariance(Q, "Q", x.shape[0])
    dt = _check_dt(dt_s)
    F = ctrv_jacobian(x, dt)
    x_new = ctrv_transition(x, dt)
    P_new = F @ P @ F.T + Q
    return x_new, 0.5 * (P_new + P_new.T)


def update(x, P, z, H, R) -> tuple[np.ndarray, np.ndarray]:
    """Kalman measurement update with the Joseph-form covariance.

    ``S = H P H^T + R``, ``K = P H^T S^-1``, ``x' = x + K (z - H x)``,
    ``P' = (I - K H) P (I - K H)^T + K R K^T`` (stays symmetric positive semi-definite under
    round-off, unlike ``(I - K H) P``). The innovation is not angle-wrapped: the measurements of this
    module are speeds and yaw rates.

    Parameters
    ----------
    x : (n,) float, n = 5 or 6
        State.
    P : (n, n) float
        State covariance.
    z : (M,) float
        Measurement (a scalar is accepted for M = 1).
    H : (M, n) float
        Measurement matrix.
    R : (M, M) float
        Measurement noise covariance (a scalar variance is accepted for M = 1), positive definite.

    Returns
    -------
    x : (n,) float, P : (n, n) float
        Updated state (heading wrapped) and covariance.
    """
    x = _check_state(x)
    n = x.shape[0]
    P = _check_covariance(P, "P", n)
    z = np.atleast_1d(_finite_array(z, "z"))
    if z.ndim != 1:
        raise ValueError(f"z must be a 1-D measurement vector, got shape {z.shape}")
    m = z.shape[0]
    H = _finite_array(H, "H", (m, n))
    R = _check_covariance(np.atleast_2d(np.asarray(R, dtype=float)), "R", m)
    S = H @ P @ H.T + R
    try:
        np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        raise ValueError("innovation covariance H P H^T + R is not positive definite; check R") from None
    K = np.linalg.solve(S, H @ P).T
    x_new = x + K @ (z - H @ x)
    x_new[2] = wrap_angle(x_new[2])
    I_KH = np.eye(n) - K @ H
    P_new = I_KH @ P @ I_KH.T + K @ R @ K.T
    return x_new, 0.5 * (P_new + P_new.T)


def wheel_speed_measurement(
    wheel_speeds_mps, track_width_m: float, wheel_speed_std_mps: float, wheelbase_m: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Turn wheel speeds into a ``[speed_mps, yaw_rate_rps]`` measurement ``(z, H, R)``.

    Kinematic (no-slip) model, forward driving, unsigned wheel speeds. Rear wheels at body positions
    ``(0, +-b/2)``: ``v = (v_rl + v_rr)/2``, ``w = (v_rr - v_rl)/b``. Front wheels at
    ``(l, +-b/2)`` roll along their steering direction at speed ``|(v -+ w b/2, w l)|``, so each gives
    the rear-axle speed ``sqrt(v_f^2 - (w l)^2) +- w b/2`` (w from the rear wheels); the speed is the
    mean of all available per-wheel estimates.

    Parameters
    ----------
    wheel_speeds_mps : (2,) or (4,) float
        ``[rear_left, rear_right]`` or ``[front_left, front_right, rear_left, rear_right]`` [m/s].
    track_width_m : float
        Distance between the left and right wheels ``b`` [m], > 0.
    wheel_speed_std_mps : float
        Standard deviation of one wheel speed [m/s], > 0, independent between wheels.
    wheelbase_m : float, optional
        Front-to-rear axle distance ``l`` [m]; required with four wheel speeds.

    Returns
    -------
    z : (2,) float
        ``[speed_mps, yaw_rate_rps]``.
    H : (2, 5) float
        :data:`H_SPEED_YAW_RATE`.
    R : (2, 2) float
        ``diag(sigma^2 / n, 2 sigma^2 / b^2)`` with ``n`` wheels in the speed mean (the small
        correlation through the front-wheel ``(w l)^2`` term is neglected).
    """
    speeds = _finite_array(wheel_speeds_mps, "wheel_speeds_mps")
    if speeds.shape not in ((2,), (4,)):
        raise ValueError(f"wheel_speeds_mps must have shape (2,) or (4,), got {speeds.shape}")
    if not np.isfinite(track_width_m) or track_width_m <= 0.0:
        raise ValueError(f"track_width_m must be finite and > 0, got {track_width_m!r}")
    if not np.isfinite(wheel_speed_std_mps) or wheel_speed_std_mps <= 0.0:
        raise ValueError(f"wheel_speed_std_mps must be finite and > 0, got {wheel_speed_std_mps!r}")
    rear_left, rear_right = speeds[-2], speeds[-1]
    yaw_rate = (rear_right - rear_left) / track_width_m
    estimates = [rear_left + 0.5 * yaw_rate * track_width_m, rear_right - 0.5 * yaw_rate * track_width_m]
    if speeds.shape == (4,):
        if wheelbase_m is None or not np.isfinite(wheelbase_m) or wheelbase_m <= 0.0:
            raise ValueError(f"four wheel speeds need a finite wheelbase_m > 0, got {wheelbase_m!r}")
        lateral_sq = (yaw_rate * wheelbase_m) ** 2
        half_track_turn = 0.5 * yaw_rate * track_width_m
        estimates.append(np.sqrt(max(speeds[0] ** 2 - lateral_sq, 0.0)) + half_track_turn)
        estimates.append(np.sqrt(max(speeds[1] ** 2 - lateral_sq, 0.0)) - half_track_turn)
    z = np.array([np.mean(estimates), yaw_rate])
    var = wheel_speed_std_mps**2
    R = np.diag([var / len(estimates), 2.0 * var / track_width_m**2])
    return z, H_SPEED_YAW_RATE.copy(), R


def relative_pose(pose_from, pose_to) -> tuple[float, float, float]:
    """Motion from ``pose_from`` to ``pose_to`` expressed in the ego frame of ``pose_from``.

    Parameters
    ----------
    pose_from, pose_to : (3,) float
        ``[x_m, y_m, heading_rad]`` in one common frame.

    Returns
    -------
    dx_m, dy_m : float
        Position of ``pose_to`` in the ego frame at ``pose_from`` (x forward, y left) [m].
    dheading_rad : float
        Heading change, wrapped to [-pi, pi).

    A static point at ``p_old`` (ego frame at ``pose_from``) is at
    ``Rot(-dheading) @ (p_old - [dx_m, dy_m])`` in the ego frame at ``pose_to``: this is the shift a
    vehicle-centred grid map applies between two scans.
    """
    a = _finite_array(pose_from, "pose_from", (3,))
    b = _finite_array(pose_to, "pose_to", (3,))
    ddx, ddy = b[0] - a[0], b[1] - a[1]
    c, s = np.cos(a[2]), np.sin(a[2])
    return float(c * ddx + s * ddy), float(-s * ddx + c * ddy), float(wrap_angle(b[2] - a[2]))


@checked_config
class EgoMotionNoise:
    """Noise parameters of :class:`EgoMotionEKF`.

    Checked when built (:mod:`roadpred.checked`): a bad value raises a one-line
    :class:`~roadpred.errors.ConfigError` (a ``ValueError``) naming the field.
    """

    #: longitudinal-acceleration white-noise spectral density [m^2/s^3]
    accel_psd_m2ps3: NonNegative = 1.0
    #: yaw-acceleration white-noise spectral density [rad^2/s^3]
    yaw_accel_psd_rad2ps3: NonNegative = 0.01
    #: default standard deviation of a rear-axle speed measurement [m/s]
    speed_std_mps: Positive = 0.05
    #: default standard deviation of a yaw-rate-sensor reading [rad/s]; without the bias state it should
    #: include an allowance for the gyro bias
    yaw_rate_std_rps: Positive = 0.01
    #: standard deviation of one wheel-speed reading [m/s]
    wheel_speed_std_mps: Positive = 0.03
    #: random-walk spectral density of the gyro bias [rad^2/s^3] (bias state only)
    gyro_bias_psd_rad2ps3: NonNegative = 1e-8
    #: initial standard deviation of the gyro bias [rad/s] (bias state only)
    gyro_bias_std_rps: Positive = 0.01


DEFAULT_P0 = np.diag([1e-6, 1e-6, 1e-8, 4.0, 0.01])
"""Default initial covariance (5, 5): the start pose defines the odometry frame (tiny variances keep
P positive definite), speed +-2 m/s and yaw rate +-0.1 rad/s unknown."""


class EgoMotionEKF:
    """Thin stateful wrapper over :func:`predict` / :func:`update` with a pose history.

    Parameters
    ----------
    noise : EgoMotionNoise, optional
        Process and measurement noise (default ``EgoMotionNoise()``).
    x0 : (n,) float, optional
        Initial state (default: zero pose, speed, yaw rate and bias).
    P0 : (n, n) float, optional
        Initial covariance (default :data:`DEFAULT_P0`, plus ``gyro_bias_std_rps^2`` for the bias).
    time_s : float
        Time of ``x0`` on the simulation clock [s].
    track_width_m : float
        Rear track width for :meth:`update_wheel_speeds` [m].
    wheelbase_m : float, optional
        Wheelbase, needed only for four wheel speeds [m].
    estimate_gyro_bias : bool
        Append ``gyro_bias_rps`` to the state (n = 6). The paper's filter is the plain 5-state CTRV
        (the default); the bias state makes a gyro offset observable against the wheel-speed yaw
        rate, which matters on long drives (see tests/localization/test_ekf.py).
    history_size : int
        Number of past (time, pose) entries kept for :meth:`relative_motion`.
    """

    def __init__(
        self,
        noise: EgoMotionNoise | None = None,
        x0=None,
        P0=None,
        time_s: float = 0.0,
        track_width_m: float = 1.6,
        wheelbase_m: float | None = None,
        estimate_gyro_bias: bool = False,
        history_size: int = 1024,
    ) -> None:
        self.noise = noise if noise is not None else EgoMotionNoise()
        n = STATE_SIZE + int(bool(estimate_gyro_bias))
        self._x = np.zeros(n) if x0 is None else _finite_array(x0, "x0", (n,)).copy()
        self._x[2] = wrap_angle(self._x[2])
        if P0 is None:
            P0 = np.zeros((n, n))
            P0[:STATE_SIZE, :STATE_SIZE] = DEFAULT_P0
            if n > STATE_SIZE:
                P0[5, 5] = self.noise.gyro_bias_std_rps**2
        self._P = _check_covariance(P0, "P0", n).copy()
        if not np.isfinite(time_s):
            raise ValueError(f"time_s must be finite, got {time_s!r}")
        if not np.isfinite(track_width_m) or track_width_m <= 0.0:
            raise ValueError(f"track_width_m must be finite and > 0, got {track_width_m!r}")
        if int(history_size) < 2:
            raise ValueError(f"history_size must be >= 2, got {history_size!r}")
        self.track_width_m = float(track_width_m)
        self.wheelbase_m = wheelbase_m
        self._h_speed = pad_measurement_matrix(H_SPEED, n)
        self._h_gyro = H_YAW_RATE_WITH_BIAS if n > STATE_SIZE else H_YAW_RATE
        self._time_s = float(time_s)
        # (time_s, x_m, y_m, unwrapped heading_rad) of the motion-integrated pose (see pose_at)
        self._history: deque[tuple[float, float, float, float]] = deque(maxlen=int(history_size))
        self._history.append((self._time_s, float(self._x[0]), float(self._x[1]), float(self._x[2])))

    @property
    def x(self) -> np.ndarray:
        """(n,) current state (a copy)."""
        return self._x.copy()

    @property
    def P(self) -> np.ndarray:
        """(n, n) current covariance (a copy)."""
        return self._P.copy()

    @property
    def time_s(self) -> float:
        """Time of the current estimate [s]."""
        return self._time_s

    @property
    def pose(self) -> np.ndarray:
        """(3,) current ``[x_m, y_m, heading_rad]`` in the odometry frame."""
        return self._x[:3].copy()

    def predict(self, dt_s: float) -> None:
        """Advance the estimate by ``dt_s`` seconds (>= 0)."""
        dt = _check_dt(dt_s)
        noise = self.noise
        Q = ctrv_process_noise(
            self._x, dt, noise.accel_psd_m2ps3, noise.yaw_accel_psd_rad2ps3, noise.gyro_bias_psd_rad2ps3
        )
        if dt > 0.0:
            _, x_m, y_m, heading = self._history[-1]
            moved = ctrv_transition([x_m, y_m, heading, self._x[3], self._x[4]], dt)
            self._history.append((self._time_s + dt, moved[0], moved[1], heading + self._x[4] * dt))
        self._x, self._P = predict(self._x, self._P, dt, Q)
        self._time_s += dt

    def _update(self, z, H, R) -> None:
        self._x, self._P = update(self._x, self._P, z, H, R)

    def update_speed(self, speed_mps: float, std_mps: float | None = None) -> None:
        """Fuse a rear-axle speed [m/s] (std default ``noise.speed_std_mps``)."""
        std = self.noise.speed_std_mps if std_mps is None else std_mps
        self._update(speed_mps, self._h_speed, std**2)

    def update_yaw_rate(self, yaw_rate_rps: float, std_rps: float | None = None) -> None:
        """Fuse a yaw-rate-sensor reading [rad/s] (std default ``noise.yaw_rate_std_rps``)."""
        std = self.noise.yaw_rate_std_rps if std_rps is None else std_rps
        self._update(yaw_rate_rps, self._h_gyro, std**2)

    def update_wheel_speeds(self, wheel_speeds_mps) -> None:
        """Fuse (2,) rear or (4,) [FL, FR, RL, RR] wheel speeds [m/s] (:func:`wheel_speed_measurement`)."""
        z, H, R = wheel_speed_measurement(
            wheel_speeds_mps, self.track_width_m, self.noise.wheel_speed_std_mps, self.wheelbase_m
        )
        self._update(z, pad_measurement_matrix(H, self._x.shape[0]), R)

    def pose_at(self, time_s: float) -> np.ndarray:
        """(3,) motion-integrated pose ``[x_m, y_m, heading_rad]`` at ``time_s``.

        Each :meth:`predict` advances this pose along the CTRV arc with the filter's current speed
        and yaw rate. Unlike :attr:`pose`, it ignores the position/heading corrections that
        speed and yaw-rate updates make through the cross-covariances of P (retroactive, not
        motion), so differences between two times are smooth: the right input for shifting a grid
        map. Linear interpolation between steps; the heading is unwrapped. Raises ``ValueError``
        outside the stored history (the last ``history_size`` steps).
        """
        hist = np.asarray(self._history)
        t0, t1 = hist[0, 0], hist[-1, 0]
        if not np.isfinite(time_s) or time_s < t0 - 1e-9 or time_s > t1 + 1e-9:
            raise ValueError(f"time_s={time_s!r} is outside the stored pose history [{t0}, {t1}] s")
        if hist.shape[0] == 1:
            return hist[0, 1:].copy()
        return np.array([np.interp(time_s, hist[:, 0], hist[:, k]) for k in (1, 2, 3)])

    def relative_motion(self, t_from_s: float, t_to_s: float) -> tuple[float, float, float]:
        """Ego motion ``(dx_m, dy_m, dheading_rad)`` from ``t_from_s`` to ``t_to_s``.

        Expressed in the ego frame at ``t_from_s`` (see :func:`relative_pose` for how to shift a grid
        map with it).
        """
        return relative_pose(self.pose_at(t_from_s), self.pose_at(t_to_s))
