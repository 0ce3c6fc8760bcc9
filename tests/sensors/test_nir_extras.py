"""Windscreen drops and tail lamps (pure numpy parts of the renderer)."""

from __future__ import annotations

import numpy as np

from roadpred.sensors.nir import agent_meshes as am
from roadpred.sensors.nir import lights as nl
from roadpred.sensors.nir import weather as nw
from roadpred.sensors.nir.look import render_stream


def _stream(*key):
    return render_stream(42, *key)


def test_drops_accumulate_within_a_wiper_cycle_and_are_wiped():
    period = nw.WIPER_PERIOD_S
    counts = [len(nw.windscreen_drops(_stream, t, 1.0, (480, 640))[1]) for t in np.linspace(0.0, period - 1e-3, 12)]
    assert counts == sorted(counts) and counts[-1] > 0.8 * nw.WINDSCREEN_DROPS
    after = len(nw.windscreen_drops(_stream, period + 1e-3, 1.0, (480, 640))[1])
    assert after < counts[-1] // 4
    a = nw.windscreen_drops(_stream, 0.7, 0.6, (480, 640))
    b = nw.windscreen_drops(_stream, 0.7, 0.6, (480, 640))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert len(nw.windscreen_drops(_stream, 0.7, 0.0, (480, 640))[1]) == 0


def test_drops_blur_only_inside_their_discs():
    rng = np.random.default_rng(0)
    image = rng.random((120, 160)).astype(np.float32)
    centres = np.array([[40.0, 60.0]])
    out = nw.apply_windscreen_drops(image, centres, np.array([8.0]))
    yy, xx = np.mgrid[0:120, 0:160]
    d = np.hypot(xx - 40.0, yy - 60.0)
    assert np.array_equal(out[d > 10.0], image[d > 10.0])
    inside = d < 6.0
    assert out[inside].std() < 0.5 * image[inside].std()


def _drops_full_frame(radiance, centres, radii):
    """The whole-image blend (every pixel computed), the reference for apply_windscreen_drops."""
    h, w = radiance.shape
    blurred = nw.gaussian_blur(radiance, 0.012 * w) * np.float32(1.15)
    yy, xx = np.mgrid[0:h, 0:w]
    mask = np.zeros((h, w), np.float32)
    for (u, v), r in zip(centres, radii, strict=True):
        disc = np.clip(r + 1.0 - np.hypot(xx - u, yy - v), 0.0, 1.0).astype(np.float32)
        np.maximum(mask, disc, out=mask)
    return radiance * (np.float32(1.0) - mask) + blurred * mask


def test_drops_equal_the_whole_image_blend_bit_for_bit():
    rng = np.random.default_rng(1)
    image = (rng.random((240, 320)) ** 4 * 30.0).astype(np.float32)
    centres, radii = nw.windscreen_drops(_stream, 1.1, 1.0, image.shape)
    centres = np.vstack([centres, [[-3.0, 5.0], [318.0, 238.0]]])  # and two over the image border
    radii = np.append(radii, [6.0, 9.0])
    out = nw.apply_windscreen_drops(image, centres, radii)
    assert out.dtype == np.float32 and len(radii) > 20
    assert out.tobytes() == _drops_full_frame(image, centres, radii).tobytes()


def test_tail_lamps_only_on_vehicles_driving_away():
    kind = np.array([0, 0, 2, 3])  # car away, car oncoming, pedestrian, cyclist away
    poses = np.array([[20.0, 0.0, 0.0, 0.0], [40.0, 3.0, 0.0, np.pi], [10.0, -5.0, 0.0, 0.0], [30.0, -4.0, 0.0, 0.0]])
    lamps = nl.tail_lamps(kind, poses, np.array([4.5, 4.5, 0.5, 1.8]), np.array([1.8, 1.8, 0.5, 0.6]), 0.0)
    assert lamps.shape == (3, 3)
    car = lamps[:2]
    assert np.allclose(car[:, 0], 20.0 - 2.25) and np.allclose(sorted(car[:, 1]), [-0.75, 0.75])  # on the housings
    assert np.allclose(lamps[2], [30.0 + am.CYCLE_TAIL_X_M, -4.0, am.TAIL_LAMP_HEIGHT_M["cyclist"]])
