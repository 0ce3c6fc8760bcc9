"""Motion of the car body (sprung mass) on its suspension: heave, pitch and roll.

Model (one second-order mode each, the modal form of a pitch-plane half-car and a roll-plane
half-car with the heave-pitch coupling left out):

``y'' + 2 zeta w (y' - u') + w^2 (y - u) = w^2 f``

with ``y`` the body's heave [m], pitch [rad] or roll [rad] against the road plane, ``u`` the road
input the four wheels give that mode (spring and damper act on ``y - u``), ``w = 2 pi f_n`` and
``f`` the static response to the inertial load (load transfer through the springs). Per mode, with
the wheels' road heights ``z_fl, z_fr, z_rl, z_rr`` (front axle ``wheelbase_m`` ahead of the rear
axle, wheel tracks ``+-track_m / 2`` about the ego path):

- heave: ``u = mean(z)``, ``f = -v^2 z''(s) / w^2`` (a sag curve presses the body down);
- pitch (> 0 nose down): ``u = ((z_rl + z_rr) - (z_fl + z_fr)) / (2 L)``,
  ``f = -K_pitch (a_x + g sin(atan(grade))) / g``: braking nose down, accelerating and driving
  uphill (the tyres push the car up the slope) nose up;
- roll (> 0 right side down): ``u = ((z_fl + z_rl) - (z_fr + z_rr)) / (2 T)``,
  ``f = K_roll a_y / g`` with ``a_y = v * yaw_rate`` (> 0 in a left curve): the body leans out of
  the curve, in a left curve to the right.

Road roughness (:func:`synthesize_profile`): an ISO 8608 profile per wheel track,
``Gd(n) = Gd(n0) (n / n0)^-2``, ``n0 = 0.1`` cycles/m, over the standard's band 0.011-2.83 cycles/m,
by spectral synthesis (sum of cosines with random phases on a 5 cm grid, via the inverse FFT). The
right track is coherent with the left as in an isotropic surface (Dodds & Robson 1973), which for
waviness 2 has the coherence ``gamma(n) = kappa B K1(kappa B)`` with ``kappa = 2 pi n`` and the track
``B`` (:func:`isotropic_coherence`). The macro profile (the road's own height and grade) stays in the
base pose; the chord effect of a vertical curve between the axles (< 1 mrad) is left out.

Frames. Heave and pitch are of the body at its *pitch centre*, the wheelbase midpoint at ground
level (the point whose height is the mean of the four wheel inputs); the *roll centre* is on the
ego path at ground level. With the body rotation ``R_b = Ry(pitch_b) Rx(roll)`` about these centres
the body frame's origin (the rear-axle ground point at rest) moves by ``d = c - R_b c + heave e_z``,
``c = (L/2, 0, 0)``, i.e. it rises by ``heave + (L/2) sin(pitch_b)``: a mount point's world position
is then ``body pose o mount offset`` exactly, with ``EgoPose`` pitch = grade pitch + body pitch.
``x_m, y_m`` stay the driven rear-axle track (the reference the truth course is measured from): the
origin's horizontal displacement, ``(L/2)(1 - cos pitch_b) + d_z sin(grade pitch)`` (< 3 mm), is
left out.

Integration: each mode is discretized (bilinear, :func:`scipy.signal.cont2discrete`) on a time grid
``K`` times finer than the tick, so that the wheels advance at most 0.1 m a step (no aliasing of
the profile's band), filtered with :func:`scipy.signal.lfilter` from its steady state, and read at
the ticks. Deterministic: the only randomness is the parameter and profile draw from ``rng``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.signal import cont2discrete, lfilter, lfilter_zi
from scipy.special import k1

from roadpred.scene.drive import BodyConfig
from roadpred.world.ego import EgoTrace
from roadpred.world.road import Road

G_MPS2 = 9.80665
#: ISO 8608 reference spatial frequency [cycles/m] and the band its classes are defined over
ISO_N0 = 0.1
ISO_BAND = (0.011, 2.83)
#: profile grid spacing [m] and the largest wheel advance per integration step [m]
PROFILE_DX_M = 0.05
MAX_STEP_M = 0.1


@dataclass(frozen=True)
class BodyParams:
    """One sequence's suspension and road: natural frequencies [Hz], damping ratios, gradients
    [rad per g] (pitch nose down per g of deceleration, roll right side down per g to the left),
    ISO 8608 level ``gd_n0_m3`` [m^3], wheelbase and track [m]."""

    bounce_freq_hz: float
    pitch_freq_hz: float
    roll_freq_hz: float
    bounce_damping: float
    pitch_damping: float
    roll_damping: float
    pitch_gradient_rad_per_g: float
    roll_gradient_rad_per_g: float
    gd_n0_m3: float
    wheelbase_m: float = 2.8
    track_m: float = 1.6


def sample_body(cfg: BodyConfig, rng: np.random.Generator, wheelbase_m: float = 2.8,
                track_m: float = 1.6) -> BodyParams:
    """Draw one sequence's body parameters within the ranges of ``cfg`` (uniform; the roughness
    level log-uniform, as the ISO classes are geometric)."""

    def uni(lo: float, hi: float) -> float:
        return float(rng.uniform(lo, hi))

    c = cfg
    return BodyParams(
        bounce_freq_hz=uni(c.bounce_freq_min_hz, c.bounce_freq_max_hz),
        pitch_freq_hz=uni(c.pitch_freq_min_hz, c.pitch_freq_max_hz),
        roll_freq_hz=uni(c.roll_freq_min_hz, c.roll_freq_max_hz),
        bounce_damping=uni(c.damping_ratio_min, c.damping_ratio_max),
        pitch_damping=uni(c.damping_ratio_min, c.damping_ratio_max),
        roll_damping=uni(c.damping_ratio_min, c.damping_ratio_max),
        pitch_gradient_rad_per_g=float(np.deg2rad(uni(c.pitch_gradient_min_deg_per_g, c.pitch_gradient_max_deg_per_g))),
        roll_gradient_rad_per_g=float(np.deg2rad(uni(c.roll_gradient_min_deg_per_g, c.roll_gradient_max_deg_per_g))),
        gd_n0_m3=float(np.exp(uni(np.log(c.roughness_gd_n0_min_m3), np.log(c.roughness_gd_n0_max_m3)))),
        wheelbase_m=float(wheelbase_m),
        track_m=float(track_m),
    )


# ------------------------------------------------------------------------------- road roughness
@dataclass(frozen=True, eq=False)
class RoadProfile:
    """Road roughness heights [m] of the left and right wheel tracks on a uniform station grid
    ``s0_m + dx_m * j`` (both (N,))."""

    s0_m: float
    dx_m: float
    left_m: np.ndarray
    right_m: np.ndarray

    def at(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Left and right heights [m] at stations ``s_m`` (any shape) [m], linearly interpolated."""
        grid = self.s0_m + self.dx_m * np.arange(self.left_m.size)
        return np.interp(s_m, grid, self.left_m), np.interp(s_m, grid, self.right_m)


