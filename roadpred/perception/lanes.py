"""The lane-marking baseline of Table II ("lane-based", after Risack et al. 1998, in spirit).

From one NIR image to the ego lane's two painted markings in the ground plane, and from them to an
:class:`~roadpred.perception.optical_map.OpticalMap` -- or to a *failure* for the frame (no optical map: the
fusion then falls back to the digital map). The detector sees the image, the camera model and the
map's meta-information only.

Steps 1-3 below live in :mod:`roadpred.perception.lane_bev`, steps 4-6 in
:mod:`roadpred.perception.lane_fit` (both re-exported here); this module holds the configuration,
the pairing, the judging, the optical map and the detector class.

Method
------
1. **Bird's-eye view** (:func:`bev_grid`, :func:`warp_to_bev`). The road ahead is resampled onto a
   ground grid in the ego frame (flat ground ``z = 0``): columns every ``cell_m`` (0.03 m, a quarter
   of a marking's width) across ``+-half_width_m`` (7 m: both markings of the ego lane and the next
   line), rows from ``x_min_m`` (5.5 m, just above the bottom image row of the default camera) to
   ``x_max_m`` (60 m), spaced ``max(row_min_m, footprint of one image row)`` (0.1 m near, ~2.5 m at
   50 m where one image row covers that much road), so no row repeats image content. One
   :func:`cv2.remap` (bilinear) per frame.
2. **Ridge filter** (:func:`ridge_response`, dark-light-dark across each row): with box means
   ``c`` over the centre (5 cells = 0.15 m, a marking's width plus a margin) and ``l``, ``r`` over
   4 cells on either side beyond a 1-cell gap, the response is ``c - max(l, r)`` [grey levels] where
   ``c >= min_ratio * max(l, r)`` (1.25: a relative contrast, so the faint ridges of road edges,
   tyre tracks and headlight reflections on a bright surface do not count), else 0. Step edges (road
   border, the headlight cone, wide bright snow bands) give ~0 on one side. Cells whose filter leaves
   the image are 0.
3. **Candidates** (:func:`ridge_candidates`): row-wise local maxima (within +-2 cells) of the
   response above ``max(min_response, k_noise * sigma)``, ``sigma = 1.4826 MAD`` of the frame's
   responses (8 grey levels, 5 sigma; since the ratio gate leaves most cells at 0 the floor decides
   in practice, the noise term guards heavily textured images), refined to sub-cell position by a
   parabola through the peak and its two neighbours. Each is a ground point ``(x, y)`` [m] on the
   flat-ground assumption.
4. **Ground tilt** (pitch). The ground ahead is not the ego's ``z = 0`` plane: grade changes tilt it
   by up to ~15 mrad in the simulated scenes, which on a flat back projection scales distances by
   ``1 + b d / h`` (``d`` the distance from the camera foot point, ``h`` its height) -- 0.19 m lateral
   and 3 m longitudinal error at 28 m for ``b = 5 mrad``. As Risack's lane model estimates pitch from
   the lane width, the fit lets the width grow linearly in the flat coordinates,
   ``W(x') = W0 + W1 x'``; ``b = W1 h / W`` follows (constant width on the tilted plane
   ``z = b (x - m_x)``), the points are re-intersected with that plane (:func:`correct_tilt`: a scale
   ``1 / (1 + b d' / h)`` about the camera's foot point; points the plane would push more than twice
   as far are dropped) and the fit is repeated (``tilt_iterations`` = 3, ``|b| <= max_tilt_rad`` =
   0.03 rad), then a final constant-width fit on the corrected points. A linear tilt does not model
   vertical curvature; on crests it biases the width by a few cm (measured: 0.02 m marking error on A).
5. **Lane model** (:func:`fit_lane`): the lane's centre line ``p(x) = a0 + a1 x + a2 x^2 + a3 x^3``
   (a clothoid to third order: offset, heading, curvature / 2, curvature rate / 6) and the lane width
   ``W``; the markings are the tracks at normal offsets ``-+ W / 2``. Residual of a point on side
   ``s`` (-1 right, +1 left): ``(y - p(x)) cos(theta) - s W / 2``, ``theta = atan p'(x)`` from the
   previous iterate (the normal distance to first order, 9 mm off at R = 150 m), solved as weighted
   linear least squares and iterated with Tukey biweights (``c = 4.685 * max(sigma_floor_m, 1.4826
   MAD)``, ``sigma_floor_m`` = 0.03 m). Gaussian priors on ``W`` (acquisition: the map's lane width
   +- ``width_prior_sigma_m`` = 0.3 m; tracking: the track's +- ``width_track_sigma_m`` = 0.05 m) and
   on the tilt (acquisition: 0 +- ``tilt_prior_sigma_rad`` = 0.01 rad; tracking: the track's +-
   ``tilt_track_sigma_rad`` = 2 mrad, five times the largest frame-to-frame pitch change in the
   scenes) and on the curvature rate ``6 a3`` (0 +- ``curvature_rate_sigma`` = 2e-4 m^-2, a clothoid
   parameter of 70 m: sharper than rural design practice) enter as pseudo-observations weighted like
   all points together: the points of one marking are one correlated measurement. With weak priors,
   reflections beside a marking pulled width and tilt (scene C: 0.2-0.45 m errors), and without the
   curvature-rate prior a dense near cluster plus a few far points on a snow bank bent the cubic
   (scene D: 0.9 m at 30 m with a 4 mm residual RMS).
6. **Association.** *Tracking*: while the last successful model is at most ``max_track_gap`` (5)
   frames old, candidates within a corridor ``track_corridor_m + track_corridor_growth * x`` (0.3 m +
   0.5 %) of its markings are assigned to the nearer marking (the track's tilt applied first). The
   detector has no ego motion; at 10 frames/s the ego lane in the ego frame changes little between
   frames. *Acquisition* (no recent track, or tracking failed): sequential RANSAC
   (:func:`ransac_lines`) of quadratics ``y = c0 + c1 x + c2 x^2`` through 3 points drawn (``rng``)
   with each later point in a forward cone (+-0.25 m per metre + 0.2 m) of the previous, scored by the
   road length their inliers cover (tolerance 0.12 m + 0.4 %), up to ``max_lines`` (5) lines of >= 3 m
   cover; the ego lane is the pair with right line ``y(0) < 0 <`` left line ``y(0)`` and a width at
   10 m within 35 % of the map's, the pair with the larger smaller cover. In both modes each marking
   is then followed outwards from the ego (:func:`near_run`): inliers beyond its first gap longer than
   ``max_marking_gap_m`` (15 m; dashed lines have 12 m gaps) are dropped and the lane refitted (a guard
   rail or the next line far ahead otherwise bent the cubic, scene E).
7. **Failure** (:func:`judge_fit`), decided by the marking evidence only:
   - each marking must cover ``>= min_cover_m`` (3 m, half a 6 m dash) of road (sum of the row
     lengths of the rows with an inlier) over a span of ``>= min_span_m`` (5 m, most of one dash);
     both together ``>= min_total_cover_m`` (15 m). Acquisition, with no track to confirm the lane,
     needs spans ``>= acquire_min_span_m`` (8 m, more than one dash) and ``>= acquire_min_total_cover_m``
     (20 m) together;
   - the ego must lie between the fitted markings at ``x = 0``;
   - the inlier residual RMS must be ``<= max_rms_m`` (0.035 m: correct fits measured 0.005-0.03 m,
     fits to snow tracks and reflections 0.04-0.06 m);
   - the width within ``lane_width_tolerance`` (25 %) of the map's lane width; the tilt below
     ``max_tilt_rad``;
   - with a track, the markings at ``consistency_x_m`` (10 m, 25 m) within ``max_jump_m`` (0.5 m,
     1.0 m) of the track's, and the width within ``max_width_jump_m`` (0.3 m) of it.
   No image brightness, scene name or weather parameter enters. The values were chosen on the
   generated sequences A-E themselves (there is no separate lane-tuning set); their numbers are in
   ``benchmarks/perf_lanes.py``.
8. **Optical map** (:func:`lane_optical_map`): on the grid ``x = 0..100 m`` the ego-lane centre is
   ``p``, the lane borders (marking centres, rightmost first) are the tracks of ``p`` at normal
   offsets ``(i - ego - 1/2) W`` (:meth:`LaneModel.track`, as the fit models them), the road borders
   the outermost ones moved out by ``shoulder_m`` (0.25 m: markings do not show the paved shoulder
   and the map's meta-information has lane count and width only, so this is an assumption -- a
   typical rural shoulder, and the simulated world's). Valid from ``x_lo - near_extrapolation_m``
   (8 m; from 0 m whenever the near marking is seen) to the farthest inlier, never beyond. Variance
   ``J C J^T + sigma_floor_m^2 + (sigma_angle_rad x)^2`` with ``C`` the fit's least-squares
   covariance (``sigma_angle_rad`` = 5 mrad as in the shaping), the borders adding their lane-width
   multiples of ``var(W)``. ``left_shape`` / ``right_shape`` hold the bins of the two markings'
   inlier points (:func:`~roadpred.perception.optical_map.bin_border_points`), ``road_width_source`` is
   ``"measured"`` (lane count x measured lane width + 2 shoulders).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from roadpred.perception.lane_bev import (
    BevGrid,
    Candidates,
    bev_grid,
    check_image,
    ridge_candidates,
    ridge_response,
    warp_to_bev,
)
from roadpred.perception.lane_config import LaneConfig
from roadpred.perception.lane_fit import (
    FitResult,
    LaneModel,
    Line,
    correct_tilt,
    covered_length,
    fit_lane_with_tilt,
    near_run,
    ransac_lines,
)
from roadpred.perception.optical_map import X_GRID_M, BorderCourse, OpticalMap, ShapePoints, bin_border_points
from roadpred.records.camera import CameraModel
from roadpred.records.streams import RoadMeta


def pick_ego_pair(lines: list[Line], meta: RoadMeta, config: LaneConfig) -> tuple[Line, Line] | None:
    """The ego lane's right and left line among RANSAC lines (module docstring, step 6), or None.

    A pair qualifies with right ``y(0) < 0 <`` left ``y(0)`` and a width at 10 m within
    ``lane_width_tolerance`` (plus 10 % for the untilted flat view) of the map's lane width; the pair
    with the largest smaller cover wins.
    """
    best, best_score = None, -1.0
    expected = meta.lane_width_m
    tol = (config.lane_width_tolerance + 0.1) * expected
    for right in lines:
        for left in lines:
            if right is left:
                continue
            y0r, y0l = right.coef[0], left.coef[0]
            if not (y0r < 0.0 < y0l):
                continue
            pr = np.polynomial.polynomial.polyval(10.0, right.coef)
            pl = np.polynomial.polynomial.polyval(10.0, left.coef)
            if abs((pl - pr) - expected) > tol:
                continue
            score = min(right.cover_m, left.cover_m)
            if score > best_score:
                best, best_score = (right, left), score
    return best


# --------------------------------------------------------------------------------------- judging
@dataclass(frozen=True)
class LaneDiagnostics:
    """What the detector saw and decided in one frame.

    mode : str -- ``"track"`` or ``"acquire"`` (how the markings were associated), ``"none"`` if no
    fit was attempted; reason : str -- ``""`` on success, else why the frame failed; n_candidates :
    int; threshold : float [grey levels] -- ridge threshold; cover_m : (2,) float [m] -- road length
    covered by the right and left marking's inliers; span_m : (2,) float [m]; n_inliers : (2,) int;
    rms_m : float [m] -- inlier RMS of the normal residuals; width_m : float [m]; tilt_rad : float;
    jump_m : (K,) float [m] -- largest marking change against the track at ``consistency_x_m`` (NaN
    without a track); width_jump_m : float [m] -- width change against the track; model : LaneModel or None -- the fit (also on failure, when one was made);
    inlier_points_m : tuple of two (N, 2) arrays [m] -- right and left inliers (tilt-corrected).
    """

    mode: str
    reason: str
    n_candidates: int
    threshold: float
    cover_m: np.ndarray = field(default_factory=lambda: np.zeros(2))
    span_m: np.ndarray = field(default_factory=lambda: np.zeros(2))
    n_inliers: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=int))
    rms_m: float = float("nan")
    width_m: float = float("nan")
    tilt_rad: float = float("nan")
    jump_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    width_jump_m: float = float("nan")
    model: LaneModel | None = None
    inlier_points_m: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 2)), np.zeros((0, 2)))


def judge_fit(diag: LaneDiagnostics, meta: RoadMeta, config: LaneConfig) -> str:
    """The failure reason (``""`` = success) from the marking evidence (module docstring, step 7).

    Acquisition (no track to confirm the lane) needs the longer ``acquire_min_span_m`` and
    ``acquire_min_total_cover_m``.
    """
    names = ("right", "left")
    acquire = diag.mode != "track"
    min_span = config.acquire_min_span_m if acquire else config.min_span_m
    min_total = config.acquire_min_total_cover_m if acquire else config.min_total_cover_m
    for k in range(2):
        if diag.cover_m[k] < config.min_cover_m:
            return f"{names[k]} marking covers {diag.cover_m[k]:.1f} m < {config.min_cover_m} m"
        if diag.span_m[k] < min_span:
            return f"{names[k]} marking spans {diag.span_m[k]:.1f} m < {min_span} m"
    if diag.cover_m.sum() < min_total:
        return f"markings cover {diag.cover_m.sum():.1f} m < {min_total} m"
    if diag.model is not None:
        right0, left0 = diag.model.markings(np.zeros(1))
        if not right0[0] < 0.0 < left0[0]:
            return f"the ego is not between the markings (right {right0[0]:.2f} m, left {left0[0]:.2f} m at 0 m)"
    if not diag.rms_m <= config.max_rms_m:
        return f"fit residual RMS {diag.rms_m:.3f} m > {config.max_rms_m} m"
    if not abs(diag.width_m - meta.lane_width_m) <= config.lane_width_tolerance * meta.lane_width_m:
        return f"lane width {diag.width_m:.2f} m implausible for the map's {meta.lane_width_m} m"
    if not abs(diag.tilt_rad) < config.max_tilt_rad:
        return f"ground tilt {diag.tilt_rad:.4f} rad at the limit {config.max_tilt_rad}"
    for x, jump, limit in zip(config.consistency_x_m, diag.jump_m, config.max_jump_m, strict=False):
        if jump > limit:
            return f"markings moved {jump:.2f} m at {x:.0f} m since the last frame (> {limit} m)"
    if diag.width_jump_m > config.max_width_jump_m:
        return f"lane width changed {diag.width_jump_m:.2f} m since the last frame (> {config.max_width_jump_m} m)"
    return ""


def _evidence(fit: FitResult, tilt: float, pts: np.ndarray, side: np.ndarray, rows: np.ndarray,
              grid: BevGrid, config: LaneConfig):
    """Inlier masks per side and the statistics of :class:`LaneDiagnostics` for one fit."""
    tol = config.inlier_tol_m + config.inlier_tol_growth * pts[:, 0]
    inl = (np.abs(fit.residual_m) <= tol) & (fit.weight > 0)
    cover, span, count, sets = np.zeros(2), np.zeros(2), np.zeros(2, dtype=int), []
    for k, s in enumerate((-1.0, 1.0)):
        sel = inl & (side == s)
        sets.append(pts[sel])
        count[k] = int(sel.sum())
        cover[k] = covered_length(rows[sel], grid.dx_m)
        span[k] = float(np.ptp(pts[sel, 0])) if sel.any() else 0.0
    rms = float(np.sqrt(np.mean(fit.residual_m[inl] ** 2))) if inl.any() else float("nan")
    if inl.any():
        x_lo, x_hi = float(pts[inl, 0].min()), float(pts[inl, 0].max())
    else:
        x_lo = x_hi = float("nan")
    model = LaneModel(fit.coef, fit.width_m, tilt, fit.cov, x_lo, x_hi)
    return model, cover, span, count, rms, (sets[0], sets[1])


def jumps(model: LaneModel, previous: LaneModel | None, config: LaneConfig) -> np.ndarray:
    """Largest marking change [m] (K,) at ``consistency_x_m`` against ``previous`` (NaN without one)."""
    x = np.asarray(config.consistency_x_m, dtype=float)
    if previous is None:
        return np.full(len(x), np.nan)
    r1, l1 = model.markings(x)
    r0, l0 = previous.markings(x)
    return np.maximum(np.abs(r1 - r0), np.abs(l1 - l0))


# --------------------------------------------------------------------------------------- the map
def lane_optical_map(model: LaneModel, meta: RoadMeta, config: LaneConfig,
                     inlier_points_m: tuple[np.ndarray, np.ndarray],
                     x_grid_m: np.ndarray | None = None) -> OpticalMap:
    """The optical map of a lane model (module docstring, step 8).

    Parameters
    ----------
    model : LaneModel
    meta : RoadMeta
        Lane count (the number of lane borders) of the road.
    inlier_points_m : (right (N, 2), left (K, 2)) float [m]
        The markings' inlier points, binned into the shape-point records.
    x_grid_m : (M,) float [m], optional
        Look-ahead distances (default 0..100 m, 1 m step).

    Returns
    -------
    OpticalMap
        ``left`` / ``right``: road borders; ``centre``: the ego-lane centre; ``lane_borders_m``
        (K + 1, M): marking centres from the rightmost lane edge.
    """
    x = X_GRID_M if x_grid_m is None else np.asarray(x_grid_m, dtype=float)
    lo = max(0.0, model.x_lo_m - config.near_extrapolation_m)
    valid = (x >= lo) & (x <= model.x_hi_m)
    p = model.centre(x)
    # Variance of p(x) and of the half width from the fit covariance.
    jac = np.column_stack([np.ones_like(x), x, x**2, x**3])
    var_p = np.einsum("ij,jk,ik->i", jac, model.cov[:4, :4], jac)
    var_w = float(model.cov[4, 4])
    base = config.sigma_floor_m**2 + (config.sigma_angle_rad * x) ** 2
    ego = config.ego_lane_from_right
    k_lanes = meta.lane_count
    w = model.width_m
    offsets = (np.arange(k_lanes + 1) - ego - 0.5) * w
    lanes = np.where(valid, model.track(x, offsets), np.nan)

    def border(offset_m: float, n_widths: float) -> BorderCourse:
        y_b = model.track(x, np.array([offset_m]))[0]
        var = np.where(valid, var_p + n_widths**2 * var_w + base, np.nan)
        return BorderCourse(np.where(valid, y_b, np.nan), valid.copy(), var)

    right = border(-(ego + 0.5) * w - config.shoulder_m, ego + 0.5)
    left = border((k_lanes - ego - 0.5) * w + config.shoulder_m, k_lanes - ego - 0.5)
    centre = BorderCourse(np.where(valid, p, np.nan), valid.copy(), np.where(valid, var_p + base, np.nan))
    none = np.zeros(len(x), dtype=bool)
    road_width = k_lanes * w + 2.0 * config.shoulder_m
    right_shape: ShapePoints = bin_border_points(inlier_points_m[0])
    left_shape: ShapePoints = bin_border_points(inlier_points_m[1])
    return OpticalMap(
        x_m=x.copy(), left=left, right=right, centre=centre, left_from_other=none,
        right_from_other=none.copy(), lane_borders_m=lanes, road_width_m=float(road_width),
        road_width_source="measured", measured_width_m=float(road_width),
        left_shape=left_shape, right_shape=right_shape,
    )


# ----------------------------------------------------------------------------------- one frame
def assign_to_model(points_flat: np.ndarray, model: LaneModel, camera: CameraModel,
                    config: LaneConfig) -> tuple[np.ndarray, np.ndarray]:
    """Side labels (N,) (-1 right, +1 left, 0 neither) of candidates within the corridor of ``model``.

    Returns ``(side, points)`` with the points (N, 2) [m] corrected by the model's tilt.
    """
    pts = correct_tilt(points_flat, model.tilt_rad, camera)
    r, lft = model.markings(pts[:, 0])
    dr, dl = np.abs(pts[:, 1] - r), np.abs(pts[:, 1] - lft)
    corridor = config.track_corridor_m + config.track_corridor_growth * pts[:, 0]
    side = np.where(dr <= dl, -1.0, 1.0)
    side[np.minimum(dr, dl) > corridor] = 0.0
    return side, pts


def assign_to_lines(points_flat: np.ndarray, pair: tuple[Line, Line], config: LaneConfig) -> np.ndarray:
    """Side labels (N,) of candidates near the RANSAC pair (right, left): -1, +1, or 0 (neither)."""
    x, y = points_flat[:, 0], points_flat[:, 1]
    tol = config.ransac_tol_m + config.ransac_tol_growth * x
    dr = np.abs(y - np.polynomial.polynomial.polyval(x, pair[0].coef))
    dl = np.abs(y - np.polynomial.polynomial.polyval(x, pair[1].coef))
    side = np.where(dr <= dl, -1.0, 1.0)
    side[np.minimum(dr, dl) > tol] = 0.0
    return side


def fit_frame(cand: Candidates, grid: BevGrid, camera: CameraModel, meta: RoadMeta, config: LaneConfig,
              previous: LaneModel | None, rng: np.random.Generator) -> LaneDiagnostics:
    """Associate, fit and judge the markings of one frame (module docstring, steps 4-7).

    ``previous`` is the track (the last successful model within ``max_track_gap`` frames) or None.
    Tracking is tried first; when it fails, acquisition; the better evidence is reported.
    """
    attempts = []
    if previous is not None:
        side, _ = assign_to_model(cand.points_m, previous, camera, config)
        attempts.append(("track", side))
    if len(cand.points_m) >= 3:
        attempts.append(("acquire", None))
    best: LaneDiagnostics | None = None
    for mode, side in attempts:
        if side is None:
            lines = ransac_lines(cand.points_m, cand.row, grid.dx_m, config, rng)
            pair = pick_ego_pair(lines, meta, config)
            if pair is None:
                diag = LaneDiagnostics(mode, "no pair of lines fits an ego lane", len(cand.points_m),
                                       cand.threshold)
                best = best or diag
                continue
            side = assign_to_lines(cand.points_m, pair, config)
        use = side != 0
        if previous is None:
            width_prior = (meta.lane_width_m, config.width_prior_sigma_m)
            tilt_prior = (0.0, config.tilt_prior_sigma_rad)
        else:
            width_prior = (previous.width_m, config.width_track_sigma_m)
            tilt_prior = (previous.tilt_rad, config.tilt_track_sigma_rad)
        fitted = fit_lane_with_tilt(cand.points_m[use], side[use], camera, config, width_prior, tilt_prior)
        if fitted is not None:
            # Follow each marking outwards from the ego: support beyond a gap is not trusted; refit.
            fit, tilt, pts, used = fitted
            keep = near_run(pts[:, 0], side[use][used], fit, config)
            if not keep.all():
                cut = np.flatnonzero(use)[np.flatnonzero(used)[~keep]]
                side = side.copy()
                side[cut] = 0.0
                use = side != 0
                fitted = fit_lane_with_tilt(cand.points_m[use], side[use], camera, config, width_prior,
                                            tilt_prior)
        if fitted is None:
            diag = LaneDiagnostics(mode, "too few marking points on a side", len(cand.points_m),
                                   cand.threshold)
            best = best or diag
            continue
        fit, tilt, pts, used = fitted
        model, cover, span, count, rms, sets = _evidence(fit, tilt, pts, side[use][used], cand.row[use][used],
                                                         grid, config)
        width_jump = float("nan") if previous is None else abs(model.width_m - previous.width_m)
        diag = LaneDiagnostics(mode, "", len(cand.points_m), cand.threshold, cover, span, count, rms,
                               model.width_m, tilt, jumps(model, previous, config), width_jump, model, sets)
        diag = replace(diag, reason=judge_fit(diag, meta, config))
        reason = diag.reason
        if not reason:
            return diag
        if best is None or best.model is None or diag.cover_m.min() > best.cover_m.min():
            best = diag
    if best is None:
        best = LaneDiagnostics("none", "fewer than 3 marking candidates", len(cand.points_m), cand.threshold)
    return best


# ------------------------------------------------------------------------------------- the class
@dataclass(frozen=True)
class LaneResult:
    """One frame's result: ``optical_map`` (None on failure), ``failed`` bool, ``diagnostics``."""

    optical_map: OpticalMap | None
    failed: bool
    diagnostics: LaneDiagnostics


