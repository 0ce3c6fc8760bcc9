"""The traffic simulation's work grows linearly with the road length (counted, not timed)."""

from __future__ import annotations

import pytest

import roadpred.world.world as world_mod
from roadpred.world import traffic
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
