"""Tests for roadpred.sensors.nir.optics: the windscreen and lens point-spread of the whole NIR image.

The PSF checks run in numpy on 640x480 images (the shipped camera: 48 deg wide); the renderer hook
renders two frames of test_nir.py's short scene at 160x120 px in one fresh subprocess (PyOpenGL fixes
its platform on first import; see test_gl.py), with and without the optics.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from roadpred.sensors.nir import optics as nopt
from roadpred.sensors.nir.look import render_stream
from tests.sensors.test_nir import CAMERA, SCENE, _frames

REPO = Path(__file__).resolve().parents[2]
W, H = 640, 480
FX = 0.5 * W / math.tan(math.radians(24.0))


def _psf(**changes) -> nopt.OpticsPsf:
    return nopt.OpticsPsf(nopt.Optics(**changes), W, H, FX)


def _model_sum(psf: nopt.OpticsPsf, row: int, col: int, mask: np.ndarray | None = None) -> float:
    """The model summed over the image's pixels (or over ``mask``) for a source at (row, col): the tails'
    density at the pixel centres, the core as its kernel sampled at them and normalized."""
    yy, xx = np.mgrid[:H, :W]
    rad = np.hypot(yy - row, xx - col)
    core = nopt.gaussian_density(rad, psf.core_sigma_px)
    dens = psf.tail_density(rad) + psf.core_weight * core / core.sum()
    return float(dens[mask].sum() if mask is not None else dens.sum())


def test_psf_weights_sum_to_one_and_energy_is_kept_inside_the_image() -> None:
    psf = _psf()
    assert psf.core_weight + psf.tail_weights.sum() == pytest.approx(1.0, abs=1e-12)
    assert psf.lens_weight + psf.ws_weight == pytest.approx(psf.tail_weights.sum(), rel=1e-12)
    resp = nopt.point_response(psf, 240, 320)
    # what the optics spread beyond the border is lost (zero border); the rest is kept
    assert resp.sum() == pytest.approx(_model_sum(psf, 240, 320), rel=2e-3)
    assert 0.98 < resp.sum() <= 1.0
    flat = np.full((H, W), 3.0, np.float32)
    out = psf.apply(flat)
    assert out[200:280, 280:360] == pytest.approx(3.0, rel=0.01)  # a uniform field stays uniform


@pytest.mark.parametrize("where", [(240, 320), (203, 301)])
def test_point_source_profile_matches_the_models_core_and_tail(where: tuple[int, int]) -> None:
    psf = _psf()
    row, col = where
    resp = nopt.point_response(psf, row, col)
    yy, xx = np.mgrid[:H, :W]
    rad = np.hypot(yy - row, xx - col)
    assert resp[row, col] == pytest.approx(psf.density(0.0), rel=0.05)  # the core
    for r in (2, 3, 5, 10, 20, 40, 80, 150):  # ring averages: the tail, over three decades of level
        ring = np.abs(rad - r) < 0.5
        assert resp[ring].mean() == pytest.approx(psf.density(rad[ring]).mean(), rel=0.05), r
    # the tail falls as r^-2 (Harvey-type) between its knee and the roll-off
    t = psf.tail_density(np.array([20.0, 40.0]))
    assert t[0] / t[1] == pytest.approx(4.0, rel=0.25)
    # the Gaussian sum follows the analytic tail over the whole image
    r = np.geomspace(2.0, 600.0, 50)
    assert psf.fitted_density(r) == pytest.approx(psf.density(r), rel=0.02)


def test_a_black_spot_in_a_bright_field_measures_the_veiling_glare_index() -> None:
    """ISO 9358's measurement: the centre of a black spot of radius VGI_SPOT_DEG in a uniform field."""
    vgi = 0.025
    psf = _psf(veiling_glare_index=vgi, windscreen_haze=0.0)
    yy, xx = np.mgrid[:H, :W]
    spot = np.hypot(yy - 240, xx - 320) < nopt.VGI_SPOT_DEG * FX * math.pi / 180.0
    field = np.where(spot, 0.0, 1.0).astype(np.float32)
    measured = float(psf.apply(field)[240, 320])
    assert measured == pytest.approx(_model_sum(psf, 240, 320, ~spot), rel=0.03)
    # the field is the image, not the whole plane: a little less than the index, and never more
    assert 0.6 * vgi < measured < vgi
    assert psf.apply(np.where(spot, 0.0, 1.0).astype(np.float32))[240, 320] == measured  # deterministic
    hazy = _psf(veiling_glare_index=vgi, windscreen_haze=0.02)
    assert hazy.apply(field)[240, 320] > measured + 0.005  # the windscreen's haze adds its own veil


