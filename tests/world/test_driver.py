"""The driver model against its cited figures (docs/realism.md): SDLP on straights, curve cutting in
curves below 300 m radius, the shift away from oncoming vehicles, staying in the lane."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from roadpred.errors import ConfigError
from roadpred.rng import component_rngs
from roadpred.scene.drive import DriverConfig, EgoConfig
from roadpred.world.driver import (
    EGO_WIDTH_M,
    lane_limit_m,
    lane_offset_profile,
    meetings,
    sample_driver,
)
from roadpred.world.ego import build_ego_path
from roadpred.world.geometry import Piece, build_centreline
from roadpred.world.road import Road
from roadpred.world.world import build_world
from tests.conftest import make_scene

EGO = EgoConfig(speed_kmh=90.0)
N_DRIVERS = 8


def _road(pieces, lane_width_m=3.25) -> Road:
    return Road(centreline=build_centreline(tuple(pieces)), lane_width_m=lane_width_m, shoulder_m=0.25)


def _drivers(cfg: DriverConfig | None = None, n: int = N_DRIVERS):
    cfg = DriverConfig() if cfg is None else cfg
    return [sample_driver(cfg, np.random.default_rng(seed)) for seed in range(n)]


def _curvy_road(lane_width_m=3.25) -> Road:
    k_l, k_r = 1.0 / 200.0, -1.0 / 250.0
    return _road([Piece("straight", 200.0, 0, 0), Piece("clothoid", 80.0, 0, k_l), Piece("arc", 400.0, k_l, k_l),
                  Piece("clothoid", 80.0, k_l, 0), Piece("straight", 300.0, 0, 0), Piece("clothoid", 80.0, 0, k_r),
                  Piece("arc", 400.0, k_r, k_r), Piece("clothoid", 80.0, k_r, 0), Piece("straight", 200.0, 0, 0)],
                 lane_width_m)


def test_sdlp_on_a_long_straight_is_that_of_alert_drivers_on_the_road():
    # Verster & Roth 2011: alert (placebo) drivers on the road ~0.18 m; the cited span 0.15-0.30 m
    road = _road([Piece("straight", 12000.0, 0, 0)])
    measured, drawn = [], []
    for d in _drivers():
        y = lane_offset_profile(road, EGO, d).offset_m
        measured.append(y.std())
        drawn.append(d.sdlp_m)
    measured, drawn = np.array(measured), np.array(drawn)
    assert (measured > 0.15 * 0.85).all() and (measured < 0.30).all(), measured
    assert 0.17 < measured.mean() < 0.23
    assert np.abs(measured / drawn - 1.0).max() < 0.15  # the process delivers the drawn SDLP


def test_lane_keeping_is_a_smooth_drivable_path():
    road = _road([Piece("straight", 3000.0, 0, 0)])
    for d in _drivers(n=3):
        path = build_ego_path(road, lane_offset_profile(road, EGO, d), 20.0, road.length_m)
        a_lat = (EGO.speed_kmh / 3.6) ** 2 * path.curvature_1pm  # the road is straight: all from wander
        assert np.abs(path.curvature_1pm).max() < 2e-3  # radius > 500 m
        assert a_lat.std() < 0.3 and np.abs(a_lat).max() < 1.2  # [m/s^2], small against 2.5 in curves
        jerk_k = np.diff(path.curvature_1pm) / np.diff(path.sigma)
        assert np.abs(jerk_k).max() < 1e-3  # curvature continuous at the 0.1 m grid


def test_drivers_cut_curves_below_300_m_radius_inward_by_0_2_to_0_5_m():
    road = _curvy_road()
    c = road.centreline
    arcs = np.abs(c.curvature_1pm) > 1.0 / 300.0
    inward = []
    for d in _drivers():
        prof = lane_offset_profile(road, EGO, d)
        inward.append(float((prof.offset_m * np.sign(c.curvature_1pm))[arcs].mean()))
        # the cut begins before the curve: 20 m before the first clothoid ends, already inward
        assert prof.cutting_m[np.searchsorted(c.s, 270.0)] > 0.05
        assert abs(prof.cutting_m[np.searchsorted(c.s, 100.0)]) < 1e-3  # and not on the straight far ahead
    assert 0.2 <= np.mean(inward) <= 0.5, inward
    assert min(inward) > 0.1


def test_the_car_stays_in_its_lane():
    cfg = DriverConfig(sdlp_min_m=0.3, sdlp_max_m=0.3, curve_cut_min_s2=0.3, curve_cut_max_s2=0.3)
    for width in (2.75, 3.25):
        road = _curvy_road(width)
        for d in _drivers(cfg, n=4):
            y = lane_offset_profile(road, EGO, d).offset_m
            assert np.abs(y).max() <= lane_limit_m(road) < 0.5 * (width - EGO_WIDTH_M)


def test_the_driver_moves_right_while_an_oncoming_vehicle_passes():
    scene = make_scene(seed=3, road={"pieces": [{"kind": "straight", "length_m": 900.0}], "elevation_amplitude_m": 0.0},
                       traffic={"oncoming_per_km": 4.0, "preceding": 0, "vru_per_km": 0.0},
                       driver={"oncoming_shift_min_m": 0.2, "oncoming_shift_max_m": 0.2})
    w = build_world(scene)
    s_meet, _ = meetings(w.ego, w.traffic, w.road.lane_width_m)
    assert len(s_meet) >= 3
    # the lane keeping alone (the same driver, before the drive): the difference is the shift
    base = lane_offset_profile(w.road, scene.ego, sample_driver(scene.driver, component_rngs(3)["driver"]))
    s = w.ego.s_road_m
    diff = w.ego.lateral_m - w.road.offset_of("ego_lane_centre") - base(s)
    gaps = np.diff(np.concatenate([[-1e9], s_meet, [1e9]]))
    isolated = s_meet[(gaps[:-1] > 140.0) & (gaps[1:] > 140.0)]
    assert len(isolated) >= 1
    for m in isolated:
        at = np.argmin(np.abs(s - m))
        assert -0.21 < diff[at] < -0.17  # 0.2 m away (the lane limit compresses a little)
        v = w.ego.speed_mps[at]
        assert abs(diff[np.argmin(np.abs(s - (m - 4.0 * v)))]) < 0.01  # 4 s before: not yet
        assert diff[np.argmin(np.abs(s - (m - 1.5 * v)))] < -0.05  # 1.5 s before: on its way
    assert diff.max() < 0.01 and diff.min() > -0.21  # only ever away from the oncoming lane
    # the re-traced ego sits on the rebuilt path at its stations
    x, y, _, _ = w.ego_path.pose(w.ego.sigma_m)
    assert np.allclose(x, w.ego.x_m) and np.allclose(y, w.ego.y_m)


def test_driver_off_drives_the_exact_lane_centre_and_same_seed_is_identical():
    scene = make_scene(seed=11, road={"length_m": 400.0}, traffic={"oncoming_per_km": 6.0},
                       driver={"enabled": False})
    w = build_world(scene)
    assert np.array_equal(w.ego.lateral_m, np.full(len(w.ego), w.road.offset_of("ego_lane_centre")))
    on = make_scene(seed=11, road={"length_m": 400.0}, traffic={"oncoming_per_km": 6.0})
    a, b = build_world(on), build_world(on)
    assert a.geometry_sha256(decimals=None) == b.geometry_sha256(decimals=None)
    assert np.abs(a.ego.lateral_m - w.ego.lateral_m).max() > 0.05


def test_bad_driver_ranges_raise():
    with pytest.raises(ConfigError, match="sdlp_max_m"):
        make_scene(driver={"sdlp_min_m": 0.25, "sdlp_max_m": 0.2})
    with pytest.raises(ConfigError, match="correction_sd_m"):
        make_scene(driver={"sdlp_min_m": 0.1, "correction_sd_m": 0.1 + 1e-3, "sdlp_max_m": 0.2})
    assert dataclasses.is_dataclass(sample_driver(DriverConfig(), np.random.default_rng(0)))
    assert sample_driver(DriverConfig(enabled=False), np.random.default_rng(0)) is None
