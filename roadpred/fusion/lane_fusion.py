"""Lane-course fusion of the optical map with the digital map (paper, "Lane Course Fusion").

The lateral positions ``y(x)`` of the same track (left border, right border, ego-lane centre) from
the optical map and from the digital map are combined per look-ahead distance ``x`` by linear
interpolation ``y = w y_opt + (1 - w) y_dig`` with a weight ``w(x)`` in [0, 1] (Schüle et al. 2013).

Schemes
-------
``"inverse_variance"`` (default, the estimated reliability)
    ``w = var_dig / (var_opt + var_dig)``, the minimum-variance linear combination of two independent
    unbiased estimates; fused variance ``var_opt var_dig / (var_opt + var_dig)``. ``var_opt(x)``
    comes from the shaping bins' interquartile ranges plus an angular term growing with ``x``
    (:mod:`roadpred.fusion.shaping`), so the optical map dominates near the ego and the digital map
    far ahead. ``var_dig`` comes from map matching: a number, an array per distance, or
    :func:`digital_lateral_variance` of the matched pose's covariance (the heading term makes it grow
    with ``x`` too). At ``x = 0`` the fused course equals the optical one up to the fraction
    ``var_opt / (var_opt + var_dig)`` of their difference (exactly when ``var_opt = 0``).
``"ramp"`` (the fixed, hand-drawn weighting, for comparison)
    ``w = clip((ramp_end_m - x) / ramp_end_m, 0, 1)``: 1 at the ego, falling linearly to 0 at
    ``ramp_end_m`` (default 50 m), whatever either source's reliability; fused variance
    ``w^2 var_opt + (1 - w)^2 var_dig``.

Either way: where only the optical map is valid the result is the optical map (``w = 1``), and where
neither is, it is invalid (NaN).

Where only the digital map is valid
-----------------------------------
``anchor=False``: the digital map as it is (``w = 0``). ``anchor=True`` (the pipeline's default): the
digital map *anchored to the optical map* (:func:`anchor_digital`). In the ego frame most of the
digital course's error is the matched pose's lateral error, which the map's shape does not share:
near a gap, the optical map measures it as ``y_opt - y_dig``. The digital course is moved by that
difference, averaged over the ``ANCHOR_WINDOW_M`` (10 m) of optical course next to the gap (beyond the
camera's reach, nearer than its first measured distance; inside a gap, interpolated between its two
sides), and carries the road course on with the map's shape. No heading is fitted: a heading from a
short, correlated optical stretch tilted the far course (tried: a weighted line fit with a 0.01-0.05
rad prior made the lane baseline's 60-100 m error in snow 3.4 -> 6.5 m). Measured on the 300-frame
quick sequences with the shipped CNN (ego-lane centre against the trajectory, mean): A 0-30 / 30-60 /
60-100 m 0.18 / 0.88 / 3.29 -> 0.15 / 0.84 / 2.72, D 0.47 / 1.65 / 3.25 -> 0.33 / 1.15 / 2.10, E 0.51 /
1.44 / 3.36 -> 0.52 / 1.41 / 2.34 (E's error is in its optical map itself). The variance reported
there stays the digital map's own ``var_dig`` (conservative: the map's shape error away from the
anchor is not modelled). Without a common distance the digital map is used as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.localization.digital_map import DigitalMap
from roadpred.perception.optical_map import BorderCourse, OpticalMap

SCHEMES = ("inverse_variance", "ramp")


@dataclass(frozen=True)
class FusedCourse:
    """One fused track at ``x_m``: ``y_m`` (M,) [m] (NaN where invalid), ``valid`` (M,) bool,
    ``var_m2`` (M,) [m^2], ``weight_optical`` (M,) in [0, 1] (0 where only the digital map counts),
    ``anchored`` (M,) bool (the digital map anchored to the optical map, module docstring)."""

    y_m: np.ndarray
    valid: np.ndarray
    var_m2: np.ndarray
    weight_optical: np.ndarray
    anchored: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.anchored is None:
            object.__setattr__(self, "anchored", np.zeros(np.shape(self.valid), dtype=bool))


@dataclass(frozen=True)
class FusedRoadCourse:
    """The final road course of one frame: ``x_m`` (M,) [m] and the three fused tracks."""

    x_m: np.ndarray
    left: FusedCourse
    right: FusedCourse
    centre: FusedCourse
    scheme: str


def _vector(name: str, value: object, m: int, dtype=float) -> np.ndarray:
    array = np.asarray(value, dtype=dtype)
    if array.ndim == 0:
        array = np.full(m, array, dtype=dtype)
    if array.shape != (m,):
        raise ValueError(f"{name} must be a scalar or have shape ({m},), got shape {array.shape}")
    return array


def _variance(name: str, value: object, m: int, needed: np.ndarray) -> np.ndarray:
    var = _vector(name, value, m)
    bad = needed & ~(np.isfinite(var) & (var >= 0.0))
    if bad.any():
        raise ValueError(f"{name} must be finite and >= 0 [m^2] where its course is valid, "
                         f"got {var[bad][:3].tolist()} at x indices {np.flatnonzero(bad)[:3].tolist()}")
    return var


def ramp_weights(x_m: np.ndarray, ramp_end_m: float = 50.0) -> np.ndarray:
    """Fixed optical weights (M,): 1 at ``x = 0`` falling linearly to 0 at ``ramp_end_m`` [m]."""
    if not np.isfinite(ramp_end_m) or ramp_end_m <= 0.0:
        raise ValueError(f"ramp_end_m must be finite and > 0 m, got {ramp_end_m!r}")
    return np.clip((ramp_end_m - np.asarray(x_m, dtype=float)) / ramp_end_m, 0.0, 1.0)


def inverse_variance_weights(optical_var_m2: np.ndarray, digital_var_m2: np.ndarray) -> np.ndarray:
    """Optical weights ``var_dig / (var_opt + var_dig)`` (M,); 1/2 where both variances are 0."""
    ov = np.asarray(optical_var_m2, dtype=float)
    dv = np.asarray(digital_var_m2, dtype=float)
    total = ov + dv
    return np.divide(dv, total, out=np.full(np.broadcast(ov, dv).shape, 0.5), where=total > 0.0)


ANCHOR_WINDOW_M = 10.0
"""Length of optical course next to a gap whose mean difference from the map anchors it [m] (five
2 m shaping bins)."""


def anchor_digital(
    x_m: np.ndarray,
    optical_y_m: np.ndarray,
    optical_ok: np.ndarray,
    optical_var_m2: np.ndarray,
    digital_y_m: np.ndarray,
    digital_ok: np.ndarray,
    window_m: float = ANCHOR_WINDOW_M,
) -> np.ndarray | None:
    """The digital course moved onto the optical one (M,) [m], or None without a common distance.

    With ``r = y_opt - y_dig`` where both are valid (module docstring): nearer than the first common
    distance ``x_0`` the shift is the mean of ``r`` over ``[x_0, x_0 + window_m]``, beyond the last one
    ``x_1`` its mean over ``[x_1 - window_m, x_1]`` (weights ``1 / max(var_opt, 1e-4)``), and inside a
    gap ``r`` interpolated linearly between its two sides. Inputs are checked by the caller.
    """
    both = optical_ok & digital_ok
    if not both.any():
        return None
    resid = np.where(both, optical_y_m - digital_y_m, 0.0)
    weight = np.where(both, 1.0 / np.maximum(np.where(both, optical_var_m2, 1.0), 1e-4), 0.0)
    xs = x_m[both]
    x0, x1 = float(xs[0]), float(xs[-1])

    def mean_over(lo: float, hi: float) -> float:
        sel = both & (x_m >= lo) & (x_m <= hi)
        return float(np.sum(weight[sel] * resid[sel]) / np.sum(weight[sel]))

    shift = np.interp(x_m, xs, resid[both])
    shift = np.where(x_m < x0, mean_over(x0, x0 + window_m), np.where(x_m > x1, mean_over(x1 - window_m, x1), shift))
    return digital_y_m + shift


def fuse_course(
    x_m: np.ndarray,
    optical_y_m: np.ndarray,
    optical_valid: np.ndarray,
    optical_var_m2: np.ndarray,
    digital_y_m: np.ndarray,
    digital_valid: np.ndarray,
    digital_var_m2: float | np.ndarray,
    *,
    scheme: str = "inverse_variance",
    ramp_end_m: float = 50.0,
    anchor: bool = False,
) -> FusedCourse:
    """Fuse one track (module docstring).

    Parameters
    ----------
    x_m : (M,) float [m]
        Look-ahead distances.
    optical_y_m, optical_valid, optical_var_m2 : (M,) float [m], bool, float [m^2]
        The optical map's track.
    digital_y_m, digital_valid : (M,) float [m], bool
        The digital map's track (e.g. from :meth:`DigitalMap.road_course`).
    digital_var_m2 : float or (M,) float [m^2]
        Lateral variance of the digital track.
    scheme : ``"inverse_variance"`` or ``"ramp"``
    ramp_end_m : float [m]
        End of the fixed ramp (``scheme="ramp"`` only).
    anchor : bool
        Where only the digital track is valid, use it anchored to the optical one
        (:func:`anchor_digital`) instead of as it is.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    x = np.asarray(x_m, dtype=float)
    if x.ndim != 1 or not np.isfinite(x).all():
        raise ValueError(f"x_m must be a finite 1-D array [m], got shape {x.shape}")
    m = len(x)
    ov_ok = _vector("optical_valid", optical_valid, m, bool)
    dv_ok = _vector("digital_valid", digital_valid, m, bool)
    oy = _vector("optical_y_m", optical_y_m, m)
    dy = _vector("digital_y_m", digital_y_m, m)
    ov_ok = ov_ok & np.isfinite(oy)
    dv_ok = dv_ok & np.isfinite(dy)
    ovar = _variance("optical_var_m2", optical_var_m2, m, ov_ok)
    dvar = _variance("digital_var_m2", digital_var_m2, m, dv_ok)
    both = ov_ok & dv_ok
    if scheme == "ramp":
        w_both = ramp_weights(x, ramp_end_m)
        var_both = w_both**2 * ovar + (1.0 - w_both) ** 2 * dvar
    else:
        w_both = inverse_variance_weights(ovar, dvar)
        var_both = w_both**2 * ovar + (1.0 - w_both) ** 2 * dvar  # = ov dv / (ov + dv)
    w = np.where(both, w_both, np.where(ov_ok, 1.0, 0.0))
    valid = ov_ok | dv_ok
    anchored = np.zeros(m, dtype=bool)
    dy_only = dy
    if anchor:
        moved = anchor_digital(x, oy, ov_ok, ovar, dy, dv_ok)
        if moved is not None:
            anchored = dv_ok & ~ov_ok
            dy_only = np.where(anchored, moved, dy)
    with np.errstate(invalid="ignore"):
        y = np.where(both, w * oy + (1.0 - w) * dy, np.where(ov_ok, oy, dy_only))
        var = np.where(both, var_both, np.where(ov_ok, ovar, dvar))
    return FusedCourse(np.where(valid, y, np.nan), valid, np.where(valid, var, np.nan),
                       np.where(valid, w, 0.0), anchored)


