"""Time one map-matching update (grid fit + GPS + resampling) with 1,000 particles.

Usage: ``.venv/bin/python -m benchmarks.perf_matching [--particles 1000] [--repeat 200] [--json OUT.json]``.
Builds a synthetic straight-and-curve road, a grid map with reflector lines along both borders, and times
:meth:`MapMatcher.predict` + :meth:`MapMatcher.update` (the issue's target: well under 5 ms) and
:func:`grid_fit_score` alone.

Floor (``versus_floor``, for both): one vectorized numpy pass over the particle arrays, the gather of
the padded occupancy grid at every sample the score reads -- ``np.take`` of N x J x K precomputed cell
indices (N particles, J stations, K lateral offsets; seeded uniform cells of the grid, so the cache
misses are if anything more than the road-band samples of the real score, the floor a little high).
What the score does beyond it (the particle-to-grid transform, the per-offset index arithmetic, the
band and surface means) and what the update adds (GPS likelihood, resampling) make the ratio. The
machine block (``host``, :func:`benchmarks.common.machine`) is measured before and after.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from benchmarks.common import (
    floor_line,
    machine,
    machine_after,
    machine_line,
    median_s,
    versus_floor,
    write_json,
)
from roadpred.localization.digital_map import DigitalMap
from roadpred.localization.gridmap import RadarGridMap
from roadpred.localization.matching import MapMatcher, grid_fit_score, padded_occupancy
from roadpred.localization.matching_config import MatchingConfig
from roadpred.records.streams import RoadMeta


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--particles", type=int, default=1000)
    p.add_argument("--repeat", type=int, default=200)
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = p.parse_args(argv)
    host = machine()
    rng = np.random.default_rng(0)
    theta = np.linspace(0.0, 0.8, 30)
    pts = np.column_stack([300.0 * np.sin(theta), 300.0 * (1 - np.cos(theta))])
    dmap = DigitalMap(pts, RoadMeta(2, 3.25))
    grid = RadarGridMap(centre_xy=dmap.offset_points(np.array([100.0]), 0.0)[0])
    s = np.linspace(40.0, 160.0, 600)
    for off in (3.6, -3.6):
        xy = dmap.offset_points(s, off)
        grid.logodds[((xy[:, 0] - grid.origin_xy[0]) / 0.5).astype(int), ((xy[:, 1] - grid.origin_xy[1]) / 0.5).astype(int)] = 3.5
    x, y, h, _ = dmap.evaluate(100.0)
    ego = np.array([float(x), float(y), float(h)])
    pf = MapMatcher(dmap, MatchingConfig(n_particles=args.particles), rng)
    pf.initialize_from_gps(ego[:2], 3.0)
    for _ in range(10):
        pf.update(grid, ego, ego[:2], 3.0)
    t0 = time.perf_counter()
    for _ in range(args.repeat):
        pf.predict((0.0, 0.0, 0.0))
        pf.update(grid, ego, ego[:2] + rng.normal(0, 3, 2), 3.0)
    dt = (time.perf_counter() - t0) / args.repeat
    occ = padded_occupancy(grid)
    cfg = pf.config
    t0 = time.perf_counter()
    for _ in range(args.repeat):
        grid_fit_score(pf.table, pf.s, pf.d, pf.psi, occ, grid.origin_xy, 0.5, ego, cfg.stations_m, pf._offsets,
                       pf._band, cfg.surface_weight)
    dt_fit = (time.perf_counter() - t0) / args.repeat
    flat = occ.ravel()
    cells = np.random.default_rng(1).integers(0, flat.size, args.particles * cfg.stations_m.size * pf._offsets.size)
    floor_s = median_s(lambda: flat.take(cells), args.repeat)
    what = (f"np.take of the padded grid at N x J x K = {args.particles} x {cfg.stations_m.size} x "
            f"{pf._offsets.size} precomputed cells (every sample the score reads)")
    result = {"particles": args.particles, "stations": int(cfg.stations_m.size), "offsets": int(pf._offsets.size),
              "predict_update_ms": round(dt * 1e3, 4), "grid_fit_score_ms": round(dt_fit * 1e3, 4),
              "versus_floor": {"predict_update": versus_floor(dt, floor_s, what),
                               "grid_fit_score": versus_floor(dt_fit, floor_s, what)},
              "host": machine_after(host)}
    print(f"{args.particles} particles, {cfg.stations_m.size} stations x {pf._offsets.size} offsets: "
          f"predict+update {dt * 1e3:.2f} ms, grid_fit_score alone {dt_fit * 1e3:.2f} ms")
    for name, vs in result["versus_floor"].items():
        print(floor_line(name, vs))
    print(machine_line(result["host"]))
    if args.json is not None:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
