"""Tests for roadpred.world.surface (the surface and verge layout) and its meshes in roadpred.sensors.nir.meshes.

The layout checks run on :func:`build_surface` alone (fast); one GL render in a fresh subprocess (as
in tests/sensors/test_nir.py) shows that the carriageway features change only NIR values, never labels.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from roadpred.errors import ConfigError
from roadpred.records.camera import CameraModel, EgoPose
from roadpred.scene.road import RoadsideConfig, SurfaceConfig, WeatherConfig
from roadpred.sensors.nir import meshes as mm
from roadpred.world.junctions import JunctionFootprints
from roadpred.world.surface import (
    EDGE_MARGIN_M,
    FEATURE_KINDS,
    SNOW_BANK_COVER,
    VERGE_KINDS,
    Surface,
    build_surface,
)
from roadpred.world.world import build_world
from tests.conftest import make_scene

REPO = Path(__file__).resolve().parents[2]
LENGTH_M, HALF_M = 5000.0, 3.5
BUSY = dict(patches_per_km=60.0, repairs_per_km=6.0, crack_sealing_per_km=80.0, longitudinal_sealing_fraction=0.5,
            paving_joint_fraction=0.6)


def _layout(seed: int = 3, surface: dict | None = None, roadside: dict | None = None, weather: dict | None = None,
            length_m: float = LENGTH_M) -> Surface:
    return build_surface(SurfaceConfig(**(surface or BUSY)), RoadsideConfig(**(roadside or {})),
                         WeatherConfig(**(weather or {})), length_m, HALF_M, np.random.default_rng(seed),
                         JunctionFootprints.empty())


def _arrays(surface: Surface) -> list[tuple[str, np.ndarray]]:
    return surface.hashed_arrays()


def test_layout_is_deterministic_per_seed():
    a, b, c = _layout(3), _layout(3), _layout(4)
    for (name, x), (_, y) in zip(_arrays(a), _arrays(b), strict=True):
        assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert any(x.shape != y.shape or not np.array_equal(x, y)
               for (_, x), (_, y) in zip(_arrays(a), _arrays(c), strict=True))


def test_every_kind_occurs_at_about_its_rate():
    ft = _layout().features
    km = LENGTH_M / 1000.0
    assert abs(ft.count("patch") - BUSY["patches_per_km"] * km) < 4 * np.sqrt(BUSY["patches_per_km"] * km)
    assert ft.count("repair") > 0 and ft.count("crack_seal") > BUSY["crack_sealing_per_km"] * km * 0.8
    assert ft.count("tar_line") >= 4 * (ft.count("patch") + ft.count("repair"))  # edges of every band
    assert ft.count("tar_line") == 0 or _layout(surface=BUSY | {"tar_lines": False}).features.count("tar_line") \
        < ft.count("tar_line")


def test_features_lie_inside_the_carriageway():
    for course in ("asphalt", "concrete"):
        ft = _layout(surface=BUSY | {"course": course}).features
        assert len(ft) > 0
        for i in range(len(ft)):
            s, lat = ft.polyline(i)
            assert len(s) >= 2
            assert np.all(np.abs(lat) + 0.5 * ft.width_m[i] <= HALF_M - EDGE_MARGIN_M + 1e-9), FEATURE_KINDS[ft.kind[i]]
            assert np.all((s >= 0.0) & (s <= LENGTH_M))


def test_concrete_has_a_joint_every_slab():
    plain = _layout(surface={"course": "asphalt", "crack_sealing_per_km": 0.0, "patches_per_km": 0.0,
                             "repairs_per_km": 0.0, "longitudinal_sealing_fraction": 0.0, "paving_joint_fraction": 0.0})
    assert len(plain.features) == 0
    slab = _layout(surface={"course": "concrete", "slab_length_m": 5.0, "crack_sealing_per_km": 0.0,
                            "patches_per_km": 0.0, "repairs_per_km": 0.0, "longitudinal_sealing_fraction": 0.0,
                            "paving_joint_fraction": 0.0}).features
    transverse = [slab.polyline(i)[0][0] for i in range(len(slab)) if np.ptp(slab.polyline(i)[0]) == 0.0]
    assert np.allclose(np.diff(transverse), 5.0) and len(transverse) == int(LENGTH_M / 5.0) - 1


def test_verge_segments_tile_both_sides_with_the_configured_shares():
    cfg = {"verge_gravel_fraction": 0.3, "verge_soil_fraction": 0.2}
    vg = _layout(roadside=cfg, length_m=40000.0).verges
    for side in (-1, 1):
        sel = vg.side == side
        a, b = vg.s_start[sel], vg.s_end[sel]
        assert a[0] == 0.0 and b[-1] == 40000.0 and np.array_equal(a[1:], b[:-1]) and np.all(b > a)
        assert np.all(np.diff(vg.kind[sel]) != 0)  # equal neighbours merged
    total = 2 * 40000.0
    for kind, share in (("gravel", 0.3), ("soil", 0.2), ("grass", 0.5)):
        assert abs(vg.length_of(kind) / total - share) < 0.08, kind
    assert vg.kind_at(1, np.array([vg.s_start[vg.side == 1][1] + 0.5]))[0] == vg.kind[vg.side == 1][1]
    only_grass = _layout(roadside={"verge_gravel_fraction": 0.0, "verge_soil_fraction": 0.0}).verges
    assert set(only_grass.kind.tolist()) == {VERGE_KINDS.index("grass")}


def test_verge_fractions_over_one_are_refused():
    with pytest.raises(ConfigError, match="verge_gravel_fraction"):
        make_scene(roadside={"verge_gravel_fraction": 0.7, "verge_soil_fraction": 0.5})


def test_snow_banks_only_with_lying_snow():
    assert len(_layout(weather={"snow_cover": 0.0}).banks) == 0
    assert len(_layout(weather={"snow_cover": SNOW_BANK_COVER - 0.01, "snow": 1.0}).banks) == 0
    banks = _layout(weather={"snow_cover": 0.7}, roadside={"verge_width_m": 2.0}).banks
    assert set(banks.side.tolist()) == {-1, 1}
    assert np.all(banks.offset_m + banks.width_m <= 2.0 + 1e-9) and np.all(banks.height_m <= 0.8)
    assert len(_layout(weather={"snow_cover": 0.7}, roadside={"snow_banks": False}).banks) == 0
    assert len(_layout(weather={"snow_cover": 0.0}, roadside={"snow_banks": True}).banks) > 0


def test_surface_stream_leaves_the_other_components_unchanged():
    quiet = build_world(make_scene(road={"length_m": 400.0}, surface={"patches_per_km": 0.0}))
    busy = build_world(make_scene(road={"length_m": 400.0}, surface=BUSY))
    assert len(busy.surface.features) > len(quiet.surface.features)
    assert quiet.geometry_sha256() != busy.geometry_sha256()
    for (name, x), (_, y) in zip(quiet.hashed_arrays(), busy.hashed_arrays(), strict=False):
        if not name.startswith("surface."):
            assert np.array_equal(x, y, equal_nan=True), name


def test_meshes_carry_the_materials():
    world = build_world(make_scene(road={"length_m": 400.0}, surface=BUSY | {"course": "concrete"},
                                   roadside={"verge_gravel_fraction": 0.5, "verge_soil_fraction": 0.5},
                                   weather={"snow_cover": 0.8}))
    m = mm.DEFAULT_MATERIALS
    chunks = mm.build_static_chunks(world, m)
    code = (lambda rho: int(np.rint(255 * rho)))  # noqa: E731
    road = np.concatenate([c.mesh.visual.vertex_colors for c in chunks if c.class_id == mm.CLASS_ROAD])
    assert {code(m.concrete_albedo), code(m.asphalt_new_albedo), code(m.bitumen_albedo)} <= set(road[:, 0].tolist())
    assert np.all(road[road[:, 0] == code(m.bitumen_albedo), 2] == 0)  # ground code: wet and snow act on them
    ground = np.concatenate([c.mesh.visual.vertex_colors for c in chunks if c.class_id == mm.CLASS_BACKGROUND])
    assert {code(m.gravel_albedo), code(m.soil_albedo), code(m.snow_albedo)} <= set(ground[:, 0].tolist())
    assert len(world.surface.banks) > 0


# ---------------------------------------------------------------------------------------- rendering
CAMERA = CameraModel.from_hfov(48.0, 160, 120, pitch_deg=1.5)
SCENE = dict(
    seed=5,
    road={"pieces": [{"kind": "straight", "length_m": 120.0},
                     {"kind": "clothoid", "length_m": 40.0, "end_radius_m": 300.0},
                     {"kind": "arc", "length_m": 60.0, "radius_m": 300.0},
                     {"kind": "clothoid", "length_m": 40.0, "end_radius_m": float("inf")},
                     {"kind": "straight", "length_m": 120.0}],
          "elevation_amplitude_m": 0.0},
    roadside={"post_spacing_m": None, "guardrail_fraction": 0.0, "trees_per_km": 0.0, "signs_per_km": 0.0,
              "buildings_per_km": 0.0},
    traffic={"oncoming_per_km": 0.0, "preceding": 0, "vru_per_km": 0.0},
    surface=BUSY | {"patches_per_km": 120.0},
    ego={"speed_kmh": 60.0},
)
CHILD = textwrap.dedent(
    """
    import sys
    from dataclasses import replace
    import numpy as np
    from roadpred.sensors.nir import backend
    backend.use_backend("egl")
    from roadpred.records.camera import CameraModel
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.world.surface import Surface
    from roadpred.world.world import build_world
    from tests.conftest import make_scene

    inf = float("inf")  # in the scene's repr
    world = build_world(make_scene(**{scene!r}))
    bare = replace(world, surface=replace(world.surface, features=Surface.empty().features))
    camera = CameraModel(**{camera!r})
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px)
    out = {{}}
    for name, w in (("with", world), ("bare", bare)):
        nr = NirRenderer(w, camera, renderer)
        for f in [int(f) for f in sys.argv[2].split(",")]:
            layers = nr.render_layers(f, attributes=True)
            out.update({{f"{{name}}_label{{f}}": layers.label, f"{{name}}_albedo{{f}}": layers.albedo,
                        f"{{name}}_depth{{f}}": layers.depth,
                        f"{{name}}_radiance{{f}}": layers.radiance}})
        out["patch_albedo"] = np.array(nr.look.materials.asphalt_new_albedo)
        out["bitumen_albedo"] = np.array(nr.look.materials.bitumen_albedo)
    renderer.delete()
    np.savez(sys.argv[1], **out)
    """
).format(scene=SCENE, camera={f: getattr(CAMERA, f) for f in CAMERA.__dataclass_fields__})


def _pose(world, frame: int) -> EgoPose:
    k, e = int(world.frame_ticks[frame]), world.ego
    return EgoPose(e.x_m[k], e.y_m[k], e.z_m[k], e.heading_rad[k], e.pitch_rad[k], e.roll_rad[k])


def _patch_points(world, frame: int) -> np.ndarray:
    """World points (N, 3) in the middle 50 % of every patch 6..30 m ahead of the ego at ``frame`` whose
    middle spans at least 3 pixels each way in the image (smaller ones blend with the road in a pixel)."""
    ft, cl = world.surface.features, world.road.centreline
    s_ego = float(world.ego.s_road_m[int(world.frame_ticks[frame])])
    out = []
    for i in np.flatnonzero(ft.kind == FEATURE_KINDS.index("patch")):
        s, lat = ft.polyline(int(i))
        if not 6.0 < s[0] - s_ego < 30.0:
            continue
        u, v = np.meshgrid(np.linspace(0.25, 0.75, 5), np.linspace(-0.25, 0.25, 5))
        ss, ll = s[0] + u.ravel() * (s[1] - s[0]), lat[0] + v.ravel() * ft.width_m[i]
        pts = np.column_stack([cl.offset_points(ll, ss), cl.height(ss) + mm.FEATURE_LIFT_M["patch"]])
        proj = CAMERA.world_to_pixel(pts, _pose(world, frame))
        if proj.valid.all() and np.all(np.ptp(proj.pixels, axis=0) >= 3.0):
            out.append(pts)
    return np.concatenate(out) if out else np.zeros((0, 3))


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> dict:
    world = build_world(make_scene(**SCENE))
    frames = [f for f in range(0, world.n_frames, 7) if len(_patch_points(world, f)) >= 25][:3]
    assert frames, "the busy scene has patches in view"
    out = tmp_path_factory.mktemp("surface") / "render.npz"
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    result = subprocess.run([sys.executable, "-c", CHILD, str(out), ",".join(map(str, frames))], cwd=REPO,
                            env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    with np.load(out) as data:
        return {"world": world, "frames": frames} | {key: data[key] for key in data.files}


def test_features_change_nir_values_not_labels(rendered):
    changed_total = 0
    for f in rendered["frames"]:
        label, bare_label = rendered[f"with_label{f}"], rendered[f"bare_label{f}"]
        assert np.array_equal(label, bare_label), f"frame {f}: labels differ"
        changed = rendered[f"with_albedo{f}"] != rendered[f"bare_albedo{f}"]
        # features sit on the road and nowhere else: the multisampled attribute pass blends road into the
        # border pixels beside it, and far away (where the road is thinner than a pixel) into background pixels
        near_road = binary_dilation(label == mm.CLASS_ROAD, np.ones((5, 5), bool)) | (rendered[f"with_depth{f}"] > 100.0)
        assert np.all(near_road[changed]) and (label[changed] == mm.CLASS_ROAD).mean() > 0.95
        assert not np.array_equal(rendered[f"with_radiance{f}"], rendered[f"bare_radiance{f}"])
        changed_total += int(changed.sum())
    assert changed_total > 50


def test_patch_pixels_have_the_patch_albedo(rendered):
    world = rendered["world"]
    want = np.rint(255 * float(rendered["patch_albedo"])) / 255
    hits = total = 0
    for f in rendered["frames"]:
        proj = CAMERA.world_to_pixel(_patch_points(world, f), _pose(world, f))
        px = np.rint(proj.pixels[proj.valid]).astype(int)
        inside = (px[:, 0] >= 0) & (px[:, 0] < CAMERA.width_px) & (px[:, 1] >= 0) & (px[:, 1] < CAMERA.height_px)
        albedo = rendered[f"with_albedo{f}"][px[inside, 1], px[inside, 0]]
        hits += int(np.isclose(albedo, want, atol=0.6 / 255).sum())
        total += int(inside.sum())
    assert total >= 25 and hits >= 0.8 * total, (hits, total)
