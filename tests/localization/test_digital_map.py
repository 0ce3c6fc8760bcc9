"""Tests of the Hermite digital map against analytic circles and lines and brute-force searches."""

from __future__ import annotations

import numpy as np
import pytest

from roadpred.localization import digital_map as dm

LANE_W = 3.5


def _circle_points(radius_m, rng, spacing=(10.0, 60.0), length_m=600.0):
    """Left-turning circle centred at (0, R) through the origin; irregular arc-length spacing."""
    s = [0.0]
    while s[-1] < length_m:
        s.append(s[-1] + rng.uniform(*spacing))
    s = np.asarray(s)
    angle = s / radius_m
    return s, np.column_stack([radius_m * np.sin(angle), radius_m * (1.0 - np.cos(angle))])


@pytest.fixture(params=[200.0, 500.0, 1000.0], ids=lambda r: f"R{r:.0f}")
def circle(request):
    radius = request.param
    s, pts = _circle_points(radius, np.random.default_rng(int(radius)))
    return radius, s, pts, dm.DigitalMap(pts, dm.RoadMeta(2, LANE_W))


def test_spline_passes_through_shape_points(circle):
    _, _, pts, road = circle
    x, y, _, _ = road.evaluate(road.knot_s_m)
    np.testing.assert_allclose(np.column_stack([x, y]), pts, rtol=0.0, atol=1e-9)


def test_circle_geometry_matches_analytic(circle):
    radius, s_knots, _, road = circle
    s = np.linspace(0.0, road.length_m, 5001)
    x, y, heading, curvature = road.evaluate(s)
    polar = np.arctan2(x, radius - y)  # angle travelled along the circle
    assert np.max(np.abs(np.hypot(x, y - radius) - radius)) < 0.01  # radial error [m]
    assert np.max(np.abs(np.angle(np.exp(1j * (heading - polar))))) < 1e-3  # tangent [rad]
    assert np.max(np.abs(s - radius * polar)) < 0.01  # arc-length reparametrization [m]
    assert abs(road.length_m - s_knots[-1]) < 0.01
    np.testing.assert_allclose(curvature * radius, 1.0, atol=0.02)