def test_optics_are_drawn_within_the_cited_ranges_from_their_own_stream() -> None:
    draws = [nopt.sample_optics(render_stream(seed, nopt.OPTICS_STREAM_KEY)) for seed in range(40)]
    assert nopt.sample_optics(render_stream(3, nopt.OPTICS_STREAM_KEY)) == draws[3]
    for o in draws:
        assert 0.4 <= o.core_px <= 0.6 and 0.01 <= o.veiling_glare_index <= 0.03
        assert 0.003 <= o.windscreen_haze <= 0.02
    assert len({o.veiling_glare_index for o in draws}) == len(draws)


def test_bad_optics_are_refused_in_one_line() -> None:
    with pytest.raises(ValueError, match=r"^core_px must be within \(0, 5\] px, got -1"):
        nopt.Optics(core_px=-1.0)
    with pytest.raises(ValueError, match="windscreen_haze must be within"):
        nopt.Optics(windscreen_haze=0.5)
    with pytest.raises(ValueError, match=r"image must be 480x640 px, got \(10, 10\)"):
        _psf().apply(np.zeros((10, 10), np.float32))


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
    from tests.sensors.test_nir import _frames

    inf = float("inf")
    world = build_world(make_scene(**{scene!r}))
    camera = CameraModel(**{camera!r})
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px)
    out = {{}}
    for shading in ("gl", "numpy"):
        nr = NirRenderer(world, camera, renderer, shading=shading)
        for f in (5, _frames(world)[2]):
            on = nr.render_layers(f)
            optics, nr.optics = nr.optics, None
            off = nr.render_layers(f)
            nr.optics = optics
            out.update({{f"{{k}}_{{shading}}_{{f}}_on": v for k, v in on._asdict().items() if v is not None}})
            out.update({{f"{{k}}_{{shading}}_{{f}}_off": v for k, v in off._asdict().items() if v is not None}})
        nr.close()
    renderer.delete()
    np.savez(sys.argv[1], **out)
    """
).format(scene=SCENE, camera={f: getattr(CAMERA, f) for f in CAMERA.__dataclass_fields__})


@pytest.fixture(scope="module")
def hooked(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("nir_optics") / "hook.npz"
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    result = subprocess.run([sys.executable, "-c", CHILD, str(out)], cwd=REPO, env=env, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    with np.load(out) as data:
        return {key: data[key] for key in data.files}


def test_the_hook_blooms_the_radiance_and_leaves_labels_and_depth(hooked: dict) -> None:
    from roadpred.world.world import build_world
    from tests.conftest import make_scene

    world = build_world(make_scene(**SCENE))
    seed = world.seed
    psf = nopt.OpticsPsf(nopt.sample_optics(render_stream(seed, nopt.OPTICS_STREAM_KEY)), CAMERA.width_px,
                         CAMERA.height_px, CAMERA.fx)
    keys = sorted({k.rsplit("_", 1)[0].split("_", 1)[1] for k in hooked if k.startswith("radiance_")})
    assert len(keys) == 4
    for key in keys:
        on, off = hooked[f"radiance_{key}_on"], hooked[f"radiance_{key}_off"]
        np.testing.assert_array_equal(hooked[f"label_{key}_on"], hooked[f"label_{key}_off"])
        np.testing.assert_array_equal(hooked[f"depth_{key}_on"], hooked[f"depth_{key}_off"])
        assert np.abs(on - off).max() > 1e-3 * off.max()
        # the optics are the last step of the radiance: the same PSF applied to the image without them
        np.testing.assert_allclose(on, psf.apply(off), rtol=1e-5, atol=1e-6 * float(off.max()))
        assert 0.97 < on.sum() / off.sum() <= 1.0 + 1e-5
    lamp = f"gl_{_frames(world)[2]}"  # the frame where the oncoming car is closest
    on, off = hooked[f"radiance_{lamp}_on"], hooked[f"radiance_{lamp}_off"]
    v, u = np.unravel_index(np.argmax(off), off.shape)
    assert on[v, u] < off[v, u]  # a lamp's point is spread out ...
    ring = on[max(v - 6, 0): v + 7, max(u - 6, 0): u + 7].sum() - on[max(v - 1, 0): v + 2, max(u - 1, 0): u + 2].sum()
    ring_off = off[max(v - 6, 0): v + 7, max(u - 6, 0): u + 7].sum() - off[max(v - 1, 0): v + 2, max(u - 1, 0): u + 2].sum()
    assert ring > ring_off  # ... into a halo around it
