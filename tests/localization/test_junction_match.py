"""Junction mouths in the grid map against the map's junction nodes (roadpred.localization.junction_match)."""

from __future__ import annotations

import numpy as np
import pytest

from roadpred.localization.digital_map import DigitalMap, MapSideRoad
from roadpred.localization.gridmap import RadarGridMap, cell_indices
from roadpred.localization.junction_match import JunctionDetection, apply_junction_fix
from roadpred.localization.matching import MapMatcher
from roadpred.localization.matching_config import MatchingConfig
from roadpred.records.streams import RoadMeta

NODE_X_M = 300.0


def _paint(grid, pts, value=3.5):
    flat, inside = cell_indices(pts, grid.origin_xy, grid.config.cell_m, grid.config.size_cells)
    grid.logodds.ravel()[flat[inside]] = value


def _scene(true_junction_x_m, side=-1, with_mouth=True):
    """A straight map road along x with a side road at x = 300 m, and a grid whose verge lines (at
    +-3.2 m) have a mouth at ``true_junction_x_m`` with the side road's edges (5.5 m wide) behind it."""
    xs = np.arange(0, 601, 30.0)
    stub = np.array([[NODE_X_M, 0.0], [NODE_X_M, side * 25.0], [NODE_X_M, side * 50.0]])
    dmap = DigitalMap(np.stack([xs, np.zeros_like(xs)], 1), RoadMeta(2, 3.0),
                      [MapSideRoad(node_index=10, points=stub, width_m=5.5)])
    grid = RadarGridMap(centre_xy=(290.0, 0.0))
    xv = np.arange(200, 400, 0.5)
    _paint(grid, np.stack([xv, np.full_like(xv, -side * 3.2)], 1))
    gap = np.abs(xv - true_junction_x_m) > (2.75 + 8.0 if with_mouth else -1.0)  # corner radii ~8 m
    _paint(grid, np.stack([xv[gap], np.full_like(xv[gap], side * 3.2)], 1))
    if with_mouth:
        yv = side * np.arange(3.2 + 8.0, 45.0, 0.5)
        for e in (-2.85, 2.85):
            _paint(grid, np.stack([np.full_like(yv, true_junction_x_m + e), yv], 1))
    return dmap, grid


def _matcher(dmap, s0=290.0):
    m = MapMatcher(dmap, MatchingConfig(n_particles=300), np.random.default_rng(0))
    m.initialize_from_pose(np.array([s0, -1.5, 0.0]), np.array([0.5, 0.2, 0.005]))
    return m


def test_map_carries_the_junction_nodes():
    dmap, _ = _scene(300.0)
    j = dmap.junctions
    assert len(j) == 1 and j.s_m[0] == pytest.approx(NODE_X_M, abs=1e-6)
    assert j.side[0] == -1 and j.angle_rad[0] == pytest.approx(np.pi / 2) and j.width_m[0] == 5.5
    assert (j.x_m[0], j.y_m[0]) == (NODE_X_M, 0.0) and j.reach_m[0] == pytest.approx(50.0)


@pytest.mark.parametrize("shift_m, side", [(3.0, -1), (-4.0, -1), (2.0, 1), (0.0, 1)])
def test_a_mouth_seen_in_the_grid_corrects_the_along_road_position(shift_m, side):
    # the cloud believes the ego at s = 290 m; the mouth lies shift_m farther along than the map says,
    # so the ego is at 290 - shift_m relative to the map
    dmap, grid = _scene(NODE_X_M + shift_m, side)
    m = _matcher(dmap)
    ego_odo = np.array([290.0, -1.5, 0.0])  # odometry frame = local frame here
    m._junction_fix(grid, ego_odo)
    fix = m.last_junction
    assert fix is not None and fix.detection.delta_m == pytest.approx(shift_m, abs=0.5)
    assert fix.measured_s_m == pytest.approx(fix.prior_s_m - fix.detection.delta_m)
    cfg = m.config
    gain = cfg.junction_prior_floor_m ** 2 / (cfg.junction_prior_floor_m ** 2 + cfg.junction_sigma_m ** 2
                                              + cfg.junction_detect_sigma_m ** 2)
    assert float(m.weights @ m.s) == pytest.approx(290.0 - gain * shift_m, abs=0.3)
    m._junction_fix(grid, ego_odo)  # each junction is used once
    assert m.last_junction is None


def test_no_mouth_no_fix():
    dmap, grid = _scene(300.0, with_mouth=False)  # the verge runs on across the node: nothing to see
    m = _matcher(dmap)
    m._junction_fix(grid, np.array([290.0, -1.5, 0.0]))
    assert m.last_junction is None and float(m.weights @ m.s) == pytest.approx(290.0, abs=0.2)


def test_fix_is_a_kalman_update_of_s():
    rng = np.random.default_rng(1)
    s = 100.0 + rng.normal(0.0, 0.5, 5000)
    w = np.full(s.size, 1.0 / s.size)
    cfg = MatchingConfig()
    new = apply_junction_fix(s, w, JunctionDetection(delta_m=4.0, score=1.0, edge=1.0, contrast=1.0), cfg)
    var, r2 = cfg.junction_prior_floor_m ** 2, cfg.junction_sigma_m ** 2 + cfg.junction_detect_sigma_m ** 2
    assert new.mean() == pytest.approx(s.mean() - 4.0 * var / (var + r2), abs=1e-9)
    assert new.std() == pytest.approx(s.std() * np.sqrt(r2 / (var + r2)), rel=1e-9)


def test_junction_fixes_can_be_turned_off():
    dmap, grid = _scene(303.0)
    m = MapMatcher(dmap, MatchingConfig(n_particles=300, junction_sigma_m=0.0), np.random.default_rng(0))
    m.initialize_from_pose(np.array([290.0, -1.5, 0.0]), np.array([0.5, 0.2, 0.005]))
    m._junction_fix(grid, np.array([290.0, -1.5, 0.0]))
    assert m.last_junction is None


def test_junction_angle_survives_a_vertex_next_to_the_node():
    # a vendor vertex 1 m before the node, both off by a few decimetres the other way: the spline kinks
    # there by tens of degrees; the angle of the side road (90 deg) is read from the chord over +-10 m
    xs = np.array([0.0, 40.0, 80.0, 119.0, 120.0, 160.0, 200.0])
    ys = np.array([0.0, 0.0, 0.0, 0.45, -0.45, 0.0, 0.0])
    stub = np.array([[120.0, -0.45], [120.0, -25.45], [120.0, -50.45]])
    dmap = DigitalMap(np.stack([xs, ys], 1), RoadMeta(2, 3.0), [MapSideRoad(node_index=4, points=stub, width_m=5.5)])
    _, _, heading, _ = dmap.evaluate(dmap.junctions.s_m[0])
    assert abs(np.rad2deg(float(heading))) > 20.0  # the spline's own tangent there is useless
    assert np.rad2deg(dmap.junctions.angle_rad[0]) == pytest.approx(90.0, abs=3.0)


def test_a_mouth_beyond_the_gate_is_not_fused():
    # the mouth 11 m from the node: inside the +-12 m sweep, but 3.4 sigma of the innovation
    # (hypot(3, 1, 0.5) = 3.2 m): another structure, not this junction; it stays open
    dmap, grid = _scene(NODE_X_M + 11.0, -1)
    m = _matcher(dmap)
    m._junction_fix(grid, np.array([290.0, -1.5, 0.0]))
    assert m.last_junction is None and m.junction_gated == 1
    assert float(m.weights @ m.s) == pytest.approx(290.0, abs=0.2)
