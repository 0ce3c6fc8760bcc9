"""The gymnasium environment: check_env, exact determinism, lane following, bad actions, faults
(several GL contexts, close, stepping past the end)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import roadpred  # noqa: F401 - registers the environment
from roadpred.env import ENV_ID
from tests.conftest import make_scene


@pytest.fixture(scope="module")
def scene():
    return make_scene(name="env", seed=5, road={"length_m": 400.0}, traffic={"oncoming_per_km": 6.0},
                      camera={"width_px": 160, "height_px": 120}, gnss={"outages_per_min": 6.0})


def _rollout(env, seed, n, action=(0.0, 0.0)):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for _ in range(n):
        obs, reward, term, trunc, info = env.step(np.asarray(action, np.float32))
        out.append(obs)
        if term or trunc:
            break
    return out, info


def _equal(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), k


def test_registered_and_passes_check_env(scene):
    env = gym.make(ENV_ID, scene=scene)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_50_steps_are_exactly_reproducible_and_seeds_differ(scene):
    env = gym.make(ENV_ID, scene=scene)
    try:
        first, _ = _rollout(env, 11, 50)
        second, _ = _rollout(env, 11, 50)
        assert len(first) == 51
        for a, b in zip(first, second, strict=True):
            _equal(a, b)
        other, _ = _rollout(env, 12, 2)
        assert not np.array_equal(other[0]["nir"], first[0]["nir"])
    finally:
        env.close()


def test_zero_action_follows_the_lane_and_offsets_steer(scene):
    env = gym.make(ENV_ID, scene=scene, camera=False)
    try:
        obs, info = env.reset(seed=3)
        assert "nir" not in obs
        offsets = []
        for _ in range(150):
            obs, reward, term, trunc, info = env.step(np.zeros(2, np.float32))
            offsets.append(info["truth"]["lane_offset_m"])
            assert reward <= 0.0
            if term or trunc:
                break
        assert np.abs(offsets).max() < 0.5
        assert obs["odometry"].shape == (5, 6) and np.all(obs["odometry"][:, 1:5] > 5.0)
        assert 0 < obs["radar_count"] <= 512
        course = info["truth"]["road_course"]
        assert np.nanmax(np.abs(course["ego_lane_centre"][:10])) < 0.6
        # a constant steering offset to the left drives the ego out of its lane, to the left
        env.reset(seed=3)
        for _ in range(20):
            _, _, _, _, info = env.step(np.array([0.05, 0.0], np.float32))
        assert info["truth"]["lane_offset_m"] > 0.5
        with pytest.raises(ValueError, match="action must be 2 finite numbers"):
            env.step(np.array([np.nan, 0.0]))
    finally:
        env.close()


@pytest.fixture(scope="module")
def short_scene():
    """100 m of empty road driven to its very end: the episode terminates after about 40 steps."""
    return make_scene(name="env-short", seed=5, road={"length_m": 100.0},
                      ego={"speed_kmh": 130.0, "start_m": 0.0, "end_margin_m": 0.0},
                      traffic={"oncoming_per_km": 0.0, "preceding": 0, "vru_per_km": 0.0},
                      camera={"width_px": 64, "height_px": 48})


def test_two_camera_envs_render_after_one_closes_and_a_third_after_both(short_scene):
    first, second = gym.make(ENV_ID, scene=short_scene), gym.make(ENV_ID, scene=short_scene)
    try:
        first.reset(seed=1)
        obs, _ = second.reset(seed=1)
        first.close()  # used to terminate the shared EGL display: EGL_BAD_DISPLAY in `second`
        after, *_ = second.step(np.zeros(2, np.float32))
        assert after["nir"].shape == (48, 64) and after["nir"].any()
        second.close()
        third = gym.make(ENV_ID, scene=short_scene)
        try:
            again, _ = third.reset(seed=1)
            assert np.array_equal(again["nir"], obs["nir"])
        finally:
            third.close()
    finally:
        first.close()
        second.close()


def test_close_is_idempotent_after_check_env_and_without_reset():
    # 160 m of empty road: the look-ahead stays on the road (check_env compares infos, NaN != NaN)
    scene = make_scene(name="env-check", seed=5, road={"length_m": 160.0},
                       traffic={"oncoming_per_km": 0.0, "preceding": 0, "vru_per_km": 0.0},
                       camera={"width_px": 64, "height_px": 48})
    never_reset = gym.make(ENV_ID, scene=scene)
    never_reset.close()
    never_reset.close()
    env = gym.make(ENV_ID, scene=scene, render_mode="rgb_array")
    raw = env.unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(raw)  # with the render check, whose extra env closes its own context
        raw.step(np.zeros(2, np.float32))  # the checked env still renders
        assert raw.render().shape == (48, 64, 3)
        env.close()
        env.close()
    assert not [w for w in caught if "close" in str(w.message)], [str(w.message) for w in caught]
    with pytest.raises(RuntimeError, match="after close"):
        raw.step(np.zeros(2, np.float32))


def test_step_after_termination_warns_once_and_stays_at_the_last_step(short_scene):
    env = gym.make(ENV_ID, scene=short_scene)
    try:
        for episode in range(2):  # the warning comes once per episode
            env.reset(seed=1)
            for _ in range(200):
                obs, reward, term, trunc, info = env.step(np.zeros(2, np.float32))
                if term or trunc:
                    break
            assert term and not trunc
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                after = [env.step(np.zeros(2, np.float32)) for _ in range(3)]
            ended = [w for w in caught if "episode ended" in str(w.message)]
            assert len(ended) == 1 and "reset()" in str(ended[0].message), episode
            for obs2, reward2, term2, trunc2, info2 in after:
                assert (reward2, term2, trunc2) == (0.0, True, False)
                _equal(obs2, obs)
                assert info2["truth"]["s_road_m"] == info["truth"]["s_road_m"]
                truth = info2["truth"]
                assert np.isfinite([truth[k] for k in ("x_m", "y_m", "lateral_m", "lane_offset_m")]).all()
                assert np.isfinite(truth["road_course"]["ego_lane_centre"][0])
            assert after[0][0] is not after[1][0]  # fresh copies, not the stored observation
    finally:
        env.close()