def iso8608_psd(n: np.ndarray, gd_n0_m3: float, waviness: float = 2.0) -> np.ndarray:
    """ISO 8608 displacement PSD ``Gd(n0) (n / n0)^-w`` [m^3] at spatial frequencies ``n`` > 0 [cycles/m]."""
    return gd_n0_m3 * (np.asarray(n, dtype=float) / ISO_N0) ** (-waviness)


def isotropic_coherence(n: np.ndarray, track_m: float) -> np.ndarray:
    """Coherence of two parallel tracks ``track_m`` apart on an isotropic surface with waviness 2:
    ``kappa B K1(kappa B)``, ``kappa = 2 pi n`` (1 at long waves, 0.60 at 10 m for B = 1.6 m)."""
    x = 2.0 * np.pi * np.asarray(n, dtype=float) * track_m
    with np.errstate(invalid="ignore", over="ignore"):
        out = np.where(x > 0.0, x * k1(np.maximum(x, 1e-300)), 1.0)
    return np.nan_to_num(out, nan=0.0)


def synthesize_profile(s_start_m: float, s_end_m: float, gd_n0_m3: float, track_m: float,
                       rng: np.random.Generator, dx_m: float = PROFILE_DX_M,
                       band: tuple[float, float] = ISO_BAND) -> RoadProfile:
    """Left and right ISO 8608 wheel-track profiles over stations ``s_start_m..s_end_m`` [m].

    A sum of cosines at the grid's Fourier frequencies within ``band`` [cycles/m], amplitudes
    ``sqrt(2 Gd(n) dn)``, random phases; the right track shares the left's component with weight
    ``gamma(n)`` (:func:`isotropic_coherence`) and adds an independent one with ``sqrt(1 - gamma^2)``.
    """
    n_pts = int(np.ceil((s_end_m - s_start_m) / dx_m)) + 2
    n_pts += n_pts % 2
    freq = np.fft.rfftfreq(n_pts, d=dx_m)
    in_band = (freq >= band[0]) & (freq <= band[1])
    amp = np.zeros_like(freq)
    amp[in_band] = np.sqrt(2.0 * iso8608_psd(freq[in_band], gd_n0_m3) * (freq[1] - freq[0]))
    phase_common = rng.uniform(0.0, 2.0 * np.pi, size=freq.size)
    phase_own = rng.uniform(0.0, 2.0 * np.pi, size=freq.size)
    gamma = isotropic_coherence(freq, track_m)
    common = np.exp(1j * phase_common)
    right = gamma * common + np.sqrt(np.clip(1.0 - gamma**2, 0.0, 1.0)) * np.exp(1j * phase_own)
    scale = 0.5 * n_pts * amp
    left_m = np.fft.irfft(scale * common, n=n_pts)
    right_m = np.fft.irfft(scale * right, n=n_pts)
    for a in (left_m, right_m):
        a.setflags(write=False)
    return RoadProfile(s0_m=float(s_start_m), dx_m=float(dx_m), left_m=left_m, right_m=right_m)


