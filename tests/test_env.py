"""The gymnasium environment: check_env, exact determinism, lane following, bad actions."""

from __future__ import annotations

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
