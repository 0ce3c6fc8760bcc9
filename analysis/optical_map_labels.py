"""Upper-bound check of the geometry chain on a generated data set: exact labels + truth pose.

Usage: ``.venv/bin/python -m analysis.optical_map_labels DATASET`` (a folder written by ``roadpred
generate``, e.g. ``roadpred generate --scene scenes/A_regular.toml --frames 300 --out /tmp/dsA``).
Per frame: labels -> segmentation -> ground points -> tracking (truth pose x, y, heading; 1 s / 10
frames) -> shaping with the map's lane meta. Prints the mean absolute error at 0-30 m of the left
border, right border and ego-lane centre against the truth road course (per-frame means, then their
mean, median, 95th percentile and the count of frames above 0.10 m). Uses the truth pose, so it is a
bench script (estimators never read truth).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from roadpred.fusion.shaping import OpticalMapper
from roadpred.fusion.tracking import BorderTracker
from roadpred.perception.optical_map import X_GRID_M
from roadpred.perception.segmentation import ground_borders
from roadpred.records.calib import camera_from_json
from roadpred.records.streams import RoadMeta

TRACKS = (("left", "left_border"), ("right", "right_border"), ("centre", "ego_lane_centre"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dataset", type=Path)
    p.add_argument("--max-x", type=float, default=30.0, help="evaluate 0..MAX_X m (default 30)")
    args = p.parse_args(argv)
    root = args.dataset
    camera = camera_from_json((root / "calib.json").read_text(encoding="utf-8"))
    sequences = json.loads((root / "map.json").read_text(encoding="utf-8"))["sequences"]
    metas = {s["sequence"]: RoadMeta(s["lane_count"], s["lane_width_m"]) for s in sequences}
    near = X_GRID_M <= args.max_x
    errors = {name: [] for name, _ in TRACKS}
    tracker, mapper, sequence = BorderTracker(1.0, 10), OpticalMapper(), None
    for line in (root / "frames.jsonl").read_text(encoding="utf-8").splitlines():
        record = json.loads(line)
        if record["sequence"] != sequence:
            tracker.clear()
            mapper.reset()
            sequence = record["sequence"]
        labels = cv2.imread(str(root / record["files"]["label"]), cv2.IMREAD_UNCHANGED)
        pose_rec = record["truth"]["pose"]
        pose = np.array([pose_rec["x_m"], pose_rec["y_m"], pose_rec["heading_rad"]])
        left, right, _ = ground_borders(camera, labels)
        tracker.add(record["t_s"], pose, left, right)
        tracked = tracker.points_in_ego(pose)
        optical = mapper.update(tracked.left_m, tracked.right_m, metas[sequence])
        truth = record["truth"]["road_course"]
        for name, key in TRACKS:
            err = np.abs(getattr(optical, name).y_m - np.asarray(truth[key], dtype=float))[near]
            errors[name].append(np.nanmean(err) if np.isfinite(err).any() else np.nan)
    print(f"{root}: {len(errors['centre'])} frames, mean absolute error at 0-{args.max_x:.0f} m per frame")
    for name, values in errors.items():
        a = np.asarray(values)
        ok = np.isfinite(a)
        print(f"  {name:7s} mean {np.mean(a[ok]):.3f} m  median {np.median(a[ok]):.3f} m  "
              f"p95 {np.percentile(a[ok], 95):.3f} m  frames > 0.10 m: {(a[ok] > 0.10).sum()}  "
              f"no course: {(~ok).sum()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
