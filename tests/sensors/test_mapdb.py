"""Map database: sparse irregular shape points, denser in curves, displaced by the configured errors."""

from __future__ import annotations

import numpy as np
import pytest

from roadpred.geo import utm_to_local
from roadpred.scene import MapConfig, RoadConfig
from roadpred.sensors.mapdb import build_map_database
from roadpred.world.geometry import build_centreline, sample_layout
from roadpred.world.road import Road


def _road(seed=4, length=20_000.0):
    pieces = sample_layout(RoadConfig(length_m=length, min_radius_m=100.0), np.random.default_rng(seed))
    return Road(build_centreline(pieces, start_heading_rad=0.4), lane_width_m=3.1, shoulder_m=0.25)


@pytest.fixture(scope="module")
def road():
    return _road()


def test_shape_points_are_sparse_irregular_and_denser_in_curves(road):
    cfg = MapConfig(noise_m=0.0, offset_sigma_m=0.0)
    db, err = build_map_database(road, cfg, np.random.default_rng(1))
    gaps = np.diff(err.s_m)
    assert gaps.min() >= 0.5 * cfg.min_spacing_m and gaps.max() <= 1.3 * cfg.max_spacing_m
    kappa = np.abs(road.centreline.curvature(err.s_m[:-1] + 0.5 * gaps))
    assert np.median(gaps[kappa > 1 / 300]) < 0.5 * np.median(gaps[kappa < 1e-5])
    x, y = utm_to_local(db.easting_m, db.northing_m, cfg.utm_origin_easting_m, cfg.utm_origin_northing_m)
    assert np.allclose(np.stack([x, y], 1), road.centreline.position(err.s_m), atol=1e-6)
    assert db.lane_count == 2 and db.lane_width_m == 3.0


@pytest.mark.parametrize("noise, offset", [(0.8, 0.0), (0.0, 2.0), (0.5, 1.5)])
def test_points_deviate_by_the_configured_amount(road, noise, offset):
    roads = [road] + [_road(seed=s) for s in (5, 6)] if offset > 0 else [road]
    dev = []
    for i, r in enumerate(roads):
        cfg = MapConfig(noise_m=noise, offset_sigma_m=offset)
        db, err = build_map_database(r, cfg, np.random.default_rng(10 + i))
        x, y = utm_to_local(db.easting_m, db.northing_m, cfg.utm_origin_easting_m, cfg.utm_origin_northing_m)
        dev.append(np.stack([x, y], 1) - r.centreline.position(err.s_m))
    dev = np.concatenate(dev)
    expected = np.hypot(noise, offset)
    # per-axis std; the offset is correlated over 300 m, so it needs a long road to average
    assert np.std(dev) == pytest.approx(expected, rel=0.15)
