"""Gymnasium environment ``roadpred/RuralNight-v0``: the ego on a simulated rural road at night.

``gymnasium.make("roadpred/RuralNight-v0", scene="A_regular")`` (registered by ``import roadpred``,
with ``max_episode_steps`` = :data:`MAX_EPISODE_STEPS`); ``scene`` is a scene file, the name of a
shipped scene or a :class:`~roadpred.scene.SceneConfig`. Each step is one camera frame
(``1 / camera.frame_rate_hz`` s), integrated in sub-steps at the odometry rate.

Episodes. ``reset(seed=s)`` builds the world of seed ``s`` and seeds ``np_random`` with it; an
unseeded ``reset()`` draws the next world's seed from ``np_random`` (a new world per episode, the same
sequence of episodes from the same first seed, as Gymnasium's and HighwayEnv's environments do). A
fresh environment reset without a seed starts from the scene's own seed. ``options={"scene": ...}``
switches to another scene (same camera size and odometry rate) from that episode on, starting from
its own seed.

Action: ``Box([-0.1, -3.0], [0.1, 2.0])`` = (steering offset [rad], acceleration offset [m/s^2]),
*added* to the built-in lane-following controller (:mod:`roadpred.world.vehicle`), so the zero
action follows the ego lane at the curve-limited speed profile.

Observation (``Dict``), all from the sensor models with the scene's noise. Odometry, GPS and radar
use the per-tick models and the random draws of ``roadpred generate`` (:func:`~roadpred.sensors.suite.simulate_sensors`:
the same seed gives the same noise, bias, outages and bus latencies), applied to the state the agent
drives:

* ``nir``: (H, W) uint8 NIR image (only with ``camera=True``, the default);
* ``radar``: (max_detections, 4) float32 rows (range [m], azimuth [rad], radial velocity [m/s],
  amplitude [dB]) of the scans since the last step, zero-padded; ``radar_count``: number of rows used;
* ``odometry``: (substeps, 6) float32 rows (bus stamp [s], wheel speeds FL, FR, RL, RR [m/s], yaw rate
  [rad/s]) of the samples taken during the step;
* ``gps``: (4,) float64 (easting [m], northing [m], age of the fix since its time of validity [s],
  valid 0/1) of the latest fix whose bus stamp has come, zeros with valid 0 before the first one or in
  an outage.

``info["truth"]``: the exact pose, speed, yaw rate, station, lateral offset from the centreline and
the ground-truth road course (left/right border, ego-lane centre at 0..100 m; NaN where invalid).

Reward: ``-|offset from the ego-lane centre| [m] * dt`` (lane keeping); an episode terminates at the
end of the road or when the ego leaves the road, and is truncated when the recorded traffic ends.
Other road users replay their highway-env trajectories and do not react to the agent.
``render()`` (``render_mode="rgb_array"``, needs ``camera=True``) returns the last observed NIR frame
as (H, W, 3) uint8 without rendering it again.

A ``step()`` after the episode ended does not drive on past the road's end: it warns once per episode
(``gymnasium.logger.warn``: call ``reset()``) and returns the episode's last observation and info
again with reward 0 and the last ``terminated`` / ``truncated`` flags. ``close()`` frees the
environment's own GL context (others in the process keep working), may be called any number of times
and never raises; ``reset()`` after ``close()`` opens a new context.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import logger, spaces

from roadpred.errors import PATH_NAME_PATTERN, ConfigError
from roadpred.resources import scenes_dir
from roadpred.rng import component_seeds
from roadpred.scene import SceneConfig, load_scene
from roadpred.sensors.gnss import fix_position, simulate_gnss
from roadpred.sensors.odometry import OdometryNoise, draw_odometry_noise, odometry_readings
from roadpred.sensors.radar import RadarModel
from roadpred.sensors.suite import actual_camera_of
from roadpred.sensors.timing import sensor_stamps
from roadpred.sensors.truth import sample_times
from roadpred.world.course import DEFAULT_LOOKAHEAD_M, course_of_polyline, to_ego_frame
from roadpred.world.ego import speed_profile
from roadpred.world.vehicle import BicycleState, bicycle_step, lane_following
from roadpred.world.world import World, build_world

ENV_ID = "roadpred/RuralNight-v0"
#: registered step limit (``gymnasium.make`` wraps the environment in ``TimeLimit``): 100 s at 10 Hz,
#: twice the longest shipped drive; the environment itself truncates when the recorded traffic ends
MAX_EPISODE_STEPS = 1000
#: the shipped scene files, found by name (``options={"scene": "D_snow"}``)
SCENES_DIR = scenes_dir()
#: readings past the recorded drive (an episode's last step may run beyond it) [s]
_MARGIN_S = 2.0


def resolve_scene(scene: str | Path | SceneConfig, where: str = "scene") -> SceneConfig:
    """A :class:`SceneConfig`, a scene file path, or the name of a shipped scene (``"A_regular"``)."""
    if isinstance(scene, SceneConfig):
        return scene
    if not isinstance(scene, str | Path):
        raise ConfigError(f"{where} {scene!r}: expected a scene file path, a shipped scene name or a SceneConfig")
    path = Path(scene)
    if path.is_file():
        return load_scene(path)
    if isinstance(scene, str) and re.fullmatch(PATH_NAME_PATTERN, scene) and (SCENES_DIR / f"{scene}.toml").is_file():
        return load_scene(SCENES_DIR / f"{scene}.toml")
    shipped = ", ".join(sorted(p.stem for p in SCENES_DIR.glob("*.toml"))) or "none found"
    raise ConfigError(f"{where} {str(scene)!r}: no such scene file, nor a shipped scene of that name ({shipped})")


class _EpisodeSensors:
    """One episode's odometry, GPS and radar: the batch models' draws (:func:`simulate_sensors`'s
    streams of the world's seed) applied per tick to the state the agent drives.

    Sample ``k`` of a sensor at rate ``r`` uses draw ``k`` of the batch model (true time ``k / r``, bus
    stamp as :mod:`roadpred.sensors.timing` draws it); readings past the recorded drive continue the
    same generators.
    """

    def __init__(self, world: World, scene: SceneConfig):
        seeds = component_seeds(world.seed)
        end_s = world.ego.duration_s + _MARGIN_S
        o, g = scene.odometry, scene.gnss
        n_odo = len(sample_times(world.ego.duration_s, o.rate_hz))
        rng = np.random.default_rng(seeds["odometry"])
        drawn = draw_odometry_noise(n_odo, o, rng)
        extra = len(sample_times(end_s, o.rate_hz)) - n_odo
        self.odo_noise = OdometryNoise(drawn.wheel_scale, drawn.yaw_rate_bias_rps,
                                       np.concatenate([drawn.wheel_noise_mps,
                                                       rng.normal(0.0, o.wheel_speed_sigma_mps, (extra, 4))]),
                                       np.concatenate([drawn.yaw_noise_rps, rng.normal(0.0, o.yaw_rate_sigma_rps, extra)]))
        self.odo_times = sample_times(end_s, o.rate_hz)
        self.odo_stamps = sensor_stamps(scene.timing, world.seed, "odometry", self.odo_times)[0]
        rng = np.random.default_rng(seeds["gnss"])
        trace, err = simulate_gnss(world, g, scene.map, rng, scene.timing)
        self.gps_times = sample_times(end_s, g.rate_hz)
        extra = len(self.gps_times) - len(trace.t_s)
        drift = [err.drift_m[-1]]
        phi = np.exp(-1.0 / (g.rate_hz * g.drift_tau_s))
        for _ in range(extra):  # the Gauss-Markov drift goes on, on the same generator
            drift.append(phi * drift[-1] + g.drift_sigma_m * np.sqrt(1 - phi * phi) * rng.normal(size=2))
        self.gps_drift = np.concatenate([err.drift_m, np.reshape(drift[1:], (extra, 2))])
        self.gps_white = np.concatenate([err.white_m, rng.normal(0.0, g.white_sigma_m, (extra, 2))])
        tail = self.gps_times[len(trace.t_s):]
        tail_valid = np.ones(extra, bool)
        for a, b in err.outages_s:
            tail_valid &= ~((tail >= a) & (tail < b))
        self.gps_valid = np.concatenate([trace.valid, tail_valid])
        self.gps_stamps = sensor_stamps(scene.timing, world.seed, "gnss", self.gps_times)[0]
        self.radar = RadarModel(world, scene.radar, scene.weather, seeds["radar"], scene.timing)

    def odometry_row(self, k: int, t_s: float, speed_mps: float, yaw_rate_rps: float, cfg) -> list[float]:
        """``[bus stamp, FL, FR, RL, RR, yaw rate]`` of odometry sample ``k``, taken at ``t_s`` from the true
        motion (``t_s`` is ``k / rate_hz`` when the rate is a multiple of the frame rate, as by default)."""
        k = min(k, len(self.odo_times) - 1)
        wheels, yaw = odometry_readings(np.array([speed_mps]), np.array([yaw_rate_rps]), self.odo_noise,
                                        np.array([k]), cfg)
        t_k = float(self.odo_times[k])
        stamp = float(self.odo_stamps[k]) if t_k == t_s else t_s + float(self.odo_stamps[k]) - t_k
        return [stamp, *wheels[0].tolist(), float(yaw[0])]

    def gps_fix(self, k: int, x_m: float, y_m: float, map_cfg) -> tuple:
        """``(k, time of validity, bus stamp, easting, northing, valid)`` of fix ``k`` at local ``(x, y)``."""
        k = min(k, len(self.gps_times) - 1)
        e, n = fix_position(np.array([x_m]), np.array([y_m]), self.gps_drift[k : k + 1], self.gps_white[k : k + 1],
                            map_cfg)
        return (k, float(self.gps_times[k]), float(self.gps_stamps[k]), float(e[0]), float(n[0]),
                bool(self.gps_valid[k]))


class RuralNightEnv(gym.Env):
    """See the module docstring. ``scene``: a scene file path, a shipped scene's name or a :class:`SceneConfig`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scene: str | Path | SceneConfig = "A_regular", camera: bool = True,
                 max_detections: int = 512, render_mode: str | None = None, backend: str = "egl"):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode {render_mode!r}: allowed are None and "
                              f"{', '.join(map(repr, self.metadata['render_modes']))}")
        if render_mode == "rgb_array" and not camera:
            raise ConfigError("render_mode 'rgb_array' needs camera=True (the frame it returns is the NIR image)")
        self.scene = resolve_scene(scene)
        self.camera_on = bool(camera)
        self.max_detections = int(max_detections)
        self.render_mode = render_mode
        self._backend = backend
        cam = self.scene.camera
        self.substeps = max(1, int(round(self.scene.odometry.rate_hz / cam.frame_rate_hz)))
        self.dt_s = 1.0 / (cam.frame_rate_hz * self.substeps)
        obs = {
            "radar": spaces.Box(-np.inf, np.inf, (self.max_detections, 4), np.float32),
            "radar_count": spaces.Discrete(self.max_detections + 1),
            "odometry": spaces.Box(-np.inf, np.inf, (self.substeps, 6), np.float32),
            "gps": spaces.Box(-np.inf, np.inf, (4,), np.float64),
        }
        if self.camera_on:
            obs["nir"] = spaces.Box(0, 255, (cam.height_px, cam.width_px), np.uint8)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(np.array([-0.1, -3.0], np.float32), np.array([0.1, 2.0], np.float32))
        self._gl = None
        self._nir = None
        self._last_nir: np.ndarray | None = None
        self.world: World | None = None
        self._final: tuple | None = None  # (obs, terminated, truncated, info) once the episode ended
        self._warned_final = False

    # ----------------------------------------------------------------------------------------- reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed``: the world's seed (and the seed of ``np_random``); without one the
        next world's seed is drawn from ``np_random`` (a fresh environment starts from the scene's own
        seed). ``options``: ``{"scene": path | shipped name | SceneConfig}`` drives that scene from now on."""
        self._apply_options(options)
        if seed is None and self._np_random is None:
            seed = self.scene.seed  # a fresh environment: the scene's own world first, then new ones
        super().reset(seed=seed)
        world_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.world = w = build_world(self.scene, world_seed)
        self._sensors = _EpisodeSensors(w, self.scene)
        p = w.ego_path
        e = self.scene.ego
        self._profile = speed_profile(p.sigma, p.curvature_1pm, e.speed_kmh / 3.6, e.max_lateral_accel_mps2,
                                      e.max_accel_mps2, e.max_decel_mps2)
        self.state = BicycleState(float(w.ego.x_m[0]), float(w.ego.y_m[0]), float(w.ego.heading_rad[0]),
                                  float(w.ego.speed_mps[0]))
        self._sigma = 0.0
        self._yaw_rate = float(w.ego.yaw_rate_rps[0])
        self._tick = 0  # sub-steps since the start: odometry sample index (t = tick / (frame rate * substeps))
        self.t_s = 0.0
        self._step = 0
        self._radar_index = 0
        self._gps_k = -1
        self._gps_pending: list[tuple] = []
        self._last_fix = None
        self._odo_rows = np.zeros((self.substeps, 6), np.float32)
        self._final = None
        self._warned_final = False
        if self.camera_on:
            self._start_renderer()
        self._gps_update()
        obs = self._observe(self._radar_scans_until(self.t_s))
        return obs, self._info()

    def _apply_options(self, options: dict | None) -> None:
        if options is None:
            return
        if not isinstance(options, dict) or set(options) - {"scene"}:
            raise ConfigError(f"reset options {options!r}: the only option is 'scene' (a scene file, a shipped "
                              "scene name or a SceneConfig)")
        if "scene" not in options:
            return
        new = resolve_scene(options["scene"], where="options['scene']")
        old = self.scene
        size = (new.camera.width_px, new.camera.height_px) != (old.camera.width_px, old.camera.height_px)
        if (size and self.camera_on) or max(1, int(round(new.odometry.rate_hz / new.camera.frame_rate_hz))) != self.substeps:
            raise ConfigError(f"options['scene'] {new.name}: its camera ({new.camera.width_px}x{new.camera.height_px}) "
                              f"or odometry rate changes the observation space of this environment "
                              f"({old.camera.width_px}x{old.camera.height_px}, {self.substeps} odometry rows); "
                              "make a new environment for it")
        self.scene = new
        self._np_random = None  # the new scene's own seed first, as for a fresh environment

    def _start_renderer(self) -> None:
        from roadpred.sensors.nir.backend import make_offscreen_renderer
        from roadpred.sensors.nir.renderer import NirRenderer

        cam = actual_camera_of(self.world)  # the camera as mounted (calibration error included)
        if self._gl is None:  # one GL context for the environment's lifetime
            self._gl = make_offscreen_renderer(cam.width_px, cam.height_px, backend=self._backend)
        self._nir = NirRenderer(self.world, cam, self._gl)

    # ------------------------------------------------------------------------------------------ step
    def step(self, action):
        if self.world is None:
            raise RuntimeError("step() called before reset() or after close(); call reset() first")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise ValueError(f"action must be 2 finite numbers (steering offset rad, accel offset m/s^2), got {action!r}")
        if self._final is not None:
            return self._step_after_end()
        a = np.clip(a, self.action_space.low, self.action_space.high)
        rows = []
        for _ in range(self.substeps):
            steer, accel, self._sigma = lane_following(self.state, self.world.ego_path, self._sigma, self._profile)
            self.state, self._yaw_rate = bicycle_step(self.state, steer + a[0], accel + a[1], self.dt_s)
            self._tick += 1
            self.t_s = self._tick / (self.scene.camera.frame_rate_hz * self.substeps)
            rows.append(self._sensors.odometry_row(self._tick, self.t_s, self.state.speed_mps, self._yaw_rate,
                                                   self.scene.odometry))
            self._gps_update()
        self._odo_rows = np.asarray(rows, np.float32)
        self._step += 1
        scans = self._radar_scans_until(self.t_s)
        obs = self._observe(scans)
        info = self._info()
        lateral = info["truth"]["lane_offset_m"]
        reward = -abs(lateral) * self.substeps * self.dt_s
        road_end = self.world.road.length_m - 5.0
        off_road = abs(info["truth"]["lateral_m"]) > self.world.road.half_width_m + self.scene.roadside.verge_width_m
        terminated = bool(info["truth"]["s_road_m"] >= road_end or off_road)
        truncated = bool(self.t_s > float(self.world.ego.t_s[-1]))
        info["off_road"] = bool(off_road)
        if terminated or truncated:
            self._final = copy.deepcopy((obs, terminated, truncated, info))
        return obs, float(reward), terminated, truncated, info

    def _step_after_end(self):
        """The episode's last step again, reward 0, without moving on (warns once per episode)."""
        if not self._warned_final:
            self._warned_final = True
            logger.warn(f"{ENV_ID}: step() called after the episode ended (terminated or truncated); "
                        "call reset() to start a new episode. Returning the last observation with reward 0.")
        obs, terminated, truncated, info = copy.deepcopy(self._final)
        return obs, 0.0, terminated, truncated, info

    def _gps_update(self) -> None:
        """Take the fixes whose time of validity has come (at the current state) and deliver those whose
        bus stamp has come (the latest one is observed)."""
        g = self.scene.gnss
        k_now = int(np.floor(self.t_s * g.rate_hz + 1e-9))
        while self._gps_k < k_now:
            self._gps_k += 1
            self._gps_pending.append(self._sensors.gps_fix(self._gps_k, self.state.x_m, self.state.y_m, self.scene.map))
        while self._gps_pending and self._gps_pending[0][2] <= self.t_s + 1e-9:
            self._last_fix = self._gps_pending.pop(0)

    def _radar_scans_until(self, t_s: float):
        """Scans due up to ``t_s``, taken from the current state (the step's radar epochs lie within it)."""
        scans = []
        period = 1.0 / self.scene.radar.rate_hz
        s = self.state
        radar = self._sensors.radar
        while self._radar_index * period <= t_s + 1e-9:
            i = self._radar_index
            scan = radar.scan_from(i, i * period, s.x_m, s.y_m, s.heading_rad, s.speed_mps, self._yaw_rate)[0]
            scans.append(scan)
            self._radar_index += 1
        return scans

    # --------------------------------------------------------------------------------------- observe
    def _observe(self, scans) -> dict:
        det = np.zeros((self.max_detections, 4), np.float32)
        rows = [np.stack([s.range_m, s.azimuth_rad, s.radial_velocity_mps, s.amplitude_db], 1) for s in scans]
        allrows = np.concatenate(rows) if rows else np.zeros((0, 4))
        n = min(len(allrows), self.max_detections)
        det[:n] = allrows[:n]
        gps = np.zeros(4, np.float64)  # before the first fix arrives
        if self._last_fix is not None:
            _, t_fix, _, e, nn, ok = self._last_fix
            age = max(0.0, round(self.t_s - t_fix, 9))
            gps = np.array([e, nn, age, 1.0] if ok else [0.0, 0.0, age, 0.0], np.float64)
        obs = {"radar": det, "radar_count": int(n), "odometry": self._odo_rows.copy(), "gps": gps}
        if self.camera_on:
            self._last_nir = self._render_nir()
            obs["nir"] = self._last_nir.copy()
        return obs

    def _render_nir(self) -> np.ndarray:
        s = self.state
        c = self.world.road.centreline
        s_road = np.array([self._s_road()])
        z = float(c.height(s_road)[0])
        pitch = -float(np.arctan(c.interp("grade", s_road)[0]))  # camera.py: nose-down positive
        nir, _, _ = self._nir.render_pose((s.x_m, s.y_m, z, s.heading_rad, pitch, 0.0), self.t_s, s.speed_mps,
                                          self._step)
        return nir

    def _s_road(self) -> float:
        return float(self.world.ego_path.at("s_road", np.asarray(self._sigma, dtype=float)))

    def _info(self) -> dict:
        w = self.world
        s = self.state
        s_road = self._s_road()
        _, lateral = w.road.to_frenet(np.array([[s.x_m, s.y_m]]), np.array([s_road]))
        c = w.road.centreline
        sel = (c.s >= s_road - 10.0) & (c.s <= s_road + 220.0)
        course = {}
        for name in ("left_border", "right_border", "ego_lane_centre"):
            pts = to_ego_frame(w.road.curve_points(name)[sel], s.x_m, s.y_m, s.heading_rad)
            course[name] = course_of_polyline(pts, DEFAULT_LOOKAHEAD_M)[0]
        return {"truth": {"t_s": self.t_s, "x_m": s.x_m, "y_m": s.y_m, "heading_rad": s.heading_rad,
                          "speed_mps": s.speed_mps, "yaw_rate_rps": self._yaw_rate, "s_road_m": s_road,
                          "lateral_m": float(lateral[0]),
                          "lane_offset_m": float(lateral[0] - w.road.offset_of("ego_lane_centre")),
                          "road_course_x_m": DEFAULT_LOOKAHEAD_M.copy(), "road_course": course}}

    def render(self):
        """``rgb_array``: the last observed NIR frame as (H, W, 3) uint8 (not rendered again); else None."""
        if self.render_mode == "rgb_array" and self._last_nir is not None:
            return np.repeat(self._last_nir[:, :, None], 3, axis=2)
        return None

    def close(self):
        """Free this environment's GL context; safe to call again, before reset() or after check_env."""
        gl = getattr(self, "_gl", None)
        self._gl = self._nir = None
        self.world = None
        self._last_nir = None
        if gl is None:
            return
        try:
            gl.delete()
        except Exception as exc:  # noqa: BLE001 - close must not raise; the context is abandoned
            logger.warn(f"{ENV_ID}: freeing the GL context on close() failed ({type(exc).__name__}: "
                        f"{' '.join(str(exc).split())[:200]}); it is left to the process exit")
