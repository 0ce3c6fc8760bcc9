"""``roadpred export-lanes DATA --out DIR``: a data set's lanes as OpenLane, for the official evaluator.

OpenLane (github.com/OpenDriveLab/OpenLane, ``data/README.md``, ``data/Coordinate_Sys.md``,
``eval/LANE_evaluation/lane3d/eval_3D_lane.py``) labels each image with a JSON file holding

* ``extrinsic`` (4, 4): camera to vehicle, the *Waymo* camera axes (x forward, y left, z up) expressed
  in the vehicle frame (x forward, y left, z up; here the body frame of docs/frames.md) [m];
* ``intrinsic`` (3, 3) [px]; ``file_path``: the image, relative to the data set;
* ``lane_lines``: per line ``xyz`` (3, N) [m] in the Waymo camera frame, ``uv`` (2, N) [px],
  ``visibility`` (N,), ``category`` (1 white dash, 2 white solid, 20 / 21 left / right curbside),
  ``attribute`` (1-4: left-left, left, right, right-right lane line; 0 otherwise), ``track_id``.

A data set's ``lanes/`` files keep roadpred's camera convention (OpenCV axes, the camera frame of
``calib.json``; :func:`roadpred.dataset.frames.openlane_lanes`); this module only changes axes and adds
the extrinsic of the camera as actually mounted (``frames.jsonl`` ``truth.camera``, the camera the
images and the labels were made with). The evaluator moves ground truth to its *ground* frame
(:func:`ground_from_ego`: x right, y forward, z up, origin on the vehicle's ground plane below the
camera) and reads predictions there directly.

Layout written to DIR (``eval_3D_lane.py --dataset_dir=DIR/annotations/ --pred_dir=DIR/results/
--test_list=DIR/test_list.txt``)::

    annotations/segment-SSS/FFFFFF.json   ground truth (frames with a lanes/ file)
    results/segment-SSS/FFFFFF.json       the lane baseline's detections (roadpred.perception.lanes)
    test_list.txt                         one annotation path per line (relative to both folders)

The lane baseline sees the NIR image, the nominal camera (``calib.json``) and the map's lane count
and width only; its two ego-lane markings are written on its fitted ground plane, sampled every
metre over the extent of its inliers, with ``category`` 0 (it does not classify markings) and
``attribute`` 3 (right) / 2 (left).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from roadpred.errors import RoadpredError
from roadpred.records.camera import CameraModel, camera_position_ego, camera_to_ego_rotation

#: ``p_waymo = WAYMO_FROM_OPENCV @ p_opencv``: camera axes x right, y down, z forward -> x forward, y left, z up
WAYMO_FROM_OPENCV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
EXTRINSIC_KEYS = ("mount_x_m", "mount_y_m", "mount_height_m", "pitch_deg", "yaw_deg", "roll_deg")


def extrinsic_matrix(camera: CameraModel) -> np.ndarray:
    """OpenLane's ``extrinsic`` (4, 4): Waymo-axes camera coordinates -> vehicle (body) coordinates [m]."""
    matrix = np.eye(4)
    matrix[:3, :3] = camera_to_ego_rotation(camera) @ WAYMO_FROM_OPENCV.T
    matrix[:3, 3] = camera_position_ego(camera)
    return matrix


def ground_from_ego(points_ego: np.ndarray, mount_m: np.ndarray) -> np.ndarray:
    """The evaluator's ground frame (N, 3) [m] of body points ``points_ego`` (N, 3) [m].

    ``eval_3D_lane.py`` turns the extrinsic's rotation to x right, y forward, z up and keeps only its
    height: ``(x, y, z) = (-(y_b - m_y), x_b - m_x, z_b)`` with ``mount_m`` (3,) [m] the camera's
    position in the body frame (the extrinsic's translation).
    """
    p = np.asarray(points_ego, dtype=float).reshape(-1, 3)
    mount = np.asarray(mount_m, dtype=float).reshape(3)
    return np.column_stack([-(p[:, 1] - mount[1]), p[:, 0] - mount[0], p[:, 2]])


def actual_camera(nominal: CameraModel, truth_camera: dict | None) -> CameraModel:
    """The camera as mounted: ``nominal`` with the extrinsics of a record's ``truth.camera`` (if any)."""
    if not isinstance(truth_camera, dict):
        return nominal
    try:
        values = {k: float(truth_camera[k]) for k in EXTRINSIC_KEYS}
    except (KeyError, TypeError, ValueError) as exc:
        raise RoadpredError(f"truth.camera: expected numbers {', '.join(EXTRINSIC_KEYS)} ({exc})") from None
    return dataclasses.replace(nominal, **values)


def gt_record(lanes: dict, camera: CameraModel, file_path: str) -> dict:
    """OpenLane ground truth of one frame from its ``lanes/`` record (OpenCV camera axes) and ``camera``
    (the camera the record was made with)."""
    lines = []
    for line in lanes.get("lane_lines", []):
        xyz = np.asarray(line["xyz"], dtype=float)
        if xyz.ndim != 2 or xyz.shape[0] != 3 or len(line["visibility"]) != xyz.shape[1]:
            raise ValueError(f"xyz is {xyz.shape}, visibility has {len(line['visibility'])} entries")
        lines.append({"xyz": np.round(WAYMO_FROM_OPENCV @ xyz, 4).tolist(), "uv": line["uv"],
                      "visibility": [float(v) for v in line["visibility"]], "category": int(line["category"]),
                      "attribute": int(line.get("attribute", 0)), "track_id": int(line.get("track_id", 0))})
    return {"file_path": file_path, "intrinsic": np.round(camera.K, 6).tolist(),
            "extrinsic": np.round(extrinsic_matrix(camera), 8).tolist(), "lane_lines": lines}


