"""Tests for the NIR renderer's GL shading (roadpred.sensors.nir.passes, nir_glsl) against the numpy path.

Rendering runs in one fresh subprocess (PyOpenGL fixes its platform on first import; see test_gl.py)
on the short scene of test_nir.py at 160x120 px: both shadings render the same frames in several
weathers and with a changed look; labels and depth must be identical, the 8-bit NIR images nearly so.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from roadpred.sensors.nir import glsl
from roadpred.sensors.nir.renderer import NirRenderer
from tests.sensors.test_nir import CAMERA, SCENE

REPO = Path(__file__).resolve().parents[2]
FRAMES = (5, 60, 100)
VARIANTS = {"clear": {}, "wet_rain": {"wetness": 1.0, "rain": 1.0}, "cover": {"snow_cover": 0.6},
            "fog": {"fog_density_per_m": 0.03}, "snowfall": {"snow": 0.9}}
#: variants whose GL particle and fog passes are compared with numpy before the sensor (luminance)
LAYER_VARIANTS = ("clear", "wet_rain", "fog", "snowfall")

CHILD = textwrap.dedent(
    """
    import gc
    import sys
    import numpy as np
    from roadpred.sensors.nir import backend
    backend.use_backend("egl")
    from roadpred.sensors.nir import passes
    from roadpred.records.camera import CameraModel
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.sensors.nir.look import look_rng, sample_look, with_materials
    from roadpred.world.world import build_world
    from tests.conftest import make_scene

    inf = float("inf")
    camera = CameraModel(**{camera!r})
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px)
    out = {{}}
    for name, weather in {variants!r}.items():
        world = build_world(make_scene(**{scene!r}, weather=weather))
        looks = {{"": None}}
        if name == "clear":  # material and beam parameters are uniforms: a changed look needs no new shader
            base = sample_look(look_rng(world.seed))
            looks["_look"] = with_materials(base, asphalt_albedo=0.3, paint_albedo=0.2, verge_retro_mcd=40.0)
        for suffix, look in looks.items():
            for shading in ("gl", "numpy"):
                nr = NirRenderer(world, camera, renderer, look=look, shading=shading)
                for f in {frames!r}:
                    nir, label, depth = nr.render(f)
                    key = f"{{name}}{{suffix}}_{{shading}}_{{f}}"
                    out.update({{"nir_" + key: nir, "label_" + key: label, "depth_" + key: depth}})
                    if name in {layer_variants!r}:
                        out["radiance_" + key] = nr.render_layers(f).radiance
                del nr
                gc.collect()  # a collected renderer's GL objects are freed on the next use of the context
    out["orphans_left"] = np.array(len(getattr(renderer, passes._ORPHANS, [])))
    nr = NirRenderer(world, camera, renderer)
    nr.render({frames!r}[0])
    out["orphans_after_use"] = np.array(len(getattr(renderer, passes._ORPHANS)))
    nr.close()
    nr.close()  # idempotent
    renderer.delete()
    np.savez(sys.argv[1], **out)
    """
)


def _render_in_child(out: Path, variants: dict, frames: tuple[int, ...]) -> dict:
    source = CHILD.format(camera={f: getattr(CAMERA, f) for f in CAMERA.__dataclass_fields__}, variants=variants,
                          scene=SCENE, frames=frames, layer_variants=LAYER_VARIANTS)
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    result = subprocess.run([sys.executable, "-c", source, str(out)], cwd=REPO, env=env, capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    with np.load(out) as data:
        return {key: data[key] for key in data.files}


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return _render_in_child(tmp_path_factory.mktemp("nir_gl") / "render.npz", VARIANTS, FRAMES)


def test_gl_particles_are_deterministic_across_processes(rendered: dict, tmp_path: Path) -> None:
    # a second process rendering only one frame of the particle weathers: byte-identical outputs
    f = FRAMES[1]
    other = _render_in_child(tmp_path / "again.npz", {k: VARIANTS[k] for k in ("wet_rain", "snowfall")}, (f,))
    for case in ("wet_rain", "snowfall"):
        for key in ("nir", "label", "depth", "radiance"):
            assert rendered[f"{key}_{case}_gl_{f}"].tobytes() == other[f"{key}_{case}_gl_{f}"].tobytes(), (case, key)


def _cases() -> list[str]:
    return [*VARIANTS, "clear_look"]


@pytest.mark.parametrize("case", _cases())
def test_gl_shading_matches_the_numpy_path(rendered: dict, case: str) -> None:
    ddn = []
    for f in FRAMES:
        gl_key, np_key = f"{case}_gl_{f}", f"{case}_numpy_{f}"
        assert rendered[f"label_{gl_key}"].tobytes() == rendered[f"label_{np_key}"].tobytes(), (case, f)
        assert rendered[f"depth_{gl_key}"].tobytes() == rendered[f"depth_{np_key}"].tobytes(), (case, f)
        ddn.append(np.abs(rendered[f"nir_{gl_key}"].astype(int) - rendered[f"nir_{np_key}"].astype(int)))
        assert rendered[f"nir_{gl_key}"].std() > 5.0, (case, f)  # a real image, not a blank one
    ddn = np.concatenate([d.ravel() for d in ddn])
    assert ddn.mean() <= 0.5, (case, ddn.mean())
    assert np.percentile(ddn, 99.9) <= 3, (case, np.percentile(ddn, 99.9))


@pytest.mark.parametrize("case", LAYER_VARIANTS)
def test_gl_particles_and_fog_veil_match_numpy_in_luminance(rendered: dict, case: str) -> None:
    # before the sensor's noise and quantization: the GL particle and fog passes compute the numpy
    # formulas in float32 (a particle landing on the neighbouring pixel is the rare exception)
    for f in FRAMES:
        a, b = rendered[f"radiance_{case}_gl_{f}"], rendered[f"radiance_{case}_numpy_{f}"]
        close = np.abs(a - b) <= 1e-3 * np.abs(b) + 1e-4
        assert close.mean() >= 0.995, (case, f, close.mean())
        assert abs(float(a.sum()) - float(b.sum())) <= 0.01 * float(b.sum()), (case, f)


def test_gl_snowflakes_match_the_numpy_ones(rendered: dict) -> None:
    # the flakes' own light (snowfall minus the clear frame): present, and where and how bright numpy draws it
    for f in FRAMES:
        flakes = {p: rendered[f"radiance_snowfall_{p}_{f}"] - rendered[f"radiance_clear_{p}_{f}"] for p in ("gl", "numpy")}
        lit = {p: flakes[p] > 0.05 for p in flakes}
        assert lit["numpy"].sum() >= 20, f
        assert (lit["gl"] != lit["numpy"]).sum() <= max(2, 0.02 * lit["numpy"].sum()), f
        both = lit["gl"] & lit["numpy"]
        np.testing.assert_allclose(flakes["gl"][both], flakes["numpy"][both], rtol=2e-3, atol=1e-3)


def test_a_changed_look_changes_the_gl_image(rendered: dict) -> None:
    f = FRAMES[1]
    a, b = rendered[f"nir_clear_gl_{f}"].astype(float), rendered[f"nir_clear_look_gl_{f}"].astype(float)
    road = rendered[f"label_clear_gl_{f}"] == 1
    assert b[road].mean() > a[road].mean() + 5.0  # brighter asphalt (markings darker, a small share)


def test_weather_features_change_the_gl_image(rendered: dict) -> None:
    f = FRAMES[0]
    clear = rendered[f"nir_clear_gl_{f}"].astype(float)
    for case in ("wet_rain", "cover", "fog"):
        assert np.abs(rendered[f"nir_{case}_gl_{f}"].astype(float) - clear).mean() > 1.0, case


def test_collected_renderers_free_their_gl_objects(rendered: dict) -> None:
    assert int(rendered["orphans_after_use"]) == 0
    assert int(rendered["orphans_left"]) >= 1  # the last one collected waited for the next use


def test_weather_features_are_compiled_in_only_when_present() -> None:
    clear = glsl.shade_source(wet=False, film=False, snow_cover=False, fog=False)
    assert "#define" not in clear and "FEATURES" not in clear
    wet = glsl.shade_source(wet=False, film=True, snow_cover=True, fog=True)
    for name in ("WET", "FILM", "SNOW_COVER", "FOG"):
        assert f"#define {name} 1" in wet


def test_unknown_shading_is_refused_in_one_line() -> None:
    renderer = SimpleNamespace(viewport_width=CAMERA.width_px, viewport_height=CAMERA.height_px)
    with pytest.raises(ValueError, match=r"shading must be one of gl, numpy, got 'cuda'"):
        NirRenderer(None, CAMERA, renderer, shading="cuda")
    with pytest.raises(ValueError, match=r"attribute_samples must be 4, or 1 with shading='gl', got 2"):
        NirRenderer(None, CAMERA, renderer, attribute_samples=2)
    with pytest.raises(ValueError, match=r"attribute_samples must be 4"):
        NirRenderer(None, CAMERA, renderer, shading="numpy", attribute_samples=1)