# ---------------------------------------------------------------------------------- body modes
def mode_response(dt_s: float, u_road: np.ndarray, u_static: np.ndarray, freq_hz: float,
                  damping: float) -> np.ndarray:
    """One body mode on a uniform time grid.

    Parameters
    ----------
    dt_s : float [s]            grid step
    u_road : (T,) float         road input (through spring and damper)
    u_static : (T,) float       static response to the inertial load (through the spring alone)
    freq_hz, damping : float    natural frequency [Hz] and damping ratio

    Returns
    -------
    y : (T,) float, starting in the steady state of the first inputs.
    """
    w = 2.0 * np.pi * freq_hz
    den = np.array([1.0, 2.0 * damping * w, w * w])
    y = np.zeros(len(u_road))
    for num, u in (([2.0 * damping * w, w * w], u_road), ([w * w], u_static)):
        b, a, _ = cont2discrete((np.atleast_2d(num), den), dt_s, method="bilinear")
        b = np.ravel(b)
        u = np.asarray(u, dtype=float)
        y += lfilter(b, a, u, zi=lfilter_zi(b, a) * u[0])[0]
    return y


@dataclass(frozen=True)
class BodyInputs:
    """The loads on the body on a uniform time grid (all (T,)): longitudinal specific force
    ``ax_mps2`` (acceleration + g sin(slope)), lateral acceleration ``ay_mps2`` (> 0 to the left),
    vertical centripetal acceleration ``az_mps2`` (v^2 z'', > 0 in a sag) and the wheels' road
    heights ``wheels_m`` (T, 4) [m] in the order front-left, front-right, rear-left, rear-right."""

    dt_s: float
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray
    az_mps2: np.ndarray
    wheels_m: np.ndarray


