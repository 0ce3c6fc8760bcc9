"""OpenLane export: the published format (keys, axes, units, a hand-computed point), the geometry against
the world and the labelled image, and OpenLane's own evaluator (vendored in tests/data/openlane_eval)."""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys
import types
from pathlib import Path

import cv2
import numpy as np
import pytest

from roadpred.cli import main as roadpred_main
from roadpred.dataset.openlane import ground_from_ego, gt_in_ego, gt_record
from roadpred.records.camera import CameraModel, ego_to_world_matrix
from roadpred.scene import load_scene
from roadpred.world.world import build_world
from tests.conftest import ROOT, SMALL_CAMERA_SCENE

EVAL_DIR = ROOT / "tests" / "data" / "openlane_eval"
FRAMES = 6


# ------------------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("openlane")
    scene = base / "tiny.toml"
    scene.write_text(SMALL_CAMERA_SCENE, encoding="utf-8")
    assert roadpred_main(["generate", "--scene", str(scene), "--frames", str(FRAMES), "--out", str(base / "ds")]) == 0
    assert roadpred_main(["export-lanes", str(base / "ds"), "--out", str(base / "ol")]) == 0
    return {"scene": scene, "data": base / "ds", "out": base / "ol"}


def _solve_min_cost_flow(adj_mat: np.ndarray, cost_mat: np.ndarray) -> list[list[int]]:
    """``utils.MinCostFlow.SolveMinCostFlow``'s contract: the cheapest assignment of min(rows, cols) pairs."""
    from scipy.optimize import linear_sum_assignment

    if adj_mat.size == 0:
        return []
    cost = np.where(adj_mat > 0, cost_mat, 10**9)
    rows, cols = linear_sum_assignment(cost)
    return [[int(i), int(j), int(cost_mat[i, j])] for i, j in zip(rows, cols, strict=True) if adj_mat[i, j]]


@pytest.fixture
def lane_eval(monkeypatch):
    """OpenLane's eval_3D_lane module, loaded unchanged, with the min-cost-flow solver injected."""
    pkg = types.ModuleType("utils")
    pkg.__path__ = [str(EVAL_DIR / "utils")]
    monkeypatch.setitem(sys.modules, "utils", pkg)
    spec = importlib.util.spec_from_file_location("utils.utils", EVAL_DIR / "utils" / "utils.py")
    utils = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "utils.utils", utils)
    spec.loader.exec_module(utils)
    flow = types.ModuleType("utils.MinCostFlow")
    flow.SolveMinCostFlow = _solve_min_cost_flow
    monkeypatch.setitem(sys.modules, "utils.MinCostFlow", flow)
    spec = importlib.util.spec_from_file_location("openlane_eval_3D_lane", EVAL_DIR / "eval_3D_lane.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _evaluate(module, gt_dir: Path, pred_dir: Path, test_list: Path) -> list[float]:
    args = argparse.Namespace(dataset_dir=f"{gt_dir}/", pred_dir=f"{pred_dir}/", test_list=str(test_list))
    evaluator = module.LaneEval(args)
    evaluator.dataset_name = "openlane"  # read by bench() but never set by the upstream __init__
    return evaluator.bench_one_submit(f"{pred_dir}/", f"{gt_dir}/", str(test_list))


def _annotations(out: Path) -> list[tuple[str, dict]]:
    rels = (out / "test_list.txt").read_text(encoding="utf-8").split()
    return [(rel, json.loads((out / "annotations" / rel).read_text(encoding="utf-8"))) for rel in rels]


# ------------------------------------------------------------------------------ the published format
def test_hand_computed_point_on_a_pitched_camera():
    """A ground point 20 m ahead of a camera 1.2 m up, pitched 10 deg down, 1.75 m to the left."""
    cam = CameraModel.from_hfov(48.0, 160, 120, mount_x_m=1.5, mount_height_m=1.2, pitch_deg=10.0)
    c, s = math.cos(math.radians(10.0)), math.sin(math.radians(10.0))
    # Waymo camera axes in the body frame: forward (c, 0, -s), left (0, 1, 0), up (s, 0, c)
    v = np.array([20.0, 1.75, -1.2])  # the point (21.5, 1.75, 0) minus the optical centre (1.5, 0, 1.2)
    waymo = np.array([20.0 * c + 1.2 * s, 1.75, 20.0 * s - 1.2 * c])
    assert np.allclose(waymo, [v @ [c, 0, -s], v @ [0, 1, 0], v @ [s, 0, c]])
    opencv = np.array([-waymo[1], -waymo[2], waymo[0]])  # x right, y down, z forward
    uv = np.array([cam.cx + cam.fx * opencv[0] / opencv[2], cam.cy + cam.fy * opencv[1] / opencv[2]])
    lanes = {"lane_lines": [{"xyz": opencv.reshape(3, 1).tolist(), "uv": uv.reshape(2, 1).tolist(),
                             "visibility": [1], "category": 2, "attribute": 2, "track_id": 3}]}
    rec = gt_record(lanes, cam, "images/000000_nir.png")
    assert set(rec) == {"file_path", "intrinsic", "extrinsic", "lane_lines"}
    assert set(rec["lane_lines"][0]) == {"xyz", "uv", "visibility", "category", "attribute", "track_id"}
    assert np.allclose(np.asarray(rec["lane_lines"][0]["xyz"]).ravel(), waymo, atol=1e-4)
    ext = np.asarray(rec["extrinsic"])
    assert np.allclose(ext[:3, 3], [1.5, 0.0, 1.2]) and np.allclose(ext[3], [0, 0, 0, 1])
    assert np.allclose(ext[:3, :3], np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]), atol=1e-8)
    assert np.allclose(gt_in_ego(rec)[0], [[21.5, 1.75, 0.0]], atol=1e-4)
    assert np.allclose(rec["intrinsic"], [[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]], atol=1e-6)
    # the evaluator's own transform of ground truth (eval_3D_lane.py, bench_one_submit) -> its ground frame
    r_vg = np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]], dtype=float)
    r_gc = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=float)
    e = ext.copy()
    e[:3, :3] = np.linalg.inv(r_vg) @ e[:3, :3] @ r_vg @ r_gc
    e[0:2, 3] = 0.0
    cam_rep = np.linalg.inv(np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=float))
    ground = (e @ cam_rep @ np.append(np.asarray(rec["lane_lines"][0]["xyz"]).ravel(), 1.0))[:3]
    assert np.allclose(ground, [-1.75, 20.0, 0.0], atol=1e-4)  # 1.75 m left, 20 m ahead of the camera, on the ground
    assert np.allclose(ground_from_ego(np.array([[21.5, 1.75, 0.0]]), ext[:3, 3]), [[-1.75, 20.0, 0.0]])


