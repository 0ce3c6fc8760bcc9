"""How much can the map's shape tell about the along-road position? A Cramer-Rao bound per frame.

Usage::

    .venv/bin/python -m analysis.longitudinal_bound [--scenes A ...] [--seed N] [--noise-m 2.0 1.0 0.5]
                                                    [--gps-sigma-m 3.04] [--offset-sigma-m 3.0]

Model (the map database's, roadpred/sensors/mapdb.py): shape point ``p_i = road(s_i) + e(s_i) + n_i``
with the smooth error ``e`` (second-order Gauss-Markov per axis, std ``offset_sigma_m``, correlation
length ``offset_correlation_m``) and independent jitter ``n_i`` of ``sigma`` per axis. The normal
components of the point errors are correlated: ``Sigma_ij = n_i.n_j offset^2 rho(s_i - s_j) +
delta_ij sigma^2``; the Fisher information is ``J^T Sigma^-1 J`` (generalized least squares; the
locally rigid part of ``e`` is what the fitted translation and rotation absorb). Shape points and
their stations are the scene's own map database (Douglas-Peucker), ``--noise-m`` replaces the jitter.
A sensor that saw the true road perfectly over ``[s - back, s + ahead]`` (here 250 m behind, 40 m
ahead: the dead-reckoned path plus the grid window) fits the points with a translation (along,
across) and a rotation about the ego; only the normal component of each point's noise matters.
Fisher information ``F = sum_i J_i^T J_i / sigma^2`` with ``J_i = [n_i.e_along, n_i.e_across,
n_i.perp(p_i - ego)]``, weak priors on the rotation (0.05 rad) and the cross shift (5 m), as in the
matcher's shape term. Reported per scene, median over frames:

* ``shape``: bound on the along-road std from the shape points of one window [m];
* ``fused``: the same combined with GPS relative to the map as one fix (its error is a bias over the
  sequence: sqrt(gps_sigma^2 + offset_sigma^2) = 4.3 m for the shipped scenes) [m];
* ``floor``: std of the along-road component of the interpolated point noise at the ego [m] -- part
  of the "map frame" truth that no sensor can see (a point slid along the road leaves the shape as
  it is), so even a perfect fit keeps it.

Sets of assumptions (ASSUMPTIONS): the matcher's (a 250 m window, rotation and cross shift free
within weak priors); the local map fit (rotation and cross shift known to what the map's points near
the ego say, as the grid fit lays the map onto the road there), over 250 m, 500 m or all points seen
so far; and a generous one (heading and lateral offset to the map known almost exactly). "All past"
takes one rigid offset for the whole drive and perfect odometry, which is optimistic: the map's offset
decorrelates over 300 m. The bound uses the true road (ground truth; bench only) and a perfect sensor:
real matching does worse.
"""

from __future__ import annotations

import argparse

import numpy as np

from analysis.localization_report import scene_path
from roadpred.scene import load_scene
from roadpred.sensors.mapdb import build_map_database
from roadpred.world.world import build_world


def bound(world, stations, sigma, back=250.0, ahead=40.0, rot_std=0.05, shift_std=5.0, gps_map_sigma=4.3,
          offset_sigma=0.0, correlation_m=200.0):
    """Per frame (every 5th): the shape-only along-road std bound and the one fused with GPS [m]."""
    c = world.road.centreline
    xy = c.position(stations)
    th_pts = c.heading(stations)
    nrm = np.stack([-np.sin(th_pts), np.cos(th_pts)], axis=1)
    shape, fused = [], []
    for f in range(0, world.n_frames, 5):
        s = float(world.ego.s_road_m[world.frame_ticks[f]])
        x, y, h = world.ego_pose(f)
        sel = (stations >= s - back) & (stations <= s + ahead)
        ea, ec = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
        r = xy[sel] - np.array([x, y])
        n = nrm[sel]
        jac = np.stack([n @ ea, n @ ec, -r[:, 1] * n[:, 0] + r[:, 0] * n[:, 1]], axis=1)
        u = np.abs(stations[sel][:, None] - stations[sel][None, :]) / correlation_m
        cov = (n @ n.T) * offset_sigma ** 2 * (1 + u) * np.exp(-u) + np.eye(len(n)) * max(sigma, 1e-3) ** 2
        fisher = jac.T @ np.linalg.solve(cov, jac) + np.diag([0.0, 1.0 / shift_std ** 2, 1.0 / rot_std ** 2])
        var = np.linalg.inv(fisher + 1e-12 * np.eye(3))[0, 0] if sel.sum() >= 3 else np.inf
        shape.append(np.sqrt(var))
        fused.append(1.0 / np.sqrt(1.0 / var + 1.0 / gps_map_sigma ** 2))
    return np.array(shape), np.array(fused)


