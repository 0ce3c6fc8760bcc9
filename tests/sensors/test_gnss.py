"""GPS: configured drift sigma and correlation time, outages, UTM output."""

from __future__ import annotations

import numpy as np
import pytest

from roadpred.geo import utm_to_local
from roadpred.rng import component_rngs
from roadpred.sensors.gnss import draw_outages, gauss_markov, simulate_gnss
from roadpred.world.world import build_world
from tests.conftest import make_scene


def test_gauss_markov_has_configured_sigma_and_correlation_time():
    sigma, tau, dt = 4.0, 30.0, 0.2
    e = gauss_markov(400_000, dt, sigma, tau, np.random.default_rng(1), dims=2)
    assert np.std(e) == pytest.approx(sigma, rel=0.1)
    x = e[:, 0] - e[:, 0].mean()
    lags = np.arange(1, int(4 * tau / dt))
    acf = np.array([np.dot(x[:-k], x[k:]) / np.dot(x, x) for k in lags])
    tau_est = lags[np.argmax(acf < np.exp(-1.0))] * dt  # first lag below 1/e
    assert tau_est == pytest.approx(tau, rel=0.1)


def test_outages_follow_their_rate():
    out = draw_outages(36_000.0, 0.5, np.random.default_rng(2))
    per_min = len(out) / (36_000.0 / 60.0)
    assert per_min == pytest.approx(0.5 / (1 + 0.5 * 9.0 / 60.0), rel=0.15)  # busy time reduces the rate
    assert all(3.0 <= b - a <= 15.0 for a, b in out)


@pytest.fixture(scope="module")
def world():
    return build_world(make_scene(seed=12, road={"length_m": 800.0},
                                  gnss={"drift_sigma_m": 5.0, "outages_per_min": 10.0}))


def test_fixes_are_truth_plus_drawn_error_in_utm(world):
    scene = world.scene
    trace, err = simulate_gnss(world, scene.gnss, scene.map, component_rngs(world.seed)["gnss"])
    assert np.allclose(np.diff(trace.t_s), 1.0 / scene.gnss.rate_hz)
    x, y = utm_to_local(trace.easting_m, trace.northing_m, scene.map.utm_origin_easting_m,
                        scene.map.utm_origin_northing_m)
    tx = np.interp(trace.t_s, world.ego.t_s, world.ego.x_m)
    ty = np.interp(trace.t_s, world.ego.t_s, world.ego.y_m)
    v = trace.valid
    assert np.allclose(x[v] - tx[v], err.drift_m[v, 0] + err.white_m[v, 0], atol=1e-6)
    assert np.allclose(y[v] - ty[v], err.drift_m[v, 1] + err.white_m[v, 1], atol=1e-6)
    assert (~v).any() and np.isnan(trace.easting_m[~v]).all()
    assert trace.easting_m[v].min() > 500_000  # really UTM
