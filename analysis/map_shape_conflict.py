"""Why a map good enough to place the car along the road leaves no camera-free road-course error to beat.

Usage::

    .venv/bin/python -m analysis.map_shape_conflict [--scenes A B C D E] [--noise-m 2.0 1.0 0.5 0.25]
                                                    [--window-m 30] [--offset-sigma-m S] [--json OUT.json]

The map database's shape points (``roadpred/sensors/mapdb.py``, the scene's own map stream; only
``noise_m`` replaced, and ``offset_sigma_m`` with ``--offset-sigma-m``) are interpolated by the digital map's Hermite spline, as the pipeline does. Against
the true centreline (ground truth: bench only), per scene and shape-point noise:

* ``kappa signal``: std of the true curvature along the drive, smoothed over 30 m [1/m] -- the only
  feature along the road the map database has (lane count, width and class are constant), hence
  the only longitudinal information map matching can use;
* ``kappa error``: std of the map's curvature minus the true one at the same point, smoothed alike;
* ``SNR``: their ratio. Below ~1 the map's curve says nothing about where along it the car is;
* ``ideal course``: the road-course error at 0-``window`` m of an *ideal* matcher -- the map laid
  onto the true road by the best lateral shift and heading over ``[-window, +window]`` m around the
  car (what a perfect grid-map fit could do), then the mean |lateral residual| ahead [m]. The real
  matcher adds its own lateral and heading errors on top, so this is a floor of ``no_optical_map``.

Independent 2-D noise per point is the shipped model. The point of the table: the camera-free course
error and the map's curvature error are the same thing seen two ways (a curvature error k over
0-30 m shows as ~150 k of lateral error), so a map whose curvature error is well below the road's
curvature -- needed to localize along the road -- has an ideal course error of decimetres, below
3x the CNN's. Section 5 of reports/localization/longitudinal.md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter1d

from analysis.localization_report import scene_path
from roadpred.localization.digital_map import DigitalMap
from roadpred.rng import component_seeds
from roadpred.scene import load_scene
from roadpred.sensors.mapdb import build_map_database
from roadpred.world.world import build_world

STEP_M = 1.0
SMOOTH_M = 30.0


def analyse(world, map_cfg, map_seed, window_m: float) -> dict:
    """The table's figures for one world and map configuration (module docstring)."""
    db, _ = build_map_database(world.road, map_cfg, np.random.default_rng(map_seed))
    dmap = DigitalMap.from_utm(db.easting_m, db.northing_m, map_cfg.utm_origin_easting_m,
                               map_cfg.utm_origin_northing_m)
    c = world.road.centreline
    s = np.arange(60.0, c.length_m - 60.0, STEP_M)
    pts = c.position(s)
    s_map, lateral = dmap.project(pts)
    kappa_true = np.interp(s, c.s, c.curvature_1pm)
    kappa_map = dmap.evaluate(np.clip(s_map, 0.0, dmap.length_m))[3]
    n = int(SMOOTH_M / STEP_M)
    k_true = uniform_filter1d(kappa_true, n, mode="nearest")
    k_map = uniform_filter1d(kappa_map, n, mode="nearest")
    signal = float(np.std(k_true))
    error = float(np.std(k_map - k_true))
    # ideal matcher: lateral(s) of the true road from the map, fitted by a + b (s - s0) over the window
    residuals = []
    w = int(window_m / STEP_M)
    for i in range(w, s.size - w, 5):
        seg = slice(i - w, i + w + 1)
        ds = s[seg] - s[i]
        coef = np.polyfit(ds, lateral[seg], 1)
        ahead = slice(i, i + w + 1)
        residuals.append(float(np.mean(np.abs(lateral[ahead] - np.polyval(coef, s[ahead] - s[i])))))
    return {"kappa_signal_1pm": signal, "kappa_error_1pm": error, "snr": signal / error if error > 0 else np.inf,
            "ideal_course_m": float(np.mean(residuals)), "shape_points": int(db.easting_m.size)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", nargs="+", default=["A", "B", "C", "D", "E"],
                   help="sequence letters A-E (scenes/<letter>_*.toml) or scene files (.toml)")
    p.add_argument("--noise-m", type=float, nargs="+", default=[2.0, 1.0, 0.5, 0.25])
    p.add_argument("--window-m", type=float, default=30.0)
    p.add_argument("--offset-sigma-m", type=float, default=None, help="replace [map] offset_sigma_m (what-if)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    rows = []
    print(f"{'seq':4s} {'noise':>5s} {'points':>6s} {'kappa signal':>12s} {'kappa error':>11s} {'SNR':>5s} "
          f"{'ideal course 0-' + str(int(args.window_m)) + ' m':>20s}")
    for letter in args.scenes:
        scene = load_scene(scene_path(letter))
        world = build_world(scene)
        seed = component_seeds(world.seed)["map"]
        for sigma in args.noise_m:
            update = {"noise_m": sigma} | ({} if args.offset_sigma_m is None else {"offset_sigma_m": args.offset_sigma_m})
            r = analyse(world, scene.map.model_copy(update=update), seed, args.window_m)
            rows.append({"sequence": letter, "noise_m": sigma, **r})
            print(f"{letter:4s} {sigma:5.2f} {r['shape_points']:6d} {r['kappa_signal_1pm']:12.5f} "
                  f"{r['kappa_error_1pm']:11.5f} {r['snr']:5.2f} {r['ideal_course_m']:20.3f}")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
