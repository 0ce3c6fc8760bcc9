"""The AR overlay (roadpred.bench.ar): a band without holes where the course kinks, distinct colours, a legend."""

from __future__ import annotations

import numpy as np

from roadpred.bench.ar import (
    BAND_BGR,
    COLOURS,
    OVERLAY_PREFERENCE,
    ar_overlay,
    band_mask,
    colour_of,
    ground_px,
)
from roadpred.records.camera import CameraModel

CAM = CameraModel(width_px=320, height_px=240, fx=300.0, fy=300.0, cx=160.0, cy=120.0)


def _zigzag(x: np.ndarray) -> np.ndarray:
    """A course that jumps sideways by 0.6 m every 4 m: kinks far sharper than a road's, the case that made
    the single-polygon band cross itself."""
    return 0.6 * ((x // 4.0) % 2) - 0.3


def test_band_has_no_holes_where_the_course_kinks() -> None:
    x = np.arange(0.0, 40.0, 1.0)
    y = _zigzag(x)
    y[x < 4.0] = np.nan
    mask = band_mask(CAM, x, y, 0.9, (240, 320))
    centre = ground_px(CAM, x[4:35], y[4:35])
    # every centre-line pixel, and the points between consecutive ones, lie inside the band
    for a, b in zip(centre[:-1], centre[1:], strict=True):
        for t in np.linspace(0.0, 1.0, 9):
            u, v = np.round(a + t * (b - a)).astype(int)
            if 0 <= u < 320 and 0 <= v < 240:
                assert mask[v, u] == 255, (u, v)
    # and it is a band, not the whole road: pixels 3 m to the side are outside
    side = ground_px(CAM, np.array([10.0, 20.0]), np.array([3.5, -3.5]))
    for u, v in np.round(side).astype(int):
        assert mask[v, u] == 0


def test_band_leaves_out_an_invalid_stretch_where_one_polygon_bridged_it() -> None:
    """A course invalid over 18-22 m: the band has two pieces with the gap between them empty. The former
    drawing (one polygon, left edge + reversed right edge, the heading taken against zeros in the gap)
    bridged the gap with skewed edges -- the test can fail."""
    import cv2

    x = np.arange(0.0, 40.0, 1.0)
    y = np.where((x >= 18.0) & (x < 23.0), np.nan, 1.5 + 0.02 * x)
    y[x < 4.0] = np.nan
    new = band_mask(CAM, x, y, 0.9, (240, 320))
    gap = np.round(ground_px(CAM, np.array([20.0]), np.array([1.9]))[0]).astype(int)
    assert new[gap[1], gap[0]] == 0
    near = np.round(ground_px(CAM, np.array([10.0, 30.0]), np.array([1.7, 2.1]))).astype(int)
    assert all(new[v, u] == 255 for u, v in near)
    ok = np.isfinite(y)
    heading = np.gradient(np.where(ok, y, 0.0), x)
    nx, ny = -np.sin(np.arctan(heading)), np.cos(np.arctan(heading))
    left = ground_px(CAM, x[ok] + 0.9 * nx[ok], y[ok] + 0.9 * ny[ok])
    right = ground_px(CAM, x[ok] - 0.9 * nx[ok], y[ok] - 0.9 * ny[ok])
    old = np.zeros((240, 320), np.uint8)
    cv2.fillPoly(old, [np.round(np.concatenate([left, right[::-1]])).astype(np.int32)], 255)
    assert old[gap[1], gap[0]] == 255


def test_colours_are_distinct_and_the_band_has_its_own() -> None:
    colours = list(COLOURS.values()) + [BAND_BGR]
    for i, a in enumerate(colours):
        for b in colours[i + 1:]:
            assert np.abs(np.subtract(a, b)).max() >= 80, (a, b)
    assert colour_of("cnn:models/default.pt") == COLOURS["cnn"]
    assert set(OVERLAY_PREFERENCE) == set(COLOURS)


def test_overlay_draws_band_lines_and_legend() -> None:
    x = np.arange(0.0, 60.0, 1.0)
    overlay = {"camera": {"width_px": 320, "height_px": 240, "fx": 300.0, "fy": 300.0, "cx": 160.0,
                          "cy": 120.0},
               "lookahead_m": x.tolist(),
               "variants": {"cnn:m": {"lateral_m": (0.01 * x).tolist()},
                            "lane_based": {"lateral_m": [None] * 5 + (0.2 + 0.01 * x[5:]).tolist()}}}
    image = np.full((240, 320), 40, np.uint8)
    out = ar_overlay(image, overlay)
    assert out.shape == (240, 320, 3) and out.dtype == np.uint8
    lane = ground_px(CAM, np.array([15.0]), np.array([0.35]))[0]
    u, v = np.round(lane).astype(int)
    patch = out[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3).astype(int)
    # the lane baseline's line is visible inside the band: some pixel near it has its blue-dominant colour
    assert any(p[0] > 150 and p[0] > p[2] + 60 for p in patch), patch
    assert out[12, 30:60].astype(int).sum() > 40 * 3 * 30  # legend text in the top-left box
