"""The human driver's lateral position in the lane: lane keeping, curve cutting, oncoming vehicles.

The ego's rear axle follows its lane centre plus a lateral offset ``y(s)`` over road station ``s``
(left positive) that a per-sequence driver produces (:class:`DriverParams`, drawn by
:func:`sample_driver` from the scene's ``[driver]`` ranges, docs/realism.md cites them):

1. **Stochastic lane keeping**, two levels (the structure of Neis & Beyerer 2024, a coarse Markov
   offset profile plus fine movements fitted to real drives): a slow drift and a fast corrective
   motion, each a third-order Gauss-Markov process in time (white noise through three equal
   first-order lags; :func:`gauss_markov`), independent, with ``drift_sd**2 + correction_sd**2 =
   sdlp**2`` (SDLP on a straight). Third order makes the offset's second derivative continuous, so
   the path built from it is C2 and the lateral acceleration the wander adds stays small (its SD is
   ``sd / tau**2`` per component).
2. **Curve cutting**: an inward offset ``curve_cut * v^2 kappa`` proportional to the lateral
   acceleration of the lane centre at the planned speed (it grows with curvature and speed),
   previewed by ``preview_s`` and smoothed over ``preview_s`` (drivers begin to cut before the
   curve, from the look-ahead curvature).
3. **Oncoming vehicles**: while one passes, a smooth bump of ``oncoming_shift`` to the right
   (Gaussian in time, sigma ``meeting_time_s``: onset about 2 s before the meeting, back about 2 s
   after). The traffic is known only after the drive, so :func:`pass_oncoming` runs after
   :func:`roadpred.world.traffic.simulate_drive`: it finds when each oncoming vehicle passes the ego,
   adds the bumps over station, rebuilds the path and re-derives the ego trace at the same road
   stations and speeds (the traffic saw the unshifted ego, at most ``oncoming_shift`` away laterally).
4. **Stays in its lane**: the sum passes a smooth saturation (:func:`soft_limit`) at
   ``(lane_width - EGO_WIDTH_M) / 2 - LANE_MARGIN_M``, so the car body keeps inside the ego lane.

Time and station are linked by the planned speed along the lane centre (the speed profile of the
scene's ego limits, :func:`planned_speed`); a drive slowed by a leader takes the same offsets per
station.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.linalg import solve_discrete_lyapunov
from scipy.ndimage import gaussian_filter1d
from scipy.signal import lfilter

from roadpred.scene.drive import DriverConfig, EgoConfig
from roadpred.world.ego import EgoPath, EgoTrace, build_ego_path, speed_profile
from roadpred.world.road import Road
from roadpred.world.traffic import AGENT_KINDS, TrafficTrace

#: width of the ego's body [m] (a mid-size passenger car, 1.75-1.85 m without mirrors)
EGO_WIDTH_M = 1.8
#: the body keeps at least this far inside the lane boundary (the marking's centre line) [m]
LANE_MARGIN_M = 0.1
#: time step of the lane-keeping processes [s]
PROCESS_DT_S = 0.05
#: stages of the Gauss-Markov lag chain (3: continuous second derivative)
GM_ORDER = 3


@dataclass(frozen=True)
class DriverParams:
    """One driver, drawn per sequence (offsets in metres, times in seconds).

    ``curve_cut_s2`` is the inward offset per lateral acceleration [m / (m/s^2)]; ``noise_seed``
    seeds the two lane-keeping processes (drawn from the driver stream, so the build is a
    deterministic function of these parameters).
    """

    drift_sd_m: float
    drift_time_s: float
    correction_sd_m: float
    correction_time_s: float
    curve_cut_s2: float
    preview_s: float
    oncoming_shift_m: float
    meeting_time_s: float
    noise_seed: int

    @property
    def sdlp_m(self) -> float:
        """SDLP of the lane keeping on a straight (before the lane limit) [m]."""
        return float(np.hypot(self.drift_sd_m, self.correction_sd_m))


def sample_driver(cfg: DriverConfig, rng: np.random.Generator) -> DriverParams | None:
    """Draw the driver from the scene's ranges (uniform); None when ``cfg.enabled`` is false."""
    if not cfg.enabled:
        return None
    sdlp = float(rng.uniform(cfg.sdlp_min_m, cfg.sdlp_max_m))
    corr = min(cfg.correction_sd_m, sdlp)
    return DriverParams(
        drift_sd_m=float(np.sqrt(sdlp**2 - corr**2)),
        drift_time_s=cfg.drift_time_s,
        correction_sd_m=corr,
        correction_time_s=cfg.correction_time_s,
        curve_cut_s2=float(rng.uniform(cfg.curve_cut_min_s2, cfg.curve_cut_max_s2)),
        preview_s=cfg.preview_s,
        oncoming_shift_m=float(rng.uniform(cfg.oncoming_shift_min_m, cfg.oncoming_shift_max_m)),
        meeting_time_s=cfg.meeting_time_s,
        noise_seed=int(rng.integers(0, 2**63 - 1)),
    )


