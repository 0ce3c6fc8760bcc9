"""Radar grid map of static reflections (paper, section "Grid Mapping").

A 2D grid of equally sized cells in the ego-motion filter's *odometry frame* (x/y plane fixed to the
ground, see :mod:`roadpred.localization.ekf`) integrates the static radar detections of many scans.
The ego-motion estimate places each scan's detections into the cells; moving targets (vehicles) are
left out by their Doppler.

What a cell holds
-----------------
Hit log-odds with decay (a standard hit-only inverse sensor model; the paper does not say which):

* every static detection adds ``hit_logodds`` to its cell (nearest cell, no splatting);
* a cell is clamped to ``[0, max_logodds]``, so a post hit in 50 scans does not outweigh a verge line
  hit a few times per cell;
* between scans all cells decay by ``exp(-dt / decay_tau_s)`` (forgetting: detections placed with an
  older, drifted ego-motion estimate fade out, and clutter hit once fades away);
* no free-space update along the radar rays: radar beams are wide and pass under and between
  objects, so "no echo" is weak evidence of "empty"; the matcher instead penalizes occupancy where the
  map expects free road.

:func:`occupancy` turns log-odds into a score in [0, 1] (``logodds / max_logodds``) for matching.

Static detections
-----------------
A static target seen from a radar moving with velocity ``v_radar`` (radar frame) has radial velocity
``v_r = -v_radar . u`` with the line-of-sight unit vector ``u = (cos az, sin az)``. The radar at
mount ``(m_x, m_y)`` on an ego with rear-axle speed ``v`` and yaw rate ``w`` moves at
``v_radar = (v - w m_y, w m_x)`` (rigid body; the radar's boresight along the ego x axis). A
detection is static when ``|v_r + v_radar . u| < static_tol_mps + static_tol_rel * |v|``
(:func:`static_mask`).

Bounded memory
--------------
The grid is a fixed ``size_cells x size_cells`` window whose origin stays on a multiple of the cell
size; when the ego moves more than ``recentre_m`` from the window's centre the content is shifted by
whole cells (:func:`scroll`) and what falls off is dropped, so memory is constant on any road length
and shifting never blurs the content.

Index convention: ``logodds[i, j]`` covers ``origin + ([i, i + 1) * cell, [j, j + 1) * cell)``, i
along the odometry x axis, j along y.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field, model_validator

from roadpred.checked import Integer, NonNegative, Positive, Real, checked_config
from roadpred.records.streams import RadarMount, RadarScan


@checked_config
class GridConfig:
    """Grid map parameters.

    Checked when built (:mod:`roadpred.checked`): a bad value raises a one-line
    :class:`~roadpred.errors.ConfigError` (a ``ValueError``) naming the field.
    """

    #: cell edge length [m] (the radar's 0.5 deg azimuth noise is 0.4 m at 50 m)
    cell_m: Annotated[Real, Field(ge=0.1, le=1.0)] = 0.5
    #: cells per side of the square window (320: 160 m x 160 m, 400 KiB as float32)
    size_cells: Annotated[Integer, Field(ge=16)] = 320
    #: distance of the ego from the window centre that triggers a scroll [m]; below half the window's side
    recentre_m: Positive = 20.0
    #: log-odds added to a cell per static detection
    hit_logodds: Positive = 0.7
    #: saturation of a cell's log-odds
    max_logodds: Positive = 3.5
    #: time constant of the exponential forgetting [s]
    decay_tau_s: Positive = 10.0
    #: Doppler tolerance of a static target: static_tol_mps + static_tol_rel x |speed| [m/s]
    static_tol_mps: NonNegative = 0.5
    #: growth of the Doppler tolerance with the ego speed [(m/s) per (m/s)]
    static_tol_rel: NonNegative = 0.01
    #: detections nearer than this are not integrated [m]; below max_range_m
    min_range_m: NonNegative = 1.0
    #: detections farther than this are not integrated [m] (far ones are the least accurate)
    max_range_m: Positive = 100.0

    @model_validator(mode="after")
    def _check_across_fields(self) -> GridConfig:
        half = 0.5 * self.size_cells * self.cell_m
        if not self.recentre_m < half:
            raise ValueError(f"recentre_m = {self.recentre_m!r}: must be below half the window's side, "
                             f"size_cells x cell_m / 2 = {half} m")
        if self.min_range_m >= self.max_range_m:
            raise ValueError(f"needs min_range_m < max_range_m, got {self.min_range_m!r}, "
                             f"{self.max_range_m!r}")
        return self

    @property
    def extent_m(self) -> float:
        """Side length of the window [m]."""
        return self.size_cells * self.cell_m


def static_mask(
    range_m, azimuth_rad, radial_velocity_mps, speed_mps: float, yaw_rate_rps: float, mount: RadarMount,
    tol_mps: float, tol_rel: float = 0.0,
) -> np.ndarray:
    """Which detections (K,) are static targets, by their Doppler (module docstring).

    Parameters
    ----------
    range_m, azimuth_rad, radial_velocity_mps : (K,) float
        Detections in the radar frame [m], [rad], [m/s] (radial velocity relative to the radar).
    speed_mps, yaw_rate_rps : float
        Ego rear-axle speed [m/s] and yaw rate [rad/s] at the scan (from the ego-motion filter).
    mount : RadarMount
        Radar position on the ego [m].
    tol_mps, tol_rel : float
        Tolerance ``tol_mps + tol_rel * |speed_mps|`` [m/s].

    Returns
    -------
    (K,) bool
        True for static detections; False for moving ones and for any non-finite reading.
    """
    rng_m = np.asarray(range_m, dtype=float)
    az = np.asarray(azimuth_rad, dtype=float)
    vr = np.asarray(radial_velocity_mps, dtype=float)
    if not (rng_m.shape == az.shape == vr.shape) or rng_m.ndim != 1:
        raise ValueError(f"detections must be (K,) arrays of equal shape, got {rng_m.shape}, {az.shape}, {vr.shape}")
    vx = speed_mps - yaw_rate_rps * mount.y_m
    vy = yaw_rate_rps * mount.x_m
    with np.errstate(invalid="ignore"):
        residual = np.abs(vr + vx * np.cos(az) + vy * np.sin(az))
        ok = residual < tol_mps + tol_rel * abs(speed_mps)
    return ok & np.isfinite(rng_m) & (rng_m >= 0.0)


def detections_to_frame(range_m, azimuth_rad, mount: RadarMount, pose) -> np.ndarray:
    """Radar detections (K,) -> points (K, 2) [m] in the frame of ``pose``.

    Parameters
    ----------
    range_m, azimuth_rad : (K,) float
        Detections in the radar frame [m], [rad] (CCW from boresight = ego x axis).
    mount : RadarMount
        Radar position on the ego [m].
    pose : (3,) float
        Ego ``(x_m, y_m, heading_rad)`` in the target frame (e.g. the odometry frame).
    """
    r = np.asarray(range_m, dtype=float)
    az = np.asarray(azimuth_rad, dtype=float)
    ex = mount.x_m + r * np.cos(az)
    ey = mount.y_m + r * np.sin(az)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.stack([pose[0] + c * ex - s * ey, pose[1] + s * ex + c * ey], axis=1)


def cell_indices(points, origin_xy, cell_m: float, size_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat cell indices (shape of points[..., 0]) int64 and an inside mask for points (..., 2) [m]."""
    pts = np.asarray(points, dtype=float)
    i = np.floor((pts[..., 0] - origin_xy[0]) / cell_m)
    j = np.floor((pts[..., 1] - origin_xy[1]) / cell_m)
    inside = (i >= 0) & (i < size_cells) & (j >= 0) & (j < size_cells)
    flat = np.where(inside, i * size_cells + j, 0).astype(np.int64)
    return flat, inside