ASSUMPTIONS = {
    # name: (window behind [m], rotation prior [rad], cross-shift prior [m]); None: from the map's local
    # accuracy -- the grid lays the map onto the road the ego sees, so the map's heading and lateral
    # offset there are known to what two shape points ~24 m apart tell: sqrt(2) sigma / 24 m, sigma / sqrt(2)
    "window, free": (250.0, 0.05, 5.0),        # what the matcher's shape term assumes
    "window, local fit": (250.0, None, None),
    "500 m, local fit": (500.0, None, None),
    "all past, local fit": (1e9, None, None),  # one rigid offset for the whole drive, perfect odometry
    "window, generous": (250.0, 0.002, 0.3),   # heading and lateral offset to the map known almost exactly
    "all past, generous": (1e9, 0.002, 0.3),
}


def floor_std(world, stations, sigma, rng, n=400) -> float:
    """Std [m] of the along-road component of the interpolated white point noise at the ego (unobservable)."""
    noise = rng.normal(0.0, sigma, (n, stations.size, 2))
    out = []
    for f in range(0, world.n_frames, 10):
        s = float(world.ego.s_road_m[world.frame_ticks[f]])
        h = world.ego_pose(f)[2]
        k = int(np.clip(np.searchsorted(stations, s) - 1, 0, stations.size - 2))
        a = (s - stations[k]) / (stations[k + 1] - stations[k])
        e = (1 - a) * noise[:, k] + a * noise[:, k + 1]
        out.append(e @ np.array([np.cos(h), np.sin(h)]))
    return float(np.std(np.concatenate(out)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", nargs="+", default=["A", "B", "C", "D", "E"],
                   help="sequence letters A-E (scenes/<letter>_*.toml) or scene files (.toml)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--noise-m", type=float, nargs="+", default=None,
                   help="shape-point jitter per axis [m] (default: the scene's [map] noise_m)")
    p.add_argument("--gps-sigma-m", type=float, default=float(np.hypot(3.0, 0.5)),
                   help="GPS error std per axis (drift and white) [m]")
    p.add_argument("--offset-sigma-m", type=float, default=None,
                   help="map smooth-error std per axis [m] (default: the scene's [map] offset_sigma_m)")
    args = p.parse_args(argv)
    offset0 = load_scene(scene_path(args.scenes[0])).map.offset_sigma_m
    offset = offset0 if args.offset_sigma_m is None else args.offset_sigma_m
    gps_map = float(np.hypot(args.gps_sigma_m, offset))
    print(f"GPS relative to the map's offset: {gps_map:.2f} m per axis, a bias over the drive (one fix's worth).")
    print("ratio = expected median |error| of an efficient estimator / that of GPS alone, both against the")
    print("map-frame truth, i.e. sqrt(fused^2 + floor^2) / sqrt(gps_map^2 + floor^2)")
    print(f"{'seq':6s} {'noise':>5s} {'floor':>5s}  " + "  ".join(f"{k + ' fused/ratio':>31s}" for k in ASSUMPTIONS))
    for letter in args.scenes:
        scene = load_scene(scene_path(letter))
        if args.seed is not None:
            scene = scene.with_seed(args.seed)
        world = build_world(scene)
        rng = np.random.default_rng(0)
        _, err = build_map_database(world.road, scene.map, rng, world.junctions)
        stations = err.s_m
        for sigma in (args.noise_m or [scene.map.noise_m]):
            fl = floor_std(world, stations, sigma, rng)
            cells = []
            for back, rot, shift in ASSUMPTIONS.values():
                # the local fit: the map's heading and lateral offset near the ego known to what two points
                # ~50 m apart say of the smooth error (its relative accuracy) and the jitter
                rel = offset * np.sqrt(2 * (1 - (1 + 50 / scene.map.offset_correlation_m)
                                            * np.exp(-50 / scene.map.offset_correlation_m)))
                rot = np.hypot(rel, sigma) * np.sqrt(2.0) / 50.0 if rot is None else rot
                shift = np.hypot(rel, sigma) / np.sqrt(2.0) if shift is None else shift
                _, fused = bound(world, stations, sigma, back=back, rot_std=rot, shift_std=shift,
                                 gps_map_sigma=gps_map, offset_sigma=offset,
                                 correlation_m=scene.map.offset_correlation_m)
                f = float(np.median(fused))
                cells.append(f"{f:26.2f} / {np.hypot(f, fl) / np.hypot(gps_map, fl):4.2f}")
            print(f"{letter + ('' if args.seed is None else str(args.seed)):6s} {sigma:5.2f} {fl:5.2f}  " + "  ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
