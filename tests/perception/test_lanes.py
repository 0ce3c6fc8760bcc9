"""The lane-marking baseline: synthetic images with known markings, bad input, and generated scenes.

The scene tests generate short 640x480 data sets with the roadpred CLI (real marking widths need the
full resolution): scene A (good paint), an unmarked copy of A, and the first frames of D (snow) and
E (worn paint), whose failure rates are printed (run with ``-s``) and only checked for sanity.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from roadpred.cli import main as roadpred_main
from roadpred.fusion.lane_fusion import fuse_optical_map
from roadpred.perception.lane_bev import bev_grid, check_image
from roadpred.perception.lane_config import LaneConfig
from roadpred.perception.lane_fit import correct_tilt, ransac_lines
from roadpred.perception.lanes import LaneMarkingDetector, LaneResult
from roadpred.perception.optical_map import X_GRID_M, OpticalMap
from roadpred.records.calib import camera_from_json
from roadpred.records.camera import (
    CameraModel,
    camera_position_ego,
    camera_to_ego_rotation,
    pixel_rays_ego,
)
from roadpred.records.streams import RoadMeta

SCENES = Path(__file__).resolve().parents[2] / "scenes"
CAMERA = CameraModel.from_hfov(48.0, 640, 480)
MARK_HALF_WIDTH_M = 0.06  # 0.12 m paint


# ------------------------------------------------------------------------------------ synthetic
def draw_markings(camera: CameraModel, lines, *, tilt_rad: float = 0.0, seed: int = 0,
                  road: float = 60.0, paint: float = 190.0) -> np.ndarray:
    """A (H, W) uint8 NIR-like image of a road with painted lines ``y = f(x)`` [m] (ego frame).

    Each pixel ray meets the ground plane ``z = tilt (x - mount_x)``; pixels whose ground point lies
    within 0.06 m of a line get ``paint``, the rest of the ground ``road``, the sky 10; plus Gaussian
    noise (sigma 3 grey levels, seeded).
    """
    h, w = camera.height_px, camera.width_px
    # 2x2 supersampling so thin far markings are anti-aliased like a renderer's.
    ss = 2
    uu, vv = np.meshgrid((np.arange(w * ss) + 0.5) / ss - 0.5, (np.arange(h * ss) + 0.5) / ss - 0.5)
    rays = pixel_rays_ego(camera, np.column_stack([uu.ravel(), vv.ravel()]))
    origin = camera_position_ego(camera)
    # origin + s ray on z = tilt (x - mx):  h + s rz = tilt (s rx)  ->  s = -h / (rz - tilt rx)
    denom = rays[:, 2] - tilt_rad * rays[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -origin[2] / denom
    ground = s > 0
    x = origin[0] + s * rays[:, 0]
    y = origin[1] + s * rays[:, 1]
    value = np.where(ground, road, 10.0)
    for f in lines:
        on = ground & (np.abs(y - f(x)) <= MARK_HALF_WIDTH_M)
        value = np.where(on, paint, value)
    image = value.reshape(h * ss, w * ss).reshape(h, ss, w, ss).mean(axis=(1, 3))
    image += np.random.default_rng(seed).normal(0.0, 3.0, image.shape)
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def run(detector: LaneMarkingDetector, image: np.ndarray, frames: int = 3) -> LaneResult:
    result = None
    for _ in range(frames):
        result = detector.step(image)
    return result


def test_two_straight_lines_give_their_offsets():
    meta = RoadMeta(2, 3.3)
    image = draw_markings(CAMERA, [lambda x: np.full_like(x, -1.6), lambda x: np.full_like(x, 1.7)])
    detector = LaneMarkingDetector(CAMERA, meta)
    first = detector.step(image)
    assert not first.failed and first.diagnostics.mode == "acquire"
    result = run(detector, image)
    assert not result.failed and result.diagnostics.mode == "track"
    om = result.optical_map
    near = X_GRID_M <= 30.0
    right, left = om.lane_borders_m[0], om.lane_borders_m[1]
    assert np.all(np.abs(right[near] + 1.6) < 0.03)
    assert np.all(np.abs(left[near] - 1.7) < 0.03)
    assert abs(result.diagnostics.width_m - 3.3) < 0.03
    assert abs(result.diagnostics.tilt_rad) < 0.001
    assert np.all(np.abs(om.centre.y_m[near] - 0.05) < 0.03)
    # Road borders: the right one is the ego lane's right marking + shoulder, the left one a lane further.
    cfg = detector.config
    assert np.allclose(om.right.y_m[near], -1.6 - cfg.shoulder_m, atol=0.03)
    assert np.allclose(om.left.y_m[near], 1.7 + 3.3 + cfg.shoulder_m, atol=0.05)


def test_curve_and_tilted_ground():
    """A left curve (R = 300 m) on ground tilted by 8 mrad: markings and tilt recovered."""
    radius, tilt = 300.0, 0.008
    meta = RoadMeta(2, 3.5)
    lines = [lambda x: -1.7 + x**2 / (2 * (radius + 1.7)), lambda x: 1.8 + x**2 / (2 * (radius - 1.8))]
    image = draw_markings(CAMERA, lines, tilt_rad=tilt, seed=1)
    result = run(LaneMarkingDetector(CAMERA, meta), image, frames=4)
    assert not result.failed
    assert abs(result.diagnostics.tilt_rad - tilt) < 0.002
    om = result.optical_map
    sel = (X_GRID_M >= 3.0) & (X_GRID_M <= 30.0)
    assert np.all(np.abs(om.lane_borders_m[0][sel] - lines[0](X_GRID_M[sel])) < 0.06)
    assert np.all(np.abs(om.lane_borders_m[1][sel] - lines[1](X_GRID_M[sel])) < 0.06)


def test_no_markings_fails_and_optical_map_is_none():
    image = draw_markings(CAMERA, [], seed=2)
    detector = LaneMarkingDetector(CAMERA, RoadMeta(2, 3.5))
    for _ in range(3):
        result = detector.step(image)
        assert result.failed and result.optical_map is None and result.diagnostics.reason


def test_one_marking_only_fails():
    image = draw_markings(CAMERA, [lambda x: np.full_like(x, -1.7)], seed=3)
    result = run(LaneMarkingDetector(CAMERA, RoadMeta(2, 3.5)), image)
    assert result.failed


def test_implausible_lane_width_fails():
    """Two lines 6 m apart are not the ego lane of a 3.25 m-lane road."""
    image = draw_markings(CAMERA, [lambda x: np.full_like(x, -3.0), lambda x: np.full_like(x, 3.0)], seed=4)
    result = run(LaneMarkingDetector(CAMERA, RoadMeta(2, 3.25)), image)
    assert result.failed


def test_optical_map_record_feeds_the_fusion():
    meta = RoadMeta(2, 3.3)
    image = draw_markings(CAMERA, [lambda x: np.full_like(x, -1.6), lambda x: np.full_like(x, 1.7)])
    om = run(LaneMarkingDetector(CAMERA, meta), image).optical_map
    assert isinstance(om, OpticalMap)
    m = len(X_GRID_M)
    assert om.lane_borders_m.shape == (meta.lane_count + 1, m)
    for track in (om.left, om.right, om.centre):
        assert track.y_m.shape == track.valid.shape == track.var_m2.shape == (m,)
        assert track.valid[0] and np.all(track.var_m2[track.valid] > 0)
        assert not track.valid[-1]  # nothing is measured at 100 m
    digital = {name: (np.full(m, offset), np.ones(m, bool)) for name, offset in
               (("left", 3.3), ("right", -3.3), ("centre", -1.65))}
    fused = fuse_optical_map(om, digital, 0.5)
    assert abs(fused.centre.y_m[0] - om.centre.y_m[0]) < 0.05
    # beyond the markings' reach: the (straight) map anchored to the optical map, not the map as it is
    assert fused.centre.anchored[-1] and abs(fused.centre.y_m[-1] - om.centre.y_m[0]) < 0.1
    plain = fuse_optical_map(om, digital, 0.5, anchor=False)
    assert np.isclose(plain.centre.y_m[-1], -1.65)


def test_deterministic_with_the_same_seed():
    image = draw_markings(CAMERA, [lambda x: np.full_like(x, -1.6), lambda x: np.full_like(x, 1.7)], seed=5)
    a = LaneMarkingDetector(CAMERA, RoadMeta(2, 3.3), rng=7).step(image)
    b = LaneMarkingDetector(CAMERA, RoadMeta(2, 3.3), rng=np.random.default_rng(7)).step(image)
    assert np.array_equal(a.optical_map.centre.y_m, b.optical_map.centre.y_m, equal_nan=True)


# ------------------------------------------------------------------------------- pure functions
def test_correct_tilt_known_value():
    cam = CAMERA
    # A point on the plane z = b (x - mx) seen on flat ground: scale about the camera foot point.
    b, x_true, y_true = 0.01, 31.6, 2.0
    z = b * (x_true - cam.mount_x_m)
    s = cam.mount_height_m / (cam.mount_height_m - z)  # flat hit = foot + s (true - foot)
    flat = np.array([[cam.mount_x_m + s * (x_true - cam.mount_x_m), s * y_true]])
    assert np.allclose(correct_tilt(flat, b, cam), [[x_true, y_true]], atol=1e-9)
    assert np.allclose(correct_tilt(flat, 0.0, cam), flat)


def test_ransac_finds_two_lines_among_clutter():
    rng = np.random.default_rng(0)
    x = np.linspace(6.0, 50.0, 80)
    pts = np.vstack([np.column_stack([x, -1.6 + 0.002 * x**2]), np.column_stack([x, 1.7 + 0.002 * x**2]),
                     np.column_stack([rng.uniform(6, 50, 60), rng.uniform(-7, 7, 60)])])
    rows = np.concatenate([np.arange(80), np.arange(80), rng.integers(0, 80, 60)])
    lines = ransac_lines(pts, rows, np.full(80, 44.0 / 79), LaneConfig(), np.random.default_rng(1))
    offsets = sorted(round(float(line.coef[0]), 1) for line in lines[:2])
    assert offsets == [-1.6, 1.7]


def test_bev_grid_rows_cover_the_range_and_grow():
    cfg = LaneConfig()
    grid = bev_grid(CAMERA, cfg)
    assert grid.x_m[0] == cfg.x_min_m and grid.x_m[-1] <= cfg.x_max_m
    assert np.all(np.diff(grid.x_m) >= cfg.row_min_m - 1e-9)
    assert np.diff(grid.x_m)[-1] > 1.0  # one image row covers metres of road far ahead
    assert grid.map_u.shape == grid.map_v.shape == grid.filter_ok.shape == (len(grid.x_m), len(grid.y_m))


# ------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("image", [
    np.zeros((480, 640, 3), np.uint8),
    np.zeros((240, 320), np.uint8),
    np.zeros((480, 640), np.float32),
    np.zeros((480, 640), np.uint16),
    [[0] * 640] * 480,
])
def test_bad_image_raises(image):
    detector = LaneMarkingDetector(CAMERA, RoadMeta(2, 3.5))
    with pytest.raises(ValueError, match="image"):
        detector.step(image)
    with pytest.raises(ValueError):
        check_image(image, CAMERA)


def test_bad_config_and_arguments_raise():
    with pytest.raises(ValueError, match="cell_m"):
        LaneConfig(cell_m=0.0)
    with pytest.raises(ValueError, match="x_min_m < x_max_m"):
        LaneConfig(x_min_m=50.0, x_max_m=40.0)
    with pytest.raises(ValueError, match="min_ratio"):
        LaneConfig(min_ratio=0.5)
    with pytest.raises(ValueError, match="ego_lane_from_right"):
        LaneMarkingDetector(CAMERA, RoadMeta(1, 3.5), LaneConfig(ego_lane_from_right=1))
    with pytest.raises(ValueError, match="meta"):
        LaneMarkingDetector(CAMERA, {"lane_count": 2})


def test_black_image_fails_quietly():
    result = LaneMarkingDetector(CAMERA, RoadMeta(2, 3.5)).step(np.zeros((480, 640), np.uint8))
    assert result.failed and result.optical_map is None


# ------------------------------------------------------------------------------ generated scenes
def _generate(scene: Path, frames: int, out: Path) -> Path:
    rc = roadpred_main(["generate", "--scene", str(scene), "--frames", str(frames), "--out", str(out)])
    assert rc == 0, f"roadpred generate failed for {scene}"
    return out


@pytest.fixture(scope="module")
def scene_data(tmp_path_factory) -> dict[str, Path]:
    """Short data sets: A (40 frames), an unmarked copy of A (30), D and E (15 each)."""
    base = tmp_path_factory.mktemp("lanes")
    unmarked = base / "unmarked.toml"
    text = (SCENES / "A_regular.toml").read_text(encoding="utf-8")
    text = text.replace('name = "A_regular"', 'name = "A_unmarked"').replace("seed = 1001", "seed = 1077")
    text = text.replace('quality = "good"', 'quality = "none"').replace("length_m = 1000.0", "length_m = 400.0")
    assert 'quality = "none"' in text
    unmarked.write_text(text, encoding="utf-8")
    return {
        "A": _generate(SCENES / "A_regular.toml", 40, base / "A"),
        "unmarked": _generate(unmarked, 30, base / "unmarked"),
        "D": _generate(SCENES / "D_snow.toml", 15, base / "D"),
        "E": _generate(SCENES / "E_bad_markings.toml", 15, base / "E"),
    }


def _true_ego_markings(camera: CameraModel, lanes: dict, x_m: np.ndarray):
    """True right and left marking of the ego lane (M,) [m] at ``x_m`` from an OpenLane-style record."""
    rot, origin = camera_to_ego_rotation(camera), camera_position_ego(camera)
    right = left = None
    for line in lanes["lane_lines"]:
        if line["name"] not in ("right_edge", "centre", "left_edge"):
            continue
        ego = np.asarray(line["xyz"], dtype=float).T @ rot.T + origin
        y = np.interp(x_m, ego[:, 0], ego[:, 1], left=np.nan, right=np.nan)
        if ego[0, 1] < 0 and (right is None or ego[0, 1] > right[0]):
            right = (ego[0, 1], y)
        if ego[0, 1] > 0 and (left is None or ego[0, 1] < left[0]):
            left = (ego[0, 1], y)
    return right[1], left[1]


def _run_scene(root: Path):
    """(fail rate, per-frame errors (K, 3) [m]: right, left marking at 3-30 m, centre at 0-30 m)."""
    camera = camera_from_json((root / "calib.json").read_text(encoding="utf-8"))
    seq = json.loads((root / "map.json").read_text(encoding="utf-8"))["sequences"][0]
    detector = LaneMarkingDetector(camera, RoadMeta(seq["lane_count"], seq["lane_width_m"]))
    near_m = (X_GRID_M >= 3.0) & (X_GRID_M <= 30.0)
    near_c = X_GRID_M <= 30.0
    fails, errors = 0, []
    records = [json.loads(line) for line in (root / "frames.jsonl").read_text(encoding="utf-8").splitlines()]
    for record in records:
        image = cv2.imread(str(root / record["files"]["nir"]), cv2.IMREAD_GRAYSCALE)
        result = detector.step(image)
        if result.failed:
            assert result.optical_map is None and result.diagnostics.reason
            fails += 1
            continue
        om = result.optical_map
        lanes = json.loads((root / record["files"]["lanes"]).read_text(encoding="utf-8"))
        tr, tl = _true_ego_markings(camera, lanes, X_GRID_M)
        truth_centre = np.asarray(record["truth"]["road_course"]["ego_lane_centre"], dtype=float)
        errors.append([np.nanmean(np.abs(om.lane_borders_m[0] - tr)[near_m]),
                       np.nanmean(np.abs(om.lane_borders_m[1] - tl)[near_m]),
                       np.nanmean(np.abs(om.centre.y_m - truth_centre)[near_c])])
    return fails / len(records), np.asarray(errors).reshape(-1, 3)


def test_scene_a_few_failures_and_markings_within_10_cm(scene_data):
    fail_rate, errors = _run_scene(scene_data["A"])
    print(f"\nscene A: {len(errors)} successful frames, fail rate {100 * fail_rate:.1f} %, "
          f"marking error mean {errors[:, :2].mean():.3f} m, max {errors[:, :2].max():.3f} m, "
          f"centre error mean {errors[:, 2].mean():.3f} m")
    assert fail_rate <= 0.15
    assert np.all(errors[:, :2] <= 0.10), "a fitted ego-lane marking is off by more than 0.1 m at 3-30 m"
    assert np.all(errors[:, 2] <= 0.10)


def test_unmarked_road_fails(scene_data):
    fail_rate, _ = _run_scene(scene_data["unmarked"])
    print(f"\nunmarked road: fail rate {100 * fail_rate:.1f} %")
    assert fail_rate >= 0.95


@pytest.mark.parametrize("name", ["D", "E"])
def test_snow_and_worn_markings_report(scene_data, name):
    fail_rate, errors = _run_scene(scene_data[name])
    mean = f"{errors[:, :2].mean():.3f} m" if len(errors) else "-"
    print(f"\nscene {name}: fail rate {100 * fail_rate:.1f} %, marking error of successes {mean}")
    assert 0.0 <= fail_rate <= 1.0
    assert np.all(np.isfinite(errors))