def _circle_road_course(radius_m, curve_radius_m, pose, x):
    """Lower branch of the circle centred at (0, R) of radius r in the ego frame."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx, dy = -pose[0], radius_m - pose[1]
    cx, cy = c * dx + s * dy, -s * dx + c * dy
    return cy - np.sqrt(curve_radius_m**2 - (x - cx) ** 2)


@pytest.mark.parametrize("reverse", [False, True])
def test_circle_road_course_matches_analytic(circle, reverse):
    radius, _, pts, road = circle
    if reverse:  # same road, shape points in the other order: drive towards the first point
        road = dm.DigitalMap(pts[::-1], road.meta)
    xs = np.arange(0.0, 101.0)
    s_ego = 150.0 if not reverse else road.length_m - 150.0
    _, _, heading, _ = road.evaluate(s_ego)
    # ego 0.3 m left of its lane centre and 0.02 rad off the road direction, driving counter-clockwise
    sign = -1.0 if reverse else 1.0
    lane = road.meta.lane_centre_offset_m()
    pos = road.offset_points(s_ego, sign * (lane + 0.3))
    pose = np.array([pos[0], pos[1], heading + (np.pi if reverse else 0.0) + 0.02])
    offsets = np.array([lane, road.meta.left_border_offset_m, road.meta.right_border_offset_m, 0.0])
    lateral, valid = road.road_course(pose, offsets, xs)
    assert lateral.shape == valid.shape == (4, xs.size)
    assert valid.all()
    for k, offset in enumerate(offsets):  # left of a counter-clockwise drive is inward
        ref = _circle_road_course(radius, radius - offset, pose, xs)
        np.testing.assert_allclose(lateral[k], ref, rtol=0.0, atol=0.02)
    assert lateral[0, 0] == pytest.approx(-0.3, abs=0.01)


def test_road_course_validity_ends_with_the_curve():
    pts = np.column_stack([np.array([0.0, 13.0, 40.0, 55.0, 90.0]), np.zeros(5)])
    road = dm.DigitalMap(pts)
    lateral, valid = road.road_course([30.0, 1.0, 0.0], 0.0, np.arange(0.0, 101.0))
    np.testing.assert_array_equal(valid, np.arange(101) <= 60)
    np.testing.assert_allclose(lateral[valid], -1.0, atol=1e-12)
    assert np.isnan(lateral[~valid]).all()
    lateral, valid = dm.polyline_road_course(pts, [10.0, 0.0, 0.0], [5.0, -20.0, 200.0])
    np.testing.assert_array_equal(valid, [True, False, False])  # behind the start, beyond the end


def test_straight_line_is_exact():
    rng = np.random.default_rng(5)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(5.0, 80.0, 12))])
    direction = np.array([np.cos(0.7), np.sin(0.7)])
    pts = np.array([100.0, -50.0]) + t[:, None] * direction
    road = dm.DigitalMap(pts)
    s = np.linspace(0.0, road.length_m, 777)
    x, y, heading, curvature = road.evaluate(s)
    np.testing.assert_allclose(np.column_stack([x, y]), pts[0] + s[:, None] * direction, atol=1e-9)
    np.testing.assert_allclose(heading, 0.7, atol=1e-12)
    np.testing.assert_allclose(curvature, 0.0, atol=1e-12)
    assert road.length_m == pytest.approx(t[-1], abs=1e-9)
    probe = pts[0] + 33.0 * direction + 2.5 * np.array([-direction[1], direction[0]])
    s_p, lat_p = road.project(probe[None])
    assert (s_p[0], lat_p[0]) == pytest.approx((33.0, 2.5), abs=1e-9)


def test_heading_is_continuous_across_knots(circle):
    _, _, _, road = circle
    knots = road.knot_s_m[1:-1]
    _, _, before, _ = road.evaluate(knots - 1e-6)
    _, _, after, _ = road.evaluate(knots + 1e-6)
    assert np.max(np.abs(np.angle(np.exp(1j * (after - before))))) < 1e-7
    s = np.linspace(0.0, road.length_m, 20001)
    _, _, heading, curvature = road.evaluate(s)
    jumps = np.abs(np.angle(np.exp(1j * np.diff(heading))))
    assert np.all(jumps <= np.max(np.abs(curvature)) * np.diff(s) * 1.01 + 1e-12)


def test_project_agrees_with_brute_force(circle):
    _, _, pts, road = circle
    rng = np.random.default_rng(9)
    base = road.offset_points(rng.uniform(20.0, road.length_m - 20.0, 150), 0.0)
    probes = base + rng.normal(0.0, 6.0, base.shape)
    s, lateral = road.project(probes)
    dense_s = np.linspace(0.0, road.length_m, 100_001)
    dense = road.offset_points(dense_s, 0.0)
    for k in range(probes.shape[0]):
        dist = np.hypot(*(dense - probes[k]).T)
        i = int(np.argmin(dist))
        assert s[k] == pytest.approx(dense_s[i], abs=2e-2)
        assert abs(lateral[k]) == pytest.approx(dist[i], abs=1e-4)
    # sign: left of the road direction is positive
    s_l, lat_l = road.project(road.offset_points(np.array([50.0, 120.0]), 2.0))
    np.testing.assert_allclose(lat_l, 2.0, atol=1e-6)
    np.testing.assert_allclose(s_l, [50.0, 120.0], atol=1e-6)


def test_utm_to_local_and_from_utm():
    x, y = dm.utm_to_local([500_010.0, 500_020.0], [5_400_003.0, 5_400_005.0], 500_000.0, 5_400_000.0)
    np.testing.assert_array_equal(x, [10.0, 20.0])
    np.testing.assert_array_equal(y, [3.0, 5.0])
    road = dm.DigitalMap.from_utm([500_010.0, 500_020.0], [5_400_003.0, 5_400_005.0], 500_000.0, 5_400_000.0)
    np.testing.assert_array_equal(road.points, [[10.0, 3.0], [20.0, 5.0]])


def test_meta_offsets():
    two = dm.RoadMeta(2, 3.5)
    assert (two.left_border_offset_m, two.right_border_offset_m) == (3.5, -3.5)
    assert two.lane_centre_offset_m() == -1.75
    four = dm.RoadMeta(4, 3.0)
    assert [four.lane_centre_offset_m(k) for k in range(4)] == [-4.5, -1.5, 1.5, 4.5]
    assert dm.RoadMeta(1, 4.0).lane_centre_offset_m() == 0.0


def test_select_window():
    _, pts = _circle_points(300.0, np.random.default_rng(3), length_m=2000.0)
    centre = pts[20] + np.array([3.0, -4.0])
    idx = dm.select_window(pts, centre, 150.0)
    np.testing.assert_array_equal(idx, np.arange(idx[0], idx[-1] + 1))
    inside = np.flatnonzero(np.hypot(*(pts - centre).T) <= 150.0)
    assert set(inside) <= set(idx)
    assert np.hypot(*(pts[idx[0]] - centre)) > 150.0 and np.hypot(*(pts[idx[-1]] - centre)) > 150.0
    # a long segment passing the centre with both ends outside the disc
    long_segment = np.array([[-500.0, 0.0], [500.0, 0.0], [600.0, 10.0]])
    np.testing.assert_array_equal(dm.select_window(long_segment, [0.0, 5.0], 20.0), [0, 1])
    with pytest.raises(ValueError, match="no road within radius_m"):
        dm.select_window(pts, [1e5, 1e5], 100.0)


@pytest.mark.parametrize(
    ("points", "message"),
    [
        ([[0.0, 0.0]], "at least 2 shape points"),
        (np.zeros((0, 2)), "at least 2 shape points"),
        ([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [20.0, 1.0]], "duplicate shape points: points 1 and 2"),
        ([[0.0, 0.0], [np.nan, 1.0], [20.0, 1.0]], r"NaN or inf at rows \[1\]"),
        ([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], r"shape \(N, 2\)"),
        ([[0.0, 0.0], [10.0, 0.0], [0.0, 0.0]], "reverse direction at point 1"),
    ],
)
def test_bad_shape_points_raise(points, message):
    with pytest.raises(ValueError, match=message):
        dm.DigitalMap(points)


def test_bad_arguments_raise():
    road = dm.DigitalMap([[0.0, 0.0], [50.0, 0.0], [100.0, 5.0]])
    with pytest.raises(ValueError, match=r"s_m must lie in \[0, "):
        road.evaluate(road.length_m + 1.0)
    with pytest.raises(ValueError, match="s_m must be finite"):
        road.evaluate(np.nan)
    with pytest.raises(ValueError, match="ego_pose_in_map must be a finite"):
        road.road_course([0.0, 0.0], 0.0, np.arange(3.0))
    with pytest.raises(ValueError, match="lane_count must be an integer"):
        dm.RoadMeta(0, 3.5)
    with pytest.raises(ValueError, match="lane_width_m must be finite"):
        dm.RoadMeta(2, -1.0)
    with pytest.raises(ValueError, match="lane_from_right must be in"):
        dm.RoadMeta(2, 3.5).lane_centre_offset_m(2)
    with pytest.raises(ValueError, match="same shape"):
        dm.utm_to_local([1.0, 2.0], [1.0], 0.0, 0.0)


def test_polyline_road_course_edges():
    line = np.array([[0.0, 1.0], [10.0, 1.0], [20.0, 1.0]])
    lateral, valid = dm.polyline_road_course(line, [0.0, 0.0, 0.0], [0.0, 10.0, 20.0, 20.1])
    np.testing.assert_array_equal(valid, [True, True, True, False])
    np.testing.assert_allclose(lateral[:3], 1.0)
    # a hairpin: only the first crossing going forward counts
    hairpin = np.array([[-5.0, 0.0], [30.0, 0.0], [30.0, 8.0], [-5.0, 8.0]])
    lateral, valid = dm.polyline_road_course(hairpin, [0.0, 0.0, 0.0], [10.0, 30.0])
    assert valid.all()
    np.testing.assert_allclose(lateral, [0.0, 0.0])
