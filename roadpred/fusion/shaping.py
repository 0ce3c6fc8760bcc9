"""Road border shaping: the optical map (paper, "Road Border Shaping").

The tracked border points of both borders, in the current ego frame, become road courses ``y(x)``
(left border, right border, ego-lane centre, lane borders) at look-ahead ``x = 0..100 m``.

Scheme and conventions
----------------------
* **Bins, detrending, reliability and shape points**: :mod:`roadpred.perception.optical_map`
  (:func:`~roadpred.perception.optical_map.bin_border_points`), shared with the lane baseline.
* **Screening** across bins (:func:`screen_shape_points`): a bin can pass the IQR rule and still be
  wrong (a few points, most of them outliers on one side). Reliable shape points farther than
  ``screen_k * max(screen_sigma_m, sigma)`` (3 x 0.1 m) from a stiff least-squares cubic spline
  (knots ~15 m apart) through the others are dropped, iterated up to 3 times.
* **Width gate** (:func:`width_gate`, ``width_gate_k`` = 3; with the digital map's borders, which the
  pipeline passes). A road keeps its width over tens of metres except at a side road's or a driveway's
  mouth, where the segmented road runs out into the other road (the truth keeps the main road's
  borders across it), and a border seen metres inside the other is a misdetection. After a first fit,
  each border's reliable shape points are compared with the other border's fit where that one is
  measured: a width off the reference (the recent frames' median width, else the map's) by more than
  3 standard deviations (the reference's, the point's spread and ray angle, the fit's) drops the point
  when more pieces of evidence say its border is the one that runs off, by as much again, than say the
  other: its offset from the digital map's border against the other's (the matched pose's error, a
  line through the offsets of all shape points from the digital borders, taken off first), its
  departure from its own course 5-20 m away (the nearest shape points carried along the digital
  border's shape; this one decides where the map near the ego is bent), and, with
  :class:`OpticalMapper` given the poses, an earlier frame's verdict at the same place within
  ``width_gate_memory_s`` (1 s, the tracker's retention). Otherwise both are kept; then both borders
  are fitted again. Found on E (2026-12-24): a side road's mouth on the left pulled the left border 3 m
  out and the ego-lane centre 1.5 m with it over 10-20 consecutive frames, and with the mouth next to
  the ego only the memory still told which border it was.
* **Spline** per border: :class:`scipy.interpolate.UnivariateSpline` (cubic, smoothing
  ``s = number of shape points``) through the reliable, screened shape points, weights
  ``1 / spread`` with ``spread = max(sigma_floor_m, fenced iqr / 1.349)`` (IQR / 1.349 is the
  standard deviation of a normal spread). Not the median's standard error ``1.2533 spread /
  sqrt(count)``: the tracked points of a bin come from up to ten frames of the same border and are
  correlated, so ``sqrt(count)`` overstated each shape point's precision and the spline followed a
  CNN's frame-to-frame border errors (wiggles of several decimetres in E's AR overlay). Measured on the
  300-frame quick sequences with the shipped CNN, ego-lane centre 0-30 m: A 0.127 -> 0.129, B 0.159 ->
  0.164, C 0.198 -> 0.199, D 0.245 -> 0.244, E 0.485 -> 0.417 m; exact labels unchanged (A 0.086, E
  0.070). With 2 or 3 such points a weighted straight line; with fewer the border is not measured.
  The screening (above) still uses the standard error ``sigma``. A guard (:func:`_guarded_spline`):
  where the smoothing spline strays from the shape points' polyline by more than 1 m plus 3 spreads
  (FITPACK's own knots can make it oscillate in a gap next to clustered points: 113 m off on a
  reseeded A frame), the screening's stiff spline is used, and where that strays too, PCHIP.
* **Measured range**: from the smallest x in the first reliable bin to the largest x in the last one,
  except across a gap wider than ``max_gap_m`` between two reliable shape points. Below the first
  shape point the spline is replaced by the near-range model (next item), which also extends the
  border towards the ego by up to ``near_extrapolation_m`` beyond the measured range.
* **Near range** (``near_carry=True``, :func:`near_border_model`). The camera does not see the first
  metres: the lowest image row meets the ground ~5 m ahead of the rear axle (1.3 m high camera,
  1.5 deg down, 48 deg hfov at 640x480), farther for a border outside the image's lateral reach at
  that row. Points seen there earlier, farther ahead, are carried in by the tracker (the ego motion),
  so with a history the bins reach ``x = 0``; without one (the first frames, after an occlusion or
  a detection gap) the course must be extrapolated. Either way the nearest stretch of the border is
  described by ``y = a + b x + c x^2 / 2`` (a circle's parabola about the ego) fitted to the shape
  points within ``near_window_m`` (15 m) of the nearest one, weights ``1 / spread^2``, with Gaussian
  priors on the border's heading relative to the ego, ``b ~ N(0, near_heading_sigma_rad^2)``, and
  on its curvature, ``c ~ N(kappa_ego, near_curvature_sigma_1pm^2)``, ``kappa_ego`` the mean
  curvature of the ego's own path over the tracker's retention (the driver follows the road; 0 when
  unknown). The priors keep the fit well posed from a single shape point on and keep a short or
  noisy stretch from bending the course (the spline's own second derivative at its end, the former
  Taylor extension, made a frame's border run off by metres at ``x = 0`` on the CNN's first frames).
  Chosen, not measured: 0.035 rad (2 deg) of heading -- a lane-keeping driver's heading stays within
  a degree or two of the lane's -- and 0.005 1/m (a 200 m radius) of curvature beyond the ego's, the
  order of the curvature change over one clothoid of a rural road; with a 15 m stretch of measured
  border the data outweigh both. Below the nearest shape point the course is the model, between
  it and the third shape point it fades linearly into the spline (continuous), and its variance is
  the fit's ``J P J^T`` plus the nearest shape point's spread squared (``J = (1, x, x^2 / 2)``, ``P``
  the posterior covariance). ``near_carry=False``: the second-order Taylor polynomial of the spline at
  its first shape point, variance plus ``(sigma_extrapolation * d)^2`` (the former shaping).
* **Extrapolation from the other border** (constant road width): where one border is not measured
  but the other is, the missing one is the other's parallel curve at normal distance ``W`` (points
  ``(x -+ W sin theta, y +- W cos theta)``, ``theta = atan(dy/dx)``, resampled at the grid ``x``).
  ``W`` is, in order: the width measured in this frame (median normal distance between the borders
  where both are measured, over at least ``min_overlap_m``), else the caller's ``road_width_m``
  (:class:`OpticalMapper` passes the median of recent frames' measurements), else the map's
  ``lane_count * lane_width_m``. The other border's own near-range extension is used the same way
  when neither border is measured there. With ``near_carry``, where neither border is measured the
  border's own near-range extension and the other's extension moved by the width are compared by
  their mean variance over that stretch (the offset one carries the width's variance,
  ``width_sigma_m^2`` when measured; a candidate that does not cover the whole stretch loses, so the
  course comes from one source there), and the more certain comes first; when neither covers it, the
  one whose nearest shape point is nearer the ego (the shorter extrapolation). A short extension of
  the border's own points so beats the other border moved by an 8 m road width whose error is the far
  range's (on A the nearest shape points of both borders are tracked ones about 1 m ahead; taking the
  other's extension by a mere 0.1 m nearer point put the ego-lane centre 0.05 m further off at 0 m
  than at 1 m). Two guards (``near_carry``):

  - *The width where the border begins* (``near_anchor``, :func:`_near_width_offset`). Below a
    border's measured range the other border's offset curve uses the width fused, by inverse
    variance, from ``W`` and the width seen at the border's first measured grid point ``k0``
    (``y_own(k0)`` less the offset curve there; variance ``var_own(k0) + var_other(k0)``). So the
    border near the ego runs parallel to the other at the distance where it was last seen and joins
    its measured stretch without a jump. Found on D's snow (2026-12-24): a frame's width measurement
    over the whole overlap was 4.8 m where the borders 9 m ahead were 5.7 m apart, and the left border
    switched between its own extension (0-4 m), the right one moved by 4.8 m (5-8 m) and its own
    measurement (9 m on), 1 m jumps each.
  - *A chi-square gate* (``near_gate_k``, default 3). Where neither border is measured, two
    candidates whose mean squared difference over the stretch exceeds ``near_gate_k^2`` times their
    summed variances cannot both be right, and the variances that describe each alone cannot say
    which is wrong: the one from the border seen nearer the ego (the shorter extrapolation) wins. On
    A a few false border points 4-7 m ahead (5 m off the right border moved by the width) gave the
    left border's own near extension a smaller variance than the right border's at ``x = 0`` alone,
    a 0.66 m jump there in 29 of 413 frames; on D's first frames a false edge beside the image side
    ran at 0.4 rad to the ego.

  Without ``near_carry`` the fixed order above (the former shaping).
* **Tracks** from the borders and the map's meta-information, for a track at centreline offset ``o``
  [m] (left positive, :class:`~roadpred.records.streams.RoadMeta`): the ego-lane centre
  (right-hand traffic, lane ``ego_lane_from_right``, default 0 = the rightmost lane) and the
  ``lane_count + 1`` lane borders. Two models (``ShapingConfig.track_model``):

  - ``"shoulder"`` (default): the lanes have the map's metric lane width and sit in the middle of the
    measured road; whatever the road is wider than ``lane_count * lane_width_m`` is paved shoulder,
    equal on both sides (the simulated world has 0.25 m shoulders). The track is
    ``mid + o / cos(theta)`` with ``mid = (left + right) / 2`` at each ``x`` and ``theta`` the heading
    of ``mid`` (the normal offset seen at fixed ``x``, exact to first order; ``o^2 kappa / 2`` =
    4 mm for ``o`` = 1.6 m on R = 300 m). Variance ``(var_left + var_right) / 4``.
  - ``"proportional"``: the lanes share the measured width in the map's proportions,
    ``right + f * (left - right)``, ``f = (o - right_offset) / (left_offset - right_offset)`` (1/4 for
    the ego lane of a two-lane road); variance ``f^2 var_left + (1 - f)^2 var_right``.
* **Variance** per distance [m^2]: ``(s(x))^2 + (sigma_angle_rad * x)^2`` for a measured border, with
  ``s(x)`` the point spread ``max(sigma_floor_m, fenced iqr / 1.349)`` of the reliable shape points
  interpolated in ``x`` (the spread of one estimate, not the error of the median: tracked points are
  correlated over frames), and ``sigma_angle_rad`` an angular error of the camera ray (pitch/yaw/
  calibration, flat-ground assumption; default 0.005 rad, a chosen value, not a measured one) that
  makes the optical map less certain far ahead. The near range has the near model's variance
  (above); a border taken from
  the other one has the other's variance plus the width variance. Track variances: see above.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.interpolate import LSQUnivariateSpline, PchipInterpolator, UnivariateSpline
from scipy.stats import theilslopes

from roadpred.fusion.tracking import ego_to_map, map_to_ego
from roadpred.perception.optical_map import (
    X_GRID_M,
    BorderCourse,
    OpticalMap,
    ShapePoints,
    ShapingConfig,
    bin_border_points,
)
from roadpred.records.streams import RoadMeta


def screen_shape_points(xs: np.ndarray, ys: np.ndarray, sigma: np.ndarray, cfg: ShapingConfig) -> np.ndarray:
    """Mask (B,) of shape points consistent with their neighbours (module docstring, "Screening").

    A least-squares cubic spline with interior knots at quantiles of ``xs`` about
    ``screen_knot_spacing_m`` apart (fixed stiffness: one wrong point cannot bend it much) is fitted to
    the kept points, weights ``1 / tol``, ``tol = max(screen_sigma_m, sigma)``; points farther than
    ``screen_k * tol`` from it are dropped, and the fit repeats on the rest (at most
    ``screen_iterations`` times, dropped points may come back). Needs >= 6 points, else keeps all.
    """
    keep = np.ones(len(xs), dtype=bool)
    tol = np.maximum(cfg.screen_sigma_m, sigma)
    for _ in range(cfg.screen_iterations):
        if keep.sum() < 6:
            break
        xk, yk = xs[keep], ys[keep]
        knots = _stiff_knots(xk, cfg)
        try:
            fit = LSQUnivariateSpline(xk, yk, knots, w=1.0 / tol[keep], k=3)
        except ValueError:  # knot placement violates the Schoenberg-Whitney conditions
            break
        new = np.abs(ys - fit(xs)) <= cfg.screen_k * tol
        if new.sum() < 2 or np.array_equal(new, keep):
            keep = new if new.sum() >= 2 else keep
            break
        keep = new
    return keep


def near_border_model(xs: np.ndarray, ys: np.ndarray, spread: np.ndarray, x_grid: np.ndarray,
                      cfg: ShapingConfig, curvature_1pm: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The border's near-range model on ``x_grid`` (module docstring, "Near range"): ``(y (M,), var (M,))``.

    ``y(x) = a + b x + c x^2 / 2`` (a circle's parabola about the ego, ``b`` the border's heading
    relative to the ego [rad], ``c`` its curvature [1/m]) fitted by weighted least squares (weights
    ``1 / spread^2``) to the shape points ``xs, ys`` (K,) [m] within ``near_window_m`` of the nearest
    one, with the Gaussian priors ``b ~ N(0, near_heading_sigma_rad^2)`` and ``c ~ N(curvature_1pm,
    near_curvature_sigma_1pm^2)`` (``curvature_1pm``: the ego's own path curvature, NaN or None: 0),
    so one shape point already gives a course and a short or noisy stretch cannot bend it.
    ``var = J P J^T + spread_0^2`` with ``J = (1, x, x^2 / 2)``, ``P`` the posterior covariance and
    ``spread_0`` the nearest shape point's spread.
    """
    kappa = 0.0 if curvature_1pm is None or not np.isfinite(curvature_1pm) else float(curvature_1pm)
    sel = xs <= xs[0] + cfg.near_window_m
    design = np.column_stack([np.ones(sel.sum()), xs[sel], 0.5 * xs[sel] ** 2])
    w = 1.0 / spread[sel] ** 2
    prior = np.diag([0.0, cfg.near_heading_sigma_rad**-2, cfg.near_curvature_sigma_1pm**-2])
    info = design.T @ (w[:, None] * design) + prior
    rhs = design.T @ (w * ys[sel]) + prior @ np.array([0.0, 0.0, kappa])
    cov = np.linalg.inv(info)
    coef = cov @ rhs
    jac = np.column_stack([np.ones(len(x_grid)), x_grid, 0.5 * x_grid**2])
    var = np.einsum("mi,ij,mj->m", jac, cov, jac) + spread[0] ** 2
    return jac @ coef, var


