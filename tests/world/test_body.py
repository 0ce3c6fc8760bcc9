"""Body motion (roadpred/world/body.py): the suspension's response against the cited gradients and
damping, the ISO 8608 roughness spectrum, the sign conventions, switching off, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal

from roadpred.records.camera import ego_to_world_matrix
from roadpred.scene.drive import BodyConfig
from roadpred.world import body
from roadpred.world.world import build_world
from tests.conftest import make_scene

G = body.G_MPS2
DT = 0.005
#: the middle of the cited ranges (docs/realism.md): pitch 1.75 deg/g, roll 5 deg/g, damping 0.3
MID = body.BodyParams(bounce_freq_hz=1.25, pitch_freq_hz=1.25, roll_freq_hz=1.65, bounce_damping=0.3,
                      pitch_damping=0.3, roll_damping=0.3, pitch_gradient_rad_per_g=np.deg2rad(1.75),
                      roll_gradient_rad_per_g=np.deg2rad(5.0), gd_n0_m3=32e-6)


def _loads(n: int, ax=0.0, ay=0.0, wheels=None) -> body.BodyInputs:
    full = lambda v: np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()  # noqa: E731
    return body.BodyInputs(dt_s=DT, ax_mps2=full(ax), ay_mps2=full(ay), az_mps2=np.zeros(n),
                           wheels_m=np.zeros((n, 4)) if wheels is None else wheels)


def _overshoot(zeta: float) -> float:
    return float(np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta**2)))


def test_braking_step_pitches_nose_down_by_the_gradient_with_the_damped_overshoot() -> None:
    t = np.arange(0.0, 12.0, DT)
    ax = np.where(t >= 1.0, -0.3 * G, 0.0)
    _, pitch, _ = body.body_states(_loads(t.size, ax=ax), MID)
    steady = pitch[t > 9.0].mean()
    assert steady == pytest.approx(0.3 * np.deg2rad(1.75), rel=0.01)  # 0.525 deg = 9.16 mrad
    assert pitch.max() == pytest.approx(steady * (1.0 + _overshoot(0.3)), rel=0.02)  # 37 % overshoot
    t_peak = t[np.argmax(pitch)] - 1.0
    assert t_peak == pytest.approx(0.5 / (1.25 * np.sqrt(1.0 - 0.09)), rel=0.05)  # half a damped period
    # against an independent reference: scipy's continuous-time simulation of the same system
    w = 2.0 * np.pi * 1.25
    ref = signal.lsim(([w * w], [1.0, 0.6 * w, w * w]), -np.deg2rad(1.75) * ax / G, t)[1]
    assert np.abs(pitch - ref).max() < 0.01 * steady
    # accelerating: nose up
    _, up, _ = body.body_states(_loads(t.size, ax=-ax / 3.0), MID)
    assert up[-1] == pytest.approx(-steady / 3.0, rel=0.01)


@pytest.mark.parametrize("seed", range(5))
def test_drawn_parameters_lie_in_the_cited_ranges(seed: int) -> None:
    p = body.sample_body(BodyConfig(), np.random.default_rng(seed))
    assert 1.0 <= p.bounce_freq_hz <= 1.5 and 1.0 <= p.pitch_freq_hz <= 1.5 and 1.3 <= p.roll_freq_hz <= 2.0
    assert all(0.2 <= z <= 0.4 for z in (p.bounce_damping, p.pitch_damping, p.roll_damping))
    assert 1.0 <= np.rad2deg(p.pitch_gradient_rad_per_g) <= 2.5
    assert 3.0 <= np.rad2deg(p.roll_gradient_rad_per_g) <= 7.0
    assert 16e-6 <= p.gd_n0_m3 <= 64e-6
    # a 0.3 g braking step and 0.3 g lateral with these draws: 0.3-0.75 deg pitch, 0.9-2.1 deg roll
    t = np.arange(0.0, 10.0, DT)
    _, pitch, roll = body.body_states(_loads(t.size, ax=np.where(t >= 1.0, -0.3 * G, 0.0),
                                             ay=np.where(t >= 1.0, 0.3 * G, 0.0)), p)
    assert 0.3 - 1e-3 <= np.rad2deg(pitch[-1]) <= 0.75 + 1e-3
    assert 0.9 - 1e-3 <= np.rad2deg(roll[-1]) <= 2.1 + 1e-3
    assert pitch.max() <= pitch[-1] * (1.0 + _overshoot(0.2)) * 1.02


def test_left_curve_at_0_3_g_rolls_right_side_down_by_the_gradient() -> None:
    # a left curve: yaw rate > 0, the centripetal acceleration points left (a_y > 0); the body
    # leans out of the curve, to the right: right side down = roll > 0
    t = np.arange(0.0, 10.0, DT)
    _, pitch, roll = body.body_states(_loads(t.size, ay=np.where(t >= 1.0, 0.3 * G, 0.0)), MID)
    assert roll[-1] == pytest.approx(0.3 * np.deg2rad(5.0), rel=0.01)  # 1.5 deg = 26.2 mrad
    assert roll.max() == pytest.approx(roll[-1] * (1.0 + _overshoot(0.3)), rel=0.02)
    assert np.all(pitch == 0.0)
    _, _, right = body.body_states(_loads(t.size, ay=np.where(t >= 1.0, -0.3 * G, 0.0)), MID)
    assert right[-1] == pytest.approx(-roll[-1])


def test_wheel_inputs_signs() -> None:
    n = 2000
    lift = np.zeros((n, 4))
    lift[:, :2] = 0.01  # both front wheels on a 1 cm plateau: nose up
    heave, pitch, roll = body.body_states(_loads(n, wheels=lift), MID)
    assert heave[-1] == pytest.approx(0.005) and pitch[-1] == pytest.approx(-0.01 / 2.8) and roll[-1] == 0.0
    left = np.zeros((n, 4))
    left[:, [0, 2]] = 0.01  # both left wheels up: right side down
    _, _, roll = body.body_states(_loads(n, wheels=left), MID)
    assert roll[-1] == pytest.approx(0.01 / 1.6)


def test_roughness_spectrum_level_slope_and_coherence() -> None:
    for seed, gd in ((1, 16e-6), (2, 64e-6)):
        prof = body.synthesize_profile(0.0, 5000.0, gd, 1.6, np.random.default_rng(seed))
        fs = 1.0 / prof.dx_m
        for track in (prof.left_m, prof.right_m):
            n, psd = signal.welch(track, fs=fs, nperseg=2**14)
            sel = (n >= 0.03) & (n <= 2.0)
            slope, icpt = np.polyfit(np.log10(n[sel] / body.ISO_N0), np.log10(psd[sel]), 1)
            assert slope == pytest.approx(-2.0, abs=0.3)
            assert 10.0**icpt == pytest.approx(gd, rel=0.3)
        n, coh = signal.coherence(prof.left_m, prof.right_m, fs=fs, nperseg=2**11)  # ~200 segments: low bias
        near = (n > 0.08) & (n < 0.12)  # isotropic model at 10 m wavelengths: gamma = 0.60
        assert np.sqrt(coh[near].mean()) == pytest.approx(float(body.isotropic_coherence(0.1, 1.6)), abs=0.1)
        assert np.sqrt(coh[(n > 1.0) & (n < 2.0)].mean()) < 0.2  # short waves: nearly independent


def test_disabled_is_identity_and_the_same_seed_gives_the_same_trace(world) -> None:
    ego = world.ego
    flat = dataclasses.replace(ego, pitch_rad=-np.arctan(world.road.centreline.interp("grade", ego.s_road_m)),
                               z_m=world.road.centreline.height(ego.s_road_m))
    off = BodyConfig(enabled=False)
    assert body.apply_body_motion(flat, world.road, off, np.random.default_rng(0)) is flat
    a = body.apply_body_motion(flat, world.road, BodyConfig(), np.random.default_rng(5))
    b = body.apply_body_motion(flat, world.road, BodyConfig(), np.random.default_rng(5))
    c = body.apply_body_motion(flat, world.road, BodyConfig(), np.random.default_rng(6))
    for name in ("z_m", "pitch_rad", "roll_rad", "heave_m"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
        assert not np.array_equal(getattr(a, name), getattr(c, name))
    assert np.array_equal(a.x_m, flat.x_m) and np.array_equal(a.heading_rad, flat.heading_rad)


@pytest.fixture(scope="module")
def world():
    return build_world(make_scene(seed=11, road={"length_m": 300.0, "elevation_amplitude_m": 6.0},
                                  traffic={"oncoming_per_km": 0.0, "preceding": 0, "vru_per_km": 0.0}))


def test_built_world_body_trace_is_finite_plausible_and_pivots_at_the_wheelbase_midpoint(world) -> None:
    e, cl = world.ego, world.road.centreline
    for a in (e.z_m, e.pitch_rad, e.roll_rad, e.heave_m):
        assert np.all(np.isfinite(a))
    body_pitch = e.pitch_rad + np.arctan(cl.interp("grade", e.s_road_m))
    k = world.frame_ticks
    assert 0.3e-3 < body_pitch[k].std() < 10e-3  # [rad]: 1.3-2.8 mrad on A and D
    assert 0.3e-3 < e.roll_rad[k].std() < 30e-3
    assert 1e-3 < e.heave_m.std() < 20e-3 and np.abs(e.heave_m).max() < 0.08
    # the pitch centre (wheelbase midpoint on the ground) moves by the heave alone, along the
    # road normal: body pose o (L/2, 0, 0) = road-plane pose o (L/2, 0, heave)
    half = 0.5 * world.scene.odometry.wheelbase_m
    for i in range(0, len(e), 97):
        pose = (e.x_m[i], e.y_m[i], e.z_m[i], e.heading_rad[i], e.pitch_rad[i], e.roll_rad[i])
        road_pose = (e.x_m[i], e.y_m[i], cl.height(e.s_road_m[i]), e.heading_rad[i], -np.arctan(cl.interp("grade", e.s_road_m[i])))
        got = ego_to_world_matrix(pose) @ np.array([half, 0.0, 0.0, 1.0])
        want = ego_to_world_matrix(road_pose) @ np.array([half, 0.0, e.heave_m[i], 1.0])
        assert np.abs(got - want).max() < 3e-3  # the neglected horizontal shift of the origin
