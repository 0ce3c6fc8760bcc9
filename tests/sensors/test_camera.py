"""Tests for roadpred.records.camera: known values, round trips, the OpenGL pose, calib.json, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from roadpred.errors import ConfigError
from roadpred.records.calib import camera_from_json, camera_to_json
from roadpred.records.camera import (
    CameraModel,
    EgoPose,
    camera_to_ego_rotation,
    ego_to_camera_rotation,
    ego_to_camera_translation,
    ego_to_world_matrix,
    opengl_camera_pose,
    pixel_rays_ego,
    world_to_ego,
)


def _pixel_grid(camera: CameraModel, step_px: int = 7) -> np.ndarray:
    us = np.arange(0.0, camera.width_px - 0.5, step_px, dtype=float)
    vs = np.arange(0.0, camera.height_px - 0.5, step_px, dtype=float)
    uu, vv = np.meshgrid(us, vs)
    return np.column_stack([uu.ravel(), vv.ravel()])


def _tilted_camera() -> CameraModel:
    return CameraModel.from_hfov(
        55.0, 320, 200, mount_x_m=1.2, mount_y_m=0.3, mount_height_m=1.5, pitch_deg=4.0, yaw_deg=-3.0,
        roll_deg=2.0,
    )


# ---------------------------------------------------------------- construction, known values


def test_default_camera_is_640x480_hfov48_centred() -> None:
    camera = CameraModel.from_hfov()
    assert camera.image_size == (640, 480)
    assert camera.fx == pytest.approx(320.0 / math.tan(math.radians(24.0)), rel=1e-12)
    assert camera.fy == camera.fx
    assert (camera.cx, camera.cy) == (319.5, 239.5)
    assert camera.hfov_deg == pytest.approx(48.0, abs=1e-9)
    assert (camera.mount_x_m, camera.mount_y_m, camera.mount_height_m) == (1.6, 0.0, 1.3)
    assert (camera.pitch_deg, camera.yaw_deg, camera.roll_deg) == (1.5, 0.0, 0.0)
    np.testing.assert_array_equal(camera.K, [[camera.fx, 0, 319.5], [0, camera.fy, 239.5], [0, 0, 1]])


def test_rotation_signs_follow_the_stated_conventions() -> None:
    level = CameraModel.from_hfov(pitch_deg=0.0)
    # Columns: camera x (right), y (down), z (forward) in ego axes (x forward, y left, z up).
    np.testing.assert_allclose(camera_to_ego_rotation(level), [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-15)
    theta = math.radians(10.0)
    down = CameraModel.from_hfov(pitch_deg=10.0)
    np.testing.assert_allclose(camera_to_ego_rotation(down)[:, 2], [math.cos(theta), 0, -math.sin(theta)])
    left = CameraModel.from_hfov(pitch_deg=0.0, yaw_deg=90.0)
    np.testing.assert_allclose(camera_to_ego_rotation(left)[:, 2], [0, 1, 0], atol=1e-15)
    rolled = CameraModel.from_hfov(pitch_deg=0.0, roll_deg=10.0)
    np.testing.assert_allclose(camera_to_ego_rotation(rolled)[:, 0], [0, -math.cos(theta), -math.sin(theta)])
    # Against scipy: intrinsic z-y-x Euler angles, then the fixed mounting.
    camera = _tilted_camera()
    mount = Rotation.from_euler("ZYX", [camera.yaw_deg, camera.pitch_deg, camera.roll_deg], degrees=True)
    base = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)
    np.testing.assert_allclose(camera_to_ego_rotation(camera), mount.as_matrix() @ base, atol=1e-15)
    np.testing.assert_allclose(ego_to_camera_rotation(camera), (mount.as_matrix() @ base).T, atol=1e-15)


def test_point_on_the_optical_axis_lands_on_the_principal_point() -> None:
    camera = _tilted_camera()
    origin = np.array([camera.mount_x_m, camera.mount_y_m, camera.mount_height_m])
    axis = camera_to_ego_rotation(camera)[:, 2]
    points = origin + np.array([[2.0], [15.0], [80.0]]) * axis
    pixels, depth, valid = camera.ego_to_pixel(points)
    np.testing.assert_allclose(pixels, [[camera.cx, camera.cy]] * 3, atol=1e-9)
    np.testing.assert_allclose(depth, [2.0, 15.0, 80.0], rtol=1e-12)
    assert valid.all()
    np.testing.assert_allclose(ego_to_camera_translation(camera), -ego_to_camera_rotation(camera) @ origin)


@pytest.mark.parametrize("distance_m", [6.0, 10.0, 42.0, 150.0])
def test_ground_point_straight_ahead_lands_on_the_analytic_row(distance_m: float) -> None:
    camera = CameraModel.from_hfov(pitch_deg=2.5, mount_height_m=1.4)
    point = np.array([[camera.mount_x_m + distance_m, 0.0, 0.0]])
    pixels, depth, valid = camera.ego_to_pixel(point)
    pitch = math.radians(camera.pitch_deg)
    below_axis = math.atan2(camera.mount_height_m, distance_m) - pitch
    assert pixels[0, 0] == pytest.approx(camera.cx, abs=1e-9)
    assert pixels[0, 1] == pytest.approx(camera.cy + camera.fy * math.tan(below_axis), abs=1e-9)
    assert depth[0] == pytest.approx(math.hypot(distance_m, camera.mount_height_m) * math.cos(below_axis))
    assert valid[0]


def test_horizon_row_known_value_and_far_points() -> None:
    camera = CameraModel.from_hfov(pitch_deg=3.0)
    assert camera.horizon_row() == pytest.approx(camera.cy - camera.fy * math.tan(math.radians(3.0)))
    # With roll the horizon is tilted: far points at camera height lie on it, column by column.
    rolled = _tilted_camera()
    azimuths = np.radians(np.linspace(-20.0, 20.0, 9))
    far = 1e7 * np.column_stack([np.cos(azimuths), np.sin(azimuths), np.zeros_like(azimuths)])
    far[:, 2] = rolled.mount_height_m
    pixels, _, _ = rolled.ego_to_pixel(far)
    np.testing.assert_allclose(rolled.horizon_row(pixels[:, 0]), pixels[:, 1], atol=1e-3)


def test_points_behind_or_outside_are_invalid() -> None:
    camera = CameraModel.from_hfov()
    points = np.array([[-5.0, 0.0, 1.0], [camera.mount_x_m - 0.5, 0.0, 1.3], [10.0, 50.0, 0.0], [10.0, 0.0, 0.0]])
    pixels, depth, valid = camera.ego_to_pixel(points)
    np.testing.assert_array_equal(valid, [False, False, False, True])
    assert np.isnan(pixels[:2]).all() and np.isfinite(pixels[2:]).all()
    assert (depth[:2] < 0.0).all() and (depth[2:] > 0.0).all()


def test_image_border_is_half_a_pixel_outside_the_outer_pixel_centres() -> None:
    camera = CameraModel.from_hfov(width_px=64, height_px=48, pitch_deg=0.0, yaw_deg=0.0)
    rays = pixel_rays_ego(camera, np.array([[-0.5, -0.5], [63.49, 47.49], [63.5, 10.0], [10.0, -0.51]]))
    points = np.array([camera.mount_x_m, camera.mount_y_m, camera.mount_height_m]) + 10.0 * rays
    np.testing.assert_array_equal(camera.ego_to_pixel(points).valid, [True, True, False, False])


# ---------------------------------------------------------------- pixel -> ground -> pixel


def test_pixel_to_ground_round_trip_and_horizon() -> None:
    camera = _tilted_camera()
    pixels = _pixel_grid(camera)
    points, valid = camera.pixel_to_ground(pixels)
    below = pixels[:, 1] > camera.horizon_row(pixels[:, 0])
    np.testing.assert_array_equal(valid, below)
    assert np.isnan(points[~valid]).all()
    np.testing.assert_array_equal(points[valid, 2], 0.0)
    assert (points[valid, 0] > camera.mount_x_m).all()
    back, depth, in_image = camera.ego_to_pixel(points[valid])
    np.testing.assert_allclose(back, pixels[valid], atol=1e-6, rtol=0)
    assert in_image.all() and (depth > 0).all()


def test_pixel_to_ground_on_a_raised_plane() -> None:
    camera = CameraModel.from_hfov()
    pixels = np.array([[319.5, 400.0], [100.0, 300.0]])
    points, valid = camera.pixel_to_ground(pixels, ground_z_m=0.4)
    assert valid.all()
    np.testing.assert_array_equal(points[:, 2], 0.4)
    np.testing.assert_allclose(camera.ego_to_pixel(points).pixels, pixels, atol=1e-9)
    # A plane above the camera is met by rays above the horizon only.
    _, valid_up = camera.pixel_to_ground(np.array([[319.5, 10.0], [319.5, 470.0]]), ground_z_m=5.0)
    np.testing.assert_array_equal(valid_up, [True, False])


# ---------------------------------------------------------------- world frame and OpenGL pose


POSE = EgoPose(x_m=250.0, y_m=-40.0, z_m=3.0, heading_rad=2.1, pitch_rad=0.02, roll_rad=-0.01)


def test_world_to_ego_matches_scipy() -> None:
    rng = np.random.default_rng(7)
    points_ego = rng.uniform([-10, -10, -1], [50, 10, 5], size=(20, 3))
    rotation = Rotation.from_euler("ZYX", [POSE.heading_rad, POSE.pitch_rad, POSE.roll_rad])
    points_world = rotation.apply(points_ego) + [POSE.x_m, POSE.y_m, POSE.z_m]
    np.testing.assert_allclose(world_to_ego(points_world, POSE), points_ego, atol=1e-10)
    np.testing.assert_allclose(ego_to_world_matrix(tuple(POSE))[:3, :3], rotation.as_matrix(), atol=1e-15)
    camera = _tilted_camera()
    a, b = camera.world_to_pixel(points_world, POSE), camera.ego_to_pixel(points_ego)
    np.testing.assert_allclose(a.pixels, b.pixels, atol=1e-8)
    np.testing.assert_array_equal(a.valid, b.valid)


def _opengl_project(pose: np.ndarray, intrinsics: dict, width: int, height: int, points_world: np.ndarray):
    """An independent OpenGL pipeline: view, projection (pyrender's IntrinsicsCamera), viewport."""
    fx, fy, cx, cy = (intrinsics[k] for k in ("fx", "fy", "cx", "cy"))
    near, far = intrinsics["znear"], intrinsics["zfar"]
    projection = np.array([
        [2 * fx / width, 0, 1 - 2 * cx / width, 0],
        [0, 2 * fy / height, 2 * cy / height - 1, 0],
        [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
        [0, 0, -1, 0],
    ])
    eye = np.linalg.inv(pose) @ np.column_stack([points_world, np.ones(len(points_world))]).T
    clip = projection @ eye
    ndc = clip[:3] / clip[3]
    window_x = (ndc[0] + 1) / 2 * width  # pixel i spans [i, i + 1]: its centre is at i + 0.5
    window_y = (ndc[1] + 1) / 2 * height  # from the bottom
    pixels_cv = np.column_stack([window_x - 0.5, (height - window_y) - 0.5])
    return pixels_cv, -eye[2]


def test_opengl_pose_agrees_with_the_opencv_projection() -> None:
    camera = _tilted_camera()
    rng = np.random.default_rng(11)
    points_ego = np.column_stack(
        [rng.uniform(3, 80, 50), rng.uniform(-15, 15, 50), rng.uniform(-1, 4, 50)]
    )
    points_world = (ego_to_world_matrix(POSE) @ np.column_stack([points_ego, np.ones(50)]).T).T[:, :3]
    expected = camera.world_to_pixel(points_world, POSE)
    pixels_gl, depth_gl = _opengl_project(
        opengl_camera_pose(camera, POSE), camera.pyrender_intrinsics(0.1, 500.0), *camera.image_size,
        points_world,
    )
    np.testing.assert_allclose(pixels_gl, expected.pixels, atol=1e-8)
    np.testing.assert_allclose(depth_gl, expected.depth_m, atol=1e-9)
    # The OpenGL camera looks down its -z along the optical axis, with y up.
    pose = camera.opengl_pose(POSE)
    cv_axes = ego_to_world_matrix(POSE)[:3, :3] @ camera_to_ego_rotation(camera)
    np.testing.assert_allclose(pose[:3, :3], cv_axes * [1, -1, -1], atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(pose[:3, :3]), 1.0)


# ---------------------------------------------------------------- calib.json


def test_json_round_trip_is_exact_and_states_conventions() -> None:
    camera = _tilted_camera()
    text = camera_to_json(camera)
    assert camera_from_json(text) == camera
    assert camera_to_json(camera_from_json(text)) == text
    data = json.loads(text)
    assert set(data) == {"format", "version", "conventions", "image_size", "intrinsics", "extrinsics"}
    assert "pitch > 0 looks down" in data["conventions"]["angles"]
    np.testing.assert_allclose(data["intrinsics"]["K"], camera.K)


def _edit(path: str, value: object, delete: bool = False) -> str:
    data = json.loads(camera_to_json(_tilted_camera()))
    *parents, last = path.split(".")
    node = data
    for key in parents:
        node = node[key]
    if delete:
        del node[last]
    else:
        node[last] = value
    return json.dumps(data)


@pytest.mark.parametrize(
    ("path", "value", "delete", "match"),
    [
        ("extra", 1, False, "unknown key 'extra'"),
        ("intrinsics.skew", 0.0, False, "unknown key 'intrinsics.skew'"),
        ("extrinsics.pitch_deg", None, True, "missing key 'extrinsics.pitch_deg'"),
        ("format", "other", False, "'format' must be"),
        ("version", 2, False, "'version' must be 1"),
        ("conventions.angles", "radians", False, "conventions.angles"),
        ("image_size.width_px", 640.0, False, "width_px must be a positive integer"),
        ("intrinsics.fx", -1.0, False, "fx must be a focal length > 0"),
        ("extrinsics.mount_height_m", 0.0, False, "mount_height_m must be > 0"),
        ("intrinsics.K", [[1, 0, 0], [0, 1, 0], [0, 0, 1]], False, "'intrinsics.K' disagrees"),
        ("extrinsics.t_ego_to_camera_m", [0, 0], False, "'extrinsics.t_ego_to_camera_m' disagrees"),
    ],
)
def test_bad_calib_json_raises_naming_the_key(path: str, value: object, delete: bool, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        camera_from_json(_edit(path, value, delete), source="seq/calib.json")
    assert str(info.value).startswith("seq/calib.json: ")


def test_calib_json_without_derived_matrices_and_not_json() -> None:
    data = json.loads(camera_to_json(_tilted_camera()))
    del data["intrinsics"]["K"], data["extrinsics"]["R_ego_to_camera"], data["extrinsics"]["t_ego_to_camera_m"]
    assert camera_from_json(json.dumps(data)) == _tilted_camera()
    with pytest.raises(ValueError, match="not valid JSON"):
        camera_from_json("{")
    with pytest.raises(ValueError, match="must hold a JSON object"):
        camera_from_json("[]")


# ---------------------------------------------------------------- bad values


GOOD = {"width_px": 640, "height_px": 480, "fx": 700.0, "fy": 700.0, "cx": 319.5, "cy": 239.5}


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("width_px", 0, "width_px must be a positive integer"),
        ("width_px", -640, "width_px must be a positive integer"),
        ("height_px", 0, "height_px must be a positive integer"),
        ("height_px", 480.0, "height_px must be a positive integer"),
        ("width_px", True, "width_px must be a positive integer"),
        ("fx", 0.0, "fx must be a focal length > 0"),
        ("fy", -5.0, "fy must be a focal length > 0"),
        ("fx", math.nan, "fx must be a finite number"),
        ("cx", math.inf, "cx must be a finite number"),
        ("cy", "centre", "cy must be a finite number"),
        ("mount_height_m", 0.0, "mount_height_m must be > 0"),
        ("mount_height_m", -1.3, "mount_height_m must be > 0"),
        ("mount_x_m", math.nan, "mount_x_m must be a finite number"),
        ("mount_y_m", -math.inf, "mount_y_m must be a finite number"),
        ("pitch_deg", 90.0, r"pitch_deg must be within \(-90, 90\)"),
        ("pitch_deg", math.nan, "pitch_deg must be a finite number"),
        ("yaw_deg", 181.0, r"yaw_deg must be within \[-180, 180\]"),
        ("roll_deg", -90.0, r"roll_deg must be within \(-90, 90\)"),
    ],
)
def test_bad_camera_values_raise(name: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CameraModel(**{**GOOD, name: value})


@pytest.mark.parametrize("hfov_deg", [0.0, -10.0, 180.0, 200.0, math.nan, math.inf])
def test_bad_fov_raises(hfov_deg: float) -> None:
    with pytest.raises(ValueError, match="hfov_deg must be"):
        CameraModel.from_hfov(hfov_deg)


@pytest.mark.parametrize(("width_px", "height_px"), [(0, 480), (640, 0), (-1, 480), (640, -480)])
def test_bad_resolution_from_fov_raises(width_px: int, height_px: int) -> None:
    with pytest.raises(ValueError, match="_px must be a positive integer"):
        CameraModel.from_hfov(48.0, width_px, height_px)


def test_bad_arrays_and_poses_raise() -> None:
    camera = CameraModel.from_hfov()
    with pytest.raises(ValueError, match=r"points_ego must have shape \(N, 3\)"):
        camera.ego_to_pixel(np.zeros(3))
    with pytest.raises(ValueError, match=r"pixels must have shape \(N, 2\)"):
        camera.pixel_to_ground(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="ego_pose must be"):
        camera.world_to_pixel(np.zeros((1, 3)), (1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="ego_pose.heading_rad must be a finite number"):
        camera.world_to_pixel(np.zeros((1, 3)), (1.0, 2.0, 3.0, math.nan))
    with pytest.raises(ValueError, match="ground_z_m must be a finite number"):
        camera.pixel_to_ground(np.zeros((1, 2)), ground_z_m=math.inf)
    with pytest.raises(ValueError, match="need 0 < znear_m < zfar_m"):
        camera.pyrender_intrinsics(znear_m=10.0, zfar_m=1.0)
    with pytest.raises(ValueError, match="need 0 < znear_m < zfar_m"):
        camera.pyrender_intrinsics(znear_m=0.0)


def test_camera_is_frozen() -> None:
    camera = CameraModel.from_hfov()
    with pytest.raises(AttributeError):
        camera.fx = 1.0  # type: ignore[misc]


# ---------------------------------------------------------------- properties over random cameras


cameras = st.builds(
    CameraModel.from_hfov,
    hfov_deg=st.floats(10.0, 140.0),
    width_px=st.integers(8, 2000),
    height_px=st.integers(8, 1500),
    mount_x_m=st.floats(-2.0, 4.0),
    mount_y_m=st.floats(-1.5, 1.5),
    mount_height_m=st.floats(0.2, 5.0),
    pitch_deg=st.floats(-20.0, 40.0),
    yaw_deg=st.floats(-45.0, 45.0),
    roll_deg=st.floats(-20.0, 20.0),
)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(camera=cameras)
def test_property_ground_round_trip_and_json(camera: CameraModel) -> None:
    pixels = _pixel_grid(camera, step_px=max(1, camera.width_px // 12))
    points, valid = camera.pixel_to_ground(pixels)
    near = valid & (np.abs(np.nan_to_num(points)).max(axis=1) < 1e5)
    back = camera.ego_to_pixel(points[near])
    np.testing.assert_allclose(back.pixels, pixels[near], atol=1e-6, rtol=0)
    assert (back.depth_m > 0).all()
    assert camera_from_json(camera_to_json(camera)) == camera


@settings(max_examples=60, deadline=None, derandomize=True)
@given(camera=cameras, seed=st.integers(0, 2**32 - 1))
def test_property_projection_lies_on_the_pixel_ray(camera: CameraModel, seed: int) -> None:
    rng = np.random.default_rng(seed)
    points = rng.uniform([-20, -30, -3], [120, 30, 8], size=(40, 3))
    pixels, depth, _ = camera.ego_to_pixel(points)
    front = depth > 1e-3
    rays = pixel_rays_ego(camera, pixels[front])  # unit camera depth
    origin = np.array([camera.mount_x_m, camera.mount_y_m, camera.mount_height_m])
    np.testing.assert_allclose(origin + depth[front, None] * rays, points[front], atol=1e-7)