def digital_lateral_variance(
    x_m: np.ndarray, pose_cov: np.ndarray, heading_rad: float, map_sigma_m: float = 0.0
) -> np.ndarray:
    """Lateral variance (M,) [m^2] of a digital-map track at look-ahead ``x_m`` from the pose covariance.

    A map point at ego ``(x, y)`` has ``y = -sin(psi)(X - t_x) + cos(psi)(Y - t_y)``; its first-order
    error under a pose error ``(d t_x, d t_y, d psi)`` has the Jacobian ``J = (sin psi, -cos psi, -x)``,
    so ``var = J P J^T + map_sigma_m^2``.

    Parameters
    ----------
    x_m : (M,) float [m]
    pose_cov : (3, 3) float
        Covariance of the matched pose ``(x_m, y_m, heading_rad)`` in the map frame [m^2, m rad, rad^2].
    heading_rad : float [rad]
        The matched heading ``psi``.
    map_sigma_m : float [m]
        Standard deviation of the map's own lateral error.
    """
    cov = np.asarray(pose_cov, dtype=float)
    if cov.shape != (3, 3) or not np.isfinite(cov).all():
        raise ValueError(f"pose_cov must be a finite (3, 3) covariance, got shape {cov.shape}")
    if not np.isfinite(map_sigma_m) or map_sigma_m < 0.0:
        raise ValueError(f"map_sigma_m must be finite and >= 0, got {map_sigma_m!r}")
    x = np.asarray(x_m, dtype=float)
    jac = np.stack([np.full(x.shape, np.sin(heading_rad)), np.full(x.shape, -np.cos(heading_rad)), -x], -1)
    var = np.einsum("...i,ij,...j->...", jac, 0.5 * (cov + cov.T), jac) + map_sigma_m**2
    return np.maximum(var, 0.0)