def test_exported_files_follow_the_format(exported):
    anns = _annotations(exported["out"])
    assert len(anns) == FRAMES
    for _, rec in anns:
        ext = np.asarray(rec["extrinsic"])
        rot = ext[:3, :3]
        assert ext.shape == (4, 4) and np.allclose(ext[3], [0, 0, 0, 1])
        assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) and np.linalg.det(rot) > 0.999
        assert rot[0, 0] > 0.99 and 1.0 < ext[2, 3] < 2.0  # looks forward, mounted 1-2 m up
        assert np.asarray(rec["intrinsic"]).shape == (3, 3)
        assert rec["file_path"].startswith("images/") and rec["file_path"].endswith("_nir.png")
        attributes = [ln["attribute"] for ln in rec["lane_lines"]]
        assert sorted(a for a in attributes if a) in ([2, 3], [1, 2, 3], [2, 3, 4], [1, 2, 3, 4])
        assert len({ln["track_id"] for ln in rec["lane_lines"]}) == len(rec["lane_lines"])
        for ln, body in zip(rec["lane_lines"], gt_in_ego(rec), strict=True):
            xyz = np.asarray(ln["xyz"])
            assert xyz.shape[0] == 3 and np.asarray(ln["uv"]).shape == (2, xyz.shape[1])
            assert len(ln["visibility"]) == xyz.shape[1] and ln["category"] in (1, 2, 20, 21)
            assert np.all(np.diff(xyz[0]) > 0)  # Waymo x: forward, sampled away from the car
            assert np.all(xyz[2, :5] < -1.0)  # z up: the near road lies below the camera
            assert np.all(np.abs(body[:, 2]) < 1.0)  # through the extrinsic: on the body's ground plane, +- the grade
            if ln["category"] in (20, 21):
                assert ln["attribute"] == 0
            side = xyz[1, 0]  # y left: at the nearest point, the lines left of the car are positive
            assert (side > 0) == (ln["attribute"] in (1, 2) or ln["category"] == 20) or ln["attribute"] == 0


