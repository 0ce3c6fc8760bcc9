"""World building costs linear time in the road length: work counted and lookups checked, not timed."""

from __future__ import annotations

import numpy as np
import pytest

import roadpred.world.world as world_mod
from roadpred.rng import component_rngs
from roadpred.world import he_network, traffic
from roadpred.world.ego import build_ego_path
from roadpred.world.geometry import build_centreline, sample_layout
from roadpred.world.road import Road
from roadpred.world.world import _window
from tests.conftest import make_scene


def _work(monkeypatch, length_m: float) -> dict:
    stats: dict = {}

    def counted(*args, **kwargs):
        return traffic.simulate_drive(*args, stats=stats, **kwargs)

    monkeypatch.setattr(world_mod, "simulate_drive", counted)
    scene = make_scene(seed=3, road={"pieces": [{"kind": "straight", "length_m": length_m}]},
                       traffic={"oncoming_per_km": 8.0, "preceding": 1, "vru_per_km": 0.0},
                       roadside={"trees_per_km": 0.0, "signs_per_km": 0.0, "buildings_per_km": 0.0,
                                 "post_spacing_m": None},
                       ego={"speed_kmh": 100.0, "tick_s": 0.05})
    world = world_mod.build_world(scene)
    stats["agents"] = world.traffic.n_agents
    return stats


def test_vehicle_steps_grow_linearly_with_the_road(monkeypatch):
    # a short window makes both roads longer than it, so both are in the linear regime
    monkeypatch.setattr(traffic, "WINDOW_AHEAD_M", 250.0)
    monkeypatch.setattr(traffic, "WINDOW_BEHIND_M", 100.0)
    short, long_ = _work(monkeypatch, 1000.0), _work(monkeypatch, 4000.0)
    tick_ratio = long_["ticks"] / short["ticks"]
    assert tick_ratio == pytest.approx(4.4, rel=0.1)
    # the vehicle-steps, neighbour projections and collision pairs per tick stay bounded (the short
    # road is a little cheaper per tick: near its end the window reaches past the road); the old
    # simulation grew them with the length, ~ length^2 in all
    for key in ("vehicle_steps", "neighbour_entries"):
        assert 0.8 * tick_ratio < long_[key] / short[key] < 1.6 * tick_ratio, (key, short, long_)
    assert long_["collision_pairs"] <= 2 * tick_ratio * max(1, short["collision_pairs"])
    # window (350 m) x 8 vehicles/km, the preceding vehicle and the ego, with room for bunching
    assert long_["vehicle_steps"] / long_["ticks"] < 8.0
    assert long_["max_vehicles"] <= 10
    # ... while the drive has many more vehicles in all (they come and go with the window)
    assert long_["agents"] > 3 * long_["max_vehicles"]


# ------------------------------------------------------------------ lookups that must not scan the road
def _curvy_road(length_m: float = 1500.0):
    scene = make_scene(seed=5, road={"length_m": length_m, "min_radius_m": 80.0, "max_radius_m": 300.0})
    pieces = sample_layout(scene.road, component_rngs(5)["road"])
    return Road(centreline=build_centreline(pieces, start_heading_rad=0.3), lane_width_m=3.25, shoulder_m=0.5)


def test_tables_read_per_tick_are_contiguous_and_writable():
    # np.interp copies a strided or read-only table on every call: a reversed view, or the frozen
    # path and centreline arrays, made each lookup O(road length)
    road = _curvy_road()
    _, lanes = he_network.build_lanes(road)
    for info in lanes.values():
        for arr in (info.lane_s, info.vmax, info.station):
            assert arr.flags.c_contiguous and arr.flags.writeable
    assert lanes["onc"].station[0] > lanes["onc"].station[-1]
    c = road.centreline
    s = np.linspace(-5.0, c.length_m + 5.0, 777)
    for name in ("heading_rad", "curvature_1pm", "z", "grade"):
        assert np.array_equal(c.interp(name, s), np.interp(s, c.s, getattr(c, name)))
    assert not c.s.flags.writeable and not c.grade.flags.writeable  # the fields stay frozen
    path = build_ego_path(road, lambda s: 0.1 * np.sin(2.0 * np.pi * s / 150.0 + 0.3), 20.0, road.length_m)
    sg = np.linspace(0.0, path.length_m, 555)
    for name in ("s_road", "lateral_m"):
        assert np.array_equal(path.at(name, sg), np.interp(sg, path.sigma, getattr(path, name)))
    assert not path.sigma.flags.writeable


