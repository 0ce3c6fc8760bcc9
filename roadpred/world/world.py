"""The whole simulated truth of one scene: road, markings, roadside, traffic, ego drive.

:func:`build_world` is the one entry point: it splits the seed into one stream per component
(:mod:`roadpred.rng`), draws each component's parameters and builds it deterministically. Same scene
and seed give a bit-identical world (see :meth:`World.geometry_sha256`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields

import numpy as np

from roadpred.errors import ConfigError
from roadpred.rng import component_rngs
from roadpred.scene import SceneConfig
from roadpred.world.body import apply_body_motion
from roadpred.world.course import (
    COURSE_CURVES,
    DEFAULT_LOOKAHEAD_M,
    RoadCourse,
    course_of_polyline,
    to_ego_frame,
)
from roadpred.world.driver import lane_offset_profile, pass_oncoming, sample_driver
from roadpred.world.ego import EgoPath, EgoTrace, build_ego_path
from roadpred.world.geometry import build_centreline, build_elevation, grid_length, sample_layout
from roadpred.world.junctions import Junctions, junction_footprints, sample_junctions
from roadpred.world.markings import Markings, build_markings
from roadpred.world.road import Road
from roadpred.world.roadside import KINDS, Roadside, build_roadside
from roadpred.world.surface import Surface, build_surface
from roadpred.world.traffic import AGENT_KINDS, TrafficTrace, sample_traffic, simulate_drive

#: decimals (of each unit: mm, mrad, ms) the world's portable sha256 rounds every float to (World.geometry_sha256)
SHA_DECIMALS = 3


def arrays_sha256(items: list[tuple[str, object]], decimals: int | None = SHA_DECIMALS) -> str:
    """sha256 over named arrays (name, dtype, shape and bytes of each, in order).

    With ``decimals`` every float array is rounded to that many decimals of its unit (3: mm, mrad, ms,
    mm/s) as float64, ``-0.0`` made ``0.0`` and every NaN one NaN; ``None`` hashes the exact bits.
    """
    h = hashlib.sha256()
    for name, arr in items:
        a = np.ascontiguousarray(np.asarray(arr))
        if decimals is not None and a.dtype.kind == "f":
            a = np.round(a.astype(np.float64), decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
            a[np.isnan(a)] = np.nan
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


CLASS_NAMES = ("background", "road", "vehicle", "sky", "vru", "infrastructure")


@dataclass(frozen=True, eq=False)
class World:
    """Exact truth of one scene under one seed."""

    scene: SceneConfig
    seed: int
    road: Road
    markings: Markings
    roadside: Roadside
    ego_path: EgoPath
    ego: EgoTrace
    traffic: TrafficTrace
    tick_s: float
    frame_ticks: np.ndarray  # (F,) tick index of each camera frame
    junctions: Junctions = Junctions.empty()
    surface: Surface = Surface.empty()

    @property
    def n_frames(self) -> int:
        return len(self.frame_ticks)

    @property
    def frame_times_s(self) -> np.ndarray:
        return self.ego.t_s[self.frame_ticks]

    def ego_pose(self, frame: int) -> tuple[float, float, float]:
        """(x_m, y_m, heading_rad) of the ego at a camera frame."""
        k = self._tick(frame)
        return float(self.ego.x_m[k]), float(self.ego.y_m[k]), float(self.ego.heading_rad[k])

    def _tick(self, frame: int) -> int:
        if not 0 <= frame < self.n_frames:
            raise ValueError(f"frame {frame} out of range: this world has frames 0..{self.n_frames - 1}")
        return int(self.frame_ticks[frame])

    def road_course(self, frame: int, lookahead_m: np.ndarray = DEFAULT_LOOKAHEAD_M) -> RoadCourse:
        """Ground-truth road course at a camera frame (left/right border, ego lane centre, trajectory)."""
        k = self._tick(frame)
        pose = (float(self.ego.x_m[k]), float(self.ego.y_m[k]), float(self.ego.heading_rad[k]))
        s_ego = float(self.ego.s_road_m[k])
        reach = float(lookahead_m.max()) * 2.0 + 20.0
        c = self.road.centreline
        # the samples in [s - 10, s + reach], found by bisection (a window, not a scan of the road)
        sel = _window(c.s, s_ego - 10.0, s_ego + reach)
        lateral, valid = {}, {}
        for name in COURSE_CURVES:
            if name == "trajectory":
                p = self.ego_path
                psel = _window(p.sigma, float(self.ego.sigma_m[k]) - 10.0, float(self.ego.sigma_m[k]) + reach)
                pts = np.stack([p.x[psel], p.y[psel]], axis=1)
            else:
                pts = c.offset_points_window(self.road.offset_of(name), sel)
            lat, ok = course_of_polyline(to_ego_frame(pts, *pose), lookahead_m)
            lateral[name], valid[name] = lat, ok
        return RoadCourse(x_m=np.asarray(lookahead_m, dtype=float), lateral_m=lateral, valid=valid)

    # --------------------------------------------------------------------------------------- summary
    def hashed_arrays(self) -> list[tuple[str, np.ndarray]]:
        """``(name, array)`` of everything :meth:`geometry_sha256` covers, in its fixed order."""
        out = []
        c = self.road.centreline
        out += [(f"centreline.{f.name}", getattr(c, f.name)) for f in fields(c)]
        out.append(("road.cross_section", np.array([self.road.lane_width_m, self.road.shoulder_m])))
        for group, rec in (("markings", self.markings), ("objects", self.roadside.objects),
                           ("linear", self.roadside.linear), ("ego", self.ego), ("traffic", self.traffic),
                           ("junctions", self.junctions)):
            out += [(f"{group}.{f.name}", getattr(rec, f.name)) for f in fields(rec)]
        out += self.surface.hashed_arrays()
        out.append(("frames", self.frame_ticks))
        return out

    def geometry_sha256(self, decimals: int | None = SHA_DECIMALS) -> str:
        """SHA-256 over every array of the world's geometry and traces (:func:`arrays_sha256`).

        With ``decimals`` (default :data:`SHA_DECIMALS`) floats are rounded first, so that two machines
        whose floating-point libraries differ in the last bits give the same digest, which so names the
        world; ``decimals=None`` hashes the exact bits (``world.json``'s ``sha256_exact``: the same on
        one machine with the locked versions).
        """
        return arrays_sha256(self.hashed_arrays(), decimals)

    def summary(self) -> dict:
        """The content of ``world.json``."""
        c = self.road.centreline
        kmax = float(np.abs(c.curvature_1pm).max())
        obj = self.roadside.objects
        counts = {name: 0 for name in CLASS_NAMES}
        for cid in obj.class_id:
            counts[CLASS_NAMES[int(cid)]] += 1
        for cid in self.roadside.linear.class_id:
            counts[CLASS_NAMES[int(cid)]] += 1
        ever = self.traffic.active.any(axis=0) if self.traffic.n_agents else np.zeros(0, bool)
        for cid in self.traffic.class_id[ever]:
            counts[CLASS_NAMES[int(cid)]] += 1
        return {
            "scene": self.scene.name,
            "seed": self.seed,
            "length_m": round(c.length_m, 3),
            "min_radius_m": round(1.0 / kmax, 3) if kmax > 0 else None,
            "n_frames": self.n_frames,
            "duration_s": round(float(self.frame_times_s[-1]), 3),
            "frame_rate_hz": self.scene.camera.frame_rate_hz,
            "ego_speed_kmh": {"min": round(float(self.ego.speed_mps.min() * 3.6), 2),
                              "max": round(float(self.ego.speed_mps.max() * 3.6), 2)},
            "max_lateral_accel_mps2": round(float(np.abs(self.ego.speed_mps * self.ego.yaw_rate_rps).max()), 3),
            "counts_per_class": counts,
            "counts_per_kind": {k: obj.count(k) for k in KINDS}
            | {"guardrail_runs": int((self.roadside.linear.kind == 0).sum()),
               "curb_runs": int((self.roadside.linear.kind == 1).sum())}
            | {f"{k}s": int(((self.traffic.kind == i) & ever).sum()) for i, k in enumerate(AGENT_KINDS)},
            "markings": {"quality": self.scene.markings.quality, "runs": len(self.markings),
                         "painted_m": round(self.markings.painted_length_m(), 2)},
            "sha256": self.geometry_sha256(),
            "sha256_exact": self.geometry_sha256(decimals=None),
        }


def _window(grid: np.ndarray, lo: float, hi: float) -> slice:
    """The slice of the sorted ``grid`` with ``lo <= grid <= hi``."""
    return slice(int(np.searchsorted(grid, lo, side="left")), int(np.searchsorted(grid, hi, side="right")))


def frame_schedule(duration_s: float, frame_rate_hz: float, tick_s: float) -> np.ndarray:
    """Tick index of every camera frame ``k / frame_rate_hz`` within ``duration_s``."""
    n = int(np.floor(duration_s * frame_rate_hz + 1e-9)) + 1
    return np.round(np.arange(n) / frame_rate_hz / tick_s).astype(np.int64)


def effective_tick(frame_rate_hz: float, tick_s: float) -> float:
    """The simulation tick actually used: ``tick_s`` rounded so that frames fall on ticks."""
    sub = max(1, int(round(1.0 / (frame_rate_hz * tick_s))))
    return 1.0 / (frame_rate_hz * sub)


def build_world(scene: SceneConfig, seed: int | None = None) -> World:
    """Build the world of ``scene`` (under ``seed``, default the scene's own)."""
    seed = scene.seed if seed is None else int(seed)
    rngs = component_rngs(seed)
    cfg = scene.road
    pieces = sample_layout(cfg, rngs["road"])
    s_grid = grid_length(pieces)
    z = build_elevation(s_grid, cfg.elevation_amplitude_m, cfg.max_grade, rngs["elevation"])
    start_heading = float(rngs["road"].uniform(-np.pi, np.pi))
    centreline = build_centreline(pieces, start_heading_rad=start_heading, z=z)
    road = Road(centreline=centreline, lane_width_m=cfg.lane_width_m, shoulder_m=cfg.shoulder_m)
    junctions = sample_junctions(scene.junctions, road.length_m, rngs["junctions"], road=road)
    mouths = junction_footprints(road, junctions)
    markings = build_markings(scene.markings, road.length_m, cfg.lane_width_m, rngs["markings"], mouths)
    roadside = build_roadside(scene.roadside, road.length_m, road.half_width_m, rngs["roadside"], mouths)
    surface = build_surface(scene.surface, scene.roadside, scene.weather, road.length_m, road.half_width_m,
                            rngs["surface"], mouths)
    ego_cfg = scene.ego
    end_m = road.length_m - ego_cfg.end_margin_m
    if end_m - ego_cfg.start_m < 10.0:
        raise ConfigError(
            f"{scene.name}: road.length_m = {road.length_m:g} leaves no drive: it must exceed ego.start_m + ego.end_margin_m + 10 "
            f"= {ego_cfg.start_m + ego_cfg.end_margin_m + 10:g} m"
        )
    # the path runs to the road's end (the driver's future trajectory); the drive stops at end_m
    driver = sample_driver(scene.driver, rngs["driver"])
    profile = lane_offset_profile(road, ego_cfg, driver)
    path = build_ego_path(road, profile, ego_cfg.start_m, road.length_m)
    sigma_end = float(np.interp(end_m, path.s_road, path.sigma))
    tick = effective_tick(scene.camera.frame_rate_hz, ego_cfg.tick_s)
    horizon = 2.0 * sigma_end / max(1.0, 0.5 * ego_cfg.speed_kmh / 3.6) + 60.0
    agents = sample_traffic(scene.traffic, ego_cfg, road.length_m, road.half_width_m,
                            scene.roadside.verge_width_m, horizon, rngs["traffic"])
    ego, traffic = simulate_drive(road, path, sigma_end, agents, ego_cfg, tick, rngs["traffic"])
    # the driver's shift away from the oncoming vehicles it met (known only after the drive)
    _, path, ego = pass_oncoming(road, profile, driver, path, ego, traffic, ego_cfg.start_m)
    ego = apply_body_motion(ego, road, scene.body, rngs["body"], wheelbase_m=scene.odometry.wheelbase_m,
                            track_m=scene.odometry.track_width_m)
    frames = frame_schedule(ego.duration_s, scene.camera.frame_rate_hz, tick)
    return World(scene=scene, seed=seed, road=road, markings=markings, roadside=roadside, ego_path=path,
                 ego=ego, traffic=traffic, tick_s=tick, frame_ticks=frames, junctions=junctions,
                 surface=surface)
