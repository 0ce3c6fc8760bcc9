"""Tests for roadpred.sensors.nir.backend: a headless render with spot-light shadows, renderers sharing the EGL
display, backend choice, errors.

Rendering runs in a fresh subprocess: PyOpenGL fixes its platform when first imported, so the test must
not depend on what other tests in this process have imported.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import binary_dilation
from scipy.spatial import ConvexHull

from roadpred.errors import RoadpredError
from roadpred.records.camera import CameraModel, EgoPose
from roadpred.sensors.nir import backend

REPO = Path(__file__).resolve().parents[2]

# Shared by the child script and the checks below.
CAMERA = CameraModel.from_hfov(60.0, 160, 120, pitch_deg=5.0)
POSE = EgoPose(100.0, -50.0, 2.0, 0.7, 0.01, -0.02)  # the scene is built in the world frame
BOX_CENTRE = (8.0, 0.0, 0.5)  # ego frame, 1 m cube standing on the ground
LIGHT = (4.0, 3.0, 4.0)  # spot light, ego frame, aimed at (9, 0, 0)

CHILD = textwrap.dedent(
    """
    import sys
    import numpy as np
    from roadpred.errors import RoadpredError
    from roadpred.sensors.nir import backend

    imported_early = sorted(m for m in ("pyrender", "OpenGL") if m in sys.modules)
    backend.use_backend("egl")
    import pyrender
    import trimesh
    from roadpred.records.camera import CameraModel, EgoPose, ego_to_world_matrix

    camera = CameraModel(**{camera!r})
    world_from_ego = ego_to_world_matrix(EgoPose(*{pose!r}))

    def placed(position, rotation=np.eye(3)):
        local = np.eye(4)
        local[:3, :3] = rotation
        local[:3, 3] = position
        return world_from_ego @ local

    grey = pyrender.MetallicRoughnessMaterial(
        baseColorFactor=[0.8, 0.8, 0.8, 1.0], metallicFactor=0.0, roughnessFactor=1.0
    )
    scene = pyrender.Scene(ambient_light=[0.0, 0.0, 0.0], bg_color=[0.0, 0.0, 0.0, 1.0])
    ground = trimesh.Trimesh(
        vertices=[[-20, -20, 0], [60, -20, 0], [60, 20, 0], [-20, 20, 0]], faces=[[0, 1, 2], [0, 2, 3]]
    )
    scene.add(pyrender.Mesh.from_trimesh(ground, material=grey, smooth=False), pose=world_from_ego)
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    box_node = scene.add(pyrender.Mesh.from_trimesh(box, material=grey, smooth=False), pose=placed({box!r}))
    light = np.array({light!r})
    back = light - np.array([9.0, 0.0, 0.0])  # the spot shines down its -z axis
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    spot = pyrender.SpotLight(color=[1.0, 1.0, 1.0], intensity=1500.0, innerConeAngle=0.35, outerConeAngle=0.5)
    scene.add(spot, pose=placed(light, np.column_stack([right, np.cross(back, right), back])))
    scene.add(pyrender.IntrinsicsCamera(**camera.pyrender_intrinsics(0.1, 200.0)), pose=camera.opengl_pose(
        EgoPose(*{pose!r})))
    bounds = np.asarray(scene.bounds)

    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px)
    shadowed, depth = renderer.render(scene, flags=pyrender.RenderFlags.SHADOWS_SPOT)
    unshadowed, _ = renderer.render(scene)
    seg, _ = renderer.render(scene, flags=pyrender.RenderFlags.SEG, seg_node_map={{box_node: (255, 0, 0)}})
    renderer.delete()

    try:
        backend.use_backend("osmesa")
        conflict = ""
    except RoadpredError as exc:
        conflict = str(exc)
    np.savez(
        sys.argv[1], shadowed=shadowed, unshadowed=unshadowed, depth=depth, seg=seg, bounds=bounds,
        imported_early=np.array(imported_early, dtype=str), conflict=np.array(conflict),
    )
    """
).format(
    camera={f: getattr(CAMERA, f) for f in CAMERA.__dataclass_fields__},
    pose=tuple(POSE), box=BOX_CENTRE, light=LIGHT,
)

FAKE_MISSING_EGL = textwrap.dedent(
    """
    import ctypes
    real_init = ctypes.CDLL.__init__

    def no_egl(self, name, *args, **kwargs):
        if name is not None and "EGL" in str(name):
            raise OSError(f"{name}: cannot open shared object file: No such file or directory")
        real_init(self, name, *args, **kwargs)

    ctypes.CDLL.__init__ = no_egl
    from roadpred.errors import RoadpredError
    from roadpred.sensors.nir import backend
    try:
        backend.make_offscreen_renderer(32, 32)
    except RoadpredError as exc:
        print("ROADPRED_ERROR " + str(exc))
    """
)


SHARED_DISPLAY = textwrap.dedent(
    """
    import json
    import numpy as np
    from roadpred.sensors.nir import backend
    backend.use_backend("egl")
    import pyrender
    import trimesh

    def scene():
        s = pyrender.Scene(ambient_light=[1.0, 1.0, 1.0], bg_color=[0.0, 0.0, 0.0, 1.0])
        s.add(pyrender.Mesh.from_trimesh(trimesh.creation.box(extents=[1.0, 1.0, 1.0])))
        s.add(pyrender.PerspectiveCamera(yfov=1.0), pose=np.array(
            [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 3.0], [0, 0, 0, 1]], float))
        return s

    out = {"users": []}
    counts = getattr(backend, "egl_display_users", dict)
    users = lambda: out["users"].append(sum(counts().values()))
    a, b = backend.make_offscreen_renderer(32, 24), backend.make_offscreen_renderer(32, 24)
    sa, sb = scene(), scene()
    first = b.render(sb)[0]
    a.render(sa)
    users()
    a.delete()
    users()
    again = b.render(sb)[0]  # the other renderer still works
    out["b_same"] = bool(np.array_equal(first, again)) and int(first.max()) > 0
    a.delete()  # a second delete is a no-op
    b.delete()
    users()
    c = backend.make_offscreen_renderer(32, 24)  # a fresh one after all were closed
    out["c_same"] = bool(np.array_equal(c.render(scene())[0], first))
    users()
    c.delete()
    users()
    print("RESULT " + json.dumps(out))
    """
)


def _run_child(source: str, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return subprocess.run(
        [sys.executable, "-c", source, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=120,
    )


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    out = tmp_path_factory.mktemp("gl") / "render.npz"
    result = _run_child(CHILD, str(out))
    assert result.returncode == 0, result.stderr[-3000:]
    with np.load(out) as data:
        return {key: data[key] for key in data.files}


def _patch_mean(image: np.ndarray, point_ego: tuple[float, float, float], half_px: int = 1) -> float:
    (u, v), = np.rint(CAMERA.ego_to_pixel(np.array([point_ego])).pixels).astype(int)
    return float(image[v - half_px: v + half_px + 1, u - half_px: u + half_px + 1].astype(float).mean())


def test_render_with_spot_shadows_is_lit_and_shadowed(rendered: dict[str, np.ndarray]) -> None:
    shadowed, unshadowed = rendered["shadowed"].mean(axis=2), rendered["unshadowed"].mean(axis=2)
    assert shadowed.shape == (CAMERA.height_px, CAMERA.width_px)
    box_face = _patch_mean(shadowed, (7.5, 0.0, 0.5))  # the face looking at the camera (and the light)
    unlit = _patch_mean(shadowed, (12.0, 4.0, 0.0))  # ground outside the spot's cone
    lit_ground = _patch_mean(shadowed, (9.33, 1.0, 0.0))
    # The shadow of the box top's centre: light -> (8, 0, 1) -> ground.
    in_shadow = _patch_mean(shadowed, (9.33, -1.0, 0.0))
    assert box_face > unlit + 40.0
    assert lit_ground > in_shadow + 40.0
    assert _patch_mean(unshadowed, (9.33, -1.0, 0.0)) > in_shadow + 40.0  # the flag made the shadow


def test_render_geometry_matches_the_camera_model(rendered: dict[str, np.ndarray]) -> None:
    # The box silhouette is the convex hull of its projected corners: every pixel centre more than
    # 0.3 px inside it is box, every one more than 0.3 px outside is not (a half-pixel slip fails).
    mask = rendered["seg"][..., 0] > 127
    vv, uu = np.mgrid[0: CAMERA.height_px, 0: CAMERA.width_px]
    pixels = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    corners = np.array(list(itertools.product([7.5, 8.5], [-0.5, 0.5], [0.0, 1.0])))
    hull = ConvexHull(CAMERA.ego_to_pixel(corners).pixels)
    outside_px = (pixels @ hull.equations[:, :2].T + hull.equations[:, 2]).max(axis=1).reshape(mask.shape)
    assert mask[outside_px < -0.3].all() and not mask[outside_px > 0.3].any()
    assert mask.sum() > 200
    # Ground depth equals the model's depth somewhere inside each pixel's footprint (MSAA depth
    # resolves may sample off the pixel centre, so the bounds are the pixel's upper and lower edges).
    depth = rendered["depth"]

    def ground_depth(offset_v: float) -> np.ndarray:
        points, valid = CAMERA.pixel_to_ground(pixels + [0.0, offset_v])
        values = np.zeros(len(pixels))
        values[valid] = CAMERA.ego_to_pixel(points[valid]).depth_m
        return values.reshape(depth.shape)

    upper, centre, lower = ground_depth(-0.5), ground_depth(0.0), ground_depth(0.5)
    near_box = binary_dilation(mask, iterations=2)
    use = (lower > 0) & (upper > 0) & (upper < 40.0) & ~near_box & (depth > 0)
    assert use.sum() > 3000
    assert (depth[use] <= upper[use] * (1 + 1e-4)).all() and (depth[use] >= lower[use] * (1 - 1e-4)).all()
    assert np.median(np.abs(depth[use] / centre[use] - 1.0)) < 0.02
    # Nothing above the horizon but sky (the box is lower than the camera).
    horizon = CAMERA.horizon_row(np.arange(CAMERA.width_px, dtype=float))
    assert (depth[vv < horizon[None, :] - 1.0] == 0.0).all()


def test_scene_bounds_work_under_numpy_2(rendered: dict[str, np.ndarray]) -> None:
    bounds = rendered["bounds"]
    assert bounds.shape == (2, 3) and np.isfinite(bounds).all()
    assert (bounds[1] - bounds[0] > 1.0).all()  # the ground plane's extent plus the camera and box


def test_backend_is_chosen_before_import_and_cannot_change(rendered: dict[str, np.ndarray]) -> None:
    assert rendered["imported_early"].size == 0  # importing roadpred.sensors.nir.backend loads no GL
    conflict = str(rendered["conflict"])
    assert "already loaded with platform 'egl'" in conflict and "use_backend()" in conflict


def test_renderers_share_the_egl_display_and_delete_independently() -> None:
    # pyrender's EGL platform terminates the per-device display on delete, which broke every other
    # renderer in the process (EGL_BAD_DISPLAY); the display is now terminated with its last user.
    result = _run_child(SHARED_DISPLAY)
    lines = [line for line in result.stdout.splitlines() if line.startswith("RESULT ")]
    assert result.returncode == 0 and len(lines) == 1, result.stderr[-3000:]
    out = json.loads(lines[0].removeprefix("RESULT "))
    assert out["b_same"] and out["c_same"]
    assert out["users"] == [2, 1, 0, 1, 0]


def test_missing_egl_library_gives_one_line_naming_the_packages() -> None:
    result = _run_child(FAKE_MISSING_EGL)
    lines = [line for line in result.stdout.splitlines() if line.startswith("ROADPRED_ERROR ")]
    assert len(lines) == 1, result.stdout + result.stderr[-3000:]
    assert "libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1" in lines[0]


def test_context_failure_is_wrapped_in_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(width_px: int, height_px: int) -> None:
        raise RuntimeError("eglInitialize failed\nEGL_NOT_INITIALIZED")

    monkeypatch.setattr(backend, "_open_renderer", fail)
    monkeypatch.setattr(backend, "use_backend", lambda name="egl": name)  # keep this process's GL untouched
    with pytest.raises(RoadpredError) as info:
        backend.make_offscreen_renderer(64, 48)
    message = str(info.value)
    assert "\n" not in message
    assert "libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1" in message
    assert "RuntimeError: eglInitialize failed EGL_NOT_INITIALIZED" in message
    assert isinstance(info.value.__cause__, RuntimeError)


def test_missing_pyrender_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    def missing(width_px: int, height_px: int) -> None:
        raise ModuleNotFoundError("No module named 'pyrender'", name="pyrender")

    monkeypatch.setattr(backend, "_open_renderer", missing)
    monkeypatch.setattr(backend, "use_backend", lambda name="egl": name)
    with pytest.raises(RoadpredError, match="Python package 'pyrender' is missing"):
        backend.make_offscreen_renderer(64, 48)


@pytest.mark.parametrize("name", ["glx", "EGL", ""])
def test_unknown_backend_raises(name: str) -> None:
    with pytest.raises(ValueError, match="allowed: egl, osmesa"):
        backend.use_backend(name)


@pytest.mark.parametrize(("width", "height"), [(0, 48), (64, -1), (64.0, 48), (True, 48)])
def test_bad_viewport_raises(width: object, height: object) -> None:
    with pytest.raises(ValueError, match="must be a positive integer number of pixels"):
        backend.make_offscreen_renderer(width, height)  # type: ignore[arg-type]