def test_fast_lane_projection_and_heading_match_brute_force():
    road = _curvy_road()
    _, lanes = he_network.build_lanes(road)
    lane = lanes["onc"].lane
    p = np.array([q.position for q in lane.curve.poses])
    rng = np.random.default_rng(0)
    # on the lane, on the other lane, and far off it (the KD-tree fallback)
    base = p[rng.integers(0, len(p), 300)]
    pts = np.concatenate([base + rng.normal(0.0, 0.8, base.shape), base + rng.normal(0.0, 3.5, base.shape),
                          base + rng.normal(0.0, 40.0, base.shape)])
    for x, y in pts:
        i = int(np.argmin((p[:, 0] - x) ** 2 + (p[:, 1] - y) ** 2))
        pose = lane.curve.poses[i]
        d = np.array([x, y]) - pose.position
        lon, lat = lane.local_coordinates(np.array([x, y]))
        assert lon == lane.curve.s_samples[i] + d[0] * pose.normal[0] + d[1] * pose.normal[1]
        assert lat == d[0] * pose.orthonormal[0] + d[1] * pose.orthonormal[1]
    for lon in np.concatenate([rng.uniform(-5.0, lane.length + 5.0, 200), lane.curve.s_samples[:50]]):
        idx = np.argwhere(lon < lane.curve.s_samples)  # highway-env's own index rule
        k = len(lane.curve.s_samples) - 1 if len(idx) == 0 else max(0, int(idx[0].item()) - 1)
        dx, dy = lane.curve.poses[k].normal
        assert lane.heading_at(lon) == np.arctan2(dy, dx)


def test_road_course_and_frenet_read_a_window_only():
    road = _curvy_road()
    c = road.centreline
    for lo, hi in ((-30.0, 50.0), (100.05, 320.0), (c.length_m - 40.0, c.length_m + 300.0)):
        sel = _window(c.s, lo, hi)
        mask = (c.s >= lo) & (c.s <= hi)
        assert np.array_equal(c.s[sel], c.s[mask])
        for name in ("left_border", "ego_lane_centre"):
            assert np.array_equal(c.offset_points_window(road.offset_of(name), sel), road.curve_points(name)[mask])
    pts = road.curve_points("ego_lane_centre", np.array([10.0, 500.0, 1200.0])) + 0.01
    s_h, lat_h = road.to_frenet(pts, np.array([12.0, 495.0, 1203.0]))
    s_f, lat_f = road.to_frenet(pts)
    assert np.array_equal(s_h, s_f) and np.array_equal(lat_h, lat_f)


def test_traffic_trace_has_a_column_per_agent_that_entered(monkeypatch):
    drawn: list = []
    original = traffic.sample_traffic

    def recording(*args, **kwargs):
        agents = original(*args, **kwargs)
        drawn.append(agents)
        return agents

    monkeypatch.setattr(world_mod, "sample_traffic", recording)
    scene = make_scene(seed=3, road={"length_m": 1200.0}, traffic={"oncoming_per_km": 8.0, "vru_per_km": 3.0})
    world = world_mod.build_world(scene)
    tr = world.traffic
    # arrivals drawn for the whole horizon but after the drive's end never get a column
    assert tr.n_agents < len(drawn[0])
    for arr in (tr.x_m, tr.y_m, tr.heading_rad, tr.speed_mps, tr.active, tr.lane_lateral_m):
        assert arr.shape == (len(world.ego.t_s), tr.n_agents)
    vehicles = tr.kind < 2
    assert tr.active[:, vehicles].any(axis=0).all()  # every kept vehicle was on the road
