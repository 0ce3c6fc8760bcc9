"""Simulated scenes shared by the localization tests (built once per test session)."""

from __future__ import annotations

from functools import cache

from tests.conftest import SCENES


@cache
def scene_a_world_and_sensors():
    """(world, sensor suite) of scene A as shipped."""
    from roadpred.scene import load_scene
    from roadpred.sensors.suite import simulate_sensors
    from roadpred.world.world import build_world

    world = build_world(load_scene(SCENES / "A_regular.toml"))
    return world, simulate_sensors(world)
