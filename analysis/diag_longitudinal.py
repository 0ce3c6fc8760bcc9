"""Diagnose the longitudinal (along-road) map-matching error, relative to the map.

Usage::

    .venv/bin/python -m analysis.diag_longitudinal [--scenes A ...] [--seed N] [--pf-seed 0] [--sweep-every 5]

Per frame (truth is used here for scoring only; the chain never sees it):

* ``e_pf``: matched arc length minus the map-relative truth (the truth moved by the map's local
  displacement, projected onto the chain's current digital map) [m];
* ``e_gps``: the latest GPS fix projected onto the same map, minus the same truth [m]
  (the "GPS projected onto the map" baseline);
* ``std_s``: the particle cloud's std of ``s`` [m] (over-confidence: ``|e_pf| / std_s``);
* road class at the ego from the true curvature: straight, constant arc, curvature change (within
  +-20 m);
* every ``--sweep-every`` frames, the grid-fit log-likelihood and the trajectory-shape
  log-likelihood swept over ``s = s_true + delta`` (``d``, ``psi`` at the truth): the ``delta`` each
  term prefers (does a term pull ``s`` the wrong way?).
"""

from __future__ import annotations

import argparse

import numpy as np

from analysis.localization_report import localizer_config, map_error_at, scene_variant
from roadpred.geo import utm_to_local
from roadpred.localization.localizer import Localizer
from roadpred.localization.longitudinal import shape_point_log_likelihood
from roadpred.localization.matching import grid_fit_score, padded_occupancy, trajectory_log_likelihood
from roadpred.sensors.suite import simulate_sensors
from roadpred.world.world import build_world

DELTAS = np.arange(-15.0, 15.01, 0.5)


def road_class(world, s_road: float) -> str:
    c = world.road.centreline
    sel = np.abs(c.s - s_road) <= 20.0
    k = c.curvature_1pm[sel]
    if np.max(np.abs(k)) < 1e-4:
        return "straight"
    if np.ptp(k) < 0.1 * np.max(np.abs(k)):
        return "arc"
    return "change"


def traj_path(matcher, ego_pose_odo):
    cfg = matcher.config
    if not matcher._path:
        return None
    back = np.array([matcher._odo_m - o for o, _ in matcher._path])
    pts = np.array([p[:2] for _, p in matcher._path])
    keep = (back > 0.5 * cfg.trajectory_step_m) & (back <= cfg.trajectory_window_m)
    if keep.sum() < 3:
        return None
    x0, y0, th0 = ego_pose_odo
    dx, dy = pts[keep, 0] - x0, pts[keep, 1] - y0
    c, sn = np.cos(th0), np.sin(th0)
    return np.stack([c * dx + sn * dy, -sn * dx + c * dy], axis=1), back[keep]


def shape_path(matcher, ego_pose_odo):
    cfg = matcher.config
    if len(matcher._fine_path) < 10:
        return None
    back = np.array([matcher._odo_m - o for o, _ in matcher._fine_path])[::-1]
    pts = np.array([p[:2] for _, p in matcher._fine_path])[::-1]
    keep = back > 0.5 * cfg.shape_path_step_m
    back, pts = np.r_[0.0, back[keep]], np.vstack([ego_pose_odo[None, :2], pts[keep]])
    x0, y0, th0 = ego_pose_odo
    dx, dy = pts[:, 0] - x0, pts[:, 1] - y0
    c, sn = np.cos(th0), np.sin(th0)
    return np.stack([c * dx + sn * dy, -sn * dx + c * dy], axis=1), float(back[-1])