def gt_in_ego(record: dict) -> list[np.ndarray]:
    """The lines of an OpenLane record as body points (N, 3) [m], through its own ``extrinsic``."""
    ext = np.asarray(record["extrinsic"], dtype=float)
    return [(ext[:3, :3] @ np.asarray(ln["xyz"], dtype=float) + ext[:3, 3:4]).T for ln in record["lane_lines"]]


def prediction_record(model, camera: CameraModel, file_path: str, step_m: float = 1.0) -> dict:
    """OpenLane prediction of one frame: the ego lane's two markings of a fitted
    :class:`~roadpred.perception.lane_fit.LaneModel` (None: no detection) in the ground frame."""
    lines = []
    if model is not None and model.x_hi_m - model.x_lo_m >= step_m:
        x = np.arange(model.x_lo_m, model.x_hi_m + 1e-9, step_m)
        z = model.tilt_rad * (x - camera.mount_x_m)  # the fitted ground plane z = b (x - mount_x)
        right, left = model.markings(x)
        for y, attribute in ((right, 3), (left, 2)):
            ground = ground_from_ego(np.column_stack([x, y, z]), camera_position_ego(camera))
            lines.append({"xyz": np.round(ground, 4).tolist(), "category": 0, "attribute": attribute})
    return {"file_path": file_path, "lane_lines": lines}


def _records(root: Path) -> list[dict]:
    from roadpred.records.checks import frame_record

    source = root / "frames.jsonl"
    try:
        lines = source.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise RoadpredError(f"{source}: unreadable ({exc}); DATA must be a folder written by roadpred generate") from None
    return [frame_record(line, f"{source}: line {n}", required=("frame", "sequence"))
            for n, line in enumerate(lines, 1) if line.strip()]


def _lanes_file(root: Path, rec: dict) -> dict | None:
    from roadpred.records.checks import path_inside

    rel = (rec.get("files") or {}).get("lanes")
    if not isinstance(rel, str):
        return None
    path = path_inside(root, rel, where=f"frame {rec['frame']} files.lanes")
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RoadpredError(f"{path}: not valid JSON text ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("lane_lines"), list):
        raise RoadpredError(f"{path}: expected an object with a 'lane_lines' list")
    return data


def export_lanes(data: Path | str, out: Path | str, *, predictions: bool = True) -> dict:
    """Write the OpenLane tree of a data set (see the module docstring); returns counts."""
    from roadpred.bench.suite import check_out_dir
    from roadpred.io import write_bytes_atomic, write_json_atomic
    from roadpred.records.recording import frames_from_dataset, sequence_info_from_dataset

    root = Path(data)
    if not root.is_dir():
        raise RoadpredError(f"DATA {root}: no such folder")
    out = check_out_dir(Path(out))
    records = _records(root)
    listed, n_pred, n_detected = [], 0, 0
    for seq in sorted({int(r["sequence"]) for r in records}):
        info = sequence_info_from_dataset(root, seq)
        ours = [r for r in records if int(r["sequence"]) == seq]
        for rec in ours:
            lanes = _lanes_file(root, rec)
            if lanes is None:
                continue
            rel = f"segment-{seq:03d}/{int(rec['frame']):06d}.json"
            camera = actual_camera(info.camera, (rec.get("truth") or {}).get("camera"))
            try:
                gt = gt_record(lanes, camera, _file_path(rec))
            except (KeyError, TypeError, ValueError) as exc:
                raise RoadpredError(f"{root / rec['files']['lanes']}: a lane line needs xyz (3, N), uv, visibility and "
                                    f"category ({type(exc).__name__}: {exc})") from None
            write_json_atomic(out / "annotations" / rel, gt)
            listed.append(rel)
        if predictions:
            n_pred, n_detected = _predict(root, out, seq, ours, info, frames_from_dataset, n_pred, n_detected)
    write_bytes_atomic(out / "test_list.txt", "".join(f"{p}\n" for p in listed).encode())
    return {"frames": len(records), "annotations": len(listed), "predictions": n_pred, "detected": n_detected}


def _file_path(rec: dict) -> str:
    return str((rec.get("files") or {}).get("nir", f"images/{int(rec['frame']):06d}_nir.png"))


def _predict(root, out, seq, records, info, frames_from_dataset, n_pred: int, n_detected: int) -> tuple[int, int]:
    """Run the lane baseline over one sequence and write its predictions (one detector per sequence)."""
    from roadpred.io import write_json_atomic
    from roadpred.perception.lanes import LaneMarkingDetector
    from roadpred.records.streams import RoadMeta

    meta = RoadMeta(lane_count=int(info.map_db.lane_count), lane_width_m=float(info.map_db.lane_width_m))
    detector = LaneMarkingDetector(info.camera, meta, rng=0)
    for rec, frame in zip(records, frames_from_dataset(root, seq, images=True), strict=True):
        model = None
        if frame.image is not None:  # no image: an empty prediction (the evaluator needs one per listed frame)
            result = detector.step(frame.image)
            model = None if result.failed else result.diagnostics.model
        write_json_atomic(out / "results" / f"segment-{seq:03d}/{int(rec['frame']):06d}.json",
                          prediction_record(model, info.camera, _file_path(rec)))
        n_pred += 1
        n_detected += model is not None
    return n_pred, n_detected