#: the smoothing spline may stray at most this far [m] (plus 3 spreads) from the shape points' polyline
SPLINE_GUARD_M = 1.0


def _stiff_knots(xs: np.ndarray, cfg: ShapingConfig) -> np.ndarray:
    """Interior knots at quantiles of ``xs`` about ``screen_knot_spacing_m`` apart (the stiff spline)."""
    n_knots = min(int((xs[-1] - xs[0]) // cfg.screen_knot_spacing_m), len(xs) - 5)
    knots = np.quantile(xs, np.linspace(0.0, 1.0, n_knots + 2)[1:-1]) if n_knots > 0 else []
    knots = np.unique(np.asarray(knots))
    return knots[(knots > xs[0]) & (knots < xs[-1])]


def _guarded_spline(xs: np.ndarray, ys: np.ndarray, spread: np.ndarray, x_grid: np.ndarray, cfg: ShapingConfig):
    """The border's smoothing spline (``f(x)``, ``f(x, nu)`` its derivative); when it strays from the polyline of the
    shape points by more than ``SPLINE_GUARD_M + 3 spread`` within their range, the stiff least-squares
    spline of the screening, and if that strays too, the shape-preserving PCHIP interpolant.

    FITPACK's smoothing spline (``UnivariateSpline``, ``s = n``) places its own knots and can oscillate
    wildly in a gap next to clustered points: found on the reseeded A (2026-12-24), a border 113 m off
    at 40 m between shape points at 36.3 and 44.4 m, both 4.5 m. A road border between shape points at
    most ``max_gap_m`` apart bends from their chord by a few decimetres (12 m in a 50 m radius: 0.36 m).
    """
    inside = (x_grid >= xs[0]) & (x_grid <= xs[-1])
    xi = x_grid[inside]
    band = SPLINE_GUARD_M + 3.0 * np.interp(xi, xs, spread)
    poly = np.interp(xi, xs, ys)

    def ok(f) -> bool:
        return bool(np.all(np.abs(f(xi) - poly) <= band))

    spline = UnivariateSpline(xs, ys, w=1.0 / spread, k=3, s=float(len(xs)))
    if ok(spline):
        return spline
    try:
        stiff = LSQUnivariateSpline(xs, ys, _stiff_knots(xs, cfg), w=1.0 / spread, k=3)
    except ValueError:  # knot placement violates the Schoenberg-Whitney conditions
        stiff = None
    if stiff is not None and ok(stiff):
        return stiff
    return PchipInterpolator(xs, ys, extrapolate=True)


def _fit_border(shape: ShapePoints, x_grid: np.ndarray, cfg: ShapingConfig, curvature_1pm: float | None = None):
    """Spline of one border on the grid: (y, measured, taylor, var) arrays (M,) and the x [m] of its
    nearest shape point (inf without a border)."""
    m = len(x_grid)
    nan = np.full(m, np.nan)
    none = np.zeros(m, dtype=bool)
    r = shape.reliable
    xs, ys = shape.x_m[r], shape.y_m[r]
    if len(xs) < 2:
        return nan, none, none.copy(), nan.copy(), np.inf
    spread = np.maximum(cfg.sigma_floor_m, shape.inlier_iqr_m[r] / 1.349)
    sigma = np.maximum(cfg.sigma_floor_m, 1.2533 * spread / np.sqrt(shape.inlier_count[r]))
    keep = screen_shape_points(xs, ys, sigma, cfg)
    xs, ys, spread, sigma = xs[keep], ys[keep], spread[keep], sigma[keep]
    if len(xs) < 2:
        return nan, none, none.copy(), nan.copy(), np.inf
    sigma = spread  # the spline's weights: the points' spread, not the median's standard error (below)
    if len(xs) >= 4:
        spline = _guarded_spline(xs, ys, sigma, x_grid, cfg)
        y = spline(x_grid)
        if hasattr(spline, "derivatives"):
            d0, d1, d2 = (float(spline.derivatives(xs[0])[i]) for i in range(3))
        else:
            d0, d1, d2 = (float(spline(xs[0], nu)) for nu in range(3))
    else:
        coef = np.polyfit(xs, ys, 1, w=1.0 / sigma)
        y = np.polyval(coef, x_grid)
        d0, d1, d2 = float(np.polyval(coef, xs[0])), float(coef[0]), 0.0
    first, last = np.flatnonzero(r)[np.flatnonzero(keep)[[0, -1]]]
    measured = (x_grid >= shape.x_lo_m[first]) & (x_grid <= shape.x_hi_m[last])
    gaps = np.flatnonzero(np.diff(xs) > cfg.max_gap_m)
    for k in gaps:
        measured &= ~((x_grid > xs[k]) & (x_grid < xs[k + 1]))
    ext = xs[0] - x_grid
    taylor = ~measured & (ext > 0.0) & (ext <= cfg.near_extrapolation_m)
    s_x = np.interp(x_grid, xs, spread)
    var = s_x**2 + (cfg.sigma_angle_rad * x_grid) ** 2
    if not cfg.near_carry:
        y = np.where(ext > 0.0, d0 - d1 * ext + 0.5 * d2 * ext**2, y)
        return y, measured, taylor, var + np.where(taylor, (cfg.sigma_extrapolation * ext) ** 2, 0.0), xs[0]
    # Near range: the near model below the nearest shape point, faded into the spline up to the third.
    y_near, var_near = near_border_model(xs, ys, spread, x_grid, cfg, curvature_1pm)
    x_end = xs[min(2, len(xs) - 1)]
    fade = np.clip((x_grid - xs[0]) / (x_end - xs[0]), 0.0, 1.0)
    y = fade * y + (1.0 - fade) * y_near
    var = fade * var + (1.0 - fade) * (var_near + (cfg.sigma_angle_rad * x_grid) ** 2)
    return y, measured, taylor, var, xs[0]


def parallel_curve(x_grid: np.ndarray, y: np.ndarray, valid: np.ndarray, offset_m: float):
    """The curve at normal distance ``offset_m`` [m] (left positive) of ``y`` (M,) on ``x_grid`` (M,).

    Returns ``(y_offset (M,), valid (M,))``. The normal is ``(-sin theta, cos theta)``, ``theta`` the
    curve's heading ``atan(dy/dx)`` from a central difference over the valid samples. The offset points
    are resampled at ``x_grid`` by linear interpolation within each run of consecutive valid samples;
    a grid point is valid when the source is valid there. Where the offset run falls short of the
    source run's ends (by ``|offset sin theta|``, the offset points move along x) it is continued
    along its end tangent, so a run that starts at the ego (``x = 0``) keeps ``x = 0`` whichever way
    the curve turns.
    """
    out = np.full(len(x_grid), np.nan)
    ok = np.zeros(len(x_grid), dtype=bool)
    idx = np.flatnonzero(valid)
    if len(idx) < 2:
        return out, ok
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    for run in runs:
        if len(run) < 2:
            continue
        xr, yr = x_grid[run], y[run]
        theta = np.arctan(np.gradient(yr, xr))
        xo = xr - offset_m * np.sin(theta)
        yo = yr + offset_m * np.cos(theta)
        if np.any(np.diff(xo) <= 0.0):  # the offset folds (radius below |offset|): not usable
            continue
        xt = x_grid[run]
        values = np.interp(xt, xo, yo)
        before, after = xt < xo[0], xt > xo[-1]
        values[before] = yo[0] + np.tan(theta[0]) * (xt[before] - xo[0])
        values[after] = yo[-1] + np.tan(theta[-1]) * (xt[after] - xo[-1])
        out[run] = values
        ok[run] = True
    return out, ok


def measure_road_width(x_grid, left_y, right_y, both: np.ndarray, min_overlap_m: float) -> float:
    """Median normal distance [m] between the borders where ``both`` (M,) are measured; NaN if too short."""
    idx = np.flatnonzero(both)
    if len(idx) < 2 or x_grid[idx[-1]] - x_grid[idx[0]] < min_overlap_m:
        return float("nan")
    centre = 0.5 * (left_y + right_y)
    theta = np.arctan(np.gradient(centre[idx], x_grid[idx]))
    return float(np.median((left_y[idx] - right_y[idx]) * np.cos(theta)))


def _fraction(meta: RoadMeta, offset_m: float) -> float:
    return (offset_m - meta.right_border_offset_m) / (meta.left_border_offset_m - meta.right_border_offset_m)


def _tracks(x_grid, left: BorderCourse, right: BorderCourse, both: np.ndarray, meta: RoadMeta,
            cfg: ShapingConfig):
    """Ego-lane centre (y, var) (M,) and lane borders (K + 1, M) [m] (module docstring, "Tracks")."""
    centre_offset = meta.lane_centre_offset_m(cfg.ego_lane_from_right)
    lane_offsets = meta.right_border_offset_m + np.arange(meta.lane_count + 1) * meta.lane_width_m
    nan = np.full(len(x_grid), np.nan)
    if cfg.track_model == "proportional":
        f = _fraction(meta, centre_offset)
        centre_y = np.where(both, right.y_m + f * (left.y_m - right.y_m), nan)
        centre_var = np.where(both, f**2 * left.var_m2 + (1.0 - f) ** 2 * right.var_m2, nan)
        fractions = (lane_offsets - meta.right_border_offset_m) / (2.0 * meta.left_border_offset_m)
        lanes = np.where(both, right.y_m + fractions[:, None] * (left.y_m - right.y_m), nan)
        return centre_y, centre_var, lanes
    mid = 0.5 * (left.y_m + right.y_m)
    inv_cos = np.ones(len(x_grid))
    idx = np.flatnonzero(both)
    if len(idx) >= 2:
        inv_cos[idx] = np.sqrt(1.0 + np.gradient(mid[idx], x_grid[idx]) ** 2)  # 1 / cos(atan(slope))
    centre_y = np.where(both, mid + centre_offset * inv_cos, nan)
    centre_var = np.where(both, 0.25 * (left.var_m2 + right.var_m2), nan)
    lanes = np.where(both, mid + lane_offsets[:, None] * inv_cos, nan)
    return centre_y, centre_var, lanes


def _other_extension_first(own_ext, other_ext, region: np.ndarray, first_own: float, first_other: float,
                           cfg: ShapingConfig) -> bool:
    """Near range (``near_carry``): does the other border's extension, moved by the road width, come
    before the border's own extension where neither border is measured (``region`` (M,))?

    ``own_ext``, ``other_ext``: ``(mask (M,), y (M,), var (M,))``. When both cover the region and
    disagree -- their mean squared difference over it exceeds ``near_gate_k^2`` times their summed
    variances (a chi-square gate) -- at least one extrapolation is wrong and the variances that
    describe each alone cannot say which: the one from the border whose nearest shape point is nearer
    the ego (the shorter extrapolation) wins. Otherwise the one of smaller mean variance over the
    region wins, a candidate that does not cover all of it counting as infinitely uncertain (the
    course then comes from one source over the whole stretch: no jump where one ends); when neither
    covers it, the one whose nearest shape point is nearer the ego.
    """
    if not region.any():
        return first_other < first_own

    def mean_var(mask: np.ndarray, var: np.ndarray) -> float:
        v = np.where(mask & np.isfinite(var), var, np.inf)[region]
        return float(np.mean(v))

    own, other = mean_var(own_ext[0], own_ext[2]), mean_var(other_ext[0], other_ext[2])
    if np.isinf(own) and np.isinf(other):
        return first_other < first_own
    if cfg.near_gate_k > 0.0 and np.isfinite(own) and np.isfinite(other):
        d2 = (own_ext[1] - other_ext[1])[region] ** 2 / (own_ext[2] + other_ext[2])[region]
        if float(np.mean(d2)) > cfg.near_gate_k**2:
            return first_other < first_own
    return other < own


def _near_width_offset(own, other, off_tay: np.ndarray, ok_tay: np.ndarray, offset_m: float, width_var: float,
                       x_grid: np.ndarray):
    """Near range (``near_anchor``): the other border's offset below the border's measured range uses the
    width there: ``(offset_m + gain r, its variance, below)`` with ``below`` (M,) the grid points before
    the border's first measured one ``k0``; None when the border is not measured from the second grid
    point on or the other's offset curve ``off_tay`` (valid where ``ok_tay``, both (M,), at ``offset_m``)
    does not reach ``k0``.

    ``r`` is the border's measured ``y`` at ``k0`` minus the other's offset curve there (the width
    seen where the measured range begins, less the given one); it counts with the inverse-variance
    weight ``gain = width_var / (width_var + var_own(k0) + var_other(k0))`` against the given width,
    whose variance ``width_var`` it shrinks to ``width_var (1 - gain)``. So the border near the ego
    runs parallel to the other at the distance where it was last seen, and joins its own measured
    stretch without a jump when that width is certain.
    """
    y_o, meas_o, _, var_o, _ = own
    var_t = other[3]
    idx = np.flatnonzero(meas_o)
    if len(idx) == 0 or idx[0] == 0:
        return None
    k0 = idx[0]
    if not ok_tay[k0] or not np.isfinite(y_o[k0] - off_tay[k0]) or not np.isfinite(var_o[k0] + var_t[k0]):
        return None
    local_var = float(var_o[k0] + var_t[k0])
    gain = width_var / (width_var + local_var) if width_var + local_var > 0.0 else 0.0
    return offset_m + gain * float(y_o[k0] - off_tay[k0]), width_var * (1.0 - gain), x_grid < x_grid[k0]


def _compose_border(own, other, offset_m: float, width_var: float, x_grid: np.ndarray, cfg: ShapingConfig):
    """One border of the optical map from its own fit and the other border's (module docstring,
    "Extrapolation from the other border"): ``(BorderCourse, from_other (M,) bool)``.

    ``own``, ``other``: ``(y, measured, taylor, var, first_x)`` of :func:`_fit_border`; ``offset_m``: the
    road width, signed towards this border from the other.
    """
    y_o, meas_o, tay_o, var_o, first_o = own
    y_t, meas_t, tay_t, var_t, first_t = other
    off_meas, ok_meas = parallel_curve(x_grid, y_t, meas_t, offset_m)
    off_tay, ok_tay = parallel_curve(x_grid, y_t, meas_t | tay_t, offset_m)
    off_var = var_t + width_var
    near = (_near_width_offset(own, other, off_tay, ok_tay, offset_m, width_var, x_grid)
            if cfg.near_carry and cfg.near_anchor else None)
    if near is not None:
        near_offset, near_width_var, below = near
        a_meas, a_ok_meas = parallel_curve(x_grid, y_t, meas_t, near_offset)
        a_tay, a_ok_tay = parallel_curve(x_grid, y_t, meas_t | tay_t, near_offset)
        off_meas, ok_meas = np.where(below, a_meas, off_meas), np.where(below, a_ok_meas, ok_meas)
        off_tay, ok_tay = np.where(below, a_tay, off_tay), np.where(below, a_ok_tay, ok_tay)
        off_var = np.where(below, var_t + near_width_var, off_var)
    y = np.full(len(x_grid), np.nan)
    var = np.full(len(x_grid), np.nan)
    from_other = np.zeros(len(x_grid), dtype=bool)
    choices = (
        (meas_o, y_o, var_o, False),
        (ok_meas, off_meas, off_var, True),
        (tay_o, y_o, var_o, False),
        (ok_tay, off_tay, off_var, True),
    )
    region = ~meas_o & ~ok_meas & (tay_o | ok_tay)
    if cfg.near_carry and _other_extension_first((tay_o, y_o, var_o), (ok_tay, off_tay, off_var), region,
                                                 first_o, first_t, cfg):
        choices = choices[:2] + choices[:1:-1]
    for mask, values, variance, other_flag in choices[::-1]:
        y = np.where(mask, values, y)
        var = np.where(mask, variance, var)
        from_other = np.where(mask, other_flag, from_other)
    valid = np.isfinite(y)
    return BorderCourse(y, valid, np.where(valid, var, np.nan)), from_other & valid


#: :func:`_own_course` predicts a border at x from its shape points at least this far from x [m]
OWN_COURSE_WINDOW_M = 5.0


def _own_course(shape: ShapePoints, x: np.ndarray, d_at_x: np.ndarray, x_grid: np.ndarray,
                d_grid: np.ndarray, reach_m: float) -> np.ndarray:
    """The border's course at ``x`` (K,) from its own reliable shape points at least
    ``OWN_COURSE_WINDOW_M`` and at most ``OWN_COURSE_WINDOW_M + reach_m`` away: the nearest such point
    on each side carried to ``x`` along the digital border's shape (``y_n + d(x) - d(x_n)``; the map's
    offset and heading errors barely change over so short a gap), the mean of the two sides where both
    exist; NaN where neither does."""
    ok = shape.reliable & np.isfinite(shape.x_m) & np.isfinite(shape.y_m)
    xs, ys = shape.x_m[ok], shape.y_m[ok]
    out = np.full(len(x), np.nan)
    if len(xs) == 0:
        return out
    d_n = np.interp(xs, x_grid, d_grid, left=np.nan, right=np.nan)
    carried = ys[None, :] + d_at_x[:, None] - d_n[None, :]  # (K, N)
    gap = xs[None, :] - x[:, None]
    far = np.abs(gap) > OWN_COURSE_WINDOW_M + reach_m
    below = np.where((gap <= -OWN_COURSE_WINDOW_M) & ~far, -gap, np.inf)
    above = np.where((gap >= OWN_COURSE_WINDOW_M) & ~far, gap, np.inf)
    sides = []
    for dist in (below, above):
        j = np.argmin(dist, axis=1)
        has = np.isfinite(dist[np.arange(len(x)), j])
        sides.append(np.where(has, carried[np.arange(len(x)), j], np.nan))
    both = np.stack(sides)
    n = np.isfinite(both).sum(axis=0)
    out[n > 0] = np.nansum(both[:, n > 0], axis=0) / n[n > 0]
    return out


def _pose_error_line(left: ShapePoints, right: ShapePoints, d_left: np.ndarray, d_right: np.ndarray,
                     x_grid: np.ndarray, remembered: tuple[np.ndarray, np.ndarray],
                     slope: bool = True) -> tuple[float, float]:
    """The matched pose's error as the digital borders show it, common to both: ``(a [m], b [rad])`` of
    the line ``a + b x`` through the offsets of all reliable shape points from their digital border
    (Theil-Sen: robust while a bulge of one border is the minority; the points that a remembered verdict
    covers are left out, so a mouth that fills the near range does not count). A lateral error is ``a``,
    a heading error ``b`` (E, 2026-12-24: 2 deg, the map 1.5 m off at 0 m and 0.5 m at 27 m). Fewer than
    two distinct distances: the median offset and no slope; none: (0, 0). ``remembered``: each border's
    :func:`_remembered` verdict per bin (B,)."""
    xs, resid = [], []
    for shape, d, rem in ((left, d_left, remembered[0]), (right, d_right, remembered[1])):
        ok = shape.reliable & np.isfinite(shape.x_m) & (rem == 0.0)
        xs.append(shape.x_m[ok])
        resid.append(shape.y_m[ok] - np.interp(shape.x_m[ok], x_grid, d, left=np.nan, right=np.nan))
    xs, resid = np.concatenate(xs), np.concatenate(resid)
    keep = np.isfinite(resid)
    xs, resid = xs[keep], resid[keep]
    if not slope or len(np.unique(xs)) < 2:
        return (float(np.median(resid)) if len(resid) else 0.0), 0.0
    fit = theilslopes(resid, xs)
    return float(fit.intercept), float(fit.slope)


def _remembered(x: np.ndarray, memory: np.ndarray | None, cfg: ShapingConfig) -> np.ndarray:
    """The remembered verdict (K,) at ``x`` (K,) [m]: +1 (too wide), -1 (too narrow) or 0, from ``memory``
    (R, 2) ``(x_m, kind)`` in the current ego frame, a remembered drop counting within the width of the
    bin that holds ``x`` (drops of both kinds there count as none)."""
    out = np.zeros(len(x))
    if memory is None or len(memory) == 0 or len(x) == 0:
        return out
    edges = np.asarray(cfg.bin_edges_m, dtype=float)
    k = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    reach = (edges[k + 1] - edges[k])[:, None]
    near = np.abs(memory[None, :, 0] - x[:, None]) <= reach
    wide, narrow = (near & (memory[None, :, 1] > 0)).any(axis=1), (near & (memory[None, :, 1] < 0)).any(axis=1)
    out[wide & ~narrow] = 1.0
    out[narrow & ~wide] = -1.0
    return out


def _gate_border(shape: ShapePoints, other_shape: ShapePoints, other_fit, own_grid: np.ndarray,
                 other_grid: np.ndarray, sign: float, ref_width_m: float, ref_var_m2: float,
                 x_grid: np.ndarray, cfg: ShapingConfig, remembered: np.ndarray):
    """One border's verdicts (:func:`width_gate`): ``(idx, drop, kind, by_evidence)`` for its reliable
    shape points ``idx`` (K,): dropped, +1 too wide / -1 too narrow, and dropped by the evidence of this
    frame (not by a remembered verdict alone); ``remembered``: the border's :func:`_remembered` verdict
    per bin (B,)."""
    oy, omeas, onear, ovar, _ = other_fit
    idx = np.flatnonzero(shape.reliable & np.isfinite(shape.x_m))
    seen = omeas | onear  # the other border measured, or its near-range extension
    none = np.zeros(len(idx), dtype=bool)
    if not len(idx) or not seen.any():
        return idx, none, np.zeros(len(idx)), none
    x = shape.x_m[idx]
    on = np.interp(x, x_grid, seen.astype(float), left=0.0, right=0.0) >= 1.0
    y_other = np.interp(x, x_grid, np.nan_to_num(oy))
    var_other = np.interp(x, x_grid, np.nan_to_num(ovar))
    spread = np.maximum(cfg.sigma_floor_m, shape.inlier_iqr_m[idx] / 1.349)
    var = ref_var_m2 + spread**2 + (cfg.sigma_angle_rad * x) ** 2 + var_other
    excess = sign * (shape.y_m[idx] - y_other) - ref_width_m
    own_d = np.interp(x, x_grid, own_grid, left=np.nan, right=np.nan)
    other_d = np.interp(x, x_grid, other_grid, left=np.nan, right=np.nan)
    own_out = sign * (shape.y_m[idx] - own_d)
    other_out = -sign * (y_other - other_d)
    known = on & np.isfinite(own_out) & np.isfinite(other_out)
    gate = cfg.width_gate_k * np.sqrt(var)
    # which one, by two pieces of evidence: the offsets from the digital borders, and each border's
    # departure from its own course away from x (:func:`_own_course`)
    reach = cfg.near_window_m  # the stretch the near model trusts a border over
    own_dev = sign * (shape.y_m[idx] - _own_course(shape, x, own_d, x_grid, own_grid, reach))
    other_dev = -sign * (y_other - _own_course(other_shape, x, other_d, x_grid, other_grid, reach))
    by_map = own_out - other_out
    by_course = np.where(np.isfinite(own_dev) & np.isfinite(other_dev), own_dev - other_dev, 0.0)
    # a vote: each piece of evidence says this border (+1), the other (-1) or neither (0) by whether it
    # exceeds the gate, and an earlier frame's verdict at this place (:func:`_remembered`) is a third
    votes = (np.sign(by_map) * (np.abs(by_map) > gate) + np.sign(by_course) * (np.abs(by_course) > gate))
    rem = remembered[idx]
    wide, narrow = known & (excess > gate), known & (excess < -gate)
    drop = (wide & (votes + rem > 0)) | (narrow & (votes + rem < 0))
    by_evidence = (wide & (votes > 0)) | (narrow & (votes < 0))
    return idx, drop, np.where(excess > 0, 1.0, -1.0), by_evidence


def _gate_pass(left: ShapePoints, right: ShapePoints, fits, ref_width_m: float, ref_var_m2: float,
               d_left: np.ndarray, d_right: np.ndarray, x_grid: np.ndarray, cfg: ShapingConfig, remembered):
    """One pass of the gate over both borders against the digital borders ``d_left``, ``d_right``
    (already moved by the pose's error): ``((left, right), (left drops, right drops))``."""
    shapes, drops = [], []
    for shape, other_shape, other_fit, own_grid, other_grid, sign, rem in (
            (left, right, fits[1], d_left, d_right, 1.0, remembered[0]),
            (right, left, fits[0], d_right, d_left, -1.0, remembered[1])):
        idx, drop, kind, by_evidence = _gate_border(shape, other_shape, other_fit, own_grid, other_grid, sign,
                                                    ref_width_m, ref_var_m2, x_grid, cfg, rem)
        rel = shape.reliable.copy()
        rel[idx[drop]] = False
        shapes.append(replace(shape, reliable=rel))
        j = idx[drop & by_evidence]
        drops.append(np.column_stack([shape.x_m[j], shape.y_m[j], kind[drop & by_evidence]]))
    return tuple(shapes), tuple(drops)


def _gate_verdicts(left: ShapePoints, right: ShapePoints, fits, ref_width_m: float, ref_var_m2: float,
                   digital_m: tuple[np.ndarray, np.ndarray], x_grid: np.ndarray, cfg: ShapingConfig,
                   memory: tuple[np.ndarray, np.ndarray] | None = None):
    """:func:`width_gate`'s shape points, and per border the drops decided by this frame's evidence,
    (D, 3) ``(x_m, y_m, kind)`` (kind +1 too wide, -1 too narrow), for the memory of
    :class:`OpticalMapper`: ``((left, right), (left drops, right drops))``.

    Two passes: the first against the digital borders moved by the median offset of the shape points
    (the pose's lateral error alone), the second by the line (lateral and heading error) through the
    offsets of the points the first pass kept, so a bulge that fills the near range cannot tilt it."""
    empty = np.zeros((0, 3))
    if cfg.width_gate_k <= 0.0 or not (np.isfinite(ref_width_m) and np.isfinite(ref_var_m2)):
        return (left, right), (empty, empty)
    d_left, d_right = (np.asarray(d, dtype=float) for d in digital_m)
    memory = memory or (None, None)
    remembered = tuple(_remembered(shape.x_m, mem, cfg) for shape, mem in ((left, memory[0]), (right, memory[1])))
    a, _ = _pose_error_line(left, right, d_left, d_right, x_grid, remembered, slope=False)
    first, _ = _gate_pass(left, right, fits, ref_width_m, ref_var_m2, d_left + a, d_right + a, x_grid, cfg,
                          remembered)
    a, b = _pose_error_line(first[0], first[1], d_left, d_right, x_grid, remembered, slope=True)
    shift = a + b * x_grid
    return _gate_pass(left, right, fits, ref_width_m, ref_var_m2, d_left + shift, d_right + shift, x_grid, cfg,
                      remembered)


def width_gate(left: ShapePoints, right: ShapePoints, fits, ref_width_m: float, ref_var_m2: float,
               digital_m: tuple[np.ndarray, np.ndarray], x_grid: np.ndarray, cfg: ShapingConfig,
               memory: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[ShapePoints, ShapePoints]:
    """The shape points with those of a bulge or a dent of one border made unreliable (module docstring,
    "Width gate").

    Each reliable shape point of a border is compared with the other border's fit ``fits`` (the
    ``_fit_border`` tuples of the left and right border) where that one is measured: the road is
    ``w = y_left - y_right`` wide there. When ``|w - ref_width_m|`` exceeds ``width_gate_k`` standard
    deviations (``ref_var_m2``, the point's and the fit's variance), one border runs off the road's
    width. A road does not widen by metres within a few tens of metres but at a side road's or a
    driveway's mouth, where the segmented road runs out into the other road, and a border seen metres
    inside the other is a misdetection. The outward offsets of both against the digital map's borders
    (``digital_m`` = (left, right) (M,) on ``x_grid``, NaN where unknown), ``y_left - digital_left`` and
    ``digital_right - y_right``, each less the matched pose's error, are one piece of evidence for which
    one: what is left of the pose's error adds to one offset what it takes from the other, so it misleads
    only when it exceeds half the excess. The pose's error is estimated in two passes
    (:func:`_gate_verdicts`): the median offset of all reliable shape points of both borders from their
    digital border (which a bulge of one border does not move while it is the minority), then the
    Theil-Sen line ``a + b x`` (lateral and heading error) through the offsets of the points the first
    pass kept (E, 2026-12-24: a 2 deg heading error, the map 1.5 m off at 0 m and 0.5 m at 27 m). The
    other piece is each border's departure from its own course away from ``x`` (:func:`_own_course`),
    which holds where the digital map near the ego is bent (C, 2026-12-24: a right-hand mouth next to the
    ego, the map 1.3 m off at 0 m). Each piece votes for the border that is the farther outward of the
    two in a road too wide (the farther inward in one too narrow) when it says so by more than the same
    ``width_gate_k`` standard deviations; the point is dropped when the votes for its border outnumber
    those for the other; otherwise both are kept (two borders both off, as on the CNN's far range in a
    tight curve, do not tell which one is wrong). The other border counts where it is measured or
    near-range extended.

    ``memory`` (left, right), each (R, 2) ``(x_m, kind)`` in the current ego frame: where earlier frames'
    evidence dropped a point of that border (kind +1 too wide, -1 too narrow; :class:`OpticalMapper`
    keeps them). Within a bin's width of such a drop of the same kind (:func:`_remembered`) it is a third
    vote, and the points it covers are left out of the pose's error: a mouth judged at 20 m, where both
    borders are seen apart, stays a mouth at 5 m, where the tracked points of both borders and the
    digital map's error near the ego may no longer tell which border runs off (E, 2026-12-24: a left-hand
    side road's mouth 1.1-1.3 m off the centre at 0-5 m on 4 frames). A point of a road of its width is
    never dropped by a memory. Returns new ShapePoints (only ``reliable`` changes).
    """
    return _gate_verdicts(left, right, fits, ref_width_m, ref_var_m2, digital_m, x_grid, cfg, memory)[0]


def _given_width(meta: RoadMeta, road_width_m, road_width_var_m2, cfg: ShapingConfig) -> tuple[float, str, float]:
    """The road width when this frame does not measure one: ``(width [m], source, variance [m^2])``, the
    caller's ``road_width_m`` ("given", its variance or ``width_sigma_m^2``), else the map's ("meta")."""
    if road_width_m is not None and np.isfinite(road_width_m) and road_width_m > 0.0:
        var = cfg.width_sigma_m**2 if road_width_var_m2 is None else float(road_width_var_m2)
        return float(road_width_m), "given", var
    return meta.left_border_offset_m - meta.right_border_offset_m, "meta", cfg.meta_width_sigma_m**2


def _gated_fits(left_shape: ShapePoints, right_shape: ShapePoints, meta: RoadMeta, road_width_m, road_width_var_m2,
                digital_borders_m, x_grid: np.ndarray, cfg: ShapingConfig, curvature_1pm, memory=None):
    """Both borders' fits, through the width gate (:func:`width_gate`, with ``memory``) when the digital
    borders are given: ``((left shape, right shape), (left fit, right fit), (left drops, right drops))``,
    a border fitted again where the gate dropped a point of it, the drops those of this frame's evidence
    ((D, 3) ``(x_m, y_m, kind)``). The reference width is ``road_width_m`` (the recent frames'), else the
    map's."""
    shapes = [left_shape, right_shape]
    fits = [_fit_border(sp, x_grid, cfg, curvature_1pm) for sp in shapes]
    drops = (np.zeros((0, 3)), np.zeros((0, 3)))
    if digital_borders_m is None or cfg.width_gate_k <= 0.0:
        return tuple(shapes), tuple(fits), drops
    ref_w, _, ref_var = _given_width(meta, road_width_m, road_width_var_m2, cfg)
    gated, drops = _gate_verdicts(shapes[0], shapes[1], fits, ref_w, ref_var, digital_borders_m, x_grid, cfg,
                                  memory)
    for i in (0, 1):
        if not np.array_equal(gated[i].reliable, shapes[i].reliable):
            shapes[i] = gated[i]
            fits[i] = _fit_border(shapes[i], x_grid, cfg, curvature_1pm)
    return tuple(shapes), tuple(fits), drops


def shape_borders(
    left_points: np.ndarray,
    right_points: np.ndarray,
    meta: RoadMeta,
    *,
    x_grid_m: np.ndarray | None = None,
    road_width_m: float | None = None,
    road_width_var_m2: float | None = None,
    config: ShapingConfig | None = None,
    ego_curvature_1pm: float | None = None,
    digital_borders_m: tuple[np.ndarray, np.ndarray] | None = None,
    gate_memory_m: tuple[np.ndarray, np.ndarray] | None = None,
) -> OpticalMap:
    """The optical map from tracked border points (module docstring).

    Parameters
    ----------
    left_points, right_points : (N, 2), (K, 2) float [m]
        Tracked border points ``(x, y)`` in the current ego frame (either may be empty).
    meta : RoadMeta
        Lane count and width from the digital map.
    x_grid_m : (M,) float [m], optional
        Look-ahead distances (default 0..100 m, 1 m step), strictly increasing.
    road_width_m, road_width_var_m2 : float, optional
        Width [m] (and its variance [m^2]) for extrapolation when this frame cannot measure it.
    config : ShapingConfig, optional
    ego_curvature_1pm : float [1/m], optional
        Curvature of the ego's own recent path (left positive, e.g.
        :meth:`~roadpred.fusion.tracking.BorderTracker.path_curvature`): the prior centre of the
        borders' curvature in the near range (module docstring, "Near range"); None: 0.
    digital_borders_m : ((M,), (M,)) float [m], optional
        The digital map's left and right road border on ``x_grid_m`` (NaN where unknown), for the width
        gate (:func:`width_gate`); None: no gate.
    gate_memory_m : ((R, 2), (R', 2)) float, optional
        Earlier frames' width-gate drops of the left and right border, ``(x_m, kind)`` in this ego frame
        (:func:`width_gate`'s ``memory``; :class:`OpticalMapper` keeps them).

    Returns
    -------
    OpticalMap
    """
    cfg = config or ShapingConfig()
    if not isinstance(meta, RoadMeta):
        raise ValueError(f"meta must be a RoadMeta, got {type(meta).__name__}")
    x_grid = X_GRID_M if x_grid_m is None else np.asarray(x_grid_m, dtype=float)
    if x_grid.ndim != 1 or len(x_grid) < 2 or not np.isfinite(x_grid).all() or np.any(np.diff(x_grid) <= 0):
        raise ValueError("x_grid_m must be a finite, strictly increasing 1-D array of >= 2 distances [m]")
    left_shape = bin_border_points(left_points, cfg)
    right_shape = bin_border_points(right_points, cfg)
    (left_shape, right_shape), (left_fit, right_fit), drops = _gated_fits(
        left_shape, right_shape, meta, road_width_m, road_width_var_m2, digital_borders_m, x_grid, cfg,
        ego_curvature_1pm, gate_memory_m)
    (ly, lmeas, _, _, _), (ry, rmeas, _, _, _) = left_fit, right_fit

    measured_w = measure_road_width(x_grid, ly, ry, lmeas & rmeas, cfg.min_overlap_m)
    if np.isfinite(measured_w):
        width, source, width_var = measured_w, "measured", cfg.width_sigma_m**2
    else:
        width, source, width_var = _given_width(meta, road_width_m, road_width_var_m2, cfg)

    # Each border: own measurement, else the other's measurement offset, else own near extension,
    # else the other's near extension offset -- these two the other way round when the other border's
    # nearest shape point is nearer the ego (near_carry: the shorter extrapolation, continuous with
    # the other's measured stretch).
    courses = [_compose_border(left_fit, right_fit, 1.0 * width, width_var, x_grid, cfg),
               _compose_border(right_fit, left_fit, -1.0 * width, width_var, x_grid, cfg)]
    (left, left_other), (right, right_other) = courses

    both = left.valid & right.valid
    centre_y, centre_var, lanes = _tracks(x_grid, left, right, both, meta, cfg)
    return OpticalMap(x_m=x_grid.copy(), left=left, right=right, centre=BorderCourse(centre_y, both.copy(), centre_var),
                      left_from_other=left_other, right_from_other=right_other, lane_borders_m=lanes,
                      road_width_m=float(width), road_width_source=source, measured_width_m=measured_w,
                      left_shape=left_shape, right_shape=right_shape, gate_drops=drops)


class OpticalMapper:
    """Border shaping with a memory of the road width and of the width gate's verdicts over recent frames.

    ``update`` calls :func:`shape_borders`; each frame's measured width joins a history of the last
    ``width_history`` frames, whose median (and IQR-based variance) is passed as ``road_width_m`` so a
    border that keeps failing is extrapolated with the width seen recently, not only the map's. Given the
    frame's pose and time, the width gate's drops on a frame's own evidence are kept in the map frame for
    ``config.width_gate_memory_s`` and passed to later frames (:func:`width_gate`'s ``memory``).
    """

    def __init__(self, config: ShapingConfig | None = None, width_history: int = 20) -> None:
        if isinstance(width_history, bool) or not isinstance(width_history, int) or width_history < 1:
            raise ValueError(f"width_history must be an integer >= 1, got {width_history!r}")
        self.config = config or ShapingConfig()
        self.width_history = width_history
        self._widths: list[float] = []
        self._drops: list[tuple[float, np.ndarray, np.ndarray]] = []  # (time, left, right) (D, 3) map frame

    def reset(self) -> None:
        """Forget the width history and the gate's verdicts."""
        self._widths.clear()
        self._drops.clear()

    def _memory(self, pose, time_s) -> tuple[np.ndarray, np.ndarray] | None:
        """The kept verdicts ``(x_m, kind)`` in the ego frame at ``pose``, those older than the memory
        forgotten (all of them after a step back in time)."""
        if pose is None or time_s is None or self.config.width_gate_memory_s <= 0.0:
            return None
        if self._drops and time_s < self._drops[-1][0]:
            self._drops.clear()
        self._drops = [d for d in self._drops if time_s - d[0] <= self.config.width_gate_memory_s]
        out = []
        for side in (1, 2):
            kept = [d[side] for d in self._drops if len(d[side])]
            pts = np.concatenate(kept) if kept else np.zeros((0, 3))
            out.append(np.column_stack([map_to_ego(pts[:, :2], pose)[:, 0], pts[:, 2]]))
        return out[0], out[1]

    def update(self, left_points: np.ndarray, right_points: np.ndarray, meta: RoadMeta,
               x_grid_m: np.ndarray | None = None, ego_curvature_1pm: float | None = None,
               digital_borders_m: tuple[np.ndarray, np.ndarray] | None = None,
               pose: np.ndarray | None = None, time_s: float | None = None) -> OpticalMap:
        """The optical map of one frame from its tracked points (N, 2), (K, 2) [m] (ego frame);
        ``ego_curvature_1pm`` [1/m] and ``digital_borders_m``: see :func:`shape_borders`; ``pose``
        ``(x_m, y_m, heading_rad)`` of the ego in the frame the points are tracked in, and ``time_s`` [s]:
        the width gate's memory (without them none)."""
        width = var = None
        if self._widths:
            history = np.asarray(self._widths)
            width = float(np.median(history))
            q1, q3 = np.percentile(history, [25.0, 75.0])
            var = max(self.config.width_sigma_m, (q3 - q1) / 1.349) ** 2
        memory = self._memory(pose, time_s)
        result = shape_borders(left_points, right_points, meta, x_grid_m=x_grid_m, road_width_m=width,
                               road_width_var_m2=var, config=self.config, ego_curvature_1pm=ego_curvature_1pm,
                               digital_borders_m=digital_borders_m, gate_memory_m=memory)
        if np.isfinite(result.measured_width_m):
            self._widths.append(result.measured_width_m)
            del self._widths[: -self.width_history]
        if memory is not None and any(len(d) for d in result.gate_drops):
            self._drops.append((float(time_s), *(np.column_stack([ego_to_map(d[:, :2], pose), d[:, 2]])
                                                 for d in result.gate_drops)))
        return result