def accumulate_hits(logodds, points, origin_xy, cell_m: float, hit_logodds: float, max_logodds: float):
    """Add ``hit_logodds`` per point (K, 2) [m] to its cell of ``logodds`` (S, S), clamped; in place.

    Points outside the window are ignored. Returns the number of points integrated.
    """
    size = logodds.shape[0]
    flat, inside = cell_indices(points, origin_xy, cell_m, size)
    flat = flat[inside]
    if flat.size == 0:
        return 0
    counts = np.bincount(flat, minlength=size * size).reshape(size, size)
    hit = counts > 0
    logodds[hit] = np.minimum(logodds[hit] + hit_logodds * counts[hit], max_logodds)
    return int(flat.size)


def scroll(logodds, shift_cells) -> np.ndarray:
    """Content of ``logodds`` (S, S) moved to a window whose origin is ``shift_cells`` (2,) int further.

    Cell ``[i, j]`` of the new window is cell ``[i + di, j + dj]`` of the old one; cells with no
    counterpart are 0 (unknown). Returns a new array.
    """
    di, dj = (int(v) for v in shift_cells)
    size = logodds.shape[0]
    out = np.zeros_like(logodds)
    if abs(di) >= size or abs(dj) >= size:
        return out
    src_i = slice(max(di, 0), size + min(di, 0))
    dst_i = slice(max(-di, 0), size + min(-di, 0))
    src_j = slice(max(dj, 0), size + min(dj, 0))
    dst_j = slice(max(-dj, 0), size + min(-dj, 0))
    out[dst_i, dst_j] = logodds[src_i, src_j]
    return out


def occupancy(logodds, max_logodds: float) -> np.ndarray:
    """Occupancy score in [0, 1] (same shape): ``logodds / max_logodds``."""
    return np.clip(np.asarray(logodds) / max_logodds, 0.0, 1.0)


