"""Tests for roadpred.sensors.nir.materials: the draws stay inside the cited ranges, and the rendered ground
brightness under the low beam follows the reflectance ordering of the cited spectra.

The rendering runs in one fresh subprocess (PyOpenGL fixes its platform on first import; see
test_gl.py): every shipped scene A-E (its road cut to :data:`ROAD_M` for speed; materials, roadside
and weather as shipped) at 320x240 px, two frames, plus variants of the same world without lying
snow's materials and without water, so each pixel's material and weather state is known from the
renderer's own attribute layers (never from the scene's name).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from roadpred.scene import load_scene
from roadpred.sensors.nir import materials as mt
from roadpred.sensors.nir import meshes as mm
from tests.conftest import SCENES, make_scene

REPO = Path(__file__).resolve().parents[2]
SHIPPED = ("A_regular", "B_wet", "C_rain", "D_snow", "E_bad_markings")
#: frames rendered per scene, and the road length the scenes are cut to [m]
FRAMES = (10, 40)
ROAD_M = 300.0
#: camera depth band compared [m]: inside the low beam's reach, beyond the bonnet's foreground
BAND_M = (8.0, 25.0)
#: fewest pixels of each material for a pair to count as occurring in a scene
MIN_PIXELS = 300
#: radiance without snow's reflectance over radiance, at most for snow-covered and at least for bare
#: pixels (bare pixels still change by the optics' veiling glare of the snow elsewhere, ~1-4 %)
COVERED_RATIO, BARE_RATIO = 0.8, 0.9
#: image cells [px] in which two materials are compared, and the fewest pixels of each in a cell
CELL_PX, MIN_CELL_PIXELS = 16, 5


# ------------------------------------------------------------------------------------------ the draws
def _scenes():
    yield None
    for name in SHIPPED:
        yield load_scene(SCENES / f"{name}.toml")
    yield make_scene(roadside={"vegetation": "dry"}, surface={"age_years": 0.0})
    yield make_scene(surface={"age_years": 40.0, "course": "concrete"})


def test_every_field_has_a_range_and_draws_stay_inside_it():
    names = {f for f in mt.Materials.__dataclass_fields__}
    for scene in _scenes():
        ranges = mt.material_ranges(scene)
        assert set(ranges) == names
        for seed in range(40):
            m = mt.sample_materials(np.random.default_rng(seed), scene)
            for name, (lo, hi) in ranges.items():
                value = getattr(m, name)
                assert lo - 1e-12 <= value <= hi + 1e-12, (scene and scene.name, seed, name, value, lo, hi)
            for ground in mt.GROUNDS:  # one backscatter k per sequence for all grounds
                assert getattr(m, f"{ground}_retro_mcd") == pytest.approx(
                    m.ground_backscatter_mcd * getattr(m, f"{ground}_albedo"))


def test_defaults_lie_inside_the_ranges():
    m = mt.Materials()
    for name, (lo, hi) in mt.material_ranges(None).items():
        assert lo <= getattr(m, name) <= hi, name


def test_draws_are_deterministic_per_seed():
    scene = load_scene(SCENES / "D_snow.toml")
    a = mt.sample_materials(np.random.default_rng(5), scene)
    assert a == mt.sample_materials(np.random.default_rng(5), scene)
    assert a != mt.sample_materials(np.random.default_rng(6), scene)
    assert mt.sample_materials(np.random.default_rng(5)) == mt.sample_materials(np.random.default_rng(5))


def test_takes_as_many_draws_from_the_look_stream_as_before():
    """The look's later draws (beam, exposure, noise levels) are those of a generator that gave the
    materials exactly LOOK_DRAWS doubles."""
    for scene in (None, load_scene(SCENES / "A_regular.toml")):
        used, reference = np.random.default_rng(11), np.random.default_rng(11)
        mt.sample_materials(used, scene)
        reference.uniform(size=mt.LOOK_DRAWS)
        assert used.random(4).tolist() == reference.random(4).tolist()


def test_scene_sets_vegetation_and_asphalt_age():
    dry = make_scene(roadside={"vegetation": "dry"})
    green = make_scene(roadside={"vegetation": "green"})
    for seed in range(20):
        assert mt.sample_materials(np.random.default_rng(seed), dry).verge_albedo <= mt.VEGETATION_ALBEDO["dry"][1]
        assert mt.sample_materials(np.random.default_rng(seed), green).verge_albedo >= mt.VEGETATION_ALBEDO["green"][0]
    # same draws, older road: lighter asphalt (binder oxidized and worn), never lighter than fully aged
    ages = (0.0, 2.0, 8.0, 20.0, 40.0)
    albedo = [mt.sample_materials(np.random.default_rng(3), make_scene(surface={"age_years": a})).asphalt_albedo
              for a in ages]
    assert np.all(np.diff(albedo) > 0.0) and albedo[-1] <= mt.ASPHALT_AGED_ALBEDO[1]
    new = mt.sample_materials(np.random.default_rng(3), make_scene(surface={"age_years": 0.0}))
    assert new.asphalt_albedo == pytest.approx(new.asphalt_new_albedo)


def test_aging_curve_known_values_and_bad_age():
    assert mt.aged_asphalt_albedo(0.0, 0.05, 0.2, 5.0) == pytest.approx(0.05)
    assert mt.aged_asphalt_albedo(5.0, 0.05, 0.2, 5.0) == pytest.approx(0.05 + 0.15 * (1.0 - np.exp(-1.0)))
    assert mt.aged_asphalt_albedo(1e3, 0.05, 0.2, 5.0) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="age_years"):
        mt.aged_asphalt_albedo(-1.0, 0.05, 0.2, 5.0)


def test_cited_reflectance_ordering_of_the_ranges():
    """The ranges themselves keep the ordering of the cited spectra: snow > dry grass > aged asphalt >
    new asphalt > bitumen (every draw, not only on average)."""
    r = mt.material_ranges(None)
    assert r["snow_albedo"][0] > mt.VEGETATION_ALBEDO["dry"][1]
    assert mt.VEGETATION_ALBEDO["dry"][0] > mt.ASPHALT_AGED_ALBEDO[1]
    assert min(r["gravel_albedo"][0], r["soil_albedo"][0]) > r["asphalt_new_albedo"][1]
    assert r["asphalt_new_albedo"][0] > r["bitumen_albedo"][0] and r["asphalt_new_albedo"][1] > r["bitumen_albedo"][1]


# ----------------------------------------------------------------------------------- rendered ordering
CHILD = textwrap.dedent(
    """
    import sys
    from dataclasses import replace
    import numpy as np
    from roadpred.sensors.nir import backend
    backend.use_backend("egl")
    from roadpred.scene import load_scene, scene_from_dict
    from roadpred.records.camera import CameraModel
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.sensors.nir.look import look_rng, sample_look, with_materials
    from roadpred.world.world import build_world

    camera = CameraModel.from_hfov(48.0, 320, 240, pitch_deg=1.5)
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px)
    out = {{}}
    for name in {names!r}:
        data = load_scene(sys.argv[2] + "/" + name + ".toml").model_dump()
        data["road"]["length_m"] = {road_m!r}
        scene = scene_from_dict(data)
        world = build_world(scene)
        look = sample_look(look_rng(world.seed), scene)
        variants = {{"": look}}
        if scene.weather.snow_cover > 0.0:  # the same look with snow that reflects nothing
            variants["nosnow"] = with_materials(look, snow_albedo=0.0, snow_retro_mcd=0.0)
        for key, vlook in variants.items():
            nr = NirRenderer(world, camera, renderer, look=vlook)
            for f in {frames!r}:
                layers = nr.render_layers(f, attributes=True)
                out[f"{{name}}_{{f}}_radiance{{key}}"] = layers.radiance
                if key == "":
                    for part in ("label", "depth", "albedo", "retro_mcd"):
                        out[f"{{name}}_{{f}}_{{part}}"] = getattr(layers, part)
            if key == "" and (nr.weather.wetness > 0.0 or nr.weather.rain > 0.0):
                nr.weather = replace(nr.weather, wetness=0.0, rain=0.0)  # the same world dried
                for f in {frames!r}:
                    out[f"{{name}}_{{f}}_radiancedry"] = nr.render_layers(f).radiance
            nr.close()
        m = look.materials
        out[name + "_materials"] = np.array([getattr(m, k) for k in {fields!r}])
    renderer.delete()
    np.savez(sys.argv[1], **out)
    """
)
FIELDS = ("asphalt_albedo", "asphalt_retro_mcd", "verge_albedo", "verge_retro_mcd", "gravel_albedo",
          "gravel_retro_mcd", "soil_albedo", "soil_retro_mcd")


@pytest.fixture(scope="module")
def renders(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("materials") / "renders.npz"
    source = CHILD.format(names=SHIPPED, frames=FRAMES, fields=FIELDS, road_m=ROAD_M)
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, "-c", source, str(out), str(SCENES)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        pytest.fail(f"rendering child failed:\n{proc.stderr[-3000:]}")
    with np.load(out) as data:
        return dict(data)


def _quantized(albedo: float, retro_mcd: float) -> tuple[float, float]:
    """The decoded attribute values a mesh of these materials carries (8-bit vertex colours)."""
    col = mm.encode_attributes(np.array([albedo]), np.array([retro_mcd]), np.zeros(1, np.uint8))
    a, r, _ = mm.decode_attributes(col[None, :, :3])
    return float(a.ravel()[0]), float(r.ravel()[0])


def _material_mask(r: dict, key: str, class_id: int, albedo: float, retro_mcd: float) -> np.ndarray:
    """Pixels of class ``class_id`` in the depth band whose (resolved, unblended) attributes are exactly
    the material's: anti-aliased edges and other materials are left out."""
    qa, qr = _quantized(albedo, retro_mcd)
    depth = r[f"{key}_depth"]
    return ((r[f"{key}_label"] == class_id) & (np.abs(r[f"{key}_albedo"] - qa) < 1e-5)
            & (np.abs(r[f"{key}_retro_mcd"] - qr) < 1e-4 * max(qr, 1.0)) & (depth > BAND_M[0]) & (depth < BAND_M[1]))


