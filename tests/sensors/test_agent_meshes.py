"""Tests for roadpred.sensors.nir.agent_meshes: the road users' low-poly meshes and their place in the renderer.

Geometry checks rasterize each mesh's triangles orthographically (side, front, back, top views on a
1 cm grid, independent of GL); the render check draws a short scene with cars, a truck, pedestrians
and cyclists in a fresh subprocess (PyOpenGL fixes its platform on first import; see test_gl.py) with
both shadings and compares their labels, and the labels with the agents' projected boxes.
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
import trimesh
from scipy import ndimage
from scipy.spatial import ConvexHull

from roadpred.records.camera import CameraModel, EgoPose
from roadpred.sensors.nir import agent_meshes as am
from roadpred.sensors.nir import lights as nl
from roadpred.sensors.nir import meshes as mm
from roadpred.sensors.nir.materials import ALBEDO_RANGES, Materials
from roadpred.world.traffic import AGENT_KINDS
from roadpred.world.world import build_world
from tests.conftest import make_scene

REPO = Path(__file__).resolve().parents[2]
#: the extremes of roadpred.world.traffic's dimensions per kind (length, width, height) [m] (vans: none there)
DIMS = {"car": [(4.0, 1.7, 1.4), (5.0, 1.95, 1.6)], "van": [(5.0, 2.0, 2.0)],
        "truck": [(8.0, 2.5, 3.2), (12.0, 2.5, 3.8)], "pedestrian": [(0.5, 0.5, 1.55), (0.5, 0.5, 1.9)],
        "cyclist": [(1.8, 0.6, 1.75)]}
#: plausible share of the box's side rectangle the side silhouette covers
SIDE_FILL = {"car": (0.6, 0.9), "van": (0.7, 0.95), "truck": (0.7, 0.95), "pedestrian": (0.2, 0.6),
             "cyclist": (0.15, 0.5)}
CELL_M = 0.01
VIEWS = {"side": (0, 2), "front": (1, 2), "top": (0, 1)}  # (horizontal, vertical) axes of each view


def _silhouette(mesh: trimesh.Trimesh, axes: tuple[int, int], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(rows, cols) bool: grid cells of the box face spanned by ``axes`` whose centre a projected triangle covers."""
    i, j = axes
    nx, ny = int(round((hi[i] - lo[i]) / CELL_M)), int(round((hi[j] - lo[j]) / CELL_M))
    out = np.zeros((ny, nx), bool)
    tri = mesh.vertices[mesh.faces][:, :, [i, j]]
    tri = (tri - [lo[i], lo[j]]) / CELL_M - 0.5  # in cell-centre units
    for t in tri:
        c0, r0 = np.floor(t.min(axis=0)).astype(int)
        c1, r1 = np.ceil(t.max(axis=0)).astype(int)
        c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, nx - 1), min(r1, ny - 1)
        if c1 < c0 or r1 < r0:
            continue
        cc, rr = np.meshgrid(np.arange(c0, c1 + 1), np.arange(r0, r1 + 1))
        p = np.column_stack([cc.ravel(), rr.ravel()]).astype(float)
        a, b, c = t
        den = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
        if abs(den) < 1e-12:
            continue
        w0 = ((b[1] - c[1]) * (p[:, 0] - c[0]) + (c[0] - b[0]) * (p[:, 1] - c[1])) / den
        w1 = ((c[1] - a[1]) * (p[:, 0] - c[0]) + (a[0] - c[0]) * (p[:, 1] - c[1])) / den
        inside = (w0 >= -1e-9) & (w1 >= -1e-9) & (1.0 - w0 - w1 >= -1e-9)
        out[rr.ravel()[inside], cc.ravel()[inside]] = True
    return out


