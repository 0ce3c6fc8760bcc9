"""Road border shaping: the optical map (paper, "Road Border Shaping").

The tracked border points of both borders, in the current ego frame, become road courses ``y(x)``
(left border, right border, ego-lane centre, lane borders) at look-ahead ``x = 0..100 m``.

Scheme and conventions
----------------------
* **Bins** (:func:`default_bin_edges`): longitudinal bins in the ego x [m], 2 m wide, widening to
  ``0.04 * x`` beyond 50 m (3 m at 75 m, 4 m at 100 m) because the ground footprint of an image row
  grows with ``x^2``. Points outside ``[edges[0], edges[-1])`` are ignored.
* **Detrending**: a bin's points are detrended by Tukey's resistant line through ``(median x, median
  y)`` with the slope between the medians of the lower-x and upper-x halves, so the border's own
  slope across the bin does not count as spread (the line passes through a point *on* a border that
  is monotonic in the bin, as medians commute with monotonic maps).
* **Reliability** from the interquartile range ``iqr_m`` of the residuals: a bin is reliable when it
  holds at least ``min_count`` points and ``iqr_m <= max_iqr_m + iqr_growth * x`` (defaults 3 points,
  0.3 m + 0.01 m per metre: 0.8 m at 50 m, 1.3 m at 100 m).
* **Shape point** of a bin: ``x = median x``, ``y = median y + median residual of the points inside
  Tukey's fences`` (``[Q1 - 1.5 IQR, Q3 + 1.5 IQR]`` of the residuals), so outliers that leave the
  bin reliable do not pull it either; the fenced residuals' IQR is the bin's spread.
* **Screening** across bins (:func:`screen_shape_points`): a bin can pass the IQR rule and still be
  wrong (a few points, most of them outliers on one side). Reliable shape points farther than
  ``screen_k * max(screen_sigma_m, sigma)`` (3 x 0.1 m) from a stiff least-squares cubic spline
  (knots ~15 m apart) through the others are dropped, iterated up to 3 times.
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
  The screening (above) still uses the standard error ``sigma``.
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
  than at 1 m). Without ``near_carry`` the fixed order above (the former shaping).
* **Tracks** from the borders and the map's meta-information, for a track at centreline offset ``o``
  [m] (left positive, :class:`~roadpred.localization.digital_map.RoadMeta`): the ego-lane centre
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

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import LSQUnivariateSpline, UnivariateSpline

from roadpred.localization.digital_map import RoadMeta

X_GRID_M = np.arange(0.0, 101.0, 1.0)
X_GRID_M.setflags(write=False)
"""The default look-ahead distances of a road course [m] (read-only)."""


def default_bin_edges(x_max_m: float = 100.0, base_m: float = 2.0, growth: float = 0.04) -> np.ndarray:
    """Bin edges (B + 1,) [m] from 0 to ``x_max_m``: width ``max(base_m, growth * x)`` at the left edge."""
    if not (np.isfinite(x_max_m) and x_max_m > 0.0 and base_m > 0.0 and growth >= 0.0):
        raise ValueError(f"need x_max_m > 0, base_m > 0, growth >= 0, got {x_max_m}, {base_m}, {growth}")
    edges = [0.0]
    while edges[-1] < x_max_m - 1e-9:
        edges.append(min(x_max_m, edges[-1] + max(base_m, growth * edges[-1])))
    return np.asarray(edges)


@dataclass(frozen=True)
class ShapingConfig:
    """Parameters of the border shaping (module docstring). Lengths in [m]."""

    bin_edges_m: np.ndarray = field(default_factory=default_bin_edges)
    min_count: int = 3
    max_iqr_m: float = 0.3
    iqr_growth: float = 0.01
    sigma_floor_m: float = 0.02
    max_gap_m: float = 12.0
    near_extrapolation_m: float = 10.0
    min_overlap_m: float = 10.0
    sigma_angle_rad: float = 0.005
    sigma_extrapolation: float = 0.03
    width_sigma_m: float = 0.3
    meta_width_sigma_m: float = 0.5
    ego_lane_from_right: int = 0
    screen_sigma_m: float = 0.1
    screen_k: float = 3.0
    screen_knot_spacing_m: float = 15.0
    screen_iterations: int = 3
    track_model: str = "shoulder"
    near_carry: bool = True
    near_window_m: float = 15.0
    near_heading_sigma_rad: float = 0.035
    near_curvature_sigma_1pm: float = 0.005

    def __post_init__(self) -> None:
        edges = np.asarray(self.bin_edges_m, dtype=float)
        if edges.ndim != 1 or len(edges) < 2 or not np.isfinite(edges).all() or np.any(np.diff(edges) <= 0):
            raise ValueError("bin_edges_m must be a finite, strictly increasing 1-D array of >= 2 edges [m]")
        object.__setattr__(self, "bin_edges_m", edges)
        if isinstance(self.min_count, bool) or not isinstance(self.min_count, int) or self.min_count < 1:
            raise ValueError(f"min_count must be an integer >= 1, got {self.min_count!r}")
        for name in ("max_iqr_m", "iqr_growth", "max_gap_m", "near_extrapolation_m", "min_overlap_m",
                     "sigma_angle_rad", "sigma_extrapolation", "width_sigma_m", "meta_width_sigma_m",
                     "screen_sigma_m", "screen_k"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        for name in ("near_window_m", "near_heading_sigma_rad", "near_curvature_sigma_1pm"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not isinstance(self.near_carry, bool | np.bool_):
            raise ValueError(f"near_carry must be true or false, got {self.near_carry!r}")
        if self.track_model not in ("shoulder", "proportional"):
            raise ValueError(f"track_model must be 'shoulder' or 'proportional', got {self.track_model!r}")
        if not np.isfinite(self.screen_knot_spacing_m) or self.screen_knot_spacing_m <= 0.0:
            raise ValueError(f"screen_knot_spacing_m must be finite and > 0, got {self.screen_knot_spacing_m!r}")
        if isinstance(self.screen_iterations, bool) or not isinstance(self.screen_iterations, int) \
                or self.screen_iterations < 0:
            raise ValueError(f"screen_iterations must be an integer >= 0, got {self.screen_iterations!r}")
        if not np.isfinite(self.sigma_floor_m) or self.sigma_floor_m <= 0.0:
            raise ValueError(f"sigma_floor_m must be finite and > 0, got {self.sigma_floor_m!r}")


@dataclass(frozen=True)
class ShapePoints:
    """Per-bin statistics of one border's points (B bins).

    x_m, y_m : (B,) float [m] -- the shape points (NaN for an empty bin); x_lo_m, x_hi_m : (B,) float
    [m] -- smallest and largest x in the bin; iqr_m : (B,) float [m] -- IQR of the detrended residuals
    (decides reliability); inlier_iqr_m : (B,) float [m] -- the same within Tukey's fences (the
    spread used for weights and variances); inlier_count, count : (B,) int; reliable : (B,) bool.
    """

    x_m: np.ndarray
    y_m: np.ndarray
    x_lo_m: np.ndarray
    x_hi_m: np.ndarray
    iqr_m: np.ndarray
    inlier_iqr_m: np.ndarray
    inlier_count: np.ndarray
    count: np.ndarray
    reliable: np.ndarray


@dataclass(frozen=True)
class BorderCourse:
    """One curve on the grid: ``y_m`` (M,) [m] (NaN where invalid), ``valid`` (M,), ``var_m2`` (M,)."""

    y_m: np.ndarray
    valid: np.ndarray
    var_m2: np.ndarray


@dataclass(frozen=True)
class OpticalMap:
    """The optical map of one frame: road courses ``y(x)`` in the ego frame at ``x_m``.

    Attributes
    ----------
    x_m : (M,) float [m]
        Look-ahead distances.
    left, right, centre : BorderCourse
        Left border, right border and ego-lane centre: ``y_m`` (M,) [m], ``valid`` (M,) bool,
        ``var_m2`` (M,) [m^2].
    left_from_other, right_from_other : (M,) bool
        Where that border was extrapolated from the other border.
    lane_borders_m : (K + 1, M) float [m]
        Lane borders from the rightmost (row 0) to the leftmost (row K) lane edge, K lanes (with the
        ``"proportional"`` track model these are the road borders); NaN where either border is
        invalid.
    road_width_m : float [m]
        Width used for extrapolation; ``road_width_source`` says where it came from:
        ``"measured"``, ``"given"`` or ``"meta"``.
    measured_width_m : float [m]
        This frame's own width measurement; NaN without enough overlap.
    left_shape, right_shape : ShapePoints
        The bins, for plotting and diagnostics.
    """

    x_m: np.ndarray
    left: BorderCourse
    right: BorderCourse
    centre: BorderCourse
    left_from_other: np.ndarray
    right_from_other: np.ndarray
    lane_borders_m: np.ndarray
    road_width_m: float
    road_width_source: str
    measured_width_m: float
    left_shape: ShapePoints
    right_shape: ShapePoints

    @property
    def any_valid(self) -> bool:
        """True when the ego-lane centre is valid somewhere."""
        return bool(self.centre.valid.any())


def _grouped_quantiles(groups: np.ndarray, values: np.ndarray, qs, n_groups: int) -> np.ndarray:
    """Quantiles (len(qs), n_groups) of ``values`` per integer group (linear interpolation; NaN if empty)."""
    order = np.lexsort((values, groups))
    v = values[order]
    counts = np.bincount(groups, minlength=n_groups)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = np.full((len(qs), n_groups), np.nan)
    has = counts > 0
    for i, q in enumerate(qs):
        pos = starts[has] + q * (counts[has] - 1)
        lo = np.floor(pos).astype(int)
        hi = np.minimum(lo + 1, starts[has] + counts[has] - 1)
        frac = pos - lo
        out[i, has] = v[lo] * (1.0 - frac) + v[hi] * frac
    return out


def bin_border_points(points: np.ndarray, config: ShapingConfig | None = None) -> ShapePoints:
    """Bin one border's points (N, 2) ``(x, y)`` [m] (ego frame) into shape points (module docstring)."""
    cfg = config or ShapingConfig()
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2) (x, y) [m], got shape {pts.shape}")
    pts = pts[np.isfinite(pts).all(axis=1)]
    edges = cfg.bin_edges_m
    n_bins = len(edges) - 1
    b = np.searchsorted(edges, pts[:, 0], side="right") - 1
    inside = (b >= 0) & (b < n_bins)
    pts, b = pts[inside], b[inside]
    x, y = pts[:, 0], pts[:, 1]
    count = np.bincount(b, minlength=n_bins)
    mx = _grouped_quantiles(b, x, (0.5,), n_bins)[0]
    my = _grouped_quantiles(b, y, (0.5,), n_bins)[0]
    # Resistant-line slope: medians of the lower-x and upper-x halves of each bin.
    order = np.lexsort((x, b))
    starts = np.concatenate([[0], np.cumsum(count)[:-1]])
    rank = np.empty(len(b), dtype=int)
    rank[order] = np.arange(len(b)) - starts[b[order]]
    half = (2 * rank >= count[b]).astype(int)
    g = 2 * b + half
    hx = _grouped_quantiles(g, x, (0.5,), 2 * n_bins)[0].reshape(n_bins, 2)
    hy = _grouped_quantiles(g, y, (0.5,), 2 * n_bins)[0].reshape(n_bins, 2)
    dx = hx[:, 1] - hx[:, 0]
    ok = np.isfinite(dx) & (dx > 1e-9)
    slope = np.zeros(n_bins)
    slope[ok] = (hy[ok, 1] - hy[ok, 0]) / dx[ok]
    resid = y - (my[b] + slope[b] * (x - mx[b]))
    q1, q3 = _grouped_quantiles(b, resid, (0.25, 0.75), n_bins)
    iqr = q3 - q1
    limit = cfg.max_iqr_m + cfg.iqr_growth * np.nan_to_num(mx)
    reliable = (count >= cfg.min_count) & np.isfinite(iqr) & (iqr <= limit)
    # Value and spread from the points inside Tukey's fences (1.5 IQR beyond the quartiles).
    inlier = (resid >= q1[b] - 1.5 * iqr[b]) & (resid <= q3[b] + 1.5 * iqr[b])
    r1, r2, r3 = _grouped_quantiles(b[inlier], resid[inlier], (0.25, 0.5, 0.75), n_bins)
    inlier_count = np.bincount(b[inlier], minlength=n_bins)
    x_lo, x_hi = _grouped_quantiles(b, x, (0.0, 1.0), n_bins)
    return ShapePoints(mx, my + r2, x_lo, x_hi, iqr, r3 - r1, inlier_count, count, reliable)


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
        n_knots = min(int((xk[-1] - xk[0]) // cfg.screen_knot_spacing_m), len(xk) - 5)
        knots = np.quantile(xk, np.linspace(0.0, 1.0, n_knots + 2)[1:-1]) if n_knots > 0 else []
        knots = np.unique(np.asarray(knots))
        knots = knots[(knots > xk[0]) & (knots < xk[-1])]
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
        spline = UnivariateSpline(xs, ys, w=1.0 / sigma, k=3, s=float(len(xs)))
        y = spline(x_grid)
        d0, d1, d2 = (float(spline.derivatives(xs[0])[i]) for i in range(3))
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


def _other_extension_first(own_ext, other_ext, region: np.ndarray, first_own: float, first_other: float) -> bool:
    """Near range (``near_carry``): does the other border's extension, moved by the road width, come
    before the border's own extension where neither border is measured (``region`` (M,))?

    ``own_ext``, ``other_ext``: ``(mask (M,), var (M,))``. The one of smaller mean variance over the
    region wins, a candidate that does not cover all of it counting as infinitely uncertain (the
    course then comes from one source over the whole stretch: no jump where one ends); when neither
    covers it, the one whose nearest shape point is nearer the ego (the shorter extrapolation).
    """
    if not region.any():
        return first_other < first_own

    def mean_var(mask: np.ndarray, var: np.ndarray) -> float:
        v = np.where(mask & np.isfinite(var), var, np.inf)[region]
        return float(np.mean(v))

    own, other = mean_var(*own_ext), mean_var(*other_ext)
    if np.isinf(own) and np.isinf(other):
        return first_other < first_own
    return other < own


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
    y = np.full(len(x_grid), np.nan)
    var = np.full(len(x_grid), np.nan)
    from_other = np.zeros(len(x_grid), dtype=bool)
    choices = (
        (meas_o, y_o, var_o, False),
        (ok_meas, off_meas, var_t + width_var, True),
        (tay_o, y_o, var_o, False),
        (ok_tay, off_tay, var_t + width_var, True),
    )
    region = ~meas_o & ~ok_meas & (tay_o | ok_tay)
    if cfg.near_carry and _other_extension_first((tay_o, var_o), (ok_tay, var_t + width_var), region,
                                                 first_o, first_t):
        choices = choices[:2] + choices[:1:-1]
    for mask, values, variance, other_flag in choices[::-1]:
        y = np.where(mask, values, y)
        var = np.where(mask, variance, var)
        from_other = np.where(mask, other_flag, from_other)
    valid = np.isfinite(y)
    return BorderCourse(y, valid, np.where(valid, var, np.nan)), from_other & valid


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
    ly, lmeas, ltay, lvar, lfirst = _fit_border(left_shape, x_grid, cfg, ego_curvature_1pm)
    ry, rmeas, rtay, rvar, rfirst = _fit_border(right_shape, x_grid, cfg, ego_curvature_1pm)

    measured_w = measure_road_width(x_grid, ly, ry, lmeas & rmeas, cfg.min_overlap_m)
    if np.isfinite(measured_w):
        width, source, width_var = measured_w, "measured", cfg.width_sigma_m**2
    elif road_width_m is not None and np.isfinite(road_width_m) and road_width_m > 0.0:
        width, source = float(road_width_m), "given"
        width_var = cfg.width_sigma_m**2 if road_width_var_m2 is None else float(road_width_var_m2)
    else:
        width, source = meta.left_border_offset_m - meta.right_border_offset_m, "meta"
        width_var = cfg.meta_width_sigma_m**2

    # Each border: own measurement, else the other's measurement offset, else own near extension,
    # else the other's near extension offset -- these two the other way round when the other border's
    # nearest shape point is nearer the ego (near_carry: the shorter extrapolation, continuous with
    # the other's measured stretch).
    left_fit, right_fit = (ly, lmeas, ltay, lvar, lfirst), (ry, rmeas, rtay, rvar, rfirst)
    courses = [_compose_border(left_fit, right_fit, 1.0 * width, width_var, x_grid, cfg),
               _compose_border(right_fit, left_fit, -1.0 * width, width_var, x_grid, cfg)]
    (left, left_other), (right, right_other) = courses

    both = left.valid & right.valid
    centre_y, centre_var, lanes = _tracks(x_grid, left, right, both, meta, cfg)
    return OpticalMap(
        x_m=x_grid.copy(),
        left=left,
        right=right,
        centre=BorderCourse(centre_y, both.copy(), centre_var),
        left_from_other=left_other,
        right_from_other=right_other,
        lane_borders_m=lanes,
        road_width_m=float(width),
        road_width_source=source,
        measured_width_m=measured_w,
        left_shape=left_shape,
        right_shape=right_shape,
    )


class OpticalMapper:
    """Border shaping with a memory of the road width over recent frames.

    ``update`` calls :func:`shape_borders`; each frame's measured width joins a history of the last
    ``width_history`` frames, whose median (and IQR-based variance) is passed as ``road_width_m`` so a
    border that keeps failing is extrapolated with the width seen recently, not only the map's.
    """

    def __init__(self, config: ShapingConfig | None = None, width_history: int = 20) -> None:
        if isinstance(width_history, bool) or not isinstance(width_history, int) or width_history < 1:
            raise ValueError(f"width_history must be an integer >= 1, got {width_history!r}")
        self.config = config or ShapingConfig()
        self.width_history = width_history
        self._widths: list[float] = []

    def reset(self) -> None:
        """Forget the width history."""
        self._widths.clear()

    def update(self, left_points: np.ndarray, right_points: np.ndarray, meta: RoadMeta,
               x_grid_m: np.ndarray | None = None, ego_curvature_1pm: float | None = None) -> OpticalMap:
        """The optical map of one frame from its tracked points (N, 2), (K, 2) [m] (ego frame);
        ``ego_curvature_1pm`` [1/m]: see :func:`shape_borders`."""
        width = var = None
        if self._widths:
            history = np.asarray(self._widths)
            width = float(np.median(history))
            q1, q3 = np.percentile(history, [25.0, 75.0])
            var = max(self.config.width_sigma_m, (q3 - q1) / 1.349) ** 2
        result = shape_borders(left_points, right_points, meta, x_grid_m=x_grid_m, road_width_m=width,
                               road_width_var_m2=var, config=self.config, ego_curvature_1pm=ego_curvature_1pm)
        if np.isfinite(result.measured_width_m):
            self._widths.append(result.measured_width_m)
            del self._widths[: -self.width_history]
        return result
