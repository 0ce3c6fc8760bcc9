"""Sensor timing (roadpred/sensors/timing.py): the drawn latencies and jitters against the cited
ranges, monotone bus stamps, and what each stamp's reading measured.

Defaults of ``TimingConfig`` (docs/realism.md): latency uniform per sequence within camera 10-35 ms,
odometry 10-40 ms, radar 20-60 ms, GPS 50-200 ms; jitter (1 sigma) 1, 1, 2 and 5 ms.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from roadpred.bench.sources import frames_from_suite
from roadpred.dataset.frames import frame_record
from roadpred.geo import local_to_utm
from roadpred.rng import component_seeds
from roadpred.scene.sensing import TimingConfig
from roadpred.sensors.odometry import simulate_odometry
from roadpred.sensors.suite import frame_stamps_of, simulate_sensors
from roadpred.sensors.timing import SENSORS, bus_stamps, sensor_stamps, timing_rng
from roadpred.sensors.truth import ego_at, sample_times
from roadpred.world.world import build_world
from tests.conftest import make_scene

CITED = {"camera": (0.010, 0.035, 0.001), "odometry": (0.010, 0.040, 0.001), "radar": (0.020, 0.060, 0.002),
         "gnss": (0.050, 0.200, 0.005)}
RATE_HZ = {"camera": 10.0, "odometry": 50.0, "radar": 20.0, "gnss": 5.0}
N_SEEDS = 1500


@pytest.fixture(scope="module")
def worlds():
    """The same short drive with timing errors on and off, and their sensor suites."""
    out = {}
    for on in (True, False):
        world = build_world(make_scene(road={"length_m": 300.0}, seed=5, timing={"enabled": on}))
        out[on] = (world, simulate_sensors(world))
    return out


def test_defaults_are_the_cited_ranges():
    cfg = TimingConfig()
    for sensor, (low, high, jitter) in CITED.items():
        assert (getattr(cfg, f"{sensor}_latency_min_s"), getattr(cfg, f"{sensor}_latency_max_s"),
                getattr(cfg, f"{sensor}_jitter_s")) == (low, high, jitter)


@pytest.mark.parametrize("sensor", SENSORS)
def test_latency_is_uniform_in_the_cited_range_and_jitter_has_the_cited_sigma(sensor):
    cfg, (low, high, jitter) = TimingConfig(), CITED[sensor]
    t = sample_times(20.0, RATE_HZ[sensor])  # 20 s of messages at the sensor's rate
    latencies, residuals = [], []
    for seed in range(N_SEEDS):
        stamps, latency = sensor_stamps(cfg, seed, sensor, t)
        latencies.append(latency)
        residuals.append(stamps - t - latency)
    lat, res = np.array(latencies), np.concatenate(residuals)
    assert low <= lat.min() and lat.max() <= high
    assert stats.kstest((lat - low) / (high - low), "uniform").pvalue > 1e-3
    assert lat.mean() == pytest.approx(0.5 * (low + high), abs=4 * (high - low) / np.sqrt(12 * N_SEEDS))
    assert lat.std() == pytest.approx((high - low) / np.sqrt(12), rel=0.05)
    # per-message jitter: zero-mean normal with the cited sigma (> 10^4 messages: within 2 %)
    assert len(res) > 10_000
    assert res.std() == pytest.approx(jitter, rel=0.02)
    assert abs(res.mean()) < 4 * jitter / np.sqrt(len(res))
    assert abs(stats.kurtosis(res)) < 0.1 and abs(stats.skew(res)) < 0.05


def test_stamps_are_never_early_and_never_go_back():
    rng = np.random.default_rng(0)
    t = np.arange(1000) * 0.01
    stamps = bus_stamps(t, 0.005, 0.02, rng)  # jitter twice the message spacing: reordering without the rule
    assert np.all(np.diff(stamps) >= 0.0)
    assert np.all(stamps >= t)
    for sensor in SENSORS:
        for seed in range(20):
            s, _ = sensor_stamps(TimingConfig(), seed, sensor, sample_times(30.0, RATE_HZ[sensor]))
            assert np.all(np.diff(s) >= 0.0)


def test_draws_are_per_seed_and_per_sensor_independent():
    cfg, t = TimingConfig(), sample_times(10.0, 50.0)
    a, la = sensor_stamps(cfg, 3, "odometry", t)
    b, lb = sensor_stamps(cfg, 3, "odometry", t)
    assert la == lb and np.array_equal(a, b)
    assert sensor_stamps(cfg, 4, "odometry", t)[1] != la
    # another sensor's message count does not move this sensor's draws
    assert sensor_stamps(cfg, 3, "gnss", sample_times(10.0, 5.0))[1] == sensor_stamps(cfg, 3, "gnss",
                                                                                      sample_times(99.0, 5.0))[1]
    assert timing_rng(3, "radar").random() != timing_rng(3, "gnss").random()
    with pytest.raises(ValueError):
        timing_rng(3, "lidar")
    with pytest.raises(ValueError):
        TimingConfig(gnss_latency_min_s=0.3, gnss_latency_max_s=0.1)


def test_disabled_stamps_are_the_true_times(worlds):
    world, suite = worlds[False]
    assert np.array_equal(suite.odometry.t_s, sample_times(world.ego.duration_s, world.scene.odometry.rate_hz))
    assert np.array_equal(suite.gnss.t_s, sample_times(world.ego.duration_s, world.scene.gnss.rate_hz))
    assert np.array_equal(suite.radar.stamps_s, suite.radar.times_s)
    assert np.array_equal(suite.frame_stamps_s, world.frame_times_s)
    assert suite.timing_errors.to_dict() == dict.fromkeys(SENSORS, 0.0)
    frames = list(frames_from_suite(suite, world, images=False, limit=5))
    assert [f.t_s for f in frames] == [float(t) for t in world.frame_times_s[:5]]
    assert all(s.t_s == float(suite.radar.times_s[0]) for s in suite.radar_scans(-1.0, 0.0))


def test_gps_fix_stamped_at_t_carries_the_position_of_t_minus_latency(worlds):
    world, suite = worlds[True]
    g, err = suite.gnss, suite.gnss_errors
    latency = suite.timing_errors.gnss_latency_s
    assert CITED["gnss"][0] <= latency <= CITED["gnss"][1]
    delay = g.t_s - err.t_valid_s
    assert np.all(np.abs(delay - latency) < 5 * CITED["gnss"][2])
    ok = g.valid
    m = world.scene.map
    for t_truth, label in ((err.t_valid_s, "time of validity"), (g.t_s - latency, "stamp - latency")):
        truth = ego_at(world, t_truth)
        e, n = local_to_utm(truth.x_m + err.drift_m[:, 0] + err.white_m[:, 0],
                            truth.y_m + err.drift_m[:, 1] + err.white_m[:, 1], m.utm_origin_easting_m,
                            m.utm_origin_northing_m)
        # exact at the time of validity; within the jitter's travel (speed x 4 sigma) at stamp - latency
        tol = 1e-6 if label == "time of validity" else float(truth.speed_mps.max()) * 5 * CITED["gnss"][2]
        assert np.hypot(g.easting_m - e, g.northing_m - n)[ok].max() < tol, label
    # at its own stamp the car is ~ speed x latency further on: the lag an estimator sees
    at_stamp = ego_at(world, g.t_s)
    at_valid = ego_at(world, err.t_valid_s)
    lag = np.hypot(at_stamp.x_m - at_valid.x_m, at_stamp.y_m - at_valid.y_m)
    assert np.allclose(lag, at_valid.speed_mps * delay, rtol=0.02)


def test_odometry_and_radar_measure_the_truth_at_their_sample_time(worlds):
    world, suite = worlds[True]
    odo = suite.odometry
    t_true = sample_times(world.ego.duration_s, world.scene.odometry.rate_hz)
    delay = odo.t_s - t_true
    assert np.all(np.abs(delay - suite.timing_errors.odometry_latency_s) < 5 * CITED["odometry"][2])
    # the readings are those of the same sensor on a perfect clock: only the stamps move
    clock, _ = simulate_odometry(world, world.scene.odometry,
                                 np.random.default_rng(component_seeds(world.seed)["odometry"]))
    assert np.array_equal(clock.t_s, t_true)
    assert np.array_equal(clock.wheel_speeds_mps, odo.wheel_speeds_mps)
    assert np.array_equal(clock.yaw_rate_rps, odo.yaw_rate_rps)
    radar = suite.radar
    assert np.all(np.abs(radar.stamps_s - radar.times_s - radar.latency_s) < 5 * CITED["radar"][2])
    i = 12
    scan, _ = radar.scan(i)
    state = ego_at(world, radar.times_s[i : i + 1])
    ref, _ = radar.scan_from(i, float(radar.times_s[i]), *(float(a[0]) for a in (
        state.x_m, state.y_m, state.heading_rad, state.speed_mps, state.yaw_rate_rps)))
    assert scan.t_s == float(radar.stamps_s[i]) > float(radar.times_s[i])
    assert np.array_equal(scan.range_m, ref.range_m)


def test_frames_carry_bus_stamps_and_the_readings_stamped_since_the_previous_frame(worlds):
    world, suite = worlds[True]
    stamps, latency = frame_stamps_of(world)
    assert np.array_equal(stamps, suite.frame_stamps_s) and latency == suite.timing_errors.camera_latency_s
    assert np.all(np.abs(stamps - world.frame_times_s - latency) < 5 * CITED["camera"][2])
    n = 20
    frames = list(frames_from_suite(suite, world, images=False, reference_pose=True, limit=n))
    assert [f.t_s for f in frames] == [float(s) for s in stamps[:n]]
    odo_t = np.concatenate([f.odometry.t_s for f in frames])
    assert np.array_equal(odo_t, suite.odometry.t_s[suite.odometry.t_s <= stamps[n - 1] + 1e-9])
    for f, prev in zip(frames[1:], frames[:-1], strict=True):
        for t in [*f.odometry.t_s, *(s.t_s for s in f.radar), *(fix.t_s for fix in f.gps)]:
            assert prev.t_s < t <= f.t_s
        # the frame index links the frame to its truth at the exposure mid-point
        assert np.allclose(f.reference_pose, world.ego_pose(f.index))
    rec = frame_record(world, suite, 7, 7, 0)
    assert rec["t_s"] == round(float(stamps[7]), 6) and rec["truth"]["t_s"] == round(float(world.frame_times_s[7]), 6)
    assert rec["t_s"] > rec["truth"]["t_s"]
    assert rec["truth"]["latency_s"] == pytest.approx(suite.timing_errors.to_dict(), abs=1e-6)
    assert all(float(stamps[6]) < t <= float(stamps[7]) for t in rec["odometry"]["t_s"])