def test_heights_follow_the_road_through_the_pitched_body_pose(exported):
    """Each labelled point, moved to the world with the truth pose (pitch, roll), lies on the road surface."""
    world = build_world(load_scene(exported["scene"]))
    records = [json.loads(line) for line in (exported["data"] / "frames.jsonl").read_text().splitlines()]
    c = world.road.centreline
    worst = 0.0
    for (_, rec), frame in zip(_annotations(exported["out"]), records, strict=True):
        p = frame["truth"]["pose"]
        to_world = ego_to_world_matrix((p["x_m"], p["y_m"], p["z_m"], p["heading_rad"], p["pitch_rad"], p["roll_rad"]))
        for pts in gt_in_ego(rec):
            w = pts @ to_world[:3, :3].T + to_world[:3, 3]
            s, _ = world.road.to_frenet(w[:, :2])
            worst = max(worst, float(np.abs(w[:, 2] - c.height(s)).max()))
    assert worst < 0.005, f"a labelled point is {worst:.3f} m off the road surface"


def test_uv_lies_on_the_labelled_road_edge(exported):
    """Visible road-border points project onto the label image's road / off-road boundary."""
    hits, total = 0, 0
    for rel, rec in _annotations(exported["out"]):
        label = cv2.imread(str(exported["data"] / "labels" / Path(rel).name.replace(".json", "_label.png")),
                           cv2.IMREAD_UNCHANGED)
        h, w = label.shape
        for ln in rec["lane_lines"]:
            if ln["category"] not in (20, 21):
                continue
            uv = np.asarray(ln["uv"]).T[np.asarray(ln["visibility"]) > 0]
            for u, v in np.round(uv).astype(int):
                if not (2 <= u < w - 2 and 2 <= v < h - 2):
                    continue
                window = label[v - 1 : v + 2, u - 2 : u + 3]
                total += 1
                hits += bool((window == 1).any() and (window != 1).any())
    assert total > 50 and hits / total > 0.9, (hits, total)


# ------------------------------------------------------------------------------ the official evaluator
def test_ground_truth_against_itself_scores_f1_one_and_zero_error(exported, lane_eval, tmp_path):
    out = exported["out"]
    for rel, rec in _annotations(out):
        ext = np.asarray(rec["extrinsic"])
        lines = []
        for ln, pts in zip(rec["lane_lines"], gt_in_ego(rec), strict=True):
            seen = np.asarray(ln["visibility"]) > 0
            lines.append({"xyz": ground_from_ego(pts[seen], ext[:3, 3]).tolist(), "category": ln["category"]})
        path = tmp_path / "pred" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"file_path": rec["file_path"], "lane_lines": lines}), encoding="utf-8")
    stats = _evaluate(lane_eval, out / "annotations", tmp_path / "pred", out / "test_list.txt")
    f1, recall, precision, category = stats[:4]
    assert (f1, recall, precision, category) == (1.0, 1.0, 1.0, 1.0)
    assert max(abs(v) for v in stats[4:8]) < 1e-9, stats[4:8]
    assert stats[11] == stats[12] >= 3 * FRAMES  # every labelled line matched, none left over


def test_lane_baseline_predictions_are_scored(exported, lane_eval):
    out = exported["out"]
    stats = _evaluate(lane_eval, out / "annotations", out / "results", out / "test_list.txt")
    f1, recall, precision = stats[:3]
    print(f"\nlane baseline on {FRAMES} frames: F1 {f1:.3f}, recall {recall:.3f}, precision {precision:.3f}, "
          f"x error close {stats[4]:.3f} m, z error close {stats[6]:.3f} m")
    # at least a marking per frame: on these 160x120 frames the baseline reports 6 lines in 6 frames since
    # issue 19's images (an edge line's sub-pixel ridge beside a bright NIR verge), 2 per frame before
    assert stats[12] >= FRAMES
    assert precision > 0.8  # what it reports lies on a painted line
    assert stats[4] < 0.15 and stats[6] < 0.15  # metres, 3-40 m


def test_export_is_deterministic_and_bad_input_is_one_line(exported, tmp_path, capsys):
    assert roadpred_main(["export-lanes", str(exported["data"]), "--out", str(tmp_path / "again")]) == 0
    tree = lambda d: {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}  # noqa: E731
    assert tree(tmp_path / "again") == tree(exported["out"])
    capsys.readouterr()
    assert roadpred_main(["export-lanes", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such folder" in err and not (tmp_path / "x").exists()
