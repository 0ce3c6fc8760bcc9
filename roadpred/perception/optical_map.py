"""The optical map's types and the binning of border points into shape points.

Shared by the road border shaping of the CNN path (:mod:`roadpred.fusion.shaping`) and the lane
baseline (:mod:`roadpred.perception.lanes`), so the lane baseline needs nothing of fusion.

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

The shaping's other parameters (``ShapingConfig``) are described in :mod:`roadpred.fusion.shaping`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np
from pydantic import PlainValidator

from roadpred.checked import Flag, NonNegative, NonNegativeInt, Positive, PositiveInt, checked_config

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


def _bin_edges(value: object) -> np.ndarray:
    """``value`` as a float array if it is a finite, strictly increasing 1-D array of >= 2 edges."""
    try:
        edges = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        edges = np.zeros(0)
    if edges.ndim != 1 or len(edges) < 2 or not np.isfinite(edges).all() or np.any(np.diff(edges) <= 0):
        raise ValueError("Input should be a finite, strictly increasing 1-D array of >= 2 edges [m]")
    return edges


#: bin edges (B + 1,) [m]: a finite, strictly increasing 1-D array of >= 2 edges, stored as float
BinEdges = Annotated[np.ndarray, PlainValidator(_bin_edges)]


@checked_config
class ShapingConfig:
    """Parameters of the border shaping (module docstring; :mod:`roadpred.fusion.shaping`). Lengths [m].

    Checked when built (:mod:`roadpred.checked`): a bad value raises a one-line
    :class:`~roadpred.errors.ConfigError` (a ``ValueError``) naming the field.
    """

    #: edges (B + 1,) of the longitudinal bins of the border points [m] (default: :func:`default_bin_edges`)
    bin_edges_m: BinEdges = field(default_factory=default_bin_edges)
    #: a reliable bin holds at least this many points
    min_count: PositiveInt = 3
    #: a reliable bin's residual IQR is at most max_iqr_m + iqr_growth x [m]
    max_iqr_m: NonNegative = 0.3
    #: growth of the reliable bin's largest IQR with the distance x [m per m]
    iqr_growth: NonNegative = 0.01
    #: floor of a shape point's spread [m] (spline weights and variances)
    sigma_floor_m: Positive = 0.02
    #: the measured range ends at a gap wider than this between two reliable shape points [m]
    max_gap_m: NonNegative = 12.0
    #: the near-range model extends a border towards the ego by up to this beyond its measured range [m]
    near_extrapolation_m: NonNegative = 10.0
    #: the road width is measured where both borders are, over at least this length [m]
    min_overlap_m: NonNegative = 10.0
    #: angular error of a camera ray [rad]: variance term (sigma_angle_rad x)^2
    sigma_angle_rad: NonNegative = 0.005
    #: without near_carry: the Taylor extension's variance grows by (sigma_extrapolation d)^2, d its length
    sigma_extrapolation: NonNegative = 0.03
    #: standard deviation of a measured road width [m]
    width_sigma_m: NonNegative = 0.3
    #: standard deviation of the road width from the map's meta-information [m]
    meta_width_sigma_m: NonNegative = 0.5
    #: the ego lane, counted from the right (0: the rightmost lane)
    ego_lane_from_right: NonNegativeInt = 0
    #: screening: a shape point farther than screen_k x max(screen_sigma_m, its sigma) from the stiff
    #: spline is dropped [m]
    screen_sigma_m: NonNegative = 0.1
    #: screening: the tolerance in multiples of max(screen_sigma_m, sigma)
    screen_k: NonNegative = 3.0
    #: screening: knot spacing of the stiff cubic spline [m]
    screen_knot_spacing_m: Positive = 15.0
    #: screening: most fits repeated on the kept points
    screen_iterations: NonNegativeInt = 3
    #: how the lane tracks sit in the measured road: "shoulder" (map lane width, equal shoulders) or
    #: "proportional" (the measured width shared in the map's proportions)
    track_model: Literal["shoulder", "proportional"] = "shoulder"
    #: the near range from a fitted parabola with priors (near_border_model); false: the spline's Taylor
    #: polynomial (the former shaping)
    near_carry: Flag = True
    #: the near-range parabola is fitted to the shape points within this of the nearest one [m]
    near_window_m: Positive = 15.0
    #: prior sigma of a border's heading relative to the ego in the near range [rad]
    near_heading_sigma_rad: Positive = 0.035
    #: prior sigma of a border's curvature about the ego path's in the near range [1/m]
    near_curvature_sigma_1pm: Positive = 0.005
    #: near range (near_carry): the two candidates for a stretch where neither border is measured
    #: disagree when their mean squared difference exceeds near_gate_k^2 times the sum of their
    #: variances; then the one from the border seen nearer the ego wins (0: no gate)
    near_gate_k: NonNegative = 3.0
    #: near range (near_carry): below a border's measured range the other border's offset curve uses
    #: the road width there, the width fused with the one measured where the border's measured range
    #: begins (false: the width alone)
    near_anchor: Flag = True
    #: width gate: a border's shape point that makes the road wider or narrower than the reference width
    #: (the recent frames' median, else the given or the map's) by more than width_gate_k standard
    #: deviations is dropped when its border is the one that runs off, by as many, against the digital
    #: map's border or its own course nearby -- a side road's or a driveway's mouth, a misdetection
    #: (0: no gate; without the digital borders no gate either)
    width_gate_k: NonNegative = 3.0
    #: width gate: where a frame's own evidence dropped a point, later frames within this time [s] count
    #: that verdict as a vote against the same border where the road is too wide (narrow) there
    #: (OpticalMapper, given the poses; the tracker's retention, a verdict as long as the points it judged;
    #: 0: no memory)
    width_gate_memory_s: NonNegative = 1.0


#: the checked configs of this module, (section name, class), for a reference table
CONFIG_SECTIONS = (("shaping", ShapingConfig),)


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
    gate_drops : ((D, 3), (D', 3)) float
        The left and right border's shape points that the width gate dropped on this frame's evidence,
        ``(x_m, y_m, kind)`` (kind +1: the road too wide there, -1: too narrow;
        :func:`roadpred.fusion.shaping.width_gate`); empty without the gate.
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
    gate_drops: tuple[np.ndarray, np.ndarray] = field(default_factory=lambda: (np.zeros((0, 3)), np.zeros((0, 3))))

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
