"""Time segmentation + ground transform + tracking + shaping + fusion per frame at 640x480.

Usage: ``.venv/bin/python -m benchmarks.perf_fusion [--frames 200] [--width 640 --height 480]``. A class
map of a left curve (R = 300 m, 2 x 3.5 m lanes) with a vehicle on the right border is rendered from the
camera model (:func:`curved_road_map`, the construction of the tests' ``tests/perception/masks.py``); the ego drives along the curve at 20 m/s, 10 Hz, so the
map is the same every frame while the tracker holds 10 frames (1 s) of points. Reports the median
and mean ms per stage (the issue's target: <= 10 ms for all stages together, CNN excluded) and the
optical-map / fused error against the true course at 0-30 m.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from roadpred.fusion.lane_fusion import digital_road_courses, fuse_optical_map
from roadpred.fusion.shaping import OpticalMapper
from roadpred.fusion.tracking import BorderTracker
from roadpred.localization.digital_map import DigitalMap
from roadpred.perception.optical_map import X_GRID_M
from roadpred.perception.segmentation import VEHICLE, borders_to_ground, segment_road
from roadpred.records.camera import CameraModel
from roadpred.records.streams import RoadMeta

RADIUS_M = 300.0


def circle_course(x_m: np.ndarray, radius_m: float, offset_m: float) -> np.ndarray:
    """y(x) [m] of the curve at lateral ``offset_m`` from a left-turning circle of radius ``radius_m``
    through the ego origin with heading 0 (centre at (0, radius_m)); NaN where it does not reach x."""
    r = radius_m - offset_m
    with np.errstate(invalid="ignore"):
        return radius_m - np.sqrt(r * r - np.asarray(x_m, dtype=float) ** 2)


def _circle_border_points(radius_m: float, offset_m: float, x_near_m: float, x_far_m: float,
                          step_m: float = 0.25) -> np.ndarray:
    """(K, 2) ego points [m] of the circle-offset curve from ``x_near_m`` to ``x_far_m`` along the arc."""
    r = radius_m - offset_m
    phi = np.arange(np.arcsin(x_near_m / r), np.arcsin(min(x_far_m / r, 1.0)), step_m / r)
    return np.column_stack([r * np.sin(phi), radius_m - r * np.cos(phi)])


def _row_crossings(camera: CameraModel, pts: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """u [px] where the projected ground polyline ``pts`` (K, 2) [m] crosses each image row (NaN outside)."""
    proj = camera.ego_to_pixel(np.column_stack([pts, np.zeros(len(pts))]))
    if not np.isfinite(proj.pixels).all():
        raise ValueError("border reaches behind the camera")
    u, v = proj.pixels[:, 0], proj.pixels[:, 1]
    order = np.argsort(v)  # v falls monotonically with distance for these borders
    return np.interp(rows, v[order], u[order], left=np.nan, right=np.nan)


def curved_road_map(camera: CameraModel, radius_m: float, left_off_m: float, right_off_m: float,
                    x_near_m: float = 3.0, x_far_m: float = 150.0) -> np.ndarray:
    """Class map (H, W) uint8 of a left curve: road (1) between the borders at lateral offsets
    ``left_off_m`` and ``right_off_m`` [m] from the circle through the ego origin, wherever a pixel's
    centre lies between the two projected borders in its row."""
    rows = np.arange(camera.height_px, dtype=float)
    u_left = _row_crossings(camera, _circle_border_points(radius_m, left_off_m, x_near_m, x_far_m), rows)
    u_right = _row_crossings(camera, _circle_border_points(radius_m, right_off_m, x_near_m, x_far_m), rows)
    cols = np.arange(camera.width_px, dtype=float)
    ok = np.isfinite(u_left) & np.isfinite(u_right)
    inside = ok[:, None] & (cols[None, :] >= np.nan_to_num(u_left)[:, None]) & (
        cols[None, :] <= np.nan_to_num(u_right)[:, None]
    )
    out = np.zeros((camera.height_px, camera.width_px), dtype=np.uint8)
    out[inside] = 1
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    args = p.parse_args(argv)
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
    print(f"{args.frames} frames at {w}x{h}, {len(tracked.left_m) + len(tracked.right_m)} tracked points")
    for name in stages:
        t = np.asarray(times[name][5:])
        print(f"  {name:15s} median {np.median(t):6.2f} ms  mean {t.mean():6.2f} ms")
    core = np.sum([np.asarray(times[n][5:]) for n in stages[:5]], axis=0)
    print(f"  {'total (target)':15s} median {np.median(core):6.2f} ms  mean {core.mean():6.2f} ms  (<= 10 ms; "
          "without the digital map's road course)")
    near = X_GRID_M <= 30.0
    true_centre = circle_course(X_GRID_M, RADIUS_M, 0.0)
    err_opt = np.abs(optical.centre.y_m - true_centre)[near]
    err_fused = np.abs(fused.centre.y_m - true_centre)[near]
    print(f"  ego-lane centre error 0-30 m: optical mean {np.nanmean(err_opt):.3f} m max {np.nanmax(err_opt):.3f} m,"
          f" fused mean {np.nanmean(err_fused):.3f} m; optical valid to {X_GRID_M[optical.centre.valid].max():.0f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
