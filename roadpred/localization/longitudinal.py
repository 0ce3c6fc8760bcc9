"""The opt-in longitudinal terms of map matching (off by default; :class:`~roadpred.localization.matching.MatchingConfig`).

* :func:`shape_point_log_likelihood`: the dead-reckoned path against the map database's raw shape
  points, with the map's accuracy class as their noise (``MatchingConfig.shape_window_m``);
* :func:`remove_longitudinal_trend`: the grid term without its smooth dependence on ``s``
  (``MatchingConfig.grid_s_trend_m``).

Why they are off: ``reports/localization/longitudinal.md`` (with the commercial-grade map they make
the particle cloud's spread honest but do not lower the longitudinal error, and they cost the road
course 5-16 %).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from roadpred.localization.map_table import MapTable


def shape_point_log_likelihood(table: MapTable, s_candidates, d_m: float, psi_rad: float, path_ego_xy,
                                points_xy, sigma_m: float, rotation_std_rad: float = 0.05,
                                shift_std_m: float = 5.0) -> np.ndarray:
    """Log-likelihood (C,) of the map's raw shape points given the ego's past path, per candidate arc length.

    ``path_ego_xy`` (J, 2): the dead-reckoned past path in the current ego frame, ordered from the ego
    backwards, a point every few metres; ``points_xy`` (I, 2): shape points of the map database (local
    frame) that lie alongside that path. For each candidate ``s`` (C,) the path is laid onto the map
    from the pose ``(s, d_m, psi_rad)``; each shape point's residual is its signed distance to the path
    along the path's normal there (first order), which the map's point noise (``sigma_m`` per axis,
    independent per point) explains. A small rotation of the laid path (about the points' centroid) and a shift along
    the ego's normal are fitted out (linear least squares, Gaussian priors ``rotation_std_rad``,
    ``shift_std_m``) and the likelihood is the marginal over both (Laplace, exact for the linear model):
    the local heading and lateral offset of a noisy map are not known to better than that, and only the
    *shape* of the path against the points should decide ``s``. On a straight or a constant arc the result
    is flat in ``s``; where the curvature changes it is peaked.
    """
    s_c = np.asarray(s_candidates, dtype=float)
    path = np.asarray(path_ego_xy, dtype=float)
    pts = np.asarray(points_xy, dtype=float)
    c_n = s_c.size
    poses = table.poses(s_c, np.full(c_n, d_m), np.full(c_n, psi_rad))  # (C, 3)
    c, sn = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    qx = poses[:, 0:1] + c * path[None, :, 0] - sn * path[None, :, 1]  # (C, J)
    qy = poses[:, 1:2] + sn * path[None, :, 0] + c * path[None, :, 1]
    # path tangents (central differences), pointing along the drive (path runs backwards)
    tx = np.gradient(-qx, axis=1)
    ty = np.gradient(-qy, axis=1)
    norm = np.hypot(tx, ty)
    tx, ty = tx / norm, ty / norm
    dist2 = (pts[None, :, None, 0] - qx[:, None, :]) ** 2 + (pts[None, :, None, 1] - qy[:, None, :]) ** 2  # (C, I, J)
    j = np.argmin(dist2, axis=2)  # (C, I) nearest path point
    ci = np.arange(c_n)[:, None]
    nqx, nqy = qx[ci, j], qy[ci, j]
    nx, ny = -ty[ci, j], tx[ci, j]  # left normal of the path at the nearest point
    r = (pts[None, :, 0] - nqx) * nx + (pts[None, :, 1] - nqy) * ny  # (C, I) signed normal distance
    ex, ey = pts[:, 0].mean(), pts[:, 1].mean()
    enx, eny = -np.sin(poses[:, 2:3]), np.cos(poses[:, 2:3])
    # displacement of a path point q by a rotation a about the points' centroid E and a shift b along the
    # ego normal: a * perp(q - E) + b * n_E; its normal component is the Jacobian of the residual (about
    # a fixed centre, the Laplace term is the same for every candidate where the shape says nothing)
    a_col = (-(nqy - ey)) * nx + (nqx - ex) * ny
    b_col = enx * nx + eny * ny
    inv2 = 1.0 / (sigma_m * sigma_m)
    p11 = inv2 * np.sum(a_col * a_col, axis=1) + 1.0 / rotation_std_rad ** 2
    p12 = inv2 * np.sum(a_col * b_col, axis=1)
    p22 = inv2 * np.sum(b_col * b_col, axis=1) + 1.0 / shift_std_m ** 2
    g1 = inv2 * np.sum(a_col * r, axis=1)
    g2 = inv2 * np.sum(b_col * r, axis=1)
    det = p11 * p22 - p12 * p12
    u1 = (p22 * g1 - p12 * g2) / det
    u2 = (p11 * g2 - p12 * g1) / det
    chi2 = inv2 * np.sum(r * r, axis=1) - (u1 * g1 + u2 * g2)
    return -0.5 * chi2 - 0.5 * np.log(det)


def remove_longitudinal_trend(weights, log_lik, s_m, knot_step_m: float, ridge: float = 1e-6) -> np.ndarray:
    """``log_lik`` (N,) minus its smooth dependence on ``s``: the weighted least-squares fit of a piecewise-
    linear function of ``s`` (knots every ``knot_step_m``) to ``log_lik`` under ``weights`` (N,).

    What stays are the differences *between particles at the same arc length* (lateral offset,
    heading): the term no longer moves weight along the road at scales above the knot step, yet all
    particles still compete laterally.
    """
    s = np.asarray(s_m, dtype=float)
    lo = float(s.min())
    u = (s - lo) / knot_step_m
    k = np.minimum(np.floor(u).astype(np.intp), max(int(np.ceil(u.max())) - 1, 0))
    f = u - k
    nk = int(k.max()) + 2
    w = np.asarray(weights, dtype=float)
    w = w / w.sum()
    ata = np.zeros((nk, nk))
    atb = np.zeros(nk)
    for a_idx, a_val in ((k, 1.0 - f), (k + 1, f)):
        np.add.at(atb, a_idx, w * a_val * log_lik)
        for b_idx, b_val in ((k, 1.0 - f), (k + 1, f)):
            np.add.at(ata, (a_idx, b_idx), w * a_val * b_val)
    ata[np.diag_indices(nk)] += ridge + 1e-12
    coef = np.linalg.solve(ata, atb)
    return log_lik - (coef[k] * (1.0 - f) + coef[k + 1] * f)
