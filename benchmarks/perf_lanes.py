"""The lane-marking baseline on generated data sets: ms per frame, failure rate, 0-30 m error.

Usage: ``.venv/bin/python -m benchmarks.perf_lanes DATASET [DATASET ...] [--max-x 30] [--json OUT.json]`` with folders written
by ``roadpred generate`` (e.g. ``roadpred generate --scene scenes/A_regular.toml --frames 150 --out
/tmp/lanes/A``, likewise B_wet, C_rain, D_snow, E_bad_markings). Per data set it runs
:class:`~roadpred.perception.lanes.LaneMarkingDetector` over every frame in order (the map's lane
meta, the data set's camera) and prints:

* ``fail %``: frames with no optical map, and the most frequent failure reasons;
* ``marking err``: mean over successful frames of the mean absolute lateral error at 3..MAX_X m of
  the fitted ego-lane markings (lane borders ``ego`` and ``ego + 1``) against the true painted line
  geometry of ``lanes/NNNNNN.json`` (camera frame -> ego frame; 3 m is where that file starts), with
  its 95th percentile and the share of successful frames above 0.10 m;
* ``centre err``: the same for the ego-lane centre at 0..MAX_X m against the truth road course (the
  measure of the paper's Table II);
* ``ms/frame``: median and mean wall time of ``step`` (image already decoded) on this machine, and
  the median of the feature stage alone (bird's-eye view, ridge filter, candidates);
* the floor (``versus_floor``, of ``step``): the least any marking detector does with a frame, timed on
  every frame after ``step``: a bare :func:`cv2.remap` of the uint8 frame to the detector's own
  bird's-eye grid (bilinear; the grid's rows are spaced by image rows, not evenly, so no homography
  and no ``cv2.warpPerspective`` gives the same grid) plus one ``cv2.Sobel`` (d/dy, 3x3, int16) of it.

The machine block (``host``, :func:`benchmarks.common.machine`) is measured before and after.
Reads truth, so it is a bench script (the detector itself never does).
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path

import cv2
import numpy as np

from benchmarks.common import floor_line, machine, machine_after, machine_line, versus_floor, write_json
from roadpred.perception.lane_bev import ridge_candidates, ridge_response, warp_to_bev
from roadpred.perception.lanes import LaneMarkingDetector
from roadpred.perception.optical_map import X_GRID_M
from roadpred.records.calib import camera_from_json
from roadpred.records.camera import CameraModel, camera_position_ego, camera_to_ego_rotation
from roadpred.records.streams import RoadMeta

PAINT_LINES = ("right_edge", "centre", "left_edge")
FLOOR = "bare cv2.remap of the uint8 frame to the detector's bird's-eye grid plus one cv2.Sobel (3x3) of it"


def bare_features(image: np.ndarray, map_u: np.ndarray, map_v: np.ndarray) -> np.ndarray:
    """The floor: bird's-eye view (R, C) of ``image`` (H, W) uint8 through ``map_u, map_v`` (R, C) float32
    [px], and its lateral gradient (R, C) int16 (the BEV's columns run along ego y)."""
    bev = cv2.remap(image, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.Sobel(bev, cv2.CV_16S, 1, 0, ksize=3)


def true_ego_markings(camera: CameraModel, lanes: dict, x_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ego lane's true right and left marking ``y`` (M,) [m] at ``x_m`` (M,) (NaN off the file's range).

    The painted lines of an OpenLane-style record are moved to the ego frame; the right marking is
    the line nearest to the ego with ``y < 0`` at its first point, the left one with ``y > 0``.
    """
    rot, origin = camera_to_ego_rotation(camera), camera_position_ego(camera)
    right = left = None
    for line in lanes["lane_lines"]:
        if line["name"] not in PAINT_LINES:
            continue
        ego = np.asarray(line["xyz"], dtype=float).T @ rot.T + origin
        if len(ego) < 2:
            continue
        y = np.interp(x_m, ego[:, 0], ego[:, 1], left=np.nan, right=np.nan)
        y0 = ego[0, 1]
        if y0 < 0 and (right is None or y0 > right[0]):
            right = (y0, y)
        if y0 > 0 and (left is None or y0 < left[0]):
            left = (y0, y)
    nan = np.full(len(x_m), np.nan)
    return (nan if right is None else right[1]), (nan if left is None else left[1])


def evaluate(root: Path, max_x_m: float = 30.0) -> dict:
    """Run the detector over one data set; returns the numbers printed by :func:`main`."""
    camera = camera_from_json((root / "calib.json").read_text(encoding="utf-8"))
    sequences = json.loads((root / "map.json").read_text(encoding="utf-8"))["sequences"]
    metas = {s["sequence"]: RoadMeta(s["lane_count"], s["lane_width_m"]) for s in sequences}
    near_c = X_GRID_M <= max_x_m
    near_m = (X_GRID_M >= 3.0) & near_c
    detector, sequence = None, None
    times, feature_times, floor_times, mark_err, centre_err = [], [], [], [], []
    reasons, n_fail, n = collections.Counter(), 0, 0
    for line in (root / "frames.jsonl").read_text(encoding="utf-8").splitlines():
        record = json.loads(line)
        if record["sequence"] != sequence:
            sequence = record["sequence"]
            detector = LaneMarkingDetector(camera, metas[sequence])
        image = cv2.imread(str(root / record["files"]["nir"]), cv2.IMREAD_GRAYSCALE)
        t0 = time.perf_counter()
        result = detector.step(image)
        times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()  # the feature stage alone (BEV, ridge filter, candidates), again
        ridge_candidates(ridge_response(warp_to_bev(image, detector.grid), detector.grid, detector.config),
                         detector.grid, detector.config)
        feature_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        bare_features(image, detector.grid.map_u, detector.grid.map_v)
        floor_times.append(time.perf_counter() - t0)
        n += 1
        if result.failed:
            n_fail += 1
            reasons[" ".join(result.diagnostics.reason.split(" ")[:2])] += 1
            continue
        om = result.optical_map
        ego = detector.config.ego_lane_from_right
        lanes = json.loads((root / record["files"]["lanes"]).read_text(encoding="utf-8"))
        tr, tl = true_ego_markings(camera, lanes, X_GRID_M)
        err = np.concatenate([np.abs(om.lane_borders_m[ego] - tr)[near_m],
                              np.abs(om.lane_borders_m[ego + 1] - tl)[near_m]])
        mark_err.append(np.nanmean(err) if np.isfinite(err).any() else np.nan)
        truth = np.asarray(record["truth"]["road_course"]["ego_lane_centre"], dtype=float)
        ce = np.abs(om.centre.y_m - truth)[near_c]
        centre_err.append(np.nanmean(ce) if np.isfinite(ce).any() else np.nan)
    mark_err, centre_err = np.asarray(mark_err), np.asarray(centre_err)
    return {
        "frames": n, "fail_rate": n_fail / max(n, 1), "reasons": reasons.most_common(3),
        "marking_err_m": float(np.nanmean(mark_err)) if len(mark_err) else float("nan"),
        "marking_err_p95_m": float(np.nanpercentile(mark_err, 95)) if len(mark_err) else float("nan"),
        "marking_above_0p1": float(np.mean(mark_err > 0.1)) if len(mark_err) else float("nan"),
        "centre_err_m": float(np.nanmean(centre_err)) if len(centre_err) else float("nan"),
        "ms_median": 1e3 * float(np.median(times)), "ms_mean": 1e3 * float(np.mean(times)),
        "ms_features_median": 1e3 * float(np.median(feature_times)),
        "ms_floor_median": 1e3 * float(np.median(floor_times)),
        "versus_floor": versus_floor(float(np.median(times)), float(np.median(floor_times)), FLOOR),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("datasets", type=Path, nargs="+")
    p.add_argument("--max-x", type=float, default=30.0, help="evaluate up to MAX_X m (default 30)")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here (per data set)")
    args = p.parse_args(argv)
    host = machine()
    results = {}
    print(f"{'data set':<28} {'frames':>6} {'fail %':>7} {'mark err':>9} {'p95':>6} {'>0.1':>5} "
          f"{'ctr err':>8} {'ms med':>7} {'ms mean':>8} {'feat ms':>8}  top failure reasons")
    for root in args.datasets:
        r = results[str(root)] = evaluate(root, args.max_x)
        reasons = ", ".join(f"{k} x{v}" for k, v in r["reasons"])
        print(f"{str(root):<28} {r['frames']:>6d} {100 * r['fail_rate']:>7.1f} {r['marking_err_m']:>9.3f} "
              f"{r['marking_err_p95_m']:>6.3f} {r['marking_above_0p1']:>5.2f} {r['centre_err_m']:>8.3f} "
              f"{r['ms_median']:>7.1f} {r['ms_mean']:>8.1f} {r['ms_features_median']:>8.1f}  {reasons}")
    for root, r in results.items():
        print(floor_line(f"step, {root}", r["versus_floor"]))
    host = machine_after(host)
    print(machine_line(host))
    if args.json is not None:
        write_json(args.json, {"datasets": results, "versus_floor": {k: r["versus_floor"] for k, r in results.items()},
                               "host": host})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