class LaneMarkingDetector:
    """The lane-marking baseline over a sequence: holds the BEV grid and the track, calls the functions.

    Parameters
    ----------
    camera : CameraModel
        The calibrated camera (``calib.json``).
    meta : RoadMeta
        The map's lane count and width.
    config : LaneConfig, optional
    rng : int or numpy.random.Generator
        Seed or generator of the RANSAC draws (default 0: reproducible).
    """

    def __init__(self, camera: CameraModel, meta: RoadMeta, config: LaneConfig | None = None, *,
                 rng: int | np.random.Generator = 0) -> None:
        if not isinstance(camera, CameraModel):
            raise ValueError(f"camera must be a CameraModel, got {type(camera).__name__}")
        if not isinstance(meta, RoadMeta):
            raise ValueError(f"meta must be a RoadMeta, got {type(meta).__name__}")
        self.config = config or LaneConfig()
        if self.config.ego_lane_from_right >= meta.lane_count:
            raise ValueError(f"ego_lane_from_right {self.config.ego_lane_from_right} must be < the map's "
                             f"lane_count {meta.lane_count}")
        self.camera = camera
        self.meta = meta
        self.rng = np.random.default_rng(rng)
        self.grid = bev_grid(camera, self.config)
        self._track: LaneModel | None = None
        self._gap = 0

    def reset(self) -> None:
        """Forget the track (a new sequence)."""
        self._track = None
        self._gap = 0

    def step(self, image: np.ndarray) -> LaneResult:
        """Detect the ego lane's markings in one NIR image ``(H, W) uint8``; see the module docstring."""
        check_image(image, self.camera)
        bev = warp_to_bev(image, self.grid)
        response = ridge_response(bev, self.grid, self.config)
        cand = ridge_candidates(response, self.grid, self.config)
        previous = self._track if self._gap < self.config.max_track_gap else None
        diag = fit_frame(cand, self.grid, self.camera, self.meta, self.config, previous, self.rng)
        if diag.reason or diag.model is None:
            self._gap += 1
            return LaneResult(None, True, diag)
        self._track, self._gap = diag.model, 0
        optical = lane_optical_map(diag.model, self.meta, self.config, diag.inlier_points_m)
        return LaneResult(optical, False, diag)