def body_states(inputs: BodyInputs, p: BodyParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heave [m], pitch [rad, > 0 nose down] and roll [rad, > 0 right side down] of the body
    against the road plane, each (T,), from the loads and wheel inputs of ``inputs``."""
    fl, fr, rl, rr = (inputs.wheels_m[:, i] for i in range(4))
    wb = 2.0 * np.pi * p.bounce_freq_hz
    heave = mode_response(inputs.dt_s, 0.25 * (fl + fr + rl + rr), -inputs.az_mps2 / wb**2,
                          p.bounce_freq_hz, p.bounce_damping)
    pitch = mode_response(inputs.dt_s, ((rl + rr) - (fl + fr)) / (2.0 * p.wheelbase_m),
                          -p.pitch_gradient_rad_per_g * inputs.ax_mps2 / G_MPS2, p.pitch_freq_hz, p.pitch_damping)
    roll = mode_response(inputs.dt_s, ((fl + rl) - (fr + rr)) / (2.0 * p.track_m),
                         p.roll_gradient_rad_per_g * inputs.ay_mps2 / G_MPS2, p.roll_freq_hz, p.roll_damping)
    return heave, pitch, roll


def drive_inputs(ego: EgoTrace, road: Road, profile: RoadProfile | None, wheelbase_m: float,
                 ) -> tuple[BodyInputs, int]:
    """The body's loads along the drive on a grid ``K`` times finer than the ticks (the wheels
    advance at most ``MAX_STEP_M`` a step); returns the inputs and ``K``."""
    t = ego.t_s
    tick = float(t[1] - t[0]) if len(t) > 1 else 1.0
    k = max(1, int(np.ceil(float(np.max(ego.speed_mps)) * tick / MAX_STEP_M)))
    t_f = t[0] + np.arange((len(t) - 1) * k + 1) * (tick / k)
    s = np.interp(t_f, t, ego.s_road_m)
    v = np.interp(t_f, t, ego.speed_mps)
    accel = np.append(np.repeat(ego.accel_mps2[:-1], k), ego.accel_mps2[-1])  # held through each tick
    c = road.centreline
    grade = c.interp("grade", s)
    vcurv = np.interp(s, c.s, np.gradient(c.grade, c.s)) / (1.0 + grade**2) ** 1.5
    if profile is None:
        wheels = np.zeros((len(t_f), 4))
    else:
        front_l, front_r = profile.at(s + wheelbase_m)
        rear_l, rear_r = profile.at(s)
        wheels = np.stack([front_l, front_r, rear_l, rear_r], axis=1)
    inputs = BodyInputs(dt_s=tick / k, ax_mps2=accel + G_MPS2 * grade / np.sqrt(1.0 + grade**2),
                        ay_mps2=np.interp(t_f, t, ego.speed_mps * ego.yaw_rate_rps), az_mps2=v**2 * vcurv,
                        wheels_m=wheels)
    return inputs, k


def body_trace(ego: EgoTrace, heave: np.ndarray, pitch_b: np.ndarray, roll: np.ndarray,
               wheelbase_m: float) -> EgoTrace:
    """``ego`` (the body on the road plane) with the body's heave, pitch and roll (all (T,)) added;
    ``z_m`` the body origin's height with the pitch centre at the wheelbase midpoint."""
    grade_pitch = ego.pitch_rad
    half = 0.5 * wheelbase_m
    d_x = half * (1.0 - np.cos(pitch_b))
    d_z = half * np.sin(pitch_b) + heave
    z = ego.z_m - d_x * np.sin(grade_pitch) + d_z * np.cos(grade_pitch)
    return dataclasses.replace(ego, z_m=z, pitch_rad=grade_pitch + pitch_b, roll_rad=roll, heave_m=heave)


def apply_body_motion(ego: EgoTrace, road: Road, cfg: BodyConfig, rng: np.random.Generator,
                      wheelbase_m: float = 2.8, track_m: float = 1.6) -> EgoTrace:
    """The ego trace with the body's pitch, roll and heave added (``cfg.enabled`` false: unchanged).

    Parameters
    ----------
    ego : EgoTrace                the drive with the body on the road plane (pitch = grade pitch)
    road : Road                   its road (height, grade; stations of the wheels)
    cfg : BodyConfig              the ranges the sequence's parameters are drawn from
    rng : Generator               the "body" stream
    wheelbase_m, track_m : float  axle distance and wheel-track spacing [m]
    """
    if not cfg.enabled or len(ego) < 2:
        return ego
    p = sample_body(cfg, rng, wheelbase_m=wheelbase_m, track_m=track_m)
    s_lo = float(np.min(ego.s_road_m)) - 1.0
    s_hi = float(np.max(ego.s_road_m)) + wheelbase_m + 1.0
    profile = synthesize_profile(s_lo, s_hi, p.gd_n0_m3, p.track_m, rng)
    inputs, k = drive_inputs(ego, road, profile, p.wheelbase_m)
    heave, pitch, roll = (a[::k] for a in body_states(inputs, p))
    return body_trace(ego, heave, pitch, roll, p.wheelbase_m)
