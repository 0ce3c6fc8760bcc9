"""Tests for roadpred.world.junctions and the junctions in markings, roadside, meshes, radar and the render.

Cited figures (JunctionsConfig): driveways 2.5 /km by default (between Fitzpatrick et al. 2008's
3 /mi = 1.9 /km and the HSM's 5 /mi = 3.1 /km base conditions), side roads 1 /km, angles 80-100 deg
(RAL 2012 preferred range), side roads 5.0-6.5 m wide (RASt 06 / RAL RQ 9), driveways 3-5 m (RLW).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pytest

from roadpred.errors import ConfigError
from roadpred.scene import scene_from_dict
from roadpred.scene.road import JunctionsConfig
from roadpred.sensors.nir.materials import Materials
from roadpred.sensors.radar import SOURCES, build_scatterers
from roadpred.world.geometry import build_centreline, layout_from_pieces
from roadpred.world.junctions import (
    END_MARGIN_M,
    junction_axis_points,
    junction_footprints,
    junction_geometry,
    sample_junctions,
)
from roadpred.world.markings import LINE_NAMES, build_markings
from roadpred.world.road import Road
from roadpred.world.roadside import KINDS, build_roadside
from roadpred.world.world import build_world
from tests.conftest import SMALL_CAMERA_SCENE, make_scene

REPO = Path(__file__).resolve().parents[2]
#: one side road to the right (leaning forward) and one driveway to the left, on a curving 400 m road
PLACED = [{"s_m": 150.0, "side": "right", "angle_deg": 80.0, "width_m": 6.0, "length_m": 60.0},
          {"s_m": 260.0, "side": "left", "kind": "driveway", "width_m": 4.0, "corner_radius_m": 5.0,
           "angle_deg": 100.0}]
PIECES = ({"kind": "straight", "length_m": 120.0}, {"kind": "clothoid", "length_m": 40.0, "end_radius_m": -250.0},
          {"kind": "arc", "length_m": 80.0, "radius_m": -250.0},
          {"kind": "clothoid", "length_m": 40.0, "end_radius_m": float("inf")}, {"kind": "straight", "length_m": 120.0})
ROADSIDE = {"post_spacing_m": 25.0, "guardrail_fraction": 1.0, "curb_fraction": 1.0, "trees_per_km": 300.0, "signs_per_km": 40.0,
            "buildings_per_km": 40.0}


def _scene(junctions: dict, **extra):
    return make_scene(road={"pieces": list(PIECES)}, junctions=junctions, roadside=ROADSIDE,
                      traffic={"oncoming_per_km": 0.0, "preceding": 0, "vru_per_km": 0.0}, **extra)


@pytest.fixture(scope="module")
def world():
    return build_world(_scene({"placed": PLACED}))


@pytest.fixture(scope="module")
def plain_world():
    return build_world(_scene({"enabled": False}))


def _road() -> Road:
    from roadpred.scene.road import PieceConfig

    pieces = layout_from_pieces(tuple(PieceConfig(**p) for p in PIECES))
    return Road(centreline=build_centreline(pieces, start_heading_rad=0.4), lane_width_m=3.25, shoulder_m=0.25)


# ------------------------------------------------------------------------------------------- sampling
def test_rates_per_km_match_the_config_over_many_long_roads() -> None:
    cfg = JunctionsConfig()
    counts = np.zeros(2)
    km = 0.0
    for seed in range(60):
        j = sample_junctions(cfg, 20000.0, np.random.default_rng(seed))
        counts += [j.of_kind("side_road").sum(), j.of_kind("driveway").sum()]
        km += (20000.0 - 2 * END_MARGIN_M) / 1000.0
    rate = counts / km
    # 1200 km: ~1200 side roads and ~3000 driveways, relative sd <= 3 % and 2 %
    assert rate[0] == pytest.approx(cfg.side_roads_per_km, rel=0.06)
    assert rate[1] == pytest.approx(cfg.driveways_per_km, rel=0.04)
    dense = JunctionsConfig(side_roads_per_km=2.0, driveways_per_km=8.0, min_spacing_m=50.0)
    n = sum(len(sample_junctions(dense, 20000.0, np.random.default_rng(s))) for s in range(10))
    assert n / (10 * 19.94) == pytest.approx(10.0, rel=0.03)  # the renewal process keeps the rate


def test_spacing_angles_widths_and_lengths_stay_in_their_ranges() -> None:
    cfg = JunctionsConfig()
    draws = [sample_junctions(cfg, 20000.0, np.random.default_rng(seed)) for seed in range(10)]
    gaps = np.concatenate([np.diff(d.s_m) for d in draws])  # ~700 gaps
    assert gaps.min() >= cfg.min_spacing_m
    assert gaps.mean() == pytest.approx(1000.0 / (cfg.side_roads_per_km + cfg.driveways_per_km), rel=0.08)
    # beyond the least spacing the gaps are exponential: their excess has sd = mean
    excess = gaps - cfg.min_spacing_m
    assert excess.std() == pytest.approx(excess.mean(), rel=0.12)
    j = draws[0]
    angle = np.rad2deg(j.angle_rad)
    assert angle.min() >= cfg.angle_min_deg and angle.max() <= cfg.angle_max_deg
    assert angle.mean() == pytest.approx(90.0, abs=1.0)
    side = j.of_kind("side_road")
    assert cfg.side_road_width_min_m <= j.width_m[side].min() and j.width_m[side].max() <= cfg.side_road_width_max_m
    assert cfg.driveway_width_min_m <= j.width_m[~side].min() and j.width_m[~side].max() <= cfg.driveway_width_max_m
    assert cfg.length_min_m <= j.length_m.min() and j.length_m.max() <= cfg.length_max_m
    assert set(np.unique(j.side)) == {-1, 1} and abs((j.side == 1).mean() - 0.5) < 0.1
    assert j.s_m.min() >= END_MARGIN_M and j.s_m.max() <= 20000.0 - END_MARGIN_M


def test_sampling_is_deterministic_per_seed_and_off_when_disabled() -> None:
    cfg = JunctionsConfig()
    a = sample_junctions(cfg, 5000.0, np.random.default_rng(11))
    b = sample_junctions(cfg, 5000.0, np.random.default_rng(11))
    c = sample_junctions(cfg, 5000.0, np.random.default_rng(12))
    for name in ("kind", "s_m", "side", "angle_rad", "width_m", "length_m", "corner_radius_m"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
    assert a.s_m.tobytes() != c.s_m.tobytes()
    assert len(sample_junctions(JunctionsConfig(enabled=False), 5000.0, np.random.default_rng(11))) == 0


def test_bad_junction_config_raises() -> None:
    with pytest.raises(ConfigError, match="min_spacing_m"):
        make_scene(junctions={"side_roads_per_km": 3.0, "driveways_per_km": 15.0, "min_spacing_m": 60.0})
    with pytest.raises(ConfigError, match="angle_min_deg"):
        make_scene(junctions={"angle_min_deg": 60.0})
    cfg = make_scene(junctions={"placed": [{"s_m": 900.0}]}).junctions
    with pytest.raises(ConfigError, match="off the road"):
        sample_junctions(cfg, 400.0, np.random.default_rng(0))


# ------------------------------------------------------------------------------------------- geometry
def test_geometry_meets_the_border_and_follows_the_axis() -> None:
    road = _road()
    j = sample_junctions(make_scene(junctions={"placed": PLACED}).junctions, road.length_m,
                         np.random.default_rng(0), road=road)
    for i in range(len(j)):
        g = junction_geometry(road, j, i)
        s, lat = road.to_frenet(g.grid[0], s_hint=np.full(g.grid.shape[1], j.s_m[i]))
        assert np.allclose(j.side[i] * lat, road.half_width_m - 0.05, atol=0.01)  # row 0 lies on the border
        assert np.allclose(np.sort(s)[[0, -1]], g.mouth_s, atol=0.05)
        axis = junction_axis_points(road, j, i, step_m=1.0)
        assert np.linalg.norm(axis[-1] - axis[0]) == pytest.approx(j.length_m[i], abs=1e-6)
        # far from the mouth the pavement is the side road's width about its axis
        far = g.grid[-1]
        assert np.linalg.norm(far[0] - far[-1]) == pytest.approx(j.width_m[i], abs=1e-6)
        assert np.abs(g.lateral_of(axis[len(axis) // 2:])).max() < 1e-9
        # the mouth is the width across the road plus both corner tangent lengths
        lo = j.width_m[i] / np.sin(j.angle_rad[i])
        assert lo < g.mouth_s[1] - g.mouth_s[0] < lo + 2 * j.corner_radius_m[i] / np.tan(np.deg2rad(40.0)) + 0.5


# ------------------------------------------------------------------------------- markings and roadside
def test_edge_line_is_absent_across_each_mouth_and_present_elsewhere(world, plain_world) -> None:
    mouths = junction_footprints(world.road, world.junctions)
    mk = world.markings
    for j in range(len(mouths)):
        line = LINE_NAMES.index("left_edge" if mouths.side[j] == 1 else "right_edge")
        sel = mk.line == line
        overlap = np.minimum(mk.s_end[sel], mouths.mouth_end_m[j]) - np.maximum(mk.s_start[sel], mouths.mouth_start_m[j])
        assert (overlap <= 1e-9).all()
        # the paint runs right up to the mouth on both ends (good paint: few worn-away runs)
        assert np.abs(mk.s_end[sel] - mouths.mouth_start_m[j]).min() < 1e-6
        assert np.abs(mk.s_start[sel] - mouths.mouth_end_m[j]).min() < 1e-6
    # elsewhere the paint is exactly the paint of the road without junctions
    plain = plain_world.markings
    cut = sum(plain.painted_length_m(n) - mk.painted_length_m(n) for n in ("left_edge", "right_edge"))
    assert cut == pytest.approx(float((mouths.mouth_end_m - mouths.mouth_start_m).sum()), rel=0.15)
    assert mk.painted_length_m("centre") == plain.painted_length_m("centre")


def test_no_roadside_object_in_a_mouth_or_on_a_junction(world, plain_world) -> None:
    mouths = junction_footprints(world.road, world.junctions)
    lin, obj = world.roadside.linear, world.roadside.objects
    for j in range(len(mouths)):
        on_side = lin.side == mouths.side[j]
        overlap = np.minimum(lin.s_end, mouths.mouth_end_m[j]) - np.maximum(lin.s_start, mouths.mouth_start_m[j])
        assert not (on_side & (overlap > 1e-9)).any()  # no guardrail or curb across the mouth
    post = obj.kind == KINDS.index("post")
    assert post.sum() > 20 and not mouths.in_mouth(obj.s[post], obj.side[post]).any()  # no post in a mouth
    assert not mouths.on_pavement(obj.s, obj.lateral_m, 0.5 * np.hypot(obj.length_m, obj.width_m)).any()
    # what stands away from the junctions is what the plain road has (cleared afterwards, not redrawn)
    plain = plain_world.roadside.objects
    far = ~mouths.on_pavement(plain.s, plain.lateral_m, 0.5 * np.hypot(plain.length_m, plain.width_m) + 1.0)
    far &= ~mouths.in_mouth(plain.s, plain.side)
    assert set(zip(plain.s[far], plain.lateral_m[far], strict=True)) <= set(zip(obj.s, obj.lateral_m, strict=True))
    assert len(obj) < len(plain)


def test_disabled_junctions_leave_the_world_as_before(world, plain_world) -> None:
    assert len(plain_world.junctions) == 0
    from roadpred.rng import component_rngs

    rngs = component_rngs(plain_world.seed)
    sc = plain_world.scene
    old_mk = build_markings(sc.markings, plain_world.road.length_m, sc.road.lane_width_m, rngs["markings"])
    old_rs = build_roadside(sc.roadside, plain_world.road.length_m, plain_world.road.half_width_m, rngs["roadside"])
    for a, b in ((old_mk, plain_world.markings), (old_rs.objects, plain_world.roadside.objects),
                 (old_rs.linear, plain_world.roadside.linear)):
        for name in a.__dataclass_fields__:
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    # junctions change only markings and roadside: road, drive and traffic are the same
    assert world.ego.x_m.tobytes() == plain_world.ego.x_m.tobytes()
    assert world.road.centreline.x.tobytes() == plain_world.road.centreline.x.tobytes()
    assert world.geometry_sha256() != plain_world.geometry_sha256()


def test_truth_road_course_ignores_the_junctions(world, plain_world) -> None:
    for f in (0, world.n_frames // 2):
        a, b = world.road_course(f), plain_world.road_course(f)
        for name in ("left_border", "right_border", "ego_lane_centre"):
            assert np.array_equal(a.lateral_m[name], b.lateral_m[name], equal_nan=True)


# ----------------------------------------------------------------------------------- meshes and radar
def test_junction_pavement_is_road_mesh_joined_to_the_border(world) -> None:
    from roadpred.sensors.nir import meshes as mm

    parts = mm.junction_meshes(world, Materials(), 2.0)
    assert len(parts) == len(world.junctions)
    for i, (_, v, f, col) in enumerate(parts):
        g = junction_geometry(world.road, world.junctions, i, step_m=2.0)
        s, _ = world.road.to_frenet(g.grid[0], s_hint=np.full(g.grid.shape[1], world.junctions.s_m[i]))
        z_road = world.road.centreline.height(s)
        assert np.allclose(v[: g.grid.shape[1], 2] - z_road, mm.MARKING_LIFT_M, atol=2e-3)  # on the road, lifted
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        assert (cross > 0).all()  # every triangle faces up, none degenerate
        assert 0.5 * cross.sum() == pytest.approx(_outline_area(g.outline()), rel=1e-6)  # no holes
        assert (col[:, 2] == 0).all()  # ground normal code
    chunks = mm.build_static_chunks(world)
    road_vertices = sum(len(c.mesh.vertices) for c in chunks if c.class_id == mm.CLASS_ROAD)
    assert road_vertices > sum(len(v) for _, v, _, _ in parts)


def _outline_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))


def test_radar_verge_scatterers_follow_the_side_road_edges_not_the_mouth(world, plain_world) -> None:
    cfg = world.scene.radar
    sc, plain = build_scatterers(world, cfg), build_scatterers(plain_world, cfg)
    verge = sc.source == SOURCES.index("verge")
    pts = np.column_stack([sc.x_m[verge], sc.y_m[verge]])
    edges = []
    for i in range(len(world.junctions)):
        g = junction_geometry(world.road, world.junctions, i, step_m=0.25)
        edges += [g.left_edge, g.right_edge]
    to_edges = np.linalg.norm(pts[:, None] - np.concatenate(edges)[None], axis=2).min(axis=1)
    main = pts[to_edges > 0.35]  # the main road's verge edge
    s, lat = world.road.to_frenet(main, s_hint=None)
    assert np.allclose(np.abs(lat), world.road.half_width_m + 0.1, atol=0.02)
    mouths = junction_footprints(world.road, world.junctions)
    assert not mouths.in_mouth(s, np.sign(lat)).any()  # none across a mouth
    for edge in edges:
        dist = np.linalg.norm(pts[:, None] - edge[None], axis=2)
        along = np.linalg.norm(np.diff(edge, axis=0), axis=1).sum()
        assert dist.min(axis=0)[:-5].max() < 0.6  # every part of the edge has a scatterer beside it (1 m apart)
        near = dist.min(axis=1) < 0.2
        assert near.sum() == pytest.approx(along / cfg.scatterer_spacing_m, rel=0.1)
    plain_verge = plain.source == SOURCES.index("verge")
    assert verge.sum() > plain_verge.sum()  # the side roads' edges are longer than the mouths they open


# -------------------------------------------------------------------------------------------- render
CHILD = textwrap.dedent(
    """
    import sys
    import numpy as np
    from roadpred.sensors.nir import backend
    backend.use_backend("egl")
    from roadpred.scene import scene_from_dict
    from roadpred.records.camera import CameraModel
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.world.junctions import junction_geometry
    from roadpred.world.world import build_world

    inf = float("inf")
    world = build_world(scene_from_dict({scene!r}, source="<test>"))
    c = world.scene.camera
    camera = CameraModel.from_hfov(c.hfov_deg, c.width_px, c.height_px, mount_x_m=c.mount_x_m,
                                   mount_height_m=c.mount_height_m, pitch_deg=c.pitch_deg)
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px)
    nr = NirRenderer(world, camera, renderer)
    s_ego = world.ego.s_road_m[world.frame_ticks]
    g = junction_geometry(world.road, world.junctions, 0, step_m=0.5)
    inner = g.grid[2:40, 3:-3].reshape(-1, 2)  # well inside the pavement, its first 20 m (many pixels)
    # verge and field beside the mouth, 2-8 m before and after it, 1-8 m beyond the border
    ds, dl = np.meshgrid(np.arange(2.0, 8.0, 0.5), np.arange(1.0, 8.0, 0.5))
    st = np.concatenate([g.mouth_s[0] - ds.ravel(), g.mouth_s[1] + ds.ravel()])
    lat = -(world.road.half_width_m + np.concatenate([dl.ravel(), dl.ravel()]))
    outside = world.road.centreline.offset_points(lat, st)
    out = {{}}
    # the side road seen from 22 m before its axis; the verge before its mouth from 34 m
    for name, xy, ahead_m in (("inner", inner, 22.0), ("outside", outside, 34.0)):
        frame = int(np.argmin(np.abs(s_ego - (world.junctions.s_m[0] - ahead_m))))
        out[name + "_label"], _ = nr.label_pass(frame)
        pose = nr.ego_pose(frame)
        s, _ = world.road.to_frenet(xy, s_hint=np.full(len(xy), world.junctions.s_m[0]), window_m=120.0)
        proj = camera.world_to_pixel(np.column_stack([xy, world.road.centreline.height(s)]), pose)
        out[name + "_px"], out[name + "_depth"] = proj.pixels, proj.depth_m
    renderer.delete()
    np.savez(sys.argv[1], **out)
    """
)


def test_rendered_label_shows_road_on_the_side_road(tmp_path: Path) -> None:
    data = tomllib.loads(SMALL_CAMERA_SCENE)
    data["junctions"] = {"placed": [{"s_m": 200.0, "side": "right", "angle_deg": 95.0, "width_m": 6.0,
                                     "length_m": 40.0}]}
    data["roadside"] = {"trees_per_km": 0.0, "buildings_per_km": 0.0, "signs_per_km": 0.0}
    data["traffic"] = {"oncoming_per_km": 0.0, "preceding": 0, "vru_per_km": 0.0}
    data["road"]["pieces"] = [{"kind": "straight", "length_m": 400.0}]
    scene_from_dict(data, source="<test>")  # valid
    out = tmp_path / "render.npz"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    done = subprocess.run([sys.executable, "-c", CHILD.format(scene=data), str(out)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=300)
    if done.returncode != 0 and "EGL" in done.stderr:
        pytest.skip(f"no EGL here: {done.stderr.strip().splitlines()[-1]}")
    assert done.returncode == 0, done.stderr
    r = np.load(out)

    def classes(name: str) -> np.ndarray:
        label = r[name + "_label"]
        h, w = label.shape
        # nearer than 20 m, where one pixel row of this 160x120 camera spans < 2 m of ground
        px, d = r[name + "_px"], r[name + "_depth"]
        ok = (d > 0.5) & (d < 20.0) & (px[:, 0] >= 0) & (px[:, 0] < w - 1) & (px[:, 1] >= 0) & (px[:, 1] < h - 1)
        return label[np.floor(px[ok, 1]).astype(int), np.floor(px[ok, 0]).astype(int)]

    inner = classes("inner")
    assert len(inner) > 200
    assert (inner == 1).mean() > 0.99  # the side road's pavement is labelled road
    outside = classes("outside")
    assert len(outside) > 10
    assert (outside == 1).mean() < 0.1  # beside it, the verge is not