def digital_road_courses(
    digital_map: DigitalMap, ego_pose_in_map: np.ndarray, x_m: np.ndarray, ego_lane_from_right: int = 0
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The digital map's ``left``, ``right`` and ``centre`` (ego lane) tracks: ``{name: (y (M,), valid (M,))}``."""
    meta = digital_map.meta
    offsets = [meta.left_border_offset_m, meta.right_border_offset_m,
               meta.lane_centre_offset_m(ego_lane_from_right)]
    lateral, valid = digital_map.road_course(ego_pose_in_map, np.asarray(offsets), x_m)
    return {name: (lateral[i], valid[i]) for i, name in enumerate(("left", "right", "centre"))}


def fuse_optical_map(
    optical: OpticalMap | None,
    digital: dict[str, tuple[np.ndarray, np.ndarray]],
    digital_var_m2: float | np.ndarray,
    *,
    x_m: np.ndarray | None = None,
    scheme: str = "inverse_variance",
    ramp_end_m: float = 50.0,
    anchor: bool = True,
) -> FusedRoadCourse:
    """Fuse the three tracks of an optical map with the digital map's.

    ``optical`` None (a failed frame: no optical map) gives the digital map alone; then ``x_m`` (M,)
    [m] is required. ``digital`` maps ``"left"``, ``"right"``, ``"centre"`` to ``(y (M,), valid (M,))``
    as :func:`digital_road_courses` returns; ``digital_var_m2`` is a number or (M,) [m^2]. ``anchor``:
    see :func:`fuse_course` (each track is anchored on its own).
    """
    missing = {"left", "right", "centre"} - set(digital)
    if missing:
        raise ValueError(f"digital must hold the tracks 'left', 'right', 'centre'; missing {sorted(missing)}")
    if optical is None:
        if x_m is None:
            raise ValueError("x_m is required when there is no optical map")
        x = np.asarray(x_m, dtype=float)
        m = len(x)
        blank = BorderCourse(np.full(m, np.nan), np.zeros(m, dtype=bool), np.full(m, np.nan))
        tracks = {"left": blank, "right": blank, "centre": blank}
    else:
        x = optical.x_m if x_m is None else np.asarray(x_m, dtype=float)
        if x.shape != optical.x_m.shape or not np.allclose(x, optical.x_m):
            raise ValueError("x_m must equal the optical map's x_m")
        tracks = {"left": optical.left, "right": optical.right, "centre": optical.centre}
    fused = {
        name: fuse_course(x, track.y_m, track.valid, track.var_m2, *digital[name], digital_var_m2,
                          scheme=scheme, ramp_end_m=ramp_end_m, anchor=anchor)
        for name, track in tracks.items()
    }
    return FusedRoadCourse(x.copy(), fused["left"], fused["right"], fused["centre"], scheme)
