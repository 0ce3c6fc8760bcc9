"""Radar grid map: Doppler static test, placement, scrolling window, decay, and the simulated radar."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roadpred.localization import gridmap as gm
from roadpred.records.streams import RadarMount, RadarScan

MOUNT = RadarMount(x_m=3.7, y_m=0.0, z_m=0.5, max_range_m=150.0, half_fov_rad=np.deg2rad(45.0))


def _scan_of_points(points_world, ego_pose, speed, yaw_rate, mount=MOUNT, target_vel=None, t_s=0.0):
    """Exact detections of world points (K, 2) seen from a moving ego (the radar model's geometry)."""
    x0, y0, h = ego_pose
    ch, sh = np.cos(h), np.sin(h)
    rx, ry = x0 + ch * mount.x_m - sh * mount.y_m, y0 + sh * mount.x_m + ch * mount.y_m
    vrx = speed * ch - yaw_rate * (mount.x_m * sh + mount.y_m * ch)
    vry = speed * sh + yaw_rate * (mount.x_m * ch - mount.y_m * sh)
    d = np.asarray(points_world, float) - [rx, ry]
    rng_m = np.hypot(d[:, 0], d[:, 1])
    u = d / rng_m[:, None]
    tv = np.zeros_like(d) if target_vel is None else np.asarray(target_vel, float)
    vr = np.sum((tv - [vrx, vry]) * u, axis=1)
    az = np.arctan2(d[:, 1], d[:, 0]) - h
    return RadarScan(t_s=t_s, range_m=rng_m, azimuth_rad=np.angle(np.exp(1j * az)), radial_velocity_mps=vr,
                     amplitude_db=np.full(len(rng_m), 20.0))


def test_static_mask_known_values_and_lever_arm():
    pts = np.array([[30.0, 5.0], [20.0, -8.0], [60.0, 1.0]])
    pose, v, w = (0.0, 0.0, 0.0), 25.0, 0.1
    scan = _scan_of_points(pts, pose, v, w)
    assert gm.static_mask(scan.range_m, scan.azimuth_rad, scan.radial_velocity_mps, v, w, MOUNT, 0.05).all()
    # without the lever arm (w * mount_x = 0.37 m/s sideways) the off-axis targets fail a tight test
    no_lever = RadarMount(0.0, 0.0, 0.5, 150.0, 1.0)
    assert not gm.static_mask(scan.range_m, scan.azimuth_rad, scan.radial_velocity_mps, v, w, no_lever, 0.05)[:2].any()
    # a preceding car at the ego's speed and an oncoming one are moving; a NaN reading is rejected
    moving = _scan_of_points(pts[:2], pose, v, w, target_vel=[[25.0, 0.0], [-20.0, 0.0]])
    assert not gm.static_mask(moving.range_m, moving.azimuth_rad, moving.radial_velocity_mps, v, w, MOUNT, 0.5).any()
    vr = scan.radial_velocity_mps.copy()
    vr[1] = np.nan
    assert gm.static_mask(scan.range_m, scan.azimuth_rad, vr, v, w, MOUNT, 0.05).tolist() == [True, False, True]


def test_detections_to_frame_inverts_the_scan_geometry():
    pts = np.array([[30.0, 5.0], [20.0, -8.0], [60.0, 1.0]])
    pose = (100.0, -50.0, 0.7)
    # points given in the world: rotate them into place first
    c, s = np.cos(0.7), np.sin(0.7)
    world = np.array([100.0, -50.0]) + pts @ np.array([[c, s], [-s, c]])
    scan = _scan_of_points(world, pose, 20.0, 0.0)
    back = gm.detections_to_frame(scan.range_m, scan.azimuth_rad, MOUNT, np.array(pose))
    np.testing.assert_allclose(back, world, atol=1e-9)


def test_accumulate_hits_clamps_and_ignores_outside():
    lo = np.zeros((4, 4), dtype=np.float32)
    pts = np.array([[0.1, 0.1]] * 10 + [[1.6, 0.4], [9.0, 9.0], [-0.1, 0.2]])
    n = gm.accumulate_hits(lo, pts, np.array([0.0, 0.0]), 0.5, 0.7, 3.5)
    assert n == 11
    assert lo[0, 0] == pytest.approx(3.5) and lo[3, 0] == pytest.approx(0.7)
    assert np.count_nonzero(lo) == 2


@settings(max_examples=40, deadline=None)
@given(di=st.integers(-12, 12), dj=st.integers(-12, 12), seed=st.integers(0, 1000))
def test_scroll_moves_content_by_whole_cells(di, dj, seed):
    a = np.random.default_rng(seed).random((10, 10))
    b = gm.scroll(a, (di, dj))
    for i in range(10):
        for j in range(10):
            si, sj = i + di, j + dj
            expected = a[si, sj] if 0 <= si < 10 and 0 <= sj < 10 else 0.0
            assert b[i, j] == expected


def test_grid_places_static_reflectors_and_drops_moving_ones():
    grid = gm.RadarGridMap(gm.GridConfig(cell_m=0.5, size_cells=200, recentre_m=10.0))
    posts = np.column_stack([np.arange(10.0, 200.0, 10.0), np.full(19, 4.0)])
    car = np.array([[40.0, -1.6]])
    for k in range(60):  # 3 s at 20 Hz, 25 m/s straight east
        t = 0.05 * k
        pose = np.array([25.0 * t, 0.0, 0.0])
        ahead = posts[(posts[:, 0] > pose[0] + 8.0) & (posts[:, 0] < pose[0] + 90.0)]
        static = _scan_of_points(ahead, pose, 25.0, 0.0, t_s=t)
        moving = _scan_of_points(car + [25.0 * t, 0.0], pose, 25.0, 0.0, target_vel=[[25.0, 0.0]], t_s=t)
        scan = RadarScan(t, *(np.concatenate([getattr(static, f), getattr(moving, f)])
                              for f in ("range_m", "azimuth_rad", "radial_velocity_mps", "amplitude_db")))
        grid.integrate(scan, pose, 25.0, 0.0, MOUNT)
    occ = grid.lookup(posts)
    seen = (posts[:, 0] > 18.0) & (posts[:, 0] < 115.0)  # in range once and inside the 100 m window
    assert (occ[seen] > 0.5).all()
    # the car (always 40 m ahead) left nothing; nothing off the post line either
    assert grid.lookup(car + [25.0 * 2.95, 0.0])[0] == 0.0
    occupied = np.argwhere(grid.occupancy() > 0.0)
    centres = grid.origin_xy + (occupied + 0.5) * grid.config.cell_m
    assert np.all(np.abs(centres[:, 1] - 4.0) < 0.5)


def test_window_scrolls_with_bounded_memory_and_decays():
    cfg = gm.GridConfig(cell_m=0.5, size_cells=64, recentre_m=5.0, decay_tau_s=2.0)
    grid = gm.RadarGridMap(cfg)
    grid.logodds[32, 32] = 3.0  # a reflector at the start (cell of x = y = 0)
    empty = RadarScan(0.0, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    for k in range(1, 2001):  # 2 km east at 1 m per 0.04 s
        grid.integrate(RadarScan(0.04 * k, *(getattr(empty, f) for f in ("range_m", "azimuth_rad",
                                                                            "radial_velocity_mps", "amplitude_db"))),
                       np.array([float(k), 0.0, 0.0]), 25.0, 0.0, MOUNT)
        if k == 10:
            # moved 10 m > recentre: the reflector moved in the window but kept its world position
            assert grid.lookup(np.array([[0.1, 0.1]]))[0] == pytest.approx(3.0 * np.exp(-0.36 / 2.0) / 3.5, rel=1e-5)  # decay from the first scan
    assert grid.logodds.shape == (64, 64)
    assert np.max(np.abs(grid.centre_xy - [2000.0, 0.0])) <= cfg.recentre_m
    assert grid.lookup(np.array([[0.1, 0.1]]))[0] == 0.0  # dropped behind


def test_simulated_radar_static_test_and_grid_on_scene(scene_a):
    """On scene A's radar, with the true ego motion: Doppler keeps static echoes, drops vehicles, and
    the grid's occupied cells lie on the true static scatterers."""
    from roadpred.sensors.radar import SOURCES
    from roadpred.sensors.truth import ego_at

    world, suite = scene_a
    cfg = gm.GridConfig()
    grid = gm.RadarGridMap(cfg, centre_xy=world.ego_pose(0)[:2])
    kept = {"static": [0, 0], "vehicle": [0, 0]}
    for i in range(0, 200):
        scan, truth = suite.radar.scan(i)
        # scan.t_s is the bus stamp (later by the radar's latency): the truth is at the scan's true time
        ego = ego_at(world, np.array([suite.radar.times_s[i]]))
        pose = np.array([ego.x_m[0], ego.y_m[0], ego.heading_rad[0]])
        v, w = float(ego.speed_mps[0]), float(ego.yaw_rate_rps[0])
        mask = gm.static_mask(scan.range_m, scan.azimuth_rad, scan.radial_velocity_mps, v, w, suite.radar.mount,
                              cfg.static_tol_mps, cfg.static_tol_rel)
        is_vehicle = np.isin(truth.source, [SOURCES.index("vehicle"), SOURCES.index("vru")])
        is_static = ~is_vehicle & (truth.source != SOURCES.index("clutter"))
        kept["static"][0] += int(mask[is_static].sum())
        kept["static"][1] += int(is_static.sum())
        kept["vehicle"][0] += int(mask[is_vehicle].sum())
        kept["vehicle"][1] += int(is_vehicle.sum())
        grid.integrate(scan, pose, v, w, suite.radar.mount)
    assert kept["static"][0] > 0.97 * kept["static"][1]
    assert kept["vehicle"][0] < 0.05 * max(kept["vehicle"][1], 1)
    occ = grid.occupancy()
    cells = np.argwhere(occ > 0.3)
    centres = grid.origin_xy + (cells + 0.5) * cfg.cell_m
    sc = suite.radar.scatterers
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(np.column_stack([sc.x_m, sc.y_m])).query(centres)
    assert np.mean(dist < 1.0) > 0.95


@pytest.mark.parametrize("kwargs, message", [
    ({"cell_m": 0.05}, "cell_m"), ({"size_cells": 8}, "size_cells"), ({"recentre_m": 500.0}, "recentre_m"),
    ({"decay_tau_s": 0.0}, "decay_tau_s"), ({"min_range_m": 200.0}, "min_range_m"),
])
def test_bad_config_raises(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gm.GridConfig(**kwargs)


def test_bad_integrate_input_raises():
    grid = gm.RadarGridMap()
    scan = RadarScan(0.0, np.ones(1), np.zeros(1), np.zeros(1), np.zeros(1))
    with pytest.raises(ValueError, match="ego_pose"):
        grid.integrate(scan, [0.0, np.nan, 0.0], 1.0, 0.0, MOUNT)
    with pytest.raises(ValueError, match="finite"):
        grid.integrate(scan, [0.0, 0.0, 0.0], np.nan, 0.0, MOUNT)


@pytest.fixture(scope="module")
def scene_a():
    from tests.localization.scene_cache import scene_a_world_and_sensors

    return scene_a_world_and_sensors()
