"""Map database: smooth correlated shape error, Douglas-Peucker shape points, junction nodes and side-road stubs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from roadpred.geo import utm_to_local
from roadpred.records.streams import MapDatabase
from roadpred.scene.road import RoadConfig
from roadpred.scene.sensing import MapConfig
from roadpred.sensors.mapdb import build_map_database, douglas_peucker, smooth_error
from roadpred.world.geometry import build_centreline, sample_layout
from roadpred.world.junctions import Junctions
from roadpred.world.road import Road


def _road(seed=4, length=20_000.0):
    pieces = sample_layout(RoadConfig(length_m=length, min_radius_m=100.0), np.random.default_rng(seed))
    return Road(build_centreline(pieces, start_heading_rad=0.4), lane_width_m=3.1, shoulder_m=0.25)


def _junctions():
    return Junctions(kind=np.array([0, 1, 0]), s_m=np.array([300.0, 600.0, 900.0]), side=np.array([-1, 1, 1]),
                     angle_rad=np.array([np.pi / 2, 1.3, 1.4]), width_m=np.array([5.6, 3.0, 6.1]),
                     length_m=np.array([80.0, 20.0, 30.0]))


@pytest.fixture(scope="module")
def road():
    return _road()


def test_smooth_error_has_the_drawn_size_and_correlation_length():
    # 40 runs of 10 km, 1 m step, sigma 4 m, L = 200 m: the empirical autocorrelation against the
    # second-order Gauss-Markov one (1 + u/L) exp(-u/L), and the lag where it falls to 2/e
    rng = np.random.default_rng(3)
    sigma, corr = 4.0, 200.0
    runs = np.stack([smooth_error(10_000, 1.0, sigma, corr, rng, dims=1)[:, 0] for _ in range(40)])
    assert np.std(runs) == pytest.approx(sigma, rel=0.08)
    lags = np.arange(0, 801, 25)
    acf = np.array([np.mean(runs[:, : runs.shape[1] - k] * runs[:, k:]) for k in lags]) / np.mean(runs * runs)
    model = (1 + lags / corr) * np.exp(-lags / corr)
    assert np.max(np.abs(acf - model)) < 0.1
    measured_l = np.interp(-2 / np.e, -acf, lags)  # acf(L) = 2/e for this process
    assert measured_l == pytest.approx(corr, rel=0.15)
    # smooth: the error's heading (slope) changes little from one metre to the next
    slope = np.diff(runs, axis=1)
    assert np.std(slope) == pytest.approx(sigma / corr, rel=0.15)  # std of e' = beta sigma


def test_douglas_peucker_keeps_the_tolerance_and_drops_straights():
    x = np.linspace(0, 1000, 1001)
    y = np.where(x < 500, 0.0, 0.002 * (x - 500) ** 2)
    pts = np.stack([x, y], 1)
    idx = douglas_peucker(pts, 1.0)
    assert idx[0] == 0 and idx[-1] == 1000
    assert not np.any((idx > 0) & (idx < 480))  # the straight needs no point
    dist = []
    for i, j in zip(idx[:-1], idx[1:], strict=True):  # each dense point's distance to its chord
        ab, r = pts[j] - pts[i], pts[i:j + 1] - pts[i]
        dist.append(np.abs(ab[0] * r[:, 1] - ab[1] * r[:, 0]) / np.hypot(*ab))
    assert np.max(np.concatenate(dist)) <= 1.0 + 1e-9


def test_shape_points_follow_the_road_within_the_tolerance_without_errors(road):
    cfg = MapConfig(noise_m=0.0, offset_sigma_m=0.0)
    db, err = build_map_database(road, cfg, np.random.default_rng(1))
    gaps = np.diff(err.s_m)
    assert gaps.max() <= cfg.max_spacing_m + 1.0
    kappa = np.abs(road.centreline.curvature(err.s_m[:-1] + 0.5 * gaps))
    # Douglas-Peucker spacing in a curve ~ sqrt(8 tol R) (49 m at R = 300 m, 1 m tolerance), straights at
    # the 50 m cap: measured medians 26 m in curves below 300 m radius vs 47 m on straights
    assert np.median(gaps[kappa > 1 / 300]) < 0.7 * np.median(gaps[kappa < 1e-5])
    x, y = utm_to_local(db.easting_m, db.northing_m, cfg.utm_origin_easting_m, cfg.utm_origin_northing_m)
    assert np.allclose(np.stack([x, y], 1), road.centreline.position(err.s_m), atol=1e-6)
    assert db.lane_count == 2 and db.lane_width_m == 3.0 and db.side_roads == ()


def test_points_deviate_by_the_configured_amount(road):
    # the shipped defaults (4 m smooth error, 0.5 m point jitter) over 3 roads of 20 km
    devs = []
    for i, r in enumerate([road, _road(5), _road(6)]):
        cfg = MapConfig()
        db, err = build_map_database(r, cfg, np.random.default_rng(10 + i))
        x, y = utm_to_local(db.easting_m, db.northing_m, cfg.utm_origin_easting_m, cfg.utm_origin_northing_m)
        devs.append(np.stack([x, y], 1) - r.centreline.position(err.s_m))
        assert np.allclose(devs[-1], err.offset_m + err.noise_m, atol=1e-3)
    dev = np.concatenate(devs)
    assert np.std(dev) == pytest.approx(np.hypot(cfg.offset_sigma_m, cfg.noise_m), rel=0.2)
    # relative accuracy: two points 100 m apart differ by sigma sqrt(2 (1 - rho(100 m))) per axis
    rho = (1 + 100 / cfg.offset_correlation_m) * np.exp(-100 / cfg.offset_correlation_m)
    e = err.dense_offset_m
    diff = e[100:] - e[:-100]
    assert np.std(diff) == pytest.approx(cfg.offset_sigma_m * np.sqrt(2 * (1 - rho)), rel=0.3)


def test_side_roads_are_nodes_with_stubs_and_driveways_are_not_in_the_map():
    road = _road(4, 1500.0)
    cfg = MapConfig()
    junctions = _junctions()
    db, err = build_map_database(road, cfg, np.random.default_rng(2), junctions)
    assert len(db.side_roads) == 2  # the driveway at 600 m is not in a commercial map
    assert np.allclose(err.node_s_m, [300.0, 900.0])
    x, y = utm_to_local(db.easting_m, db.northing_m, cfg.utm_origin_easting_m, cfg.utm_origin_northing_m)
    for stub, j, k in zip(db.side_roads, (0, 2), err.node_point_index, strict=True):
        assert stub.node_index == k
        sx, sy = utm_to_local(stub.easting_m, stub.northing_m, cfg.utm_origin_easting_m, cfg.utm_origin_northing_m)
        assert (sx[0], sy[0]) == pytest.approx((x[k], y[k]))
        # the stub leaves at the junction's angle on its side (within the point jitter over 25-50 m)
        heading = road.centreline.heading(np.array([junctions.s_m[j]]))[0]
        d = np.array([sx[-1] - sx[0], sy[-1] - sy[0]])
        rel = np.angle(np.exp(1j * (np.arctan2(d[1], d[0]) - heading)))
        assert rel == pytest.approx(junctions.side[j] * junctions.angle_rad[j], abs=0.15)
        assert stub.width_m == round(junctions.width_m[j] * 4) / 4
    # the node's own error is the node error (1 m per axis class), not the 0.5 m point jitter
    assert np.all(np.abs(err.noise_m[err.node_point_index]) < 5 * cfg.node_noise_m)


def test_node_error_statistics_over_many_seeds():
    road = _road(4, 1500.0)
    cfg = MapConfig()
    own, shared = [], []
    for seed in range(120):
        _, err = build_map_database(road, cfg, np.random.default_rng(seed), _junctions())
        own.append(err.noise_m[err.node_point_index])
        shared.append(err.offset_m[err.node_point_index])
    assert np.std(np.concatenate(own)) == pytest.approx(cfg.node_noise_m, rel=0.12)
    assert np.std(np.concatenate(shared)) == pytest.approx(cfg.offset_sigma_m, rel=0.12)


def test_map_json_round_trip_and_old_files():
    road = _road(4, 1500.0)
    db, _ = build_map_database(road, MapConfig(), np.random.default_rng(2), _junctions())
    back = MapDatabase.from_dict(json.loads(json.dumps(db.to_dict())))
    assert len(back.side_roads) == 2 and back.side_roads[1].node_index == db.side_roads[1].node_index
    assert np.allclose(back.side_roads[0].easting_m, db.side_roads[0].easting_m, atol=1e-3)
    old = db.to_dict()
    del old["side_roads"]  # a map.json written before junctions existed: a map without side roads
    assert MapDatabase.from_dict(old).side_roads == ()
    bad = db.to_dict()
    bad["side_roads"][0]["node_index"] = len(db.easting_m) + 3
    with pytest.raises(ValueError, match="node_index"):
        MapDatabase.from_dict(bad)


def test_same_seed_same_map():
    road = _road(4, 1500.0)
    a, _ = build_map_database(road, MapConfig(), np.random.default_rng(7), _junctions())
    b, _ = build_map_database(road, MapConfig(), np.random.default_rng(7), _junctions())
    assert json.dumps(a.to_dict()) == json.dumps(b.to_dict())
