"""Lane-course fusion of the optical map with the digital map."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from roadpred.fusion.lane_fusion import (
    anchor_digital,
    digital_lateral_variance,
    digital_road_courses,
    fuse_course,
    fuse_optical_map,
    inverse_variance_weights,
    ramp_weights,
)
from roadpred.fusion.shaping import shape_borders
from roadpred.fusion.tracking import map_to_ego
from roadpred.localization.digital_map import DigitalMap
from roadpred.perception.optical_map import X_GRID_M
from roadpred.records.streams import RoadMeta

META = RoadMeta(lane_count=2, lane_width_m=3.5)
M = len(X_GRID_M)


def optical_map(rng, x_max_m=100.0):
    """An optical map of a straight road (left 5.25 m, right -1.75 m) measured from 0 to ``x_max_m``."""
    x = rng.uniform(0.0, x_max_m, 1500)
    left = np.column_stack([x, 5.25 + rng.normal(0.0, 0.03, len(x))])
    right = np.column_stack([x, -1.75 + rng.normal(0.0, 0.03, len(x))])
    return shape_borders(left, right, META)


def digital(offset_m=1.0):
    """Digital tracks of the same road, shifted laterally by ``offset_m`` (a map-matching error)."""
    valid = np.ones(M, dtype=bool)
    return {"left": (np.full(M, 5.25 + offset_m), valid), "right": (np.full(M, -1.75 + offset_m), valid),
            "centre": (np.full(M, offset_m), valid)}


def test_at_distance_zero_the_result_is_the_optical_map():
    optical = optical_map(np.random.default_rng(0))
    fused = fuse_optical_map(optical, digital(1.0), digital_var_m2=1.0)
    for name in ("left", "right", "centre"):
        track, out = getattr(optical, name), getattr(fused, name)
        assert track.valid[0]
        # Off by var_opt / (var_opt + var_dig) of the 1 m disagreement: a few millimetres.
        assert abs(out.y_m[0] - track.y_m[0]) <= 0.01
        assert out.weight_optical[0] >= 0.99
    exact = fuse_course(X_GRID_M, np.zeros(M), np.ones(M, bool), np.zeros(M), np.ones(M), np.ones(M, bool), 1.0)
    assert exact.y_m[0] == 0.0 and exact.var_m2[0] == 0.0


def test_far_ahead_the_result_tends_to_the_digital_map():
    optical = optical_map(np.random.default_rng(1))
    fused = fuse_optical_map(optical, digital(1.0), digital_var_m2=0.25, anchor=False)  # the weights alone
    w = fused.centre.weight_optical
    assert np.all(np.diff(w[::10]) < 0.0)  # the optical weight falls with distance
    assert w[0] > 0.95 and w[100] < 0.6
    gap = np.abs(fused.centre.y_m - digital(1.0)["centre"][0])
    assert gap[100] < 0.6 * gap[0]
    # With the same variance model on a longer look-ahead, the weight goes to 0.
    x = np.arange(0.0, 1001.0, 10.0)
    var_opt = 0.03**2 + (0.005 * x) ** 2
    far = fuse_course(x, np.zeros(len(x)), np.ones(len(x), bool), var_opt, np.ones(len(x)),
                      np.ones(len(x), bool), 0.25)
    assert far.weight_optical[-1] < 0.01 and far.y_m[-1] > 0.99


def test_where_the_optical_map_is_invalid_the_result_is_the_digital_map():
    optical = optical_map(np.random.default_rng(2), x_max_m=60.0)
    dig = digital(0.7)
    fused = fuse_optical_map(optical, dig, digital_var_m2=0.5, anchor=False)
    beyond = ~optical.centre.valid
    assert beyond[62:].all()
    np.testing.assert_array_equal(fused.centre.y_m[beyond], dig["centre"][0][beyond])
    assert np.all(fused.centre.weight_optical[beyond] == 0.0)
    assert fused.centre.valid.all()
    # No optical map at all (a failed frame): the digital map everywhere.
    failed = fuse_optical_map(None, dig, 0.5, x_m=X_GRID_M)
    np.testing.assert_array_equal(failed.left.y_m, dig["left"][0])
    # Neither source valid: invalid, NaN.
    none = {k: (np.full(M, np.nan), np.zeros(M, bool)) for k in ("left", "right", "centre")}
    empty = fuse_optical_map(None, none, 0.5, x_m=X_GRID_M)
    assert not empty.centre.valid.any() and np.isnan(empty.centre.y_m).all()
    assert not failed.centre.anchored.any()  # nothing to anchor to: the map as it is
    # Digital map invalid where the optical map is valid: the optical map.
    half = {k: (v[0], X_GRID_M > 50) for k, v in dig.items()}
    opt_only = fuse_optical_map(optical, half, 0.5, anchor=False)
    np.testing.assert_array_equal(opt_only.centre.y_m[:50], optical.centre.y_m[:50])


def test_beyond_the_optical_map_the_digital_map_is_anchored_to_it():
    """A map course off by an offset and a heading error, an optical map of the near 40 m: beyond the
    camera's reach the result keeps the map's shape (a curve) without the pose error."""
    rng = np.random.default_rng(11)
    x = X_GRID_M
    true_centre = 0.002 * x**2  # a left curve, R = 250 m
    x_pts = rng.uniform(0.0, 40.0, 1200)
    left = np.column_stack([x_pts, 0.002 * x_pts**2 + 5.25 + rng.normal(0.0, 0.03, len(x_pts))])
    right = np.column_stack([x_pts, 0.002 * x_pts**2 - 1.75 + rng.normal(0.0, 0.03, len(x_pts))])
    optical = shape_borders(left, right, META)
    beyond = ~optical.centre.valid
    assert beyond[55:].all() and optical.centre.valid[5:40].all()
    pose_error = 1.2 + 0.0005 * x  # 1.2 m off, a small heading error
    valid = np.ones(M, dtype=bool)
    dig = {"left": (true_centre + 5.25 + pose_error, valid), "right": (true_centre - 1.75 + pose_error, valid),
           "centre": (true_centre + pose_error, valid)}
    anchored = fuse_optical_map(optical, dig, digital_var_m2=4.0)
    plain = fuse_optical_map(optical, dig, digital_var_m2=4.0, anchor=False)
    err_anchored = np.abs(anchored.centre.y_m - true_centre)[beyond]
    err_plain = np.abs(plain.centre.y_m - true_centre)[beyond]
    assert err_plain.min() > 1.0  # the map as it is keeps its pose error
    assert err_anchored.max() < 0.1, err_anchored.max()  # the curve's shape, the camera's offset
    assert anchored.centre.anchored[beyond].all() and not anchored.centre.anchored[~beyond].any()
    # where the camera sees, anchoring changes nothing
    np.testing.assert_array_equal(anchored.centre.y_m[~beyond], plain.centre.y_m[~beyond])
    # the variance stays the map's (conservative), the source code says "anchored"
    np.testing.assert_array_equal(anchored.centre.var_m2[beyond], 4.0)


def test_anchoring_fills_near_range_and_gaps_from_their_own_sides():
    """The shift nearer than the camera's first distance comes from the near end of the optical course,
    a gap is bridged between its two sides -- not one offset for the whole course."""
    x = X_GRID_M
    ok = (x >= 8.0) & (x <= 60.0) & ~((x > 30.0) & (x < 40.0))
    optical = np.where(ok, 0.5 + 0.02 * x, np.nan)  # the map's error changes along the road
    digital_y = np.zeros(len(x))
    moved = anchor_digital(x, optical, ok, np.full(len(x), 0.01), digital_y, np.ones(len(x), bool))
    near = 0.5 + 0.02 * np.mean(x[(x >= 8.0) & (x <= 18.0)])
    np.testing.assert_allclose(moved[x < 8.0], near)
    np.testing.assert_allclose(moved[(x > 30.0) & (x < 40.0)], 0.5 + 0.02 * x[(x > 30.0) & (x < 40.0)])
    np.testing.assert_allclose(moved[x > 60.0], 0.5 + 0.02 * np.mean(x[(x >= 50.0) & (x <= 60.0)]))
    assert anchor_digital(x, optical, np.zeros(len(x), bool), np.ones(len(x)), digital_y, np.ones(len(x), bool)) is None


def test_anchoring_needs_a_common_distance():
    """An optical track valid only where the map is not: nothing to anchor to, the map as it is."""
    optical = optical_map(np.random.default_rng(12), x_max_m=40.0)
    dig = digital(0.7)
    dig_far = {k: (y, X_GRID_M > 60.0) for k, (y, _) in dig.items()}
    fused = fuse_optical_map(optical, dig_far, 0.5)
    np.testing.assert_array_equal(fused.centre.y_m[X_GRID_M > 60.0], dig["centre"][0][X_GRID_M > 60.0])
    assert not fused.centre.anchored.any()


def test_fixed_ramp():
    w = ramp_weights(X_GRID_M, 50.0)
    assert w[0] == 1.0 and w[25] == pytest.approx(0.5) and np.all(w[50:] == 0.0)
    optical = optical_map(np.random.default_rng(3))
    fused = fuse_optical_map(optical, digital(1.0), 0.25, scheme="ramp", ramp_end_m=50.0, anchor=False)
    assert fused.scheme == "ramp"
    assert fused.centre.y_m[0] == optical.centre.y_m[0]
    np.testing.assert_array_equal(fused.centre.y_m[50:], digital(1.0)["centre"][0][50:])


@pytest.mark.parametrize("optical_growth", [0.002, 0.01, 0.05])
def test_estimated_weights_beat_the_fixed_ramp(optical_growth):
    """Monte Carlo: optical error 0.05 m + growth * x, digital error 0.8 m; inverse variance wins."""
    rng = np.random.default_rng(4)
    sigma_opt = 0.05 + optical_growth * X_GRID_M
    sigma_dig = 0.8
    trials = 400
    optical = rng.normal(0.0, sigma_opt, (trials, M))
    dig = rng.normal(0.0, sigma_dig, (trials, 1)) + rng.normal(0.0, 0.1, (trials, M))
    valid = np.ones(M, dtype=bool)
    rmse = {}
    for scheme in ("inverse_variance", "ramp"):
        errors = np.array([
            fuse_course(X_GRID_M, optical[k], valid, sigma_opt**2, dig[k], valid, sigma_dig**2 + 0.01,
                        scheme=scheme).y_m
            for k in range(trials)
        ])
        rmse[scheme] = np.sqrt(np.mean(errors**2, axis=0))
    print(f"growth {optical_growth}: RMSE 0-100 m inverse variance {rmse['inverse_variance'].mean():.3f} m, "
          f"ramp {rmse['ramp'].mean():.3f} m")
    ratio = rmse["inverse_variance"].mean() / rmse["ramp"].mean()
    assert ratio < 0.98
    assert np.all(rmse["inverse_variance"] <= rmse["ramp"] * 1.1 + 0.01)


@given(st.lists(st.tuples(st.floats(0.0, 10.0), st.floats(0.0, 10.0)), min_size=1, max_size=20))
def test_inverse_variance_weights_are_in_unit_interval_and_minimise_the_variance(pairs):
    ov, dv = np.array(pairs).T
    w = inverse_variance_weights(ov, dv)
    assert np.all((w >= 0.0) & (w <= 1.0))
    best = w**2 * ov + (1 - w) ** 2 * dv
    for other in (0.0, 0.25, 0.5, 0.75, 1.0):
        assert np.all(best <= other**2 * ov + (1 - other) ** 2 * dv + 1e-12)


def test_digital_lateral_variance_matches_the_numerical_jacobian():
    rng = np.random.default_rng(5)
    a = rng.normal(size=(3, 3))
    cov = a @ a.T * np.array([0.5, 0.5, 0.001])[:, None] ** 0.5 * np.array([0.5, 0.5, 0.001])[None, :] ** 0.5
    pose = np.array([10.0, -4.0, 0.7])
    x = np.array([0.0, 10.0, 50.0, 100.0])
    var = digital_lateral_variance(x, cov, pose[2], map_sigma_m=0.2)
    points_map = np.column_stack([pose[0] + np.cos(pose[2]) * x, pose[1] + np.sin(pose[2]) * x])
    eps = 1e-6
    jac = np.zeros((len(x), 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        jac[:, i] = (map_to_ego(points_map, pose + d)[:, 1] - map_to_ego(points_map, pose - d)[:, 1]) / (2 * eps)
    expected = np.einsum("ki,ij,kj->k", jac, cov, jac) + 0.04
    np.testing.assert_allclose(var, expected, rtol=1e-6)
    # Known value: heading 0, diagonal covariance -> var_y + x^2 var_heading.
    simple = digital_lateral_variance(x, np.diag([4.0, 0.25, 1e-4]), 0.0)
    np.testing.assert_allclose(simple, 0.25 + x**2 * 1e-4)


def test_digital_road_courses_of_a_straight_map():
    dmap = DigitalMap(np.column_stack([np.linspace(-50, 300, 15), np.zeros(15)]), META)
    tracks = digital_road_courses(dmap, np.array([0.0, -1.75, 0.0]), X_GRID_M)
    np.testing.assert_allclose(tracks["left"][0], 5.25, atol=1e-9)
    np.testing.assert_allclose(tracks["right"][0], -1.75, atol=1e-9)
    np.testing.assert_allclose(tracks["centre"][0], 0.0, atol=1e-9)
    assert all(v.all() for _, v in tracks.values())
    fused = fuse_optical_map(optical_map(np.random.default_rng(6)), tracks, 0.3)
    assert np.nanmax(np.abs(fused.centre.y_m)) < 0.05


def test_bad_inputs_raise():
    valid = np.ones(M, dtype=bool)
    with pytest.raises(ValueError, match="scheme"):
        fuse_course(X_GRID_M, np.zeros(M), valid, np.zeros(M), np.zeros(M), valid, 1.0, scheme="hand")
    with pytest.raises(ValueError, match="optical_y_m"):
        fuse_course(X_GRID_M, np.zeros(5), valid, np.zeros(M), np.zeros(M), valid, 1.0)
    with pytest.raises(ValueError, match="digital_var_m2"):
        fuse_course(X_GRID_M, np.zeros(M), valid, np.zeros(M), np.zeros(M), valid, -1.0)
    with pytest.raises(ValueError, match="optical_var_m2"):
        fuse_course(X_GRID_M, np.zeros(M), valid, np.full(M, np.nan), np.zeros(M), valid, 1.0)
    with pytest.raises(ValueError, match="ramp_end_m"):
        ramp_weights(X_GRID_M, 0.0)
    with pytest.raises(ValueError, match="missing"):
        fuse_optical_map(None, {"left": (np.zeros(M), valid)}, 1.0, x_m=X_GRID_M)
    with pytest.raises(ValueError, match="x_m is required"):
        fuse_optical_map(None, digital(), 1.0)
    with pytest.raises(ValueError, match="x_m must equal"):
        fuse_optical_map(optical_map(np.random.default_rng(7)), digital(), 1.0, x_m=X_GRID_M[:50])
    with pytest.raises(ValueError, match="pose_cov"):
        digital_lateral_variance(X_GRID_M, np.eye(2), 0.0)
