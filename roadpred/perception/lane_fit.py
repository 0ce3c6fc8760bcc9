"""Lane model, tilt-corrected robust fit and RANSAC line search of the lane-marking baseline.

Steps 4-6 of the method of :mod:`roadpred.perception.lanes`: the ego lane as a cubic centre line
and a width, the ground-tilt correction, the robust joint fit with priors, sequential RANSAC for
acquisition and the outward following of each marking (:func:`near_run`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from roadpred.records.camera import CameraModel

if TYPE_CHECKING:  # only the config's type is needed here
    from roadpred.perception.lane_config import LaneConfig

_TUKEY_C = 4.685
_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class LaneModel:
    """The ego lane in the ego frame (on the tilted ground plane).

    coef : (4,) float -- centre line ``p(x) = coef[0] + coef[1] x + coef[2] x^2 + coef[3] x^3`` [m];
    width_m : float [m] -- lane width between the marking centres; tilt_rad : float [rad] -- ground
    tilt ``b`` (plane ``z = b (x - mount_x)``); cov : (5, 5) float -- covariance of
    ``(coef, width_m)`` [m^2 ...]; x_lo_m, x_hi_m : float [m] -- extent of the inliers.
    """

    coef: np.ndarray
    width_m: float
    tilt_rad: float
    cov: np.ndarray
    x_lo_m: float
    x_hi_m: float

    def centre(self, x_m: np.ndarray) -> np.ndarray:
        """``p(x)`` (M,) [m] at ``x_m`` (M,) [m]."""
        return np.polynomial.polynomial.polyval(np.asarray(x_m, dtype=float), self.coef)

    def track(self, x_m: np.ndarray, offsets_m: np.ndarray) -> np.ndarray:
        """Tracks (K, M) [m] at normal offsets ``offsets_m`` (K,) [m] (left positive) from ``p``.

        ``p(x) + o sqrt(1 + p'(x)^2)`` -- the offset ``o / cos(theta)`` seen at the same ``x``, the
        first-order normal offset the fit's residual uses (so the output is the fitted model).
        """
        x = np.asarray(x_m, dtype=float)
        slope = np.polynomial.polynomial.polyval(x, np.polynomial.polynomial.polyder(self.coef))
        return self.centre(x)[None, :] + np.asarray(offsets_m, dtype=float)[:, None] * np.sqrt(1.0 + slope**2)

    def markings(self, x_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Right and left marking ``y`` (M,) [m] at ``x_m`` (M,) [m]: :meth:`track` at ``-+ W / 2``."""
        right, left = self.track(x_m, np.array([-0.5, 0.5]) * self.width_m)
        return right, left


def correct_tilt(points_flat: np.ndarray, tilt_rad: float, camera: CameraModel) -> np.ndarray:
    """Re-intersect flat-ground points (N, 2) [m] with the plane ``z = b (x - mount_x)`` (N, 2) [m].

    A point ``(x', y')`` seen on ``z = 0`` lies on the ray from the optical centre ``(m_x, m_y, h)``;
    the ray meets the tilted plane at ``t = 1 / (1 + b (x' - m_x) / h)`` of the way, so
    ``x = m_x + t (x' - m_x)``, ``y = m_y + t (y' - m_y)``.
    """
    pts = np.asarray(points_flat, dtype=float)
    mx, my, h = camera.mount_x_m, camera.mount_y_m, camera.mount_height_m
    d = pts[:, 0] - mx
    t = 1.0 / (1.0 + tilt_rad * d / h)
    return np.column_stack([mx + t * d, my + t * (pts[:, 1] - my)])


@dataclass(frozen=True)
class FitResult:
    """Output of :func:`fit_lane`: ``coef`` (4,), ``width_m``, ``width_slope`` (dW/dx) [-], ``cov``
    (P, P) of ``(a0..a3, W[, W1])`` (P = 5, or 6 with the width slope), ``residual_m`` (N,) normal
    residuals [m], ``weight`` (N,) Tukey weights."""

    coef: np.ndarray
    width_m: float
    width_slope: float
    cov: np.ndarray
    residual_m: np.ndarray
    weight: np.ndarray


def _prior_rows(n_par: int, scale_m: float, scale_x: float, width_prior, slope_prior, cubic_prior=None):
    """Pseudo-observation rows (K, n_par) and right-hand sides (K,) of the priors of :func:`fit_lane`."""
    rows, rhs = [], []
    for k, prior, unit in ((4, width_prior, 1.0), (5, slope_prior, scale_x), (3, cubic_prior, scale_x**3)):
        if prior is None or k >= n_par:
            continue
        mean, sigma = prior
        row = np.zeros(n_par)
        # Parameter k is W (k = 4), W1 * scale_x (k = 5) or a3 * scale_x^3 (k = 3; conditioned).
        row[k] = scale_m / (sigma * unit)
        rows.append(row)
        rhs.append(scale_m * mean / sigma)
    return np.asarray(rows).reshape(len(rows), n_par), np.asarray(rhs)


def fit_lane(points: np.ndarray, side: np.ndarray, config: LaneConfig, *, fit_width_slope: bool,
             coef0: np.ndarray | None = None, width_prior: tuple[float, float] | None = None,
             slope_prior: tuple[float, float] | None = None,
             cubic_prior: tuple[float, float] | None = None) -> FitResult | None:
    """Robust joint fit of the lane model to labelled marking points (module docstring, step 5).

    Parameters
    ----------
    points : (N, 2) float [m]
        ``(x, y)`` ego frame.
    side : (N,) float
        -1 for the right marking, +1 for the left one.
    fit_width_slope : bool
        Also fit ``W1`` (width growing with ``x``, for the tilt estimate).
    coef0 : (4,) float, optional
        Start for the heading factor ``cos(theta)`` (default: a straight lane, ``cos = 1``).
    width_prior, slope_prior, cubic_prior : (mean, sigma), optional
        Gaussian priors on the width ``W`` [m], the width slope ``W1`` [-] and the cubic coefficient
        ``a3`` [1/m^2] (curvature rate / 6), added as
        pseudo-observations weighted ``sum(w) (scale / sigma)^2`` with ``scale`` the robust residual
        scale [m] and ``w`` the Tukey weights: the points of a marking are one correlated measurement
        (one painted line, one detection error along it), so a prior counts as much as all of them.

    Returns
    -------
    FitResult, or None when the system is degenerate (fewer points than parameters on a side).
    """
    x, y = points[:, 0], points[:, 1]
    s = np.asarray(side, dtype=float)
    n_par = 6 if fit_width_slope else 5
    if len(x) < n_par + 2 or (s < 0).sum() < 2 or (s > 0).sum() < 2:
        return None
    scale_x = 50.0  # condition the cubic: powers of x / 50
    u = x / scale_x
    weight = np.ones(len(x))
    coef = np.zeros(4) if coef0 is None else np.asarray(coef0, dtype=float)
    scale = config.prior_scale_m
    result = None
    for _ in range(max(1, config.robust_iterations)):
        slope = np.polynomial.polynomial.polyval(x, np.polynomial.polynomial.polyder(coef))
        g = 1.0 / np.sqrt(1.0 + slope**2)
        cols = [g, g * u, g * u**2, g * u**3, 0.5 * s]
        if fit_width_slope:
            cols.append(0.5 * s * u)
        a = np.column_stack(cols)
        b = g * y
        sw = np.sqrt(weight)
        a_all, b_all = a * sw[:, None], b * sw
        prior_rows, prior_rhs = _prior_rows(n_par, scale * np.sqrt(weight.sum()), scale_x, width_prior,
                                            slope_prior, cubic_prior)
        a_all = np.vstack([a_all, prior_rows])
        b_all = np.concatenate([b_all, prior_rhs])
        try:
            sol, *_ = np.linalg.lstsq(a_all, b_all, rcond=None)
        except np.linalg.LinAlgError:
            return None
        if not np.isfinite(sol).all():
            return None
        coef = sol[:4] / scale_x ** np.arange(4)
        resid = b - a @ sol
        active = weight > 0
        mad = float(np.median(np.abs(resid[active]))) if active.any() else 0.0
        scale = max(config.sigma_floor_m, _MAD_TO_SIGMA * mad)
        z = resid / (_TUKEY_C * scale)
        weight = np.where(np.abs(z) < 1.0, (1.0 - z**2) ** 2, 0.0)
        result = (sol, resid, a)
    sol, resid, a = result
    sigma2 = max(config.sigma_floor_m**2, float(np.sum(weight * resid**2) / max(weight.sum(), 1e-9)))
    aw = a * np.sqrt(weight)[:, None]
    prior_rows, _ = _prior_rows(n_par, np.sqrt(sigma2 * weight.sum()), scale_x, width_prior, slope_prior,
                                cubic_prior)
    aw = np.vstack([aw, prior_rows])
    try:
        cov_scaled = sigma2 * np.linalg.pinv(aw.T @ aw)
    except np.linalg.LinAlgError:
        return None
    unscale = np.concatenate([1.0 / scale_x ** np.arange(4), [1.0], [1.0 / scale_x] if fit_width_slope else []])
    cov = cov_scaled * np.outer(unscale, unscale)
    width_slope = float(sol[5] / scale_x) if fit_width_slope else 0.0
    return FitResult(coef, float(sol[4]), width_slope, cov, resid, weight)


def fit_lane_with_tilt(points_flat: np.ndarray, side: np.ndarray, camera: CameraModel, config: LaneConfig,
                       width_prior: tuple[float, float],
                       tilt_prior: tuple[float, float]) -> tuple[FitResult, float, np.ndarray, np.ndarray] | None:
    """Alternate :func:`fit_lane` (with a width slope) and :func:`correct_tilt` (module docstring, 4).

    Parameters
    ----------
    points_flat : (N, 2) float [m]
        Flat-ground points.
    side : (N,) float
        -1 right, +1 left.
    width_prior : (mean, sigma) [m]
        Prior on the lane width (the map's lane width, or the track's).
    tilt_prior : (mean, sigma) [rad]
        Prior on the ground tilt (0, or the track's); it becomes a prior on the width slope
        ``W1 = W (b - b_current) / h`` in the current corrected frame.

    Returns
    -------
    ``(fit, tilt_rad, points, used)``: the final constant-width fit on the corrected points (K, 2) [m]
    of the ``used`` (N,) bool points (those whose ray meets the tilted plane at most twice as far as
    the flat one), or None when a fit is degenerate.
    """
    tilt = float(tilt_prior[0])
    h = camera.mount_height_m
    cubic = (0.0, config.curvature_rate_sigma / 6.0)
    fit = None
    used = np.ones(len(points_flat), dtype=bool)
    for _ in range(config.tilt_iterations):
        used = _tilt_ok(points_flat, tilt, camera)
        pts = correct_tilt(points_flat[used], tilt, camera)
        w = width_prior[0] if fit is None else fit.width_m
        slope_prior = (w * (tilt_prior[0] - tilt) / h, w * tilt_prior[1] / h)
        fit = fit_lane(pts, side[used], config, fit_width_slope=True,
                       coef0=None if fit is None else fit.coef, width_prior=width_prior, slope_prior=slope_prior,
                       cubic_prior=cubic)
        if fit is None or fit.width_m <= 0.0:
            return None
        # In the corrected frame the width still grows by dW/dx = W b' / h for a residual tilt b'.
        tilt = float(np.clip(tilt + fit.width_slope * h / fit.width_m, -config.max_tilt_rad, config.max_tilt_rad))
    used = _tilt_ok(points_flat, tilt, camera)
    pts = correct_tilt(points_flat[used], tilt, camera)
    final = fit_lane(pts, side[used], config, fit_width_slope=False, coef0=None if fit is None else fit.coef,
                     width_prior=width_prior, cubic_prior=cubic)
    if final is None:
        return None
    return final, tilt, pts, used


def _tilt_ok(points_flat: np.ndarray, tilt_rad: float, camera: CameraModel) -> np.ndarray:
    """(N,) bool: the tilted plane is met at most twice as far as the flat one, ``1 + b d' / h >= 0.5``."""
    d = points_flat[:, 0] - camera.mount_x_m
    return 1.0 + tilt_rad * d / camera.mount_height_m >= 0.5


# ----------------------------------------------------------------------------------- acquisition
@dataclass(frozen=True)
class Line:
    """A RANSAC line ``y = c[0] + c[1] x + c[2] x^2`` [m]: ``coef`` (3,), ``inliers`` (N,) bool over
    the candidates, ``cover_m`` covered road length [m]."""

    coef: np.ndarray
    inliers: np.ndarray
    cover_m: float


def covered_length(rows: np.ndarray, dx_m: np.ndarray) -> float:
    """Road length [m] covered by the distinct BEV ``rows`` (K,) int, with row lengths ``dx_m`` (R,)."""
    if len(rows) == 0:
        return 0.0
    return float(dx_m[np.unique(rows)].sum())


def ransac_lines(points: np.ndarray, rows: np.ndarray, dx_m: np.ndarray, config: LaneConfig,
                 rng: np.random.Generator) -> list[Line]:
    """Sequential RANSAC of quadratic lines through marking candidates (module docstring, step 6).

    Parameters
    ----------
    points : (N, 2) float [m]
        Candidates ``(x, y)``.
    rows : (N,) int
        Their BEV rows (for the covered length).
    dx_m : (R,) float [m]
        Road length per BEV row.
    rng : numpy.random.Generator
        Draws the minimal samples.

    Returns
    -------
    Lines, best first, each covering at least ``min_line_cover_m``.
    """
    x, y = points[:, 0], points[:, 1]
    free = np.ones(len(x), dtype=bool)
    lines: list[Line] = []
    tol = config.ransac_tol_m + config.ransac_tol_growth * x
    weight = dx_m[rows]
    for _ in range(config.max_lines):
        idx = np.flatnonzero(free)
        if len(idx) < 3:
            break
        n_draw = 4 * config.ransac_hypotheses
        tri = np.sort(rng.integers(0, len(idx), size=(n_draw, 3)), axis=1)
        tri = idx[tri]
        order = np.argsort(x[tri], axis=1)
        tri = np.take_along_axis(tri, order, axis=1)
        xs, ys = x[tri], y[tri]
        dx1, dx2 = xs[:, 1] - xs[:, 0], xs[:, 2] - xs[:, 1]
        ok = (dx1 > 1.0) & (dx2 > 1.0)
        # A marking runs forward: each later point within a cone of the first.
        ok &= np.abs(ys[:, 1] - ys[:, 0]) <= config.ransac_cone * dx1 + 0.2
        ok &= np.abs(ys[:, 2] - ys[:, 1]) <= config.ransac_cone * dx2 + 0.2
        tri, xs, ys = tri[ok][: config.ransac_hypotheses], xs[ok][: config.ransac_hypotheses], \
            ys[ok][: config.ransac_hypotheses]
        if len(tri) == 0:
            break
        vander = np.stack([np.ones_like(xs), xs, xs**2], axis=2)
        coefs = np.linalg.solve(vander, ys[..., None])[..., 0]  # (n_hyp, 3)
        pred = coefs[:, 0:1] + coefs[:, 1:2] * x[idx] + coefs[:, 2:3] * x[idx] ** 2
        inl = np.abs(pred - y[idx]) <= tol[idx]
        score = inl.astype(float) @ weight[idx]
        best = int(np.argmax(score))
        inliers = np.zeros(len(x), dtype=bool)
        inliers[idx[inl[best]]] = True
        coef = coefs[best]
        for _refine in range(2):  # least-squares refit on the inliers, then re-collect them
            if inliers.sum() < 3:
                break
            coef = np.polynomial.polynomial.polyfit(x[inliers], y[inliers], 2)
            resid = np.abs(np.polynomial.polynomial.polyval(x, coef) - y)
            inliers = free & (resid <= tol)
        cover = covered_length(rows[inliers], dx_m)
        if cover < config.min_line_cover_m:
            break
        lines.append(Line(np.asarray(coef), inliers, cover))
        free &= ~inliers
    return lines



def near_run(x_m: np.ndarray, side: np.ndarray, fit: FitResult, config: LaneConfig) -> np.ndarray:
    """Mask (N,) of points to keep: per side, the fitted inliers beyond the first gap longer than
    ``max_marking_gap_m`` between consecutive inliers (from the ego outwards) are dropped.

    A dashed line's gaps are 12 m; a longer gap means the far points may belong to something else
    (a guard rail, the next line) that the cubic can bend to follow. Outliers of the fit are kept
    (they carry no weight).
    """
    tol = config.inlier_tol_m + config.inlier_tol_growth * x_m
    inl = (np.abs(fit.residual_m) <= tol) & (fit.weight > 0)
    keep = np.ones(len(x_m), dtype=bool)
    for s in (-1.0, 1.0):
        idx = np.flatnonzero(inl & (side == s))
        if len(idx) < 2:
            continue
        order = idx[np.argsort(x_m[idx])]
        gaps = np.flatnonzero(np.diff(x_m[order]) > config.max_marking_gap_m)
        if len(gaps):
            keep[order[gaps[0] + 1:]] = False
    return keep