def _box(length: float, width: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    return np.array([-0.5 * length, -0.5 * width, 0.0]), np.array([0.5 * length, 0.5 * width, height])


CASES = [(kind, dims) for kind, all_dims in DIMS.items() for dims in all_dims]


@pytest.mark.parametrize(("kind", "dims"), CASES)
def test_mesh_lies_inside_its_box_and_fills_a_plausible_share(kind: str, dims: tuple) -> None:
    mesh = am.agent_mesh(kind, *dims, Materials(), np.random.default_rng(3))
    lo, hi = _box(*dims)
    assert (mesh.vertices >= lo - 1e-9).all() and (mesh.vertices <= hi + 1e-9).all()
    assert np.isclose(mesh.vertices[:, 2].min(), 0.0, atol=0.01)  # it stands on the road
    assert np.isclose(mesh.vertices[:, 2].max(), dims[2], atol=0.03 * dims[2])
    assert 20 <= len(mesh.faces) <= 600  # low poly
    side = _silhouette(mesh, VIEWS["side"], lo, hi)
    low, high = SIDE_FILL[kind]
    assert low <= side.mean() <= high, f"{kind}: side silhouette {side.mean():.2f} of the box"


@pytest.mark.parametrize(("kind", "dims"), CASES)
def test_parts_are_closed_and_wound_outwards(kind: str, dims: tuple) -> None:
    for v, f, albedo, retro in am.agent_parts(kind, *dims, Materials(), np.random.default_rng(3)):
        part = trimesh.Trimesh(v, f, process=True)
        assert part.is_watertight and part.volume > 0.0  # closed, normals outwards (the label pass culls)
        assert 0.0 <= albedo <= 1.0 and retro >= 0.0


@pytest.mark.parametrize("kind", ["car", "van", "truck", "pedestrian"])
def test_no_holes_seen_from_front_back_side_and_top(kind: str) -> None:
    dims = DIMS[kind][-1]
    mesh = am.agent_mesh(kind, *dims, Materials())
    lo, hi = _box(*dims)
    for name, axes in VIEWS.items():  # an orthographic view from either side shows the same silhouette
        sil = _silhouette(mesh, axes, lo, hi)
        filled = ndimage.binary_fill_holes(sil)
        assert (filled & ~sil).sum() * CELL_M ** 2 < 1e-3, f"{kind} {name}: a hole of {(filled & ~sil).sum()} cells"
        labels, n = ndimage.label(sil)
        assert n == 1 or np.bincount(labels.ravel())[1:].max() > 0.98 * sil.sum(), f"{kind} {name}: parts float apart"


def test_meshes_are_deterministic_per_seed_and_paint_varies_per_agent() -> None:
    m = Materials()
    a = am.agent_mesh("car", 4.5, 1.8, 1.5, m, np.random.default_rng(7))
    b = am.agent_mesh("car", 4.5, 1.8, 1.5, m, np.random.default_rng(7))
    assert a.vertices.tobytes() == b.vertices.tobytes()
    assert a.visual.vertex_colors.tobytes() == b.visual.vertex_colors.tobytes()
    paints = np.array([am.paint_albedo(np.random.default_rng(s)) for s in range(400)])
    lo, hi = ALBEDO_RANGES["vehicle_albedo"]  # the cited range of vehicle paint
    assert lo <= paints.min() and paints.max() <= hi and paints.std() > 0.15
    share, white_lo, white_hi = am.paint_ranges()[0]
    assert am.PAINT_COLOURS[0][0] == "white" and white_lo > 0.5
    assert abs(np.mean((paints >= white_lo) & (paints <= white_hi)) - share) < 0.08  # colour shares respected
    plain = am.agent_mesh("car", 4.5, 1.8, 1.5, m)  # no generator: the sequence's vehicle albedo
    body = round(255 * m.vehicle_albedo)
    assert (plain.visual.vertex_colors[:, 0] == body).mean() > 0.1
    assert not (a.visual.vertex_colors[:, 0] == body).any()  # a drawn paint (seed 7: not the default)


def test_materials_reach_the_vertex_colours() -> None:
    m = Materials()
    mesh = am.agent_mesh("car", 4.5, 1.8, 1.5, m, np.random.default_rng(1))
    albedo, retro, code = mm.decode_attributes(mesh.visual.vertex_colors[:, :3])
    assert set(np.unique(code)) <= {0, mm.FACING_CODE} and (code == mm.FACING_CODE).mean() > 0.5
    # plates and rear reflectors are retroreflective, the rest is not
    encoded = min(max(m.vehicle_reflector_retro_mcd, m.plate_retro_mcd), mm.RETRO_MAX_MCD)  # G saturates
    assert np.isclose(retro.max(), encoded, rtol=0.02) and (retro > 0).mean() < 0.2
    for value in (m.tyre_albedo, m.vehicle_glass_albedo, m.plate_albedo):
        assert np.isclose(albedo, value, atol=0.5 / 255).any()
    top = (mesh.vertices[mesh.faces][:, :, 2] > 1.5 - 1e-6).all(axis=1)
    assert top.any() and (code[mesh.faces[top]] == 0).all()  # the roof faces up
    assert (mesh.vertices[code == 0, 2] > 0.4).all()  # no side face is coded "up"


def _exit_along(v: np.ndarray, f: np.ndarray, p: np.ndarray, sign: float) -> float | None:
    """Where the line through ``p`` along x leaves the convex part (v, f) towards ``sign`` x, as ``sign * x``;
    None if the line misses it."""
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    c = np.einsum("ij,ij->i", n, v[f[:, 0]]) - n @ p
    d = sign * n[:, 0]
    parallel = np.abs(d) < 1e-12
    if (c[parallel] < -1e-9).any():
        return None
    t_max = np.min(c[d > 1e-12] / d[d > 1e-12])
    t_min = np.max(c[d < -1e-12] / d[d < -1e-12])
    return float(sign * p[0] + t_max) if t_min <= t_max + 1e-9 else None


@pytest.mark.parametrize("kind", ["car", "van", "truck", "cyclist"])
def test_lamps_sit_on_their_housings(kind: str) -> None:
    dims = DIMS[kind][0]
    parts = am.agent_parts(kind, *dims, Materials())
    head, tail = am.lamp_points(kind, dims[0], dims[1])
    assert len(head) == len(tail) == (1 if kind == "cyclist" else 2)
    lo, hi = _box(*dims)
    for p, sign in itertools.chain(((p, 1.0) for p in head), ((p, -1.0) for p in tail)):
        assert (p >= lo).all() and (p <= hi).all()
        # the parts seen along x through the lamp point: one ends exactly there (the housing's face), none beyond
        ends = [e for v, f, _, _ in parts if (e := _exit_along(v, f, p, sign)) is not None]
        assert np.isclose(max(ends), sign * p[0], atol=1e-9), (kind, p, max(ends))


def test_nir_lights_read_the_lamp_points() -> None:
    poses = np.array([[20.0, 0.0, 0.0, 0.0], [40.0, 3.0, 0.0, np.pi], [30.0, -4.0, 0.0, np.pi]])
    kind = np.array([AGENT_KINDS.index(k) for k in ("car", "truck", "cyclist")])
    length, width = np.array([4.5, 10.0, 1.8]), np.array([1.8, 2.5, 0.6])
    lamps, _ = nl.oncoming_lamps(kind, poses, length, width, 0.0)
    truck_head, _ = am.lamp_points("truck", 10.0, 2.5)
    cycle_head, _ = am.lamp_points("cyclist", 1.8, 0.6)
    expected = np.vstack([[40.0, 3.0, 0.0] - truck_head * [1, 1, -1], [30.0, -4.0, 0.0] - cycle_head * [1, 1, -1]])
    assert np.allclose(np.sort(lamps, axis=0), np.sort(expected, axis=0))
    tails = nl.tail_lamps(kind, poses, length, width, 0.0)
    _, car_tail = am.lamp_points("car", 4.5, 1.8)
    assert np.allclose(np.sort(tails, axis=0), np.sort(car_tail + [20.0, 0.0, 0.0], axis=0))


def test_unknown_kind_is_refused() -> None:
    with pytest.raises(ValueError, match="agent kind must be one of"):
        am.agent_mesh("tram", 20.0, 2.5, 3.5, Materials())


# ----------------------------------------------------------------------------------- the renderer
CAMERA = CameraModel.from_hfov(48.0, 256, 192, pitch_deg=1.5)
#: a straight road busy with cars, a truck, pedestrians and cyclists (seed 2: all kinds near the ego by frame 81)
SCENE = dict(
    seed=2, road={"pieces": [{"kind": "straight", "length_m": 300.0}]},
    roadside={"post_spacing_m": None, "guardrail_fraction": 0.0, "trees_per_km": 0.0, "signs_per_km": 0.0,
              "buildings_per_km": 0.0},
    traffic={"oncoming_per_km": 12.0, "preceding": 2, "vru_per_km": 30.0}, ego={"speed_kmh": 50.0},
)
FRAMES = (81, 90)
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

    world = build_world(make_scene(**{scene!r}))
    camera = CameraModel(**{camera!r})
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px)
    out = {{}}
    for shading in ("gl", "numpy", "gl_again"):
        nr = NirRenderer(world, camera, renderer, shading=shading[:2] if shading != "numpy" else "numpy")
        for f in {frames!r}[-1:] if shading == "gl_again" else {frames!r}:
            nir, label, depth = nr.render(f)
            out.update({{f"nir_{{shading}}_{{f}}": nir, f"label_{{shading}}_{{f}}": label,
                        f"depth_{{shading}}_{{f}}": depth}})
        nr.close()
        del nr
    renderer.delete()
    np.savez(sys.argv[1], **out)
    """
)


@pytest.fixture(scope="module")
def traffic_world():
    return build_world(make_scene(**SCENE))


@pytest.fixture(scope="module")
def traffic_render(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("agents") / "render.npz"
    source = CHILD.format(scene=SCENE, camera={f: getattr(CAMERA, f) for f in CAMERA.__dataclass_fields__},
                          frames=FRAMES)
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    result = subprocess.run([sys.executable, "-c", source, str(out)], cwd=REPO, env=env, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    with np.load(out) as data:
        return {key: data[key] for key in data.files}


def _agent_hulls(world, frame: int) -> list[tuple[int, np.ndarray, float, float]]:
    """(class id, signed pixel distance (H, W) outside the projected box (< 0 inside), hull area [px], nearest
    corner depth [m]) of every active agent whose box lies wholly in front of the camera."""
    k = int(world.frame_ticks[frame])
    tr = world.traffic
    e = world.ego
    pose = EgoPose(e.x_m[k], e.y_m[k], e.z_m[k], e.heading_rad[k], e.pitch_rad[k], e.roll_rad[k])
    vv, uu = np.mgrid[0: CAMERA.height_px, 0: CAMERA.width_px]
    pixels = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    out = []
    for a in np.flatnonzero(tr.active[k]):
        centre = np.array([tr.x_m[k, a], tr.y_m[k, a]])
        s, _ = world.road.to_frenet(centre[None])
        z = float(world.road.centreline.height(s)[0])
        yaw = tr.heading_rad[k, a]
        rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        corners = np.array([[*(centre + rot @ [dx * tr.length_m[a], dy * tr.width_m[a]]), z + dz * tr.height_m[a]]
                            for dx, dy, dz in itertools.product([-0.5, 0.5], [-0.5, 0.5], [0.0, 1.0])])
        proj = CAMERA.world_to_pixel(corners, pose)
        if not proj.valid.all():
            continue
        hull = ConvexHull(proj.pixels)
        dist = (pixels @ hull.equations[:, :2].T + hull.equations[:, 2]).max(axis=1).reshape(CAMERA.height_px, -1)
        out.append((int(tr.class_id[a]), dist, float(hull.volume), float(proj.depth_m.min())))
    return out


def test_both_shadings_label_the_agent_meshes_alike_and_deterministically(traffic_render: dict) -> None:
    for f in FRAMES:
        for key in ("label", "depth"):
            assert traffic_render[f"{key}_gl_{f}"].tobytes() == traffic_render[f"{key}_numpy_{f}"].tobytes(), (key, f)
        ddn = np.abs(traffic_render[f"nir_gl_{f}"].astype(int) - traffic_render[f"nir_numpy_{f}"].astype(int))
        assert ddn.mean() <= 0.5
    f = FRAMES[-1]
    for key in ("nir", "label", "depth"):  # a second renderer: the same meshes, the same paint
        assert traffic_render[f"{key}_gl_{f}"].tobytes() == traffic_render[f"{key}_gl_again_{f}"].tobytes(), key


def test_vehicle_and_vru_pixels_lie_in_their_agents_boxes(traffic_world, traffic_render: dict) -> None:
    seen = {mm.CLASS_VEHICLE: 0, mm.CLASS_VRU: 0}
    for f in FRAMES:
        label = traffic_render[f"label_gl_{f}"]
        hulls = _agent_hulls(traffic_world, f)
        for cid in seen:
            mask = label == cid
            inside = np.zeros(label.shape, bool)
            for c, dist, _, _ in hulls:
                inside |= (dist < 1.0) if c == cid else False
            assert mask.any() and not mask[~inside].any(), (f, cid)  # each class only inside its own agents' boxes
        for i, (cid, dist, area, depth) in enumerate(hulls):
            others = [h for j, h in enumerate(hulls) if j != i and h[3] < depth]
            if area < 150 or any(((h[1] < 1.0) & (dist < 1.0)).any() for h in others):
                continue  # too small or partly hidden by a nearer agent
            share = (label[dist < -1.0] == cid).mean()
            low = 0.55 if cid == mm.CLASS_VEHICLE else 0.12
            assert low <= share <= 0.97, (f, cid, area, share)  # a shape, not a box, yet filling it plausibly
            seen[cid] += 1
    assert seen[mm.CLASS_VEHICLE] >= 1 and seen[mm.CLASS_VRU] >= 1, seen
