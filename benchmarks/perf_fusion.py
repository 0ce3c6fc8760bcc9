"""Time segmentation + ground transform + tracking + shaping + fusion per frame at 640x480.

Usage: ``.venv/bin/python -m benchmarks.perf_fusion [--frames 200] [--width 640 --height 480] [--json OUT.json]``. A class
map of a left curve (R = 300 m, 2 x 3.5 m lanes) with a vehicle on the right border is rendered from the
camera model (:func:`curved_road_map`, from :mod:`roadpred.perception.synthetic`); the ego drives along the curve at 20 m/s, 10 Hz, so the
map is the same every frame while the tracker holds 10 frames (1 s) of points. Reports the median
and mean ms per stage (the issue's target: <= 10 ms for all stages together, CNN excluded) and the
optical-map / fused error against the true course at 0-30 m.

Floor (``versus_floor``, of the stages' total without the digital course): a bare
:func:`cv2.findContours` (``RETR_EXTERNAL``, ``CHAIN_APPROX_NONE``) of the road mask
(``class_map == ROAD``, made in the timed pass) of the same class map, timed every frame after the
stages: the least a border extraction from a class map does. The machine block (``host``,
:func:`benchmarks.common.machine`) is measured before and after.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from benchmarks.common import floor_line, machine, machine_after, machine_line, versus_floor, write_json
from roadpred.fusion.lane_fusion import digital_road_courses, fuse_optical_map
from roadpred.fusion.shaping import OpticalMapper
from roadpred.fusion.tracking import BorderTracker
from roadpred.localization.digital_map import DigitalMap
from roadpred.perception.optical_map import X_GRID_M
from roadpred.perception.segmentation import ROAD, VEHICLE, borders_to_ground, segment_road
from roadpred.perception.synthetic import circle_course, curved_road_map
from roadpred.records.camera import CameraModel
from roadpred.records.streams import RoadMeta

RADIUS_M = 300.0
FLOOR = "bare cv2.findContours (RETR_EXTERNAL, CHAIN_APPROX_NONE) of the road mask of the same class map"
WARMUP = 5


def bare_contours(class_map: np.ndarray) -> tuple:
    """The floor: the outer contours of the road pixels of ``class_map`` (H, W) uint8."""
    return cv2.findContours((class_map == ROAD).view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args(argv)
    if args.frames <= WARMUP:
        p.error(f"--frames must be > {WARMUP} (the first {WARMUP} are warm-up)")
    host = machine()
    camera = CameraModel.from_hfov(48, args.width, args.height)
    meta = RoadMeta(2, 3.5)
    class_map = curved_road_map(camera, RADIUS_M, 5.25, -1.75)
    h, w = class_map.shape
    class_map[int(0.55 * h): int(0.62 * h), int(0.70 * w): int(0.80 * w)] = VEHICLE
    # Digital map: the road centreline (1.75 m left of the ego lane centre), shape points every ~25 m.
    phi = np.linspace(-0.2, 2.0, 30)
    r_c = RADIUS_M - 1.75
    dmap = DigitalMap(np.column_stack([r_c * np.sin(phi), RADIUS_M - r_c * np.cos(phi)]), meta)

    tracker = BorderTracker(max_age_s=1.0, max_frames=10)
    mapper = OpticalMapper()
    stages = ("segmentation", "ground", "tracking", "shaping", "fusion", "digital course")
    times = {name: [] for name in stages}
    floor_ms = []
    clock = time.perf_counter
    for k in range(args.frames):
        s = 2.0 * k
        pose = np.array([RADIUS_M * np.sin(s / RADIUS_M), RADIUS_M * (1 - np.cos(s / RADIUS_M)), s / RADIUS_M])
        t0 = clock()
        borders = segment_road(class_map)
        t1 = clock()
        left = borders_to_ground(camera, borders.left_px, 150.0)
        right = borders_to_ground(camera, borders.right_px, 150.0)
        t2 = clock()
        tracker.add(0.1 * k, pose, left, right)
        tracked = tracker.points_in_ego(pose)
        t3 = clock()
        optical = mapper.update(tracked.left_m, tracked.right_m, meta)
        t4 = clock()
        digital = digital_road_courses(dmap, pose, X_GRID_M)
        t5 = clock()
        fused = fuse_optical_map(optical, digital, digital_var_m2=0.5**2)
        t6 = clock()
        for name, dt in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t6 - t5, t5 - t4), strict=True):
            times[name].append(dt * 1e3)
        t0 = clock()
        bare_contours(class_map)
        floor_ms.append(1e3 * (clock() - t0))
    print(f"{args.frames} frames at {w}x{h}, {len(tracked.left_m) + len(tracked.right_m)} tracked points")
    for name in stages:
        t = np.asarray(times[name][WARMUP:])
        print(f"  {name:15s} median {np.median(t):6.2f} ms  mean {t.mean():6.2f} ms")
    core = np.sum([np.asarray(times[n][WARMUP:]) for n in stages[:5]], axis=0)
    print(f"  {'total (target)':15s} median {np.median(core):6.2f} ms  mean {core.mean():6.2f} ms  (<= 10 ms; "
          "without the digital map's road course)")
    near = X_GRID_M <= 30.0
    true_centre = circle_course(X_GRID_M, RADIUS_M, 0.0)
    err_opt = np.abs(optical.centre.y_m - true_centre)[near]
    err_fused = np.abs(fused.centre.y_m - true_centre)[near]
    print(f"  ego-lane centre error 0-30 m: optical mean {np.nanmean(err_opt):.3f} m max {np.nanmax(err_opt):.3f} m,"
          f" fused mean {np.nanmean(err_fused):.3f} m; optical valid to {X_GRID_M[optical.centre.valid].max():.0f} m")
    total_ms, floor = float(np.median(core)), float(np.median(floor_ms[WARMUP:]))
    result = {"frames": args.frames, "size_px": [w, h],
              "stage_ms_median": {n: round(float(np.median(times[n][WARMUP:])), 3) for n in stages},
              "total_ms_median": round(total_ms, 3),
              "error_0_30_m": {"optical_mean": float(np.nanmean(err_opt)), "fused_mean": float(np.nanmean(err_fused))},
              "versus_floor": versus_floor(1e-3 * total_ms, 1e-3 * floor, FLOOR),
              "host": machine_after(host)}
    print(floor_line("  stages (total)", result["versus_floor"]))
    print(machine_line(result["host"]))
    if args.json is not None:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
