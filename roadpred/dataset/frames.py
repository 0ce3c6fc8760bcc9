"""Per-frame JSON records of a data set (one line of ``frames.jsonl`` each) and the lane labels (``lanes/``).

A record holds what a real car would have recorded at that camera frame - the frame's bus stamp
``t_s``, the odometry since the previous camera frame of the sequence, the latest GPS fix, the radar
scans since the previous frame, all by their bus stamps - and, under ``"truth"`` (a real recording has
none; the readers ignore it):

* ``t_s``: the frame's exposure mid-point (true time); ``pose`` and ``road_course`` are at that time;
* ``latency_s``: the drawn per-sequence latency of each sensor (:mod:`roadpred.sensors.timing`);
* ``camera``: the camera's actual extrinsics (calib.json holds the nominal ones the estimators use)
  and ``calibration_error`` (actual minus nominal, :mod:`roadpred.sensors.calibration`).
"""

from __future__ import annotations

import numpy as np

from roadpred.records.camera import ego_to_camera, world_to_ego
from roadpred.sensors.calibration import extrinsics_dict
from roadpred.sensors.suite import SensorSuite
from roadpred.sensors.truth import body_pose_at
from roadpred.world.markings import LINE_NAMES
from roadpred.world.world import World

DECIMALS = 6
#: OpenLane lane categories used here (OpenLane v1: 1 white-dash, 2 white-solid, 20/21 left/right curbside)
OPENLANE_CATEGORY = {"centre": 1, "right_edge": 2, "left_edge": 2, "left_border": 20, "right_border": 21}
#: OpenLane ``track_id`` of each line: one id per physical line, the same in every frame of a sequence
TRACK_ID = {"left_border": 1, "left_edge": 2, "centre": 3, "right_edge": 4, "right_border": 5}


def _r(a) -> list:
    return np.round(np.asarray(a, dtype=float), DECIMALS).tolist()


def image_paths(frame: int) -> dict[str, str]:
    return {"nir": f"images/{frame:06d}_nir.png", "label": f"labels/{frame:06d}_label.png",
            "depth": f"depth/{frame:06d}_depth.png", "lanes": f"lanes/{frame:06d}.json"}


def frame_record(world: World, suite: SensorSuite, seq_frame: int, frame: int, sequence: int) -> dict:
    """The ``frames.jsonl`` record of camera frame ``seq_frame`` of a sequence, exported as ``frame``."""
    t = float(suite.frame_stamps_s[seq_frame])
    t_prev = float(suite.frame_stamps_s[seq_frame - 1]) if seq_frame > 0 else -1.0  # frame 0: from t = 0
    odo = suite.odometry.window(t_prev, t)
    g = suite.gnss
    last = np.nonzero(g.t_s <= t + 1e-9)[0]
    gps = None
    if len(last):
        i = int(last[-1])
        gps = {"t_s": round(float(g.t_s[i]), DECIMALS), "valid": bool(g.valid[i]),
               "easting_m": None if not g.valid[i] else round(float(g.easting_m[i]), 3),
               "northing_m": None if not g.valid[i] else round(float(g.northing_m[i]), 3),
               "sigma_m": round(g.sigma_m, 3)}
    radar = [{"t_s": round(s.t_s, DECIMALS), "range_m": _r(s.range_m), "azimuth_rad": _r(s.azimuth_rad),
              "radial_velocity_mps": _r(s.radial_velocity_mps), "amplitude_db": _r(s.amplitude_db)}
             for s in suite.radar_scans(t_prev, t)]
    k = int(world.frame_ticks[seq_frame])
    e = world.ego
    return {
        "frame": frame, "sequence": sequence, "scene": world.scene.name, "seed": world.seed,
        "seq_frame": seq_frame, "t_s": round(t, DECIMALS), "files": image_paths(frame),
        "odometry": {"t_s": _r(odo.t_s), "wheel_speeds_mps": np.round(odo.wheel_speeds_mps, DECIMALS).tolist(),
                     "yaw_rate_rps": _r(odo.yaw_rate_rps)},
        "gps": gps,
        "radar": radar,
        "truth": {
            "t_s": round(float(world.frame_times_s[seq_frame]), DECIMALS),
            "latency_s": {n: round(v, DECIMALS) for n, v in suite.timing_errors.to_dict().items()},
            "camera": {n: round(v, DECIMALS) for n, v in extrinsics_dict(suite.camera_actual).items()},
            "calibration_error": {n: round(v, DECIMALS) for n, v in suite.calibration_errors.to_dict().items()},
            "pose": {"x_m": round(float(e.x_m[k]), DECIMALS), "y_m": round(float(e.y_m[k]), DECIMALS),
                     "z_m": round(float(e.z_m[k]), DECIMALS), "heading_rad": round(float(e.heading_rad[k]), DECIMALS),
                     "pitch_rad": round(float(e.pitch_rad[k]), DECIMALS),
                     "roll_rad": round(float(e.roll_rad[k]), DECIMALS),
                     "speed_mps": round(float(e.speed_mps[k]), DECIMALS),
                     "yaw_rate_rps": round(float(e.yaw_rate_rps[k]), DECIMALS)},
            "road_course": world.road_course(seq_frame).to_dict(),
        },
    }


