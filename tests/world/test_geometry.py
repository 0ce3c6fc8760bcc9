"""Centreline geometry: continuity, exact borders, arc length, and random valid configs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from roadpred.errors import ConfigError
from roadpred.scene.road import RoadConfig
from roadpred.world.geometry import (
    DEFAULT_DS_M,
    Piece,
    build_centreline,
    layout_from_pieces,
    sample_layout,
)
from roadpred.world.road import Road
from tests.conftest import make_scene


def _check_continuity(c, pieces):
    ds = np.diff(c.s)
    assert (ds > 0).all(), "arc length must increase strictly"
    kmax = np.abs(c.curvature_1pm).max()
    dkmax = max(abs(p.dk) for p in pieces)
    # heading changes by at most |kappa| ds between samples, curvature by |dk| ds: no jumps
    assert np.abs(np.diff(c.heading_rad)).max() <= kmax * ds.max() + 1e-9
    assert np.abs(np.diff(c.curvature_1pm)).max() <= dkmax * ds.max() + 1e-9
    # positions agree with the heading: chord direction equals the mean heading of its ends
    chord = np.arctan2(np.diff(c.y), np.diff(c.x))
    mid = 0.5 * (c.heading_rad[1:] + c.heading_rad[:-1])
    err = np.angle(np.exp(1j * (chord - mid)))
    assert np.abs(err).max() < 1e-6
    # chord length equals arc length to second order
    assert np.allclose(np.hypot(np.diff(c.x), np.diff(c.y)), ds, atol=1e-7)


def _segment_distance(points, line):
    """Exact distance from each point to a dense polyline (nearest sample's two segments)."""
    out = np.empty(len(points))
    for i, p in enumerate(points):
        j = int(np.argmin(((line - p) ** 2).sum(axis=1)))
        best = np.inf
        for a, b in ((j - 1, j), (j, j + 1)):
            if a < 0 or b >= len(line):
                continue
            ab = line[b] - line[a]
            t = np.clip((p - line[a]) @ ab / (ab @ ab), 0.0, 1.0)
            best = min(best, float(np.linalg.norm(line[a] + t * ab - p)))
        out[i] = best
    return out


def test_generated_centreline_is_continuous_and_exactly_long():
    cfg = RoadConfig(length_m=1500.0, min_radius_m=80.0)
    pieces = sample_layout(cfg, np.random.default_rng(11))
    assert sum(p.length_m for p in pieces) == pytest.approx(1500.0, abs=1e-9)
    for a, b in zip(pieces[:-1], pieces[1:], strict=True):
        assert a.k1 == pytest.approx(b.k0, abs=1e-12)
    c = build_centreline(pieces, start_heading_rad=0.7)
    _check_continuity(c, pieces)
    assert np.abs(c.curvature_1pm).max() <= 1.0 / 80.0 + 1e-12
    assert c.length_m == pytest.approx(1500.0)


def test_borders_are_half_a_road_width_from_the_centreline():
    scene = make_scene(road={"length_m": 800.0, "min_radius_m": 80.0, "lane_width_m": 3.5, "shoulder_m": 0.5})
    pieces = sample_layout(scene.road, np.random.default_rng(2))
    c = build_centreline(pieces, ds=DEFAULT_DS_M)
    road = Road(c, lane_width_m=3.5, shoulder_m=0.5)
    fine = build_centreline(pieces, ds=0.02)  # reference polyline, independent sampling
    line = np.stack([fine.x, fine.y], axis=1)
    for curve in ("left_border", "right_border"):
        pts = road.curve_points(curve, np.linspace(1.0, c.length_m - 1.0, 400))
        d = _segment_distance(pts, line)
        assert np.abs(d - road.half_width_m).max() < 1e-3


def test_explicit_circle_matches_analytic_circle():
    radius = 250.0
    pieces = (Piece("arc", 500.0, 1.0 / radius, 1.0 / radius),)
    c = build_centreline(pieces, start_xy=(10.0, -5.0), start_heading_rad=0.3)
    centre = np.array([10.0 - radius * np.sin(0.3), -5.0 + radius * np.cos(0.3)])
    r = np.hypot(c.x - centre[0], c.y - centre[1])
    assert np.abs(r - radius).max() < 1e-8
    assert np.allclose(c.heading_rad, 0.3 + c.s / radius, atol=1e-12)
    # evaluation between samples (Hermite spline) stays on the circle
    s = np.linspace(0.0, 500.0, 3337)
    p = c.position(s)
    assert np.abs(np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) - radius).max() < 1e-8


def test_curvature_jump_in_explicit_layout_is_refused():
    scene = make_scene(road={"pieces": [{"kind": "straight", "length_m": 100.0},
                                        {"kind": "arc", "length_m": 100.0, "radius_m": 200.0}]})
    with pytest.raises(ConfigError, match="insert a clothoid"):
        layout_from_pieces(scene.road.pieces)


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(
    length=st.floats(150.0, 2500.0),
    rmin=st.floats(80.0, 1000.0),
    straight=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
    heading=st.floats(-np.pi, np.pi),
)
# found by hypothesis: a length just below a multiple of the grid step left the last sample unset
@example(length=2499.9999999999995, rmin=80.0, straight=0.35776918391410845, seed=221, heading=0.357)
def test_property_random_valid_configs(length, rmin, straight, seed, heading):
    cfg = RoadConfig(length_m=length, min_radius_m=rmin, max_radius_m=max(rmin, 1500.0), straight_fraction=straight)
    pieces = sample_layout(cfg, np.random.default_rng(seed))
    assert all(p.length_m > 0 for p in pieces)
    c = build_centreline(pieces, start_heading_rad=heading)
    assert c.length_m == pytest.approx(length, abs=1e-6)
    assert np.abs(c.curvature_1pm).max() <= 1.0 / rmin + 1e-12
    _check_continuity(c, pieces)
