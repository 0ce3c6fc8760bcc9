"""Time world building with traffic against road length: is it linear?

Usage::

    .venv/bin/python -m benchmarks.perf_world [--long] [--scene scenes/A_regular.toml] [--json OUT.json]

Builds the world of the scene (default A_regular: 4 oncoming vehicles per km, one preceding) with
``road.length_m`` set to 1, 2 and 4 km (``--long``: also 10 and 20 km, the documented maximum), one
build each (``--lengths-km``: other lengths, e.g. short ones for a smoke run), and reports per length the wall time [s], the simulation ticks, the vehicle-steps the
traffic simulation evaluated and the most vehicles on the road at one tick. The target (issue
"inputs inside the documented ranges must finish", part 7) is ``t(20 km) / t(2 km) < 10``; the
vehicle-step ratio shows the same without the noise of a shared machine, and the time per
vehicle-step (printed per length) stays flat when the build is linear in its work. Note that the
drive itself (ticks) grows ~10.6x from 2 to 20 km (start 20 m, end margin 110 m) and the window
around the ego holds ~10% more vehicles than a 2 km road has on average, so a build whose cost is
exactly linear in its work gives ``t(20)/t(2)`` ~ 11.7 for A_regular. The machine's float32
matmul throughput (numpy, 1024 x 1024, the threads numpy has; median of 5) is measured in the same run
so that timings from different machines can be compared (``matmul_gflops_float32``, before the builds;
``host``, :func:`benchmarks.common.machine`: before and after, CPUs, load, date).

Floor (``versus_floor``, per length): building the road geometry alone, timed right after each world
(:func:`road_geometry`: the layout, elevation and centreline steps of ``build_world`` with the same
generators -- no junctions, markings, roadside, surface, ego path, traffic or drive; checked to give
the world's road length), so the ratio is what everything on and around the road costs on top.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

import roadpred.world.world as world_mod
from benchmarks.common import floor_line, machine, machine_after, machine_line, versus_floor, write_json
from roadpred.rng import component_rngs
from roadpred.scene import SceneConfig, load_scene, scene_from_dict
from roadpred.world import traffic
from roadpred.world.geometry import build_centreline, build_elevation, grid_length, sample_layout
from roadpred.world.road import Road

FLOOR = "the road geometry alone (layout, elevation, centreline; nothing on or around the road, no drive)"
SHORT_KM = (1.0, 2.0, 4.0)
LONG_KM = (10.0, 20.0)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--long", action="store_true", help="also 10 and 20 km (minutes)")
    parser.add_argument("--scene", type=Path, default=Path("scenes/A_regular.toml"), help="base scene")
    parser.add_argument("--lengths-km", type=float, nargs="+", default=list(SHORT_KM),
                        help="road lengths [km] (default 1 2 4; --long adds 10 and 20)")
    parser.add_argument("--json", type=Path, default=None, help="write the figures there as JSON")
    return parser


def road_geometry(scene: SceneConfig) -> Road:
    """The floor: the road of ``build_world(scene)`` alone (its first steps, the same generators)."""
    rngs = component_rngs(scene.seed)
    cfg = scene.road
    pieces = sample_layout(cfg, rngs["road"])
    z = build_elevation(grid_length(pieces), cfg.elevation_amplitude_m, cfg.max_grade, rngs["elevation"])
    centreline = build_centreline(pieces, start_heading_rad=float(rngs["road"].uniform(-np.pi, np.pi)), z=z)
    return Road(centreline=centreline, lane_width_m=cfg.lane_width_m, shoulder_m=cfg.shoulder_m)


def time_world(scene_path: Path, length_km: float) -> dict:
    """Build the scene's world at ``length_km``: wall time [s] and the traffic simulation's work."""
    data = load_scene(scene_path).model_dump()
    data["road"]["length_m"] = 1000.0 * length_km
    scene = scene_from_dict(data, source=f"{scene_path} (length {length_km:g} km)")
    stats: dict = {}
    original = world_mod.simulate_drive

    def counted(*args, **kwargs):
        return traffic.simulate_drive(*args, stats=stats, **kwargs)

    world_mod.simulate_drive = counted
    try:
        start = time.perf_counter()
        world = world_mod.build_world(scene)
        seconds = time.perf_counter() - start
    finally:
        world_mod.simulate_drive = original
    start = time.perf_counter()
    road = road_geometry(scene)
    road_s = time.perf_counter() - start
    if road.length_m != world.road.length_m:
        raise SystemExit(f"perf_world: road_geometry gives {road.length_m} m, build_world {world.road.length_m} m: "
                         "road_geometry no longer follows build_world")
    return {"length_km": length_km, "seconds": round(seconds, 2), "road_geometry_s": round(road_s, 4),
            "versus_floor": versus_floor(seconds, road_s, FLOOR), "ticks": stats["ticks"],
            "vehicle_steps": stats["vehicle_steps"], "max_vehicles": stats["max_vehicles"],
            "agents": world.traffic.n_agents,
            "us_per_vehicle_step": round(1e6 * seconds / max(1, stats["vehicle_steps"]), 1)}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    host = machine()
    gflops = host["matmul_gflops_float32"]["before"]
    rows = []
    for km in (*args.lengths_km, *(LONG_KM if args.long else ())):
        row = time_world(args.scene, km)
        rows.append(row)
        print(f"{km:5.1f} km: {row['seconds']:7.1f} s, {row['ticks']} ticks, {row['vehicle_steps']} vehicle-steps "
              f"({row['us_per_vehicle_step']:.0f} us each), at most {row['max_vehicles']} vehicles at once, "
              f"{row['agents']} agents", flush=True)
    by_km = {r["length_km"]: r for r in rows}
    result = {"scene": str(args.scene), "machine": platform.machine(), "cpus": os.cpu_count(),
              "matmul_gflops_float32": gflops, "worlds": rows}
    if 20.0 in by_km and 2.0 in by_km:
        result["ratio_t20_t2"] = round(by_km[20.0]["seconds"] / by_km[2.0]["seconds"], 2)
        result["ratio_steps20_steps2"] = round(by_km[20.0]["vehicle_steps"] / by_km[2.0]["vehicle_steps"], 2)
        result["ratio_ticks20_ticks2"] = round(by_km[20.0]["ticks"] / by_km[2.0]["ticks"], 2)
    if 4.0 in by_km and 2.0 in by_km:
        result["ratio_t4_t2"] = round(by_km[4.0]["seconds"] / by_km[2.0]["seconds"], 2)
    print(f"float32 matmul: {gflops:.1f} GFLOP/s"
          + (f"; t(4 km)/t(2 km) = {result['ratio_t4_t2']}" if "ratio_t4_t2" in result else "")
          + (f"; t(20 km)/t(2 km) = {result['ratio_t20_t2']} (target < 10; the work itself grows "
             f"{result['ratio_steps20_steps2']}x in vehicle-steps, {result['ratio_ticks20_ticks2']}x in ticks)"
             if "ratio_t20_t2" in result else ""))
    result["versus_floor"] = {f"{r['length_km']:g}_km": r["versus_floor"] for r in rows}
    result["host"] = machine_after(host)
    for name, vs in result["versus_floor"].items():
        print(floor_line(f"build {name}", vs))
    print(machine_line(result["host"]))
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
