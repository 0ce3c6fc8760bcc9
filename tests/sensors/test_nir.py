"""Tests for roadpred.sensors.nir.renderer and roadpred.sensors.nir.meshes: exact labels, determinism, photometry.

The GL rendering runs in one fresh subprocess (PyOpenGL fixes its platform on first import; see
test_gl.py) on a short scene at 160x120 px; the checks here rebuild the same world in this process and
compare the images with independent projections of its ground truth through the camera model.
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from roadpred.records.camera import CameraModel, EgoPose, world_to_ego
from roadpred.sensors.nir import agent_meshes as am
from roadpred.sensors.nir import lights as nl
from roadpred.sensors.nir import look, photometry, renderer
from roadpred.sensors.nir import meshes as mm
from roadpred.sensors.nir import weather as nw
from roadpred.world.world import build_world
from tests.conftest import make_scene

REPO = Path(__file__).resolve().parents[2]
CAMERA = CameraModel.from_hfov(48.0, 160, 120, pitch_deg=1.5)
SCENE = dict(
    seed=6,  # an oncoming car passes close to the ego within the drive
    road={"pieces": [{"kind": "straight", "length_m": 90.0},
                     {"kind": "clothoid", "length_m": 40.0, "end_radius_m": 250.0},
                     {"kind": "arc", "length_m": 100.0, "radius_m": 250.0},
                     {"kind": "clothoid", "length_m": 40.0, "end_radius_m": float("inf")},
                     {"kind": "straight", "length_m": 60.0}],
          "elevation_amplitude_m": 2.0},
    roadside={"post_spacing_m": None, "guardrail_fraction": 0.0, "trees_per_km": 0.0, "signs_per_km": 0.0,
              "buildings_per_km": 0.0, "snow_banks": False},  # banks are geometry: the weather variants keep the world
    traffic={"oncoming_per_km": 3.0, "preceding": 0, "vru_per_km": 0.0},
    ego={"speed_kmh": 60.0},
)

CHILD = textwrap.dedent(
    """
    import sys
    import numpy as np
    from roadpred.sensors.nir import backend
    backend.use_backend("egl")
    from roadpred.records.camera import CameraModel
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.world.world import build_world
    from tests.conftest import make_scene

    inf = float("inf")  # in the scene's repr
    world = build_world(make_scene(**{scene!r}))
    camera = CameraModel(**{camera!r})
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px)
    nr = NirRenderer(world, camera, renderer)
    frames = [int(f) for f in sys.argv[2].split(",")]
    out = {{}}
    for f in frames:
        nir, label, depth = nr.render(f)
        layers = nr.render_layers(f, attributes=True)
        out.update({{f"nir{{f}}": nir, f"label{{f}}": label, f"depth{{f}}": depth,
                    f"radiance{{f}}": layers.radiance, f"retro{{f}}": layers.retro_mcd}})
    again = nr.render(frames[0])  # after other frames: nothing may leak from frame to frame
    out.update(nir_again=again[0], label_again=again[1], depth_again=again[2])
    try:
        nr.render(world.n_frames)
        bad_frame = ""
    except ValueError as exc:
        bad_frame = str(exc)
    out["bad_frame"] = np.array(bad_frame)
    renderer.delete()
    np.savez(sys.argv[1], **out)
    """
).format(scene=SCENE, camera={f: getattr(CAMERA, f) for f in CAMERA.__dataclass_fields__})


WEATHER_CHILD = textwrap.dedent(
    """
    import sys
    import numpy as np
    from roadpred.sensors.nir import backend
    backend.use_backend("egl")
    from roadpred.records.camera import CameraModel
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.world.world import build_world
    from tests.conftest import make_scene

    inf = float("inf")
    camera = CameraModel(**{camera!r})
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px)
    out = {{}}
    frame, car_frame = (int(f) for f in sys.argv[2].split(","))
    for name, weather in {variants!r}.items():
        nr = NirRenderer(build_world(make_scene(**{scene!r}, weather=weather)), camera, renderer)
        nr.optics = None  # the weather's own light, without the lens' spread (tests/sensors/test_nir_optics.py)
        layers = nr.render_layers(frame, attributes=True)
        nir, label, depth = nr.render(frame)
        out.update({{f"{{name}}_radiance": layers.radiance, f"{{name}}_retro": layers.retro_mcd,
                    f"{{name}}_nir": nir, f"{{name}}_label": label, f"{{name}}_depth": depth,
                    f"{{name}}_again": nr.render(frame)[0],
                    f"{{name}}_car_radiance": nr.render_layers(car_frame).radiance}})
    renderer.delete()
    np.savez(sys.argv[1], **out)
    """
)
WEATHER_VARIANTS = {
    "clear": {}, "wet": {"wetness": 0.9}, "cover": {"snow_cover": 1.0}, "fog": {"fog_density_per_m": 0.03},
    "snowfall": {"snow": 1.0}, "rain": {"rain": 1.0},
}


@pytest.fixture(scope="module")
def world():
    return build_world(make_scene(**SCENE))


def _pose(world, frame: int) -> EgoPose:
    k = int(world.frame_ticks[frame])
    e = world.ego
    return EgoPose(e.x_m[k], e.y_m[k], e.z_m[k], e.heading_rad[k], e.pitch_rad[k], e.roll_rad[k])


def _vehicle_corners(world, frame: int) -> np.ndarray | None:
    """The 8 world corners of the one active agent, standing on the road (independent of the renderer)."""
    k = int(world.frame_ticks[frame])
    tr = world.traffic
    active = np.flatnonzero(tr.active[k])
    if len(active) != 1:
        return None
    a = int(active[0])
    centre = np.array([tr.x_m[k, a], tr.y_m[k, a]])
    s, _ = world.road.to_frenet(centre[None])
    z = float(world.road.centreline.height(s)[0])
    yaw = tr.heading_rad[k, a]
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    out = []
    for dx, dy, dz in itertools.product([-0.5, 0.5], [-0.5, 0.5], [0.0, 1.0]):
        xy = centre + rot @ [dx * tr.length_m[a], dy * tr.width_m[a]]
        out.append([xy[0], xy[1], z + dz * tr.height_m[a]])
    return np.array(out)


def _frames(world) -> list[int]:
    """An early frame, one on the curve, and the frame where the agent's image is largest."""
    best, area = 0, 0.0
    for f in range(0, world.n_frames, 5):
        corners = _vehicle_corners(world, f)
        if corners is None:
            continue
        proj = CAMERA.world_to_pixel(corners, _pose(world, f))
        if proj.valid.all():
            a = ConvexHull(proj.pixels).volume
            if a > area:
                best, area = f, a
    return [5, world.n_frames // 2, best]


def _render_in_child(frames: list[int], out: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    result = subprocess.run([sys.executable, "-c", CHILD, str(out), ",".join(map(str, frames))], cwd=REPO,
                            env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    with np.load(out) as data:
        arrays = {key: data[key] for key in data.files}
    arrays["frames"] = frames
    return arrays


@pytest.fixture(scope="module")
def rendered(world, tmp_path_factory: pytest.TempPathFactory) -> dict:
    return _render_in_child(_frames(world), tmp_path_factory.mktemp("nir") / "render.npz")


@pytest.fixture(scope="module")
def weathered(world, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("nir_weather") / "weather.npz"
    source = WEATHER_CHILD.format(camera={f: getattr(CAMERA, f) for f in CAMERA.__dataclass_fields__},
                                  variants=WEATHER_VARIANTS, scene=SCENE)
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    result = subprocess.run([sys.executable, "-c", source, str(out), f"5,{_frames(world)[2]}"], cwd=REPO, env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    with np.load(out) as data:
        return {key: data[key] for key in data.files}


def _row_crossings(pixels: np.ndarray, depth_m: np.ndarray, row: float) -> list[float]:
    """Columns where the projected polyline (N, 2) crosses image row ``row`` (points in front only)."""
    out = []
    d = pixels[:, 1] - row
    for i in range(len(d) - 1):
        if depth_m[i] > 0.5 and depth_m[i + 1] > 0.5 and d[i] * d[i + 1] <= 0 and d[i] != d[i + 1]:
            t = d[i] / (d[i] - d[i + 1])
            out.append(float(pixels[i, 0] + t * (pixels[i + 1, 0] - pixels[i, 0])))
    return out


def test_road_label_boundary_matches_projected_borders(world, rendered) -> None:
    checked = 0
    for f in rendered["frames"]:
        label = rendered[f"label{f}"]
        road = label == mm.CLASS_ROAD
        pose = _pose(world, f)
        s_ego = float(world.ego.s_road_m[int(world.frame_ticks[f])])
        s = np.arange(s_ego, min(world.road.length_m, s_ego + 120.0), 0.05)
        z = world.road.centreline.height(s)
        for name in ("left_border", "right_border"):
            pts = np.column_stack([world.road.curve_points(name, s), z])
            proj = CAMERA.world_to_pixel(pts, pose)
            for v in range(CAMERA.height_px // 2 + 4, CAMERA.height_px):
                for u in _row_crossings(proj.pixels, proj.depth_m, float(v)):
                    if not 2.0 <= u <= CAMERA.width_px - 3.0:
                        continue
                    j = int(np.floor(u))
                    window = label[v, max(0, j - 3): j + 5]
                    if (window == mm.CLASS_VEHICLE).any():
                        continue  # the car may hide the border
                    edges = np.flatnonzero(road[v, 1:] != road[v, :-1]) + 0.5
                    assert len(edges), (f, name, v)
                    miss = np.abs(edges - u).min()
                    assert miss <= 1.0, f"frame {f} {name} row {v}: label edge {miss:.2f} px from the border"
                    checked += 1
    assert checked > 80


def test_vehicle_mask_matches_projected_box(world, rendered) -> None:
    f = rendered["frames"][2]
    corners = _vehicle_corners(world, f)
    assert corners is not None
    hull = ConvexHull(CAMERA.world_to_pixel(corners, _pose(world, f)).pixels)
    mask = rendered[f"label{f}"] == mm.CLASS_VEHICLE
    vv, uu = np.mgrid[0: CAMERA.height_px, 0: CAMERA.width_px]
    pixels = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    outside_px = (pixels @ hull.equations[:, :2].T + hull.equations[:, 2]).max(axis=1).reshape(mask.shape)
    assert mask.sum() >= 20
    # the car's mesh lies inside its box (agent_meshes) and fills most of its image, not all of it
    assert 0.6 <= mask[outside_px < -1.0].mean() < 1.0 and not mask[outside_px > 1.0].any()
    depth = rendered[f"depth{f}"][mask]
    proj_depth = CAMERA.world_to_pixel(corners, _pose(world, f)).depth_m
    assert proj_depth.min() - 0.05 <= depth.min() and depth.max() <= proj_depth.max() + 0.05


def test_render_is_deterministic(rendered, tmp_path: Path) -> None:
    f = rendered["frames"][0]
    for key in ("nir", "label", "depth"):
        assert rendered[f"{key}{f}"].tobytes() == rendered[f"{key}_again"].tobytes(), key
    # a second process that renders only this frame: no state from the first process or other frames
    other = _render_in_child([f], tmp_path / "again.npz")
    for key in ("nir", "label", "depth"):
        assert rendered[f"{key}{f}"].tobytes() == other[f"{key}{f}"].tobytes(), key
    g = rendered["frames"][1]
    assert rendered[f"nir{f}"].tobytes() != rendered[f"nir{g}"].tobytes()
    assert rendered[f"nir{f}"].dtype == np.uint8 and rendered[f"label{f}"].dtype == np.uint8
    assert rendered[f"depth{f}"].dtype == np.float32
    assert rendered[f"nir{f}"].shape == (CAMERA.height_px, CAMERA.width_px)


def _right_edge_line(world, frame: int, depth: np.ndarray, half_width_px: float = 0.35) -> np.ndarray:
    """Pixels (H, W) bool whose ground point lies within ``half_width_px`` m of the right edge line."""
    v, u = np.mgrid[0:CAMERA.height_px, 0:CAMERA.width_px]
    ahead = depth + CAMERA.mount_x_m  # depth is the camera z (forward) distance; pitch ~1.5 deg neglected
    lateral = -(u - CAMERA.cx) / CAMERA.fx * depth
    course = world.road_course(frame)
    edge = course.lateral_m["right_border"] + world.road.shoulder_m - 0.5 * world.scene.markings.line_width_m
    return (depth > 0) & (np.abs(lateral - np.interp(ahead, course.x_m, edge)) < half_width_px)


def test_markings_are_brighter_than_asphalt_and_fade_with_range(world, rendered) -> None:
    # Paint pixels: road pixels whose (anti-aliased) retroreflection attribute is far above asphalt's
    # (<= 20 mcd); thin far lines cover only part of a pixel, so the falloff with range is checked on
    # luminance per unit retroreflection, which is the headlight illuminance reaching the paint. The
    # falloff is measured on one line, the right edge line, so that both bands see paint at similar
    # horizontal beam angles (the centre line's dashes run through the beam's hot spot far ahead and
    # through its flank near by: mixing lines measures where the dashes fall, not the falloff).
    bands = {"near": (10.0, 16.0), "far": (25.0, 45.0)}
    for f in rendered["frames"][:2]:
        label, depth = rendered[f"label{f}"], rendered[f"depth{f}"]
        radiance, retro, image = rendered[f"radiance{f}"], rendered[f"retro{f}"], rendered[f"nir{f}"]
        road = label == mm.CLASS_ROAD
        paint = road & (retro > 60.0)
        asphalt = road & (retro < 25.0)
        edge = paint & _right_edge_line(world, int(f), depth)
        per_retro = {}
        for name, (lo, hi) in bands.items():
            band = (depth >= lo) & (depth < hi)
            assert (paint & band).sum() >= 5 and (asphalt & band).sum() >= 30, (f, name)
            # dry paint's R_L (~150-450) is 5-20x aged asphalt's (~15-30, issue 19's materials); far lines
            # cover only part of a pixel, so their pixels' mean is lower there
            contrast = 3.0 if name == "near" else 2.0
            assert radiance[paint & band].mean() > contrast * radiance[asphalt & band].mean(), (f, name)
            assert (edge & band).sum() >= 2, (f, name, "right edge line not found")
            per_retro[name] = float(np.median(radiance[edge & band] / retro[edge & band]))
            if name == "near":
                assert np.median(image[paint & band]) > np.median(image[asphalt & band]) + 20, f
        # below 1: (13 m / 35 m)^2 from the lamps, times more beam intensity towards the cutoff and
        # less loss to the observation angle far away; a constant glow would give 1. At 160 x 120 the
        # far line covers about half a pixel, and the asphalt in those mixed pixels lifts the ratio:
        # 0.93 measured on frame 5 with the ego on the lane centre (issue 18). The bound says "falls",
        # not by how much (test_retroreflection_falls_with_inverse_square_range checks the law).
        assert per_retro["far"] < 0.97 * per_retro["near"], (f, per_retro)


def test_sky_is_dark_and_labelled_sky(rendered) -> None:
    for f in rendered["frames"]:
        label, depth, image = rendered[f"label{f}"], rendered[f"depth{f}"], rendered[f"nir{f}"]
        assert ((label == mm.CLASS_SKY) == (depth == 0.0)).all()
        top = label[: CAMERA.height_px // 3]
        assert (top == mm.CLASS_SKY).mean() > 0.95  # nothing tall stands in this scene
        assert image[label == mm.CLASS_SKY].mean() < 25.0
        assert set(np.unique(label)) <= {0, 1, 2, 3, 4, 5}


# ------------------------------------------------------------------------------- no GL needed
def test_retroreflection_falls_with_inverse_square_range() -> None:
    camera = CameraModel.from_hfov(48.0, 64, 48, pitch_deg=0.0, mount_height_m=0.65)
    geometry = photometry.shade_geometry(camera, lamps_ego=((camera.mount_x_m, 0.0, 0.65),))
    shape = (48, 64)
    out = []
    for d in (10.0, 20.0, 40.0):
        depth = np.full(shape, d, np.float32)
        normal = np.zeros((3, *shape), np.float32)
        normal[0] = 1.0
        ray = geometry.ray_ego.reshape(3, *shape)
        radiance = photometry.shade(depth, np.zeros(shape, np.float32), np.full(shape, 250.0, np.float32), normal,
                             np.zeros(shape, bool), ray, geometry.lamps_cam_ego, photometry.LowBeam(cutoff_deg=2.0, rise_deg=0.0))
        out.append(radiance[24, 32])
    # on the axis the intensity is the same: 1/d^2 exactly (up to the half-pixel ray offset)
    assert out[0] / out[1] == pytest.approx(4.0, rel=1e-2)
    assert out[1] / out[2] == pytest.approx(4.0, rel=1e-2)


def test_low_beam_cuts_off_above_the_horizon_on_the_oncoming_side() -> None:
    beam = photometry.LowBeam()
    t = np.tan(np.radians([[-1.5, 1.0, 3.0]])).astype(np.float32)
    below = beam.intensity_cd(np.zeros_like(t) + np.float32(0.1), t * 0 - np.float32(0.03))
    left_above = beam.intensity_cd(np.float32(0.1) + 0 * t, np.float32(np.tan(np.radians(1.0))) + 0 * t)
    right_above = beam.intensity_cd(np.float32(-0.1) + 0 * t, np.float32(np.tan(np.radians(0.2))) + 0 * t)
    assert (left_above < 0.05 * below).all()
    assert (right_above > 3.0 * left_above).all()  # the 15 deg rise lights the right-hand verge


def test_frame_rng_is_a_pure_function_of_seed_and_frame() -> None:
    a = look.frame_rng(3, 17).standard_normal(5)
    assert np.array_equal(a, look.frame_rng(3, 17).standard_normal(5))
    assert not np.array_equal(a, look.frame_rng(3, 18).standard_normal(5))
    assert not np.array_equal(a, look.frame_rng(4, 17).standard_normal(5))


def test_attributes_round_trip() -> None:
    albedo = np.array([0.0, 0.1, 0.55, 1.0])
    retro = np.array([0.0, 12.0, 250.0, 1200.0, 30000.0])
    codes = np.array([0, 1, 128, 255, 7], np.uint8)
    albedo = np.append(albedo, 0.5)
    rgb = mm.encode_attributes(albedo, retro, codes)[None, :, :3]
    a, r, c = mm.decode_attributes(rgb)
    assert np.allclose(a[0], albedo, atol=0.5 / 255)
    half_step = (retro + mm.RETRO_KNEE_MCD) * np.expm1(0.5 * mm.RETRO_LOG_SPAN / 255)  # half a log step
    assert (np.abs(r[0] - retro) <= half_step + 1e-3).all() and half_step[1] < 0.4  # ~1.7 % above the knee
    assert np.array_equal(c[0], codes)
    az = np.radians([0.0, 90.0, 181.0, 359.0])
    back = mm.code_azimuth(mm.azimuth_code(az))
    assert np.allclose(np.angle(np.exp(1j * (back - az))), 0.0, atol=np.pi / 254 + 1e-6)


def test_static_meshes_face_up_and_follow_the_road(world) -> None:
    chunks = mm.build_static_chunks(world)
    assert {c.class_id for c in chunks} == {mm.CLASS_BACKGROUND, mm.CLASS_ROAD}
    for c in chunks:
        v, f = c.mesh.vertices, c.mesh.faces
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        assert (n[:, 2] > 0).all()  # CCW from above: the label pass culls back faces
    road = [c for c in chunks if c.class_id == mm.CLASS_ROAD]
    s, lateral = world.road.to_frenet(road[0].mesh.vertices[::7, :2])
    assert np.abs(lateral).max() <= world.road.half_width_m + 1e-6
    z = road[0].mesh.vertices[::7, 2]
    assert np.allclose(z, world.road.centreline.height(s), atol=mm.MARKING_LIFT_M + 2e-3)


def test_renderer_refuses_a_frame_out_of_range(world, rendered) -> None:
    n = world.n_frames
    assert f"frame must be an integer within 0..{n - 1} (this world's camera frames), got {n}" == str(rendered["bad_frame"])


def test_camera_pitch_follows_the_road_grade() -> None:
    # On a hilly road the lane ahead must lie on the ego's ground plane (z ~ 0): a wrong pitch sign
    # (the world's nose-up vs camera.py's nose-down) would put it 2 * grade * distance off.
    w = build_world(make_scene(road={"length_m": 600.0, "elevation_amplitude_m": 12.0, "max_grade": 0.06},
                               traffic={"oncoming_per_km": 0.0, "preceding": 0, "vru_per_km": 0.0}))
    cl = w.road.centreline
    worst_grade, worst_z = 0.0, 0.0
    for f in range(0, w.n_frames, 10):
        pose = renderer.ego_pose_at(w, f)
        s = float(w.ego.s_road_m[int(w.frame_ticks[f])]) + np.array([3.0, 6.0])
        pts = np.column_stack([w.road.curve_points("ego_lane_centre", s), cl.height(s)])
        worst_z = max(worst_z, float(np.abs(world_to_ego(pts, pose)[:, 2]).max()))
        worst_grade = max(worst_grade, float(np.abs(np.tan(w.ego.pitch_rad[int(w.frame_ticks[f])]))))
    assert worst_grade > 0.02  # the test means something
    assert worst_z < 0.25 * worst_grade * 6.0


def test_renderer_refuses_a_mismatched_viewport(world) -> None:
    class Fake:
        viewport_width, viewport_height = 320, 240

    with pytest.raises(ValueError, match="must equal the camera image 160x120"):
        renderer.NirRenderer(world, CAMERA, Fake())


# ------------------------------------------------------------------------------------ weather
def _band_means(r: dict, name: str, lo: float, hi: float) -> dict[str, float]:
    clear_label, clear_retro, depth = r["clear_label"], r["clear_retro"], r["clear_depth"]
    band = (depth >= lo) & (depth < hi)
    paint = band & (clear_label == mm.CLASS_ROAD) & (clear_retro > 60.0)
    asphalt = band & (clear_label == mm.CLASS_ROAD) & (clear_retro < 25.0)
    verge = band & (clear_label == mm.CLASS_BACKGROUND)
    rad = r[f"{name}_radiance"]
    return {"paint": float(rad[paint].mean()), "asphalt": float(rad[asphalt].mean()), "verge": float(rad[verge].mean())}


def test_weather_changes_neither_labels_nor_depth(weathered) -> None:
    for name in WEATHER_VARIANTS:
        assert weathered[f"{name}_label"].tobytes() == weathered["clear_label"].tobytes(), name
        assert weathered[f"{name}_depth"].tobytes() == weathered["clear_depth"].tobytes(), name
        assert weathered[f"{name}_nir"].tobytes() == weathered[f"{name}_again"].tobytes(), name  # deterministic


def test_wet_road_lowers_marking_contrast(weathered) -> None:
    dry, wet = _band_means(weathered, "clear", 6.0, 16.0), _band_means(weathered, "wet", 6.0, 16.0)
    assert wet["asphalt"] < dry["asphalt"]
    assert wet["paint"] / wet["asphalt"] < 0.75 * dry["paint"] / dry["asphalt"]
    assert wet["verge"] == pytest.approx(dry["verge"])  # grass is not a water film


def _marking_contrast(r: dict, name: str, lo: float, hi: float) -> float:
    """Mean luminance of paint pixels over that of the road pixels within 2 px beside them."""
    from scipy.ndimage import binary_dilation

    label, retro, depth = r["clear_label"], r["clear_retro"], r["clear_depth"]
    band = (depth >= lo) & (depth < hi)
    paint = (label == mm.CLASS_ROAD) & (retro > 60.0)
    ring = binary_dilation(paint, structure=np.ones((1, 5), bool)) & ~paint & (label == mm.CLASS_ROAD) & (retro < 25.0)
    rad = r[f"{name}_radiance"]
    return float(rad[paint & band].mean() / rad[ring & band].mean())


def test_lying_snow_hides_markings_and_whitens_the_verge(weathered) -> None:
    assert _marking_contrast(weathered, "clear", 6.0, 16.0) > 2.0
    assert _marking_contrast(weathered, "cover", 6.0, 16.0) < 1.3  # markings lie outside the wheel tracks
    dry, snow = _band_means(weathered, "clear", 6.0, 16.0), _band_means(weathered, "cover", 6.0, 16.0)
    assert snow["verge"] > 1.3 * dry["verge"]


def test_fog_dims_the_road_and_veils_the_sky(weathered) -> None:
    sky = weathered["clear_label"] == mm.CLASS_SKY
    assert np.median(weathered["clear_radiance"][sky]) == 0.0
    assert np.median(weathered["fog_radiance"][sky] - weathered["clear_radiance"][sky]) > 0.05  # backscatter (~0.16)
    clear_far, fog_far = _band_means(weathered, "clear", 20.0, 45.0), _band_means(weathered, "fog", 20.0, 45.0)
    assert fog_far["paint"] < 0.5 * clear_far["paint"]  # exp(-0.03 * 2 * ~30 m) ~ 0.17, plus the veil


def test_falling_snow_and_rain_are_lit_particles(weathered) -> None:
    clear = weathered["clear_radiance"]
    snow = weathered["snowfall_radiance"]
    assert (snow >= clear - 1e-6).all()  # flakes only add light
    assert ((snow - clear) > 0.2).sum() > 50
    rain = weathered["rain_radiance"] - nw.gaussian_blur(clear, 1.2 * CAMERA.width_px / 640.0)
    assert (rain > 0.2).sum() > 20  # streaks of lit drops (the blur is the same as the renderer's)


def test_snow_coverage_keeps_the_wheel_tracks_clear() -> None:
    lateral = np.array([-3.25, -2.425, -1.625, -0.825, 0.0, 0.825, 3.25, 5.0], np.float32)
    on_road = np.array([True] * 7 + [False])
    full = nw.snow_coverage(np.full(8, 0.5, np.float32), lateral, on_road, 1.0, 3.25)
    assert np.allclose(full[[1, 3, 5]], 0.0) and np.allclose(full[[0, 2, 4, 6, 7]], 1.0)
    assert np.allclose(nw.snow_coverage(np.full(8, 0.99, np.float32), lateral, on_road, 0.0, 3.25), 0.0)


# ---------------------------------------------------------------------------- other lights
def _lamps(world, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """World positions of the oncoming car's two headlamps and of their mirror images in the road."""
    corners = _vehicle_corners(world, frame)
    k = int(world.frame_ticks[frame])
    a = int(np.flatnonzero(world.traffic.active[k])[0])
    tr = world.traffic
    yaw = tr.heading_rad[k, a]
    assert np.cos(yaw - world.ego.heading_rad[k]) < -0.9  # it drives towards us
    z = corners[:, 2].min()
    centre = np.array([tr.x_m[k, a], tr.y_m[k, a]])
    fwd, left = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    head, _ = am.lamp_points(int(tr.kind[a]), float(tr.length_m[a]), float(tr.width_m[a]))  # on the mesh's housings
    lamps = np.array([[*(centre + fx * fwd + fy * left), z + fz] for fx, fy, fz in head])
    mirror = lamps.copy()
    mirror[:, 2] = 2 * z - lamps[:, 2]
    return lamps, mirror


def test_oncoming_headlamps_glare_without_changing_labels(world, rendered, weathered) -> None:
    f = rendered["frames"][2]
    lamps, _ = _lamps(world, f)
    proj = CAMERA.world_to_pixel(lamps, _pose(world, f))
    assert proj.valid.all()
    uv = np.rint(proj.pixels).astype(int)
    radiance = weathered["clear_car_radiance"]
    for u, v in uv:
        assert radiance[v, u] > 100.0 * look.NirLook().exposure_cd  # a point source: the core saturates
        assert rendered[f"nir{f}"][v, u] == 255
        assert rendered[f"label{f}"][v, u] == mm.CLASS_VEHICLE  # glare is not in the labels
    # the bloom fades with distance from the lamp
    u, v = uv[0]
    assert radiance[v, u] > radiance[v - 2, u] > radiance[v - 6, u]


def test_wet_road_mirrors_the_oncoming_headlamps(world, rendered, weathered) -> None:
    f = rendered["frames"][2]
    _, mirror = _lamps(world, f)
    proj = CAMERA.world_to_pixel(mirror, _pose(world, f))
    for u, v in np.rint(proj.pixels).astype(int):
        if rendered[f"label{f}"][v, u] != mm.CLASS_ROAD:
            continue  # hidden behind the car's own body
        assert weathered["wet_car_radiance"][v, u] > weathered["clear_car_radiance"][v, u] + 5.0


def test_psf_sums_to_one_and_is_added_whole() -> None:
    psf = nl.Psf().patch()
    assert psf.sum() == pytest.approx(1.0, rel=1e-5)
    image = np.zeros((100, 120), np.float32)
    nl.add_psf(image, np.array([[60.0, 50.0], [-500.0, 10.0]]), np.array([7.0, 3.0]), psf)
    assert image.sum() == pytest.approx(7.0, rel=1e-4)  # the second lamp is far outside the image
    assert image[50, 60] == image.max()


def test_roadside_meshes_are_low_poly_and_carry_their_retroreflection(scenes_dir: Path) -> None:
    from roadpred.scene import load_scene

    world = build_world(load_scene(scenes_dir / "A_regular.toml"))
    chunks = mm.build_static_chunks(world)
    assert sum(len(c.mesh.faces) for c in chunks) < 20 * world.road.length_m  # < 20 triangles per metre
    infra = np.concatenate([c.mesh.visual.vertex_colors for c in chunks if c.class_id == mm.CLASS_INFRA])
    _, retro, code = mm.decode_attributes(infra[None, :, :3])
    objects = world.roadside.objects.retro_mcd  # post reflectors and sign sheeting
    assert retro.max() == pytest.approx(objects.max(), rel=0.02)  # the brightest is there (half a log step)
    assert (code[retro > 100] > 0).mean() == pytest.approx(4 / 6)  # reflector boxes: 4 of 6 faces vertical
    road = np.concatenate([c.mesh.visual.vertex_colors for c in chunks if c.class_id == mm.CLASS_ROAD])
    _, road_retro, _ = mm.decode_attributes(road[None, :, :3])
    # per-run paint retroreflection (8-bit log code: 3.3 % steps), not one constant
    assert np.unique(road_retro).size > 15


def test_water_transmission_follows_fresnel() -> None:
    normal = float(nw.water_transmission(np.array([1.0]))[0])
    assert normal == pytest.approx(1.0 - ((1.333 - 1.0) / (1.333 + 1.0)) ** 2, abs=1e-6)
    cos = np.cos(np.radians(np.array([0.0, 60.0, 80.0, 85.0, 88.0, 89.9])))
    t = nw.water_transmission(cos)
    assert np.all(np.diff(t) < 0.0)  # less and less gets through towards grazing incidence
    assert t[-1] < 0.02


def test_film_cover_is_a_smooth_step_between_a_damp_and_a_flooded_road() -> None:
    assert nw.film_cover(nw.film_depth_mm(1.0, 0.0)) == 0.0  # damp road: water inside the texture
    assert nw.film_cover(nw.film_depth_mm(1.0, 1.0)) == 1.0
    depths = np.linspace(0.0, 1.5, 31)
    assert np.all(np.diff([nw.film_cover(h) for h in depths]) >= 0.0)


def test_a_water_film_in_rain_drowns_the_markings(weathered) -> None:
    """Rain keeps a film over the texture: paint (RR) loses its contrast more than on a damp road (RW),
    and more with range (grazing incidence); the verge (no film) keeps its brightness."""
    def excess(name: str, lo: float, hi: float) -> float:
        m = _band_means(weathered, name, lo, hi)
        return m["paint"] - m["asphalt"]

    for lo, hi in ((6.0, 16.0), (16.0, 30.0)):
        assert excess("rain", lo, hi) < 0.3 * excess("clear", lo, hi), (lo, hi)
        assert excess("rain", lo, hi) < excess("wet", lo, hi), (lo, hi)  # flat markings: RR below RW
    near = excess("rain", 6.0, 16.0) / excess("clear", 6.0, 16.0)
    far = excess("rain", 16.0, 30.0) / excess("clear", 16.0, 30.0)
    assert far < near
    rain, clear = _band_means(weathered, "rain", 6.0, 16.0), _band_means(weathered, "clear", 6.0, 16.0)
    assert rain["verge"] == pytest.approx(clear["verge"], rel=0.05)