def _pooled(r: dict, name: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per material state of scene ``name``: the radiance [cd m^-2] of its pixels over all frames and
    each pixel's image cell (frame, :data:`CELL_PX` block), so states are compared in the same viewing
    directions, i.e. under the same headlamp intensity (the beam falls off towards the verge)."""
    m = dict(zip(FIELDS, r[name + "_materials"], strict=True))
    pools: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for i, f in enumerate(FRAMES):
        key = f"{name}_{f}"
        rad = r[f"{key}_radiance"]
        rows, cols = np.indices(rad.shape)
        cells = (i * 10_000 + (rows // CELL_PX) * 100 + cols // CELL_PX).astype(np.int64)

        def add(state: str, values: np.ndarray, mask: np.ndarray, cells=cells) -> None:
            pools.setdefault(state, []).append((values[mask], cells[mask]))

        snowless = r.get(f"{key}_radiancenosnow")
        if snowless is None:
            covered, bare = np.zeros(rad.shape, bool), np.ones(rad.shape, bool)
        else:  # lying snow reflects most of the light here / nothing but glare from elsewhere
            covered, bare = snowless < COVERED_RATIO * rad, snowless > BARE_RATIO * rad
        asphalt = _material_mask(r, key, mm.CLASS_ROAD, m["asphalt_albedo"], m["asphalt_retro_mcd"])
        grounds = {"grass": _material_mask(r, key, mm.CLASS_BACKGROUND, m["verge_albedo"], m["verge_retro_mcd"]),
                   "gravel": _material_mask(r, key, mm.CLASS_BACKGROUND, m["gravel_albedo"], m["gravel_retro_mcd"]),
                   "soil": _material_mask(r, key, mm.CLASS_BACKGROUND, m["soil_albedo"], m["soil_retro_mcd"])}
        add("asphalt", rad, asphalt & bare)
        if f"{key}_radiancedry" in r:
            add("asphalt_dried", r[f"{key}_radiancedry"], asphalt & bare)
        for ground, mask in grounds.items():
            add(ground, rad, mask & bare)
        add("snow", rad, covered & (asphalt | grounds["grass"] | grounds["gravel"] | grounds["soil"]))
    return {state: (np.concatenate([v for v, _ in parts]), np.concatenate([c for _, c in parts]))
            for state, parts in pools.items()}


def _matched_means(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
                   ) -> tuple[float, float, int]:
    """Mean radiance of two states over the image cells where both have >= :data:`MIN_CELL_PIXELS`
    pixels, each cell weighted by the smaller count; and the pixels of the smaller state in those cells."""
    (va, ca), (vb, cb) = a, b
    cells = np.union1d(ca, cb)
    ia, ib = np.searchsorted(cells, ca), np.searchsorted(cells, cb)
    na, nb = np.bincount(ia, minlength=len(cells)), np.bincount(ib, minlength=len(cells))
    shared = (na >= MIN_CELL_PIXELS) & (nb >= MIN_CELL_PIXELS)
    if not shared.any():
        return 0.0, 0.0, 0
    w = np.minimum(na, nb)[shared].astype(float)
    ma = np.bincount(ia, va, minlength=len(cells))[shared] / na[shared]
    mb = np.bincount(ib, vb, minlength=len(cells))[shared] / nb[shared]
    return float(w @ ma / w.sum()), float(w @ mb / w.sum()), int(min(na[shared].sum(), nb[shared].sum()))


#: gravel and soil are compared with asphalt only where their drawn reflectance is this much higher
CLEAR_RATIO = 1.5
#: (brighter, darker) material states, after the reflectance ordering of the cited spectra
ORDER = (("snow", "grass"), ("snow", "gravel"), ("snow", "soil"), ("snow", "asphalt"), ("grass", "asphalt"),
         ("gravel", "asphalt"), ("soil", "asphalt"), ("asphalt_dried", "asphalt"))


@pytest.mark.parametrize("name", SHIPPED)
def test_rendered_ground_brightness_follows_reflectance_ordering(renders, name):
    pools = _pooled(renders, name)
    assert len(pools["asphalt"][0]) >= MIN_PIXELS  # bare asphalt is in view on every shipped scene
    measured = []
    m = dict(zip(FIELDS, renders[name + "_materials"], strict=True))
    for bright, dark in ORDER:
        if bright not in pools or dark not in pools:
            continue  # e.g. a dry scene: no wet asphalt to compare with
        if bright in ("gravel", "soil") and m[f"{bright}_albedo"] < CLEAR_RATIO * m["asphalt_albedo"]:
            continue  # their cited ranges overlap aged asphalt's (0.14-0.22): no ordering to test this draw
        mean_bright, mean_dark, pixels = _matched_means(pools[bright], pools[dark])
        if pixels < MIN_PIXELS:
            continue  # the pair does not occur (side by side) in this scene's frames
        measured.append((bright, dark))
        assert mean_bright > mean_dark, (name, bright, dark, mean_bright, mean_dark, pixels)
    # a road-beside-verge pair is measured in every scene (vegetation, gravel/soil or snow vs asphalt)
    assert any(dark == "asphalt" and bright != "asphalt_dried" for bright, dark in measured), (name, measured)
    weather = load_scene(SCENES / f"{name}.toml").weather
    if weather.wetness > 0.0 or weather.rain > 0.0:
        assert ("asphalt_dried", "asphalt") in measured
    if weather.snow_cover > 0.0:
        assert ("snow", "asphalt") in measured