# ------------------------------------------------------------------------------------ the processes
def _lag_chain(dt_s: float, tau_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State-space (A, B) of GM_ORDER equal discrete first-order lags and the output's stationary
    variance for unit white input (discrete Lyapunov equation)."""
    a = float(np.exp(-dt_s / tau_s))
    n = GM_ORDER
    A = np.zeros((n, n))
    B = np.zeros(n)
    for i in range(n):  # x_i' = a x_i + (1 - a) x_{i-1}'  (x_0' = a x_0 + w)
        B[i] = (1.0 - a) ** i
        for j in range(i + 1):
            A[i, j] = a * (1.0 - a) ** (i - j)
    P = solve_discrete_lyapunov(A, np.outer(B, B))
    return A, B, P


def gauss_markov(n: int, dt_s: float, sd_m: float, tau_s: float, rng: np.random.Generator) -> np.ndarray:
    """A stationary third-order Gauss-Markov process: ``n`` samples every ``dt_s`` [s] -> (n,) [m].

    White noise through GM_ORDER equal first-order lags of time constant ``tau_s`` [s] (spectrum
    ``~ 1 / (1 + (omega tau)^2)^3``), started from the stationary state distribution and scaled to
    the standard deviation ``sd_m``.
    """
    if sd_m <= 0.0 or n == 0:
        return np.zeros(n)
    A, B, P = _lag_chain(dt_s, tau_s)
    state = np.linalg.cholesky(P + 1e-15 * np.eye(GM_ORDER)) @ rng.standard_normal(GM_ORDER)
    w = rng.standard_normal(n)
    a = A[0, 0]
    x = w
    for i in range(GM_ORDER):  # stage i: x_i[k] = a x_i[k-1] + g x_{i-1}[k], g = 1 (i = 0) or 1 - a
        gain = 1.0 if i == 0 else 1.0 - a
        x, _ = lfilter([gain], [1.0, -a], x, zi=[a * state[i]])  # x_i[-1] = state[i]
    return x * (sd_m / np.sqrt(P[-1, -1]))


def planned_speed(road: Road, ego_cfg: EgoConfig, s: np.ndarray) -> np.ndarray:
    """Speed the driver plans along the ego-lane centre at stations ``s`` (M,) [m] -> (M,) [m/s]."""
    d = road.offset_of("ego_lane_centre")
    k = road.centreline.curvature(s)
    k_lane = k / (1.0 - k * d)
    return speed_profile(s, k_lane, ego_cfg.speed_kmh / 3.6, ego_cfg.max_lateral_accel_mps2,
                         ego_cfg.max_accel_mps2, ego_cfg.max_decel_mps2)


def soft_limit(y: np.ndarray, limit_m: float) -> np.ndarray:
    """Smooth saturation ``y / (1 + (y / L)^4)^(1/4)``: ~linear below L/2 (-1.5 % at L/2), never
    beyond L, infinitely differentiable."""
    return y / (1.0 + (y / limit_m) ** 4) ** 0.25


def lane_limit_m(road: Road) -> float:
    """Largest offset of the rear axle from the lane centre that keeps the body in the lane [m]."""
    return max(0.0, 0.5 * (road.lane_width_m - EGO_WIDTH_M) - LANE_MARGIN_M)


# ---------------------------------------------------------------------------------- the profile
@dataclass(frozen=True, eq=False)
class LateralProfile:
    """The driver's offset from the lane centre over road station: ``y(s) = soft_limit(base + bump)``.

    Attributes
    ----------
    s : (M,) float [m]          station grid (the centreline's)
    keeping_m : (M,) float [m]  two-level lane keeping
    cutting_m : (M,) float [m]  curve cutting (left positive: inward in a left curve)
    oncoming_m : (M,) float [m] the shift away from oncoming vehicles (<= 0)
    limit_m : float [m]         the lane limit of :func:`soft_limit`
    """

    s: np.ndarray
    keeping_m: np.ndarray
    cutting_m: np.ndarray
    oncoming_m: np.ndarray
    limit_m: float

    @classmethod
    def zero(cls, s: np.ndarray) -> LateralProfile:
        z = np.zeros_like(s)
        return cls(s=s, keeping_m=z, cutting_m=z, oncoming_m=z, limit_m=1.0)

    @property
    def offset_m(self) -> np.ndarray:
        """(M,) the driven offset [m]."""
        return soft_limit(self.keeping_m + self.cutting_m + self.oncoming_m, self.limit_m)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """Offset [m] at stations ``s`` (M,) [m] (exact at the grid's stations)."""
        return np.interp(s, self.s, self.offset_m)


def curve_cutting(road: Road, s: np.ndarray, v_mps: np.ndarray, params: DriverParams) -> np.ndarray:
    """Inward offset ``curve_cut * v^2 kappa`` (left positive) from the curvature ``preview_s``
    ahead, smoothed over ``preview_s`` (Gaussian sigma) -> (M,) [m]."""
    d = road.offset_of("ego_lane_centre")
    ahead = np.minimum(s + v_mps * params.preview_s, s[-1])
    k = road.centreline.curvature(ahead)
    a_lat = np.interp(ahead, s, v_mps) ** 2 * k / (1.0 - k * d)
    ds = float(np.median(np.diff(s))) if len(s) > 1 else 1.0
    sigma = float(np.median(v_mps)) * params.preview_s / ds
    return params.curve_cut_s2 * gaussian_filter1d(a_lat, sigma, mode="nearest")


def lane_offset_profile(road: Road, ego_cfg: EgoConfig, params: DriverParams | None) -> LateralProfile:
    """The driver's offset profile over the whole road (lane keeping + curve cutting); zero offsets
    when ``params`` is None (the driver model is off)."""
    s = road.centreline.s
    if params is None:
        return LateralProfile.zero(s)
    v = planned_speed(road, ego_cfg, s)
    t = np.concatenate([[0.0], np.cumsum(np.diff(s) / np.maximum(0.5 * (v[1:] + v[:-1]), 0.5))])
    n = int(np.ceil(t[-1] / PROCESS_DT_S)) + 2
    tg = np.arange(n) * PROCESS_DT_S
    rng = np.random.default_rng(params.noise_seed)
    y = gauss_markov(n, PROCESS_DT_S, params.drift_sd_m, _stage_tau(params.drift_time_s), rng)
    y = y + gauss_markov(n, PROCESS_DT_S, params.correction_sd_m, _stage_tau(params.correction_time_s), rng)
    keeping = CubicSpline(tg, y)(t)
    return LateralProfile(s=s, keeping_m=keeping, cutting_m=curve_cutting(road, s, v, params),
                          oncoming_m=np.zeros_like(s), limit_m=lane_limit_m(road))


def _stage_tau(correlation_time_s: float) -> float:
    """Lag time constant whose chain has autocorrelation 1/e at ``correlation_time_s``.

    For three equal lags the autocorrelation is ``exp(-u) (1 + u + u^2 / 3)``, u = t / tau; it
    falls to 1/e at u = 2.9046.
    """
    return correlation_time_s / 2.9046


# ------------------------------------------------------------------------------ oncoming vehicles
def meetings(ego: EgoTrace, traffic: TrafficTrace, lane_width_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Where oncoming vehicles pass the ego: (road station (K,) [m], ego speed (K,) [m/s]).

    A meeting: a car or truck heading against the ego, left of it within two lane widths, whose
    longitudinal distance in the ego frame changes sign between two ticks it is active on.
    """
    vehicles = np.isin(traffic.kind, [AGENT_KINDS.index("car"), AGENT_KINDS.index("truck")])
    if traffic.n_agents == 0 or not vehicles.any() or len(ego) < 2:
        return np.zeros(0), np.zeros(0)
    c, s_ = np.cos(ego.heading_rad)[:, None], np.sin(ego.heading_rad)[:, None]
    dx, dy = traffic.x_m - ego.x_m[:, None], traffic.y_m - ego.y_m[:, None]
    lon, lat = dx * c + dy * s_, -dx * s_ + dy * c
    against = np.cos(traffic.heading_rad - ego.heading_rad[:, None]) < 0.0
    ok = traffic.active & against & (lat > 0.0) & (lat < 2.0 * lane_width_m) & vehicles[None, :]
    hit = ok[:-1] & ok[1:] & (lon[:-1] > 0.0) & (lon[1:] <= 0.0)
    k, _ = np.nonzero(hit)
    a = np.nonzero(hit)[1]
    f = lon[k, a] / (lon[k, a] - lon[k + 1, a])
    s_meet = ego.s_road_m[k] + f * (ego.s_road_m[k + 1] - ego.s_road_m[k])
    order = np.argsort(s_meet, kind="stable")
    return s_meet[order], ego.speed_mps[k][order]


def oncoming_shift(s: np.ndarray, s_meet: np.ndarray, v_meet: np.ndarray, params: DriverParams) -> np.ndarray:
    """The shift to the right while oncoming vehicles pass -> (M,) [m] (<= 0).

    Each meeting is a Gaussian bump in time (sigma ``meeting_time_s``, in station ``v sigma``);
    overlapping bumps combine as ``1 - prod(1 - b_i)``, so the shift never exceeds ``oncoming_shift_m``.
    """
    keep = np.ones_like(s)
    for sm, vm in zip(s_meet, v_meet, strict=True):
        width = max(float(vm), 2.0) * params.meeting_time_s
        lo, hi = np.searchsorted(s, sm - 5.0 * width), np.searchsorted(s, sm + 5.0 * width)
        keep[lo:hi] *= 1.0 - np.exp(-0.5 * ((s[lo:hi] - sm) / width) ** 2)
    return -params.oncoming_shift_m * (1.0 - keep)


def retrace(ego: EgoTrace, path: EgoPath) -> EgoTrace:
    """The ego trace on a new path at the same road stations, times and speeds (z and pitch, which
    follow the station, unchanged)."""
    sigma = np.interp(ego.s_road_m, path.s_road, path.sigma)
    x, y, h, k = path.pose(sigma)
    return dataclasses.replace(ego, x_m=x, y_m=y, heading_rad=h, yaw_rate_rps=ego.speed_mps * k, sigma_m=sigma,
                               lateral_m=np.interp(sigma, path.sigma, path.lateral_m))


def pass_oncoming(road: Road, profile: LateralProfile, params: DriverParams | None, path: EgoPath,
                  ego: EgoTrace, traffic: TrafficTrace, start_m: float) -> tuple[LateralProfile, EgoPath, EgoTrace]:
    """Add the shifts away from the oncoming vehicles the drive met; rebuild path and trace.

    Unchanged (the same objects) when the driver model is off or no oncoming vehicle passed.
    """
    if params is None or params.oncoming_shift_m <= 0.0:
        return profile, path, ego
    s_meet, v_meet = meetings(ego, traffic, road.lane_width_m)
    if len(s_meet) == 0:
        return profile, path, ego
    profile = dataclasses.replace(profile, oncoming_m=oncoming_shift(profile.s, s_meet, v_meet, params))
    path = build_ego_path(road, profile, start_m, road.length_m)
    return profile, path, retrace(ego, path)