def run(scene, pf_seed: int, sweep_every: int, config=None):
    world = build_world(scene)
    suite = simulate_sensors(world)
    m = scene.map
    gx, gy = utm_to_local(suite.gnss.easting_m, suite.gnss.northing_m, m.utm_origin_easting_m, m.utm_origin_northing_m)
    loc = Localizer(suite.odometry, suite.gnss, suite.map_db, suite.radar_scans, suite.radar.mount,
                    m.utm_origin_easting_m, m.utm_origin_northing_m, np.random.default_rng(pf_seed), config)
    rows = []
    for f, t in enumerate(world.frame_times_s):
        fr = loc.step(float(t))
        if loc.matcher is None or not np.isfinite(fr.pose).all():
            continue
        s_road = float(world.ego.s_road_m[world.frame_ticks[f]])
        truth = np.asarray(world.ego_pose(f))
        aligned = truth.copy()
        aligned[:2] += map_error_at(suite, s_road)
        dmap, pf = loc.map, loc.matcher
        s_ref, d_ref = (float(v[0]) for v in dmap.project(aligned[None, :2]))
        psi_ref = float(np.angle(np.exp(1j * (aligned[2] - pf.table.heading_at(s_ref)))))
        ok = np.flatnonzero(suite.gnss.valid & (suite.gnss.t_s <= t + 1e-9))
        e_gps = np.nan
        if ok.size and t - suite.gnss.t_s[ok[-1]] < 1.0:
            e_gps = float(dmap.project(np.array([[gx[ok[-1]], gy[ok[-1]]]]))[0][0]) - s_ref
        row = {"f": f, "t": float(t), "cls": road_class(world, s_road), "e_pf": float(fr.map_state[0]) - s_ref,
               "e_gps": e_gps, "std_s": float(fr.std[0]), "grid_best": np.nan, "traj_best": np.nan,
               "grid_gap": np.nan, "traj_gap": np.nan, "shape_best": np.nan, "shape_gap": np.nan}
        if sweep_every and f % sweep_every == 0 and 2 * abs(DELTAS[0]) < s_ref < dmap.length_m - 50:
            s = s_ref + DELTAS
            d = np.full(s.size, d_ref)
            psi = np.full(s.size, psi_ref)
            cfg = pf.config
            score, _, _ = grid_fit_score(pf.table, s, d, psi, padded_occupancy(loc.grid), loc.grid.origin_xy,
                                         loc.grid.config.cell_m, fr.odometry_pose, cfg.stations_m, pf._offsets,
                                         pf._band, cfg.surface_weight)
            ll = score / cfg.temperature
            row["grid_best"] = float(DELTAS[np.argmax(ll)])
            row["grid_gap"] = float(ll.max() - ll[DELTAS.size // 2])  # nats the best wrong s beats the true one
            tp = traj_path(pf, fr.odometry_pose)
            if tp is not None:
                tl = trajectory_log_likelihood(pf.table, s, d, psi, tp[0], tp[1], cfg.trajectory_sigma_m)
                row["traj_best"] = float(DELTAS[np.argmax(tl)])
                row["traj_gap"] = float(tl.max() - tl[DELTAS.size // 2])
            sp = shape_path(pf, fr.odometry_pose)
            if sp is not None:
                path, length = sp
                knots = dmap.knot_s_m
                sel = (knots >= s[-1] - length + 10.0) & (knots <= s[0] - 2.5)
                if sel.sum() >= 3:
                    sl = shape_point_log_likelihood(pf.table, s, d_ref, psi_ref, path, dmap.points[sel],
                                                    cfg.shape_point_sigma_m)
                    row["shape_best"] = float(DELTAS[np.argmax(sl)])
                    row["shape_gap"] = float(sl.max() - sl[DELTAS.size // 2])
        rows.append(row)
    return rows


def summarize(rows, label: str) -> None:
    def col(name, sel=None):
        v = np.array([r[name] for r in rows], dtype=float)
        return v if sel is None else v[sel]

    cls = np.array([r["cls"] for r in rows])
    print(f"== {label}: {len(rows)} frames")
    print(f"{'class':10s} {'n':>4s} {'|e_pf| med/p95':>16s} {'|e_gps| med/p95':>16s} {'pf worse than gps':>18s} "
          f"{'std_s med':>9s} {'|e|/std med':>11s}")
    for c in ("straight", "arc", "change", "all"):
        sel = np.ones(len(rows), bool) if c == "all" else cls == c
        if not sel.any():
            continue
        ep, eg, sd = np.abs(col("e_pf", sel)), np.abs(col("e_gps", sel)), col("std_s", sel)
        g = np.isfinite(eg)
        print(f"{c:10s} {sel.sum():4d} {np.median(ep):7.2f}/{np.percentile(ep, 95):6.2f}  "
              f"{np.nanmedian(eg):7.2f}/{np.nanpercentile(eg, 95):6.2f}  {np.mean(ep[g] > eg[g]):18.2f} "
              f"{np.median(sd):9.2f} {np.median(ep / sd):11.2f}")
    t = col("t")
    print("over time (5 s bins): t0  mean e_pf  mean e_gps  std_s")
    for a in np.arange(0, t.max() + 5, 5.0):
        sel = (t >= a) & (t < a + 5)
        if sel.any():
            print(f"  {a:5.0f}  {np.mean(col('e_pf', sel)):+7.2f}  {np.nanmean(col('e_gps', sel)):+7.2f}  "
                  f"{np.mean(col('std_s', sel)):5.2f}   {' '.join(sorted(set(cls[sel])))}")
    gb, tb = col("grid_best"), col("traj_best")
    for name, b, gap in (("grid", gb, col("grid_gap")), ("trajectory", tb, col("traj_gap")),
                         ("shape", col("shape_best"), col("shape_gap"))):
        g = np.isfinite(b)
        if g.any():
            print(f"{name} term: best delta at the truth +-1 m in {np.mean(np.abs(b[g]) <= 1.0):.2f} of {g.sum()} sweeps; "
                  f"|best delta| median {np.median(np.abs(b[g])):.1f} m; beats the truth by median "
                  f"{np.median(gap[g]):.2f} nats (p90 {np.percentile(gap[g], 90):.2f})")
            for c in ("straight", "arc", "change"):
                sel = g & (cls == c)
                if sel.any():
                    print(f"   {c:9s} n={sel.sum():3d} |best| median {np.median(np.abs(b[sel])):5.1f} m, "
                          f"within 1 m {np.mean(np.abs(b[sel]) <= 1.0):.2f}, gap median {np.median(gap[sel]):.2f}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", nargs="+", default=["A"],
                   help="sequence letters A-E (scenes/<letter>_*.toml) or scene files (.toml)")
    p.add_argument("--seed", type=int, default=None, help="world seed override")
    p.add_argument("--pf-seed", type=int, default=0)
    p.add_argument("--sweep-every", type=int, default=5)
    p.add_argument("--map-noise-m", type=float, default=None, help="override [map] noise_m (what-if)")
    p.add_argument("--map-offset-sigma-m", type=float, default=None, help="override [map] offset_sigma_m")
    p.add_argument("--matching", nargs="*", default=[], metavar="KEY=VALUE", help="MatchingConfig overrides")
    args = p.parse_args(argv)
    config = localizer_config(dict(kv.split("=", 1) for kv in args.matching))
    for letter in args.scenes:
        scene = scene_variant(letter, args.seed, args.map_noise_m, args.map_offset_sigma_m)
        summarize(run(scene, args.pf_seed, args.sweep_every, config), f"{letter} seed {scene.seed}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