def lane_attributes(lateral_m: dict[str, float], ego_lateral_m: float) -> dict[str, int]:
    """OpenLane ``attribute`` of painted lines: 1 left-left, 2 left, 3 right, 4 right-right, else 0.

    ``lateral_m`` maps each painted line with a label in this frame to its offset from the centreline
    [m] (left positive); ``ego_lateral_m`` is the ego's (the body origin's) offset [m]. The nearest two
    lines on each side of the ego get 2, 1 (left) and 3, 4 (right); as in OpenLane, road edges
    (curbsides) are not among them.
    """
    left = sorted((d - ego_lateral_m, n) for n, d in lateral_m.items() if d > ego_lateral_m)
    right = sorted((ego_lateral_m - d, n) for n, d in lateral_m.items() if d <= ego_lateral_m)
    out = dict.fromkeys(lateral_m, 0)
    for (_, name), value in zip(left, (2, 1), strict=False):
        out[name] = value
    for (_, name), value in zip(right, (3, 4), strict=False):
        out[name] = value
    return out


def openlane_lanes(world: World, suite: SensorSuite, seq_frame: int, image_path: str) -> dict:
    """The ``lanes/`` record of a frame: 3D lane lines in the camera frame (OpenCV: x right, y down, z forward).

    Each painted line (edge lines, centre line) and both road borders, sampled every 1 m along the
    road from 3 m to 100 m ahead: ``xyz`` (3, N) [m], ``uv`` (2, N) [px] (-1 behind the camera),
    ``visibility`` (N,) 1 where paint is present (borders: always) and the point lies in the image,
    ``category`` (OpenLane v1), ``attribute`` (:func:`lane_attributes`), ``track_id`` (:data:`TRACK_ID`).
    Heights follow the road's elevation. The frame is the actual camera (``suite.camera_actual``) on
    the true 6-DoF body pose at the exposure (pitch and roll included), the one the images are
    rendered with. :mod:`roadpred.dataset.openlane` turns these records into OpenLane's own
    convention (Waymo camera axes, ``extrinsic``) for the official evaluator.
    """
    cam = suite.camera_actual
    k = int(world.frame_ticks[seq_frame])
    e = world.ego
    pose = body_pose_at(world, float(world.frame_times_s[seq_frame]))
    c = world.road.centreline
    s_ego = float(e.s_road_m[k])
    s = np.arange(s_ego + 3.0, min(c.length_m, s_ego + 100.0), 1.0)
    lines = []
    m = world.markings
    offsets = {"right_edge": -world.road.lane_width_m, "centre": 0.0, "left_edge": world.road.lane_width_m,
               "left_border": world.road.half_width_m, "right_border": -world.road.half_width_m}
    for name, lateral in offsets.items():
        if name in LINE_NAMES:
            idx = LINE_NAMES.index(name)
            if not (m.line == idx).any():
                continue
            sel = m.line == idx
            painted = ((s[:, None] >= m.s_start[sel][None, :]) & (s[:, None] <= m.s_end[sel][None, :])).any(axis=1)
        else:
            painted = np.ones(len(s), bool)
        if len(s) == 0:
            continue
        xy = c.offset_points(np.full(len(s), lateral), s)
        pts_ego = world_to_ego(np.column_stack([xy, c.height(s)]), pose)
        pts_cam = ego_to_camera(cam, pts_ego)
        proj = cam.ego_to_pixel(pts_ego)
        vis = painted & proj.valid
        lines.append({
            "category": OPENLANE_CATEGORY[name], "name": name, "track_id": TRACK_ID[name],
            "xyz": np.round(pts_cam.T, 4).tolist(),
            "uv": np.round(np.nan_to_num(proj.pixels.T, nan=-1.0), 2).tolist(),
            "visibility": vis.astype(int).tolist(),
            "attribute": 0,
        })
    labelled = {ln["name"]: offsets[ln["name"]] for ln in lines
                if ln["name"] in LINE_NAMES and sum(ln["visibility"]) >= 2}
    attributes = lane_attributes(labelled, float(e.lateral_m[k]))
    for ln in lines:
        ln["attribute"] = attributes.get(ln["name"], 0)
    return {"file_path": image_path, "coordinate_system": "camera_opencv (x right, y down, z forward) [m]",
            "intrinsic": np.round(cam.K, 6).tolist(), "lane_lines": lines}