def window_origin(centre_xy, cell_m: float, size_cells: int) -> np.ndarray:
    """Origin (2,) [m] on the cell lattice of the window centred (to a cell) on ``centre_xy`` [m]."""
    c = np.asarray(centre_xy, dtype=float)
    return (np.round(c / cell_m) - size_cells // 2) * cell_m


class RadarGridMap:
    """Ego-centred scrolling grid of static radar detections (thin state over the functions above).

    Parameters
    ----------
    config : GridConfig, optional
    centre_xy : (2,) float
        Initial window centre in the odometry frame [m] (default the origin).

    Attributes
    ----------
    logodds : (S, S) float32
        Cell log-odds (module docstring).
    origin_xy : (2,) float
        Odometry-frame position of the window's corner ``[0, 0]`` [m].
    time_s : float or None
        Time of the last integrated scan [s].
    """

    def __init__(self, config: GridConfig | None = None, centre_xy=(0.0, 0.0)) -> None:
        self.config = config if config is not None else GridConfig()
        cfg = self.config
        self.logodds = np.zeros((cfg.size_cells, cfg.size_cells), dtype=np.float32)
        self.origin_xy = window_origin(centre_xy, cfg.cell_m, cfg.size_cells)
        self.time_s: float | None = None
        self.scans_integrated = 0
        self.detections_integrated = 0

    @property
    def centre_xy(self) -> np.ndarray:
        """(2,) odometry-frame centre of the window [m]."""
        return self.origin_xy + 0.5 * self.config.extent_m

    def recentre(self, ego_xy) -> bool:
        """Scroll the window when ``ego_xy`` (2,) [m] is more than ``recentre_m`` from its centre."""
        cfg = self.config
        ego = np.asarray(ego_xy, dtype=float)
        if np.max(np.abs(ego - self.centre_xy)) <= cfg.recentre_m:
            return False
        new_origin = window_origin(ego, cfg.cell_m, cfg.size_cells)
        shift = np.round((new_origin - self.origin_xy) / cfg.cell_m).astype(int)
        self.logodds = scroll(self.logodds, shift)
        self.origin_xy = self.origin_xy + shift * cfg.cell_m
        return True

    def decay_to(self, time_s: float) -> None:
        """Apply the forgetting from the last scan's time to ``time_s`` [s]."""
        if self.time_s is not None and time_s > self.time_s:
            self.logodds *= np.float32(np.exp(-(time_s - self.time_s) / self.config.decay_tau_s))
        if self.time_s is None or time_s > self.time_s:
            self.time_s = float(time_s)

    def integrate(self, scan: RadarScan, ego_pose, speed_mps: float, yaw_rate_rps: float,
                  mount: RadarMount) -> int:
        """Integrate the static detections of one scan; returns how many went into the grid.

        Parameters
        ----------
        scan : RadarScan
        ego_pose : (3,) float
            Ego ``(x_m, y_m, heading_rad)`` in the odometry frame at the scan time.
        speed_mps, yaw_rate_rps : float
            Ego-motion estimate at the scan time (for the Doppler test).
        mount : RadarMount
        """
        cfg = self.config
        pose = np.asarray(ego_pose, dtype=float)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ValueError(f"ego_pose must be a finite (3,) (x_m, y_m, heading_rad), got {ego_pose!r}")
        if not (np.isfinite(speed_mps) and np.isfinite(yaw_rate_rps)):
            raise ValueError(f"speed_mps and yaw_rate_rps must be finite, got {speed_mps!r}, {yaw_rate_rps!r}")
        self.decay_to(scan.t_s)
        self.recentre(pose[:2])
        keep = static_mask(scan.range_m, scan.azimuth_rad, scan.radial_velocity_mps, speed_mps, yaw_rate_rps,
                           mount, cfg.static_tol_mps, cfg.static_tol_rel)
        keep &= (scan.range_m >= cfg.min_range_m) & (scan.range_m <= cfg.max_range_m)
        keep &= np.isfinite(scan.azimuth_rad)
        pts = detections_to_frame(scan.range_m[keep], scan.azimuth_rad[keep], mount, pose)
        n = accumulate_hits(self.logodds, pts, self.origin_xy, cfg.cell_m, cfg.hit_logodds, cfg.max_logodds)
        self.scans_integrated += 1
        self.detections_integrated += n
        return n

    def occupancy(self) -> np.ndarray:
        """(S, S) occupancy score in [0, 1] (:func:`occupancy`)."""
        return occupancy(self.logodds, self.config.max_logodds)

    def lookup(self, points) -> np.ndarray:
        """Occupancy score at points (..., 2) [m] in the odometry frame; 0 outside the window."""
        cfg = self.config
        flat, inside = cell_indices(points, self.origin_xy, cfg.cell_m, cfg.size_cells)
        return np.where(inside, self.occupancy().ravel()[flat], 0.0)
