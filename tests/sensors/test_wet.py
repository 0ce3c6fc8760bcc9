"""Markings and road under water (roadpred.sensors.nir.weather's wet model, in the GL and numpy shading).

One fresh subprocess (PyOpenGL fixes its platform on first import) renders the short scene of
test_nir.py at 160x120 px dry, damp, in rain (flat and structured markings) and in a drizzle; the
tests compare marking-to-asphalt contrast, the wheel tracks and the two shadings.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from roadpred.sensors.nir import weather as nw
from tests.sensors.test_nir import CAMERA, SCENE

REPO = Path(__file__).resolve().parents[2]
FRAMES = (40,)
#: name: (weather, markings overrides, shadings)
VARIANTS = {
    "dry": ({}, {}, ("gl",)),
    "damp": ({"wetness": 1.0}, {}, ("gl", "numpy")),
    "rain": ({"wetness": 1.0, "rain": 0.8}, {}, ("gl", "numpy")),
    "rain_structured": ({"wetness": 1.0, "rain": 0.8}, {"structured_share": 1.0}, ("gl",)),
    "drizzle": ({"wetness": 1.0, "rain": 0.25}, {}, ("gl",)),
}

CHILD = textwrap.dedent(
    """
    import sys
    import numpy as np
    from roadpred.sensors.nir import backend
    backend.use_backend("egl")
    from roadpred.sensors.nir import weather as nw
    from roadpred.records.camera import CameraModel, camera_position_ego, ego_to_world_matrix
    from roadpred.sensors.nir.renderer import NirRenderer, ego_pose_at
    from roadpred.world.world import build_world
    from tests.conftest import make_scene

    inf = float("inf")
    camera = CameraModel(**{camera!r})
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px)
    out = {{}}
    for name, (weather, markings, shadings) in {variants!r}.items():
        world = build_world(make_scene(**{scene!r}, weather=weather, markings={{"quality": "good", **markings}}))
        for shading in shadings:
            nr = NirRenderer(world, camera, renderer, shading=shading)
            for f in {frames!r}:
                key = f"{{name}}_{{shading}}_{{f}}"
                layers = nr.render_layers(f, attributes=True)
                out["radiance_" + key] = layers.radiance
                out["nir_" + key] = nr.render(f)[0]
                if name == "dry":
                    depth = layers.depth
                    out[f"depth_{{f}}"], out[f"label_{{f}}"], out[f"retro_{{f}}"] = depth, layers.label, layers.retro_mcd
                    ego = nr._geometry.ray_ego * depth.ravel()[None, :]  # camera-relative, ego axes
                    ego = ego + np.asarray(camera_position_ego(camera), float).reshape(3, 1)
                    m = ego_to_world_matrix(ego_pose_at(world, f))
                    xy = (m[:2, :3] @ ego + m[:2, 3:]).T
                    _, lateral = world.road.to_frenet(xy)
                    out[f"track_{{f}}"] = nw.wheel_tracks(lateral, world.road.lane_width_m).reshape(depth.shape)
            nr.close()
    renderer.delete()
    np.savez(sys.argv[1], **out)
    """
)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("wet") / "render.npz"
    source = CHILD.format(camera={f: getattr(CAMERA, f) for f in CAMERA.__dataclass_fields__}, variants=VARIANTS,
                          scene=SCENE, frames=FRAMES)
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    result = subprocess.run([sys.executable, "-c", source, str(out)], cwd=REPO, env=env, capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    with np.load(out) as data:
        return {key: data[key] for key in data.files}


def _masks(r: dict, f: int, lo: float = 6.0, hi: float = 25.0) -> dict[str, np.ndarray]:
    from roadpred.sensors.nir import meshes as mm

    depth, label, retro = r[f"depth_{f}"], r[f"label_{f}"], r[f"retro_{f}"]
    band = (depth >= lo) & (depth < hi) & (label == mm.CLASS_ROAD)
    asphalt = band & (retro < 25.0)
    return {"paint": band & (retro > 60.0), "asphalt": asphalt, "track": asphalt & (r[f"track_{f}"] > 0.95),
            "between": asphalt & (r[f"track_{f}"] < 0.05)}


def _contrast(r: dict, name: str) -> float:
    """Mean paint minus mean asphalt luminance [cd m^-2] over FRAMES, 6..25 m (what the lane detector's
    ridge filter sees after a fixed exposure)."""
    paint, asphalt = [], []
    for f in FRAMES:
        m, rad = _masks(r, f), r[f"radiance_{name}_gl_{f}"]
        paint.append(rad[m["paint"]])
        asphalt.append(rad[m["asphalt"]])
    return float(np.concatenate(paint).mean() - np.concatenate(asphalt).mean())


def test_marking_contrast_falls_from_dry_to_damp_to_rain(rendered: dict) -> None:
    dry, damp, rain = (_contrast(rendered, n) for n in ("dry", "damp", "rain"))
    assert dry > damp > rain, (dry, damp, rain)
    assert rain > 0.0  # flat markings in rain fade but are still measured above the asphalt (RR0)


def test_structured_markings_keep_their_contrast_in_rain(rendered: dict) -> None:
    flat, structured = _contrast(rendered, "rain"), _contrast(rendered, "rain_structured")
    assert structured > 2.0 * flat, (flat, structured)


def _track_ratio(r: dict, name: str) -> float:
    """(luminance in the wheel tracks / between them) wet over the same dry: > 1 means lighter tracks."""
    out = []
    for f in FRAMES:
        m = _masks(r, f)
        assert m["track"].sum() > 30 and m["between"].sum() > 30, f  # the test sees both
        wet, dry = r[f"radiance_{name}_gl_{f}"], r[f"radiance_dry_gl_{f}"]
        out.append((wet[m["track"]] / dry[m["track"]]).mean() / (wet[m["between"]] / dry[m["between"]]).mean())
    return float(np.mean(out))


def test_wheel_tracks_dry_first_on_a_damp_road_and_hold_water_in_rain(rendered: dict) -> None:
    assert _track_ratio(rendered, "damp") > 1.1  # lighter: tyres squeezed the water out
    assert _track_ratio(rendered, "drizzle") < 0.9  # darker: the ruts hold a film sooner


@pytest.mark.parametrize("case", ["damp", "rain"])
def test_gl_and_numpy_agree_under_water(rendered: dict, case: str) -> None:
    ddn = np.concatenate([np.abs(rendered[f"nir_{case}_gl_{f}"].astype(int)
                                 - rendered[f"nir_{case}_numpy_{f}"].astype(int)).ravel() for f in FRAMES])
    assert ddn.mean() <= 0.5, ddn.mean()
    assert np.percentile(ddn, 99.9) <= 3
    for f in FRAMES:
        assert rendered[f"nir_{case}_gl_{f}"].std() > 5.0  # a real image


def test_marking_coefficient_moves_from_dry_to_rw_to_rr() -> None:
    dry, wet, rain = np.array([300.0]), np.array([30.0]), np.array([15.0])
    assert nw.marking_retro_mcd(dry, wet, rain, 0.0, 0.0)[0] == pytest.approx(300.0)
    assert nw.marking_retro_mcd(dry, wet, rain, 1.0, 0.0)[0] == pytest.approx(30.0)  # a damp film stays in the texture
    assert nw.marking_retro_mcd(dry, wet, rain, 0.5, 0.0)[0] == pytest.approx(165.0)
    assert nw.marking_retro_mcd(dry, wet, rain, 1.0, 1.0)[0] == pytest.approx(15.0)  # continuous film: RR
    sweep = [nw.marking_retro_mcd(dry, wet, rain, 1.0, r)[0] for r in np.linspace(0.0, 1.0, 21)]
    assert np.all(np.diff(sweep) <= 0.0)


def test_water_darkens_as_lekner_and_dorf_say() -> None:
    # r_e of water for Lambertian light ~0.066 (n = 1.333), internal ~0.47; a dark surface loses about half
    assert nw.WATER_MEAN_REFLECTANCE == pytest.approx(0.066, abs=0.003)
    assert nw.WATER_INTERNAL_REFLECTANCE == pytest.approx(0.475, abs=0.01)
    ratio = nw.wet_darkening(np.array([0.0, 0.1, 0.5, 1.0], np.float32))
    assert ratio[1] == pytest.approx(0.515, abs=0.01)
    assert np.all(np.diff(ratio) > 0.0) and ratio[-1] == pytest.approx(1.0 - nw.WATER_MEAN_REFLECTANCE, abs=1e-5)


def test_rr_is_not_brightened_near_the_car_but_dims_past_the_measuring_geometry() -> None:
    cos = np.cos(np.radians([60.0, 85.0, 88.5, 89.5])).astype(np.float32)
    paint = np.ones(4, bool)
    _, retro = nw.water_film(np.full(4, 0.5, np.float32), np.full(4, 20.0, np.float32), paint, cos,
                             np.full(4, 2.0, np.float32))
    assert retro[0] == pytest.approx(20.0) and retro[1] == pytest.approx(20.0)
    assert retro[3] < retro[2] < 20.0
