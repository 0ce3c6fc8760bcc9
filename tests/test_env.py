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


# ------------------------------------------------------------------- episodes, sensors, options, render
def _world_key(env) -> tuple:
    w = env.unwrapped.world
    return w.seed, float(w.road.centreline.x[-1]), float(w.road.centreline.y[-1])


def test_unseeded_resets_give_new_worlds_reproducible_from_the_first_seed(scene):
    first, second = gym.make(ENV_ID, scene=scene, camera=False), gym.make(ENV_ID, scene=scene, camera=False)
    fresh = gym.make(ENV_ID, scene=scene, camera=False)
    try:
        episodes = []
        for env in (first, second):
            keys, obs0 = [], []
            obs, _ = env.reset(seed=21)
            keys.append(_world_key(env))
            obs0.append(obs)
            for _ in range(2):
                obs, _ = env.reset()
                keys.append(_world_key(env))
                obs0.append(obs)
            episodes.append((keys, obs0))
        keys, obs0 = episodes[0]
        assert len(set(keys)) == 3, keys  # three different worlds (seed and road geometry)
        assert keys[0][0] == 21
        assert episodes[1][0] == keys  # the same first seed: the same sequence of episodes
        for a, b in zip(obs0, episodes[1][1], strict=True):
            _equal(a, b)
        fresh.reset()
        assert _world_key(fresh)[0] == scene.seed  # a fresh environment starts from the scene's own world
    finally:
        for env in (first, second, fresh):
            env.close()


def test_sensor_stream_equals_generate_for_the_same_seed():
    """Odometry and GPS of the environment carry the batch models' draws (noise, bias, drift, outages,
    bus stamps) of the same seed: reading minus truth is the same number in both."""
    from roadpred.geo import local_to_utm
    from roadpred.sensors.odometry import wheel_speeds_from_motion
    from roadpred.sensors.suite import simulate_sensors
    from roadpred.sensors.truth import ego_at
    from roadpred.world.world import build_world

    scene = make_scene(name="env-stream", seed=5, road={"length_m": 400.0}, gnss={"outages_per_min": 10.0},
                       odometry={"wheel_speed_quantum_mps": 0.0, "yaw_rate_quantum_rps": 0.0})
    env = gym.make(ENV_ID, scene=scene, camera=False).unwrapped
    env.reset(seed=9)
    suite = simulate_sensors(build_world(scene, 9))  # what `roadpred generate --seed 9` exports
    o, g, cfg, mp = suite.odometry, suite.gnss, scene.odometry, scene.map
    scale = np.asarray(suite.odometry_errors.wheel_scale)
    truth_at, odo_checked, fixes, in_outage = {0.0: (env.state.x_m, env.state.y_m)}, 0, set(), 0
    for _ in range(80):
        obs, _, term, trunc, info = env.step(np.zeros(2, np.float32))
        tr = info["truth"]
        t = round(tr["t_s"], 9)
        truth_at[t] = (tr["x_m"], tr["y_m"])
        k = int(round(t * cfg.rate_hz))  # the step's last odometry sample
        row = obs["odometry"][-1].astype(float)
        assert row[0] == np.float32(o.t_s[k])  # the same bus stamp
        kin = wheel_speeds_from_motion(tr["speed_mps"], tr["yaw_rate_rps"], cfg.track_width_m, cfg.wheelbase_m)
        batch = ego_at(suite.world, np.array([k / cfg.rate_hz]))
        kin_b = wheel_speeds_from_motion(batch.speed_mps[0], batch.yaw_rate_rps[0], cfg.track_width_m, cfg.wheelbase_m)
        assert np.allclose(row[1:5] - kin * (1 + scale), o.wheel_speeds_mps[k] - kin_b * (1 + scale), atol=2e-5)
        assert abs((row[5] - tr["yaw_rate_rps"]) - (o.yaw_rate_rps[k] - batch.yaw_rate_rps[0])) < 1e-6
        odo_checked += 1
        # GPS: the latest fix whose bus stamp has come, as frames.jsonl picks it
        arrived = np.nonzero(g.t_s <= t + 1e-9)[0]
        e, n, age, valid = obs["gps"]
        if not len(arrived):
            assert valid == 0.0
            continue
        j = int(arrived[-1])
        assert bool(valid) == bool(g.valid[j])
        in_outage += not g.valid[j]
        if valid:
            t_valid = round(t - age, 9)
            assert abs(t_valid - j / scene.gnss.rate_hz) < 1e-9
            x, y = truth_at[t_valid]
            b = ego_at(suite.world, np.array([t_valid]))
            mine = np.subtract((e, n), local_to_utm(x, y, mp.utm_origin_easting_m, mp.utm_origin_northing_m))
            theirs = np.subtract((g.easting_m[j], g.northing_m[j]),
                                 local_to_utm(b.x_m[0], b.y_m[0], mp.utm_origin_easting_m, mp.utm_origin_northing_m))
            assert np.allclose(mine, theirs, atol=1e-6)
            fixes.add(j)
        if term or trunc:
            break
    assert odo_checked >= 60 and len(fixes) >= 5 and in_outage >= 5  # seed 9: an outage from 3.1 s on
    env.close()


def test_render_mode_options_and_step_limit(scene, tmp_path):
    from roadpred.env import MAX_EPISODE_STEPS, resolve_scene
    from roadpred.errors import ConfigError

    assert gym.spec(ENV_ID).max_episode_steps == MAX_EPISODE_STEPS
    with pytest.raises(ConfigError, match=r"render_mode 'rgb': allowed are None and 'rgb_array'"):
        gym.make(ENV_ID, scene=scene, render_mode="rgb")
    with pytest.raises(ConfigError, match="needs camera=True"):
        gym.make(ENV_ID, scene=scene, camera=False, render_mode="rgb_array")
    assert resolve_scene("A_regular").name == "A_regular"
    env = gym.make(ENV_ID, scene=scene, render_mode="rgb_array")
    raw = env.unwrapped
    try:
        assert raw.render() is None  # nothing observed yet
        env.reset(seed=4)
        obs, *_ = env.step(np.zeros(2, np.float32))
        raw._nir.render_pose = None  # render() must not render again
        frame = raw.render()
        assert frame.shape == (120, 160, 3) and np.array_equal(frame[:, :, 1], obs["nir"])
        other = tmp_path / "other.toml"
        other.write_text('[scene]\nname = "other"\nseed = 31\n[road]\nlength_m = 300.0\n'
                         '[camera]\nwidth_px = 160\nheight_px = 120\n', encoding="utf-8")
        env.reset(options={"scene": str(other)})
        assert raw.scene.name == "other" and raw.world.seed == 31
        with pytest.raises(ConfigError, match=r"options\['scene'\] 'no_such_scene': no such scene file.*A_regular"):
            env.reset(options={"scene": "no_such_scene"})
        with pytest.raises(ConfigError, match="observation space"):
            env.reset(options={"scene": "A_regular"})  # 640x480: another observation space
        with pytest.raises(ConfigError, match="the only option is 'scene'"):
            env.reset(options={"seed": 3})
    finally:
        env.close()
