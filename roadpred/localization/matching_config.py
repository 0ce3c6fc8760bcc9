"""Parameters of map matching (:class:`MatchingConfig`); the filter is :mod:`roadpred.localization.matching`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MatchingConfig:
    """Particle-filter parameters (validated when built).

    Attributes
    ----------
    n_particles : int
    station_start_m, station_stop_m, station_step_m : float
        Feature stations along the map relative to the ego [m] (default -20..40 m every 2 m).
    band_offsets_m : tuple of float
        Reflector-band offsets outside the map border [m].
    surface_margin_m : float
        The road-surface samples stay this far inside the map borders [m].
    surface_weight : float
        Weight of the free-surface penalty.
    temperature : float
        Score-to-log-likelihood divisor.
    gps_sigma_scale : float
        The GPS likelihood uses ``gps_sigma_scale * sigma_m`` (the GPS error is correlated over a
        minute, so each fix carries much less information than its stated sigma suggests).
    init_heading_std_rad : float
    noise_s_m, noise_s_rel, noise_d_m, noise_psi_rad : float
        Process noise per prediction: ``s`` std ``noise_s_m + noise_s_rel * |ds|`` [m], ``d`` std [m],
        ``psi`` std [rad].
    ess_fraction : float
        Resample when ESS < ``ess_fraction * n_particles``.
    inject_fraction : float
        Share of particles re-drawn about the GPS fix after each resampling.
    max_abs_heading_rad : float
        Heading errors are clipped to this [rad].
    lateral_margin_m : float
        ``d`` is clipped to ``+-(B + lateral_margin_m)`` (the ego is on or beside the road).
    table_step_m : float
        Sampling step of the map table used by the vectorized code [m].
    trajectory_window_m, trajectory_step_m, trajectory_every_m, trajectory_sigma_m : float
        The trajectory-shape feature (:mod:`roadpred.localization.matching` docstring): path length compared [m] (0: off), spacing of
        its points [m], travel between two applications [m], lateral residual sigma [m] (map shape
        error plus lane keeping).
    gps_gate_sigma : float
        A GPS fix farther than ``gps_gate_sigma * gps_sigma_scale * sigma_m`` from the cloud's mean
        position is ignored as an outlier (:attr:`MapMatcher.last_gps_gated`).
    gps_correlation_s : float
        If > 0 (off by default), a GPS fix is weighted as what it is relative to the map: its error is
        drift-dominated (a receiver's drift correlation time, about a minute for consumer GPS: a design
        value, the receiver class's, not read from a scene) and the map adds its own systematic offset,
        so each fix counts ``min(1, dt / (2 gps_correlation_s))`` of an independent one with sigma
        ``hypot(sigma_m, map_offset_sigma_m)`` (``dt`` the time since the previous fix used; the first fix
        is the prior of :meth:`MapMatcher.initialize_from_gps`). Needs the fix time (``gps_t_s`` of
        :meth:`MapMatcher.update`); without it the ``gps_sigma_scale`` model applies. The gate is the
        same either way. With junction fixes it is what holds issue 18's restated criterion: with white
        fixes the cloud follows the GPS bias back within a few hundred metres of each junction fix
        (scene D, side roads every 300 m: matched/GPS median 1.12x between junctions, 1.44x near them;
        with 60 s 0.38x and 0.23x; shipped A-E mean 0.84 -> 0.60, road course 0-30 m the same to
        0.01 m; reports/localization/longitudinal.md section 0). Why it is still off: GPS then no longer
        overrides a confidently wrong prior within seconds (tests/localization/test_localizer.py, a 20 m
        wrong initial guess with a 2 m std, fails), and on a road without junction fixes the grid's
        spurious pull on ``s`` runs free (A, side roads but the fixes off: 1.34x -> 1.66x GPS).
    map_offset_sigma_m : float
        Systematic offset of the map database per axis [m] (the map's accuracy class: 3 m for a
        commercial navigation map); used by the ``gps_correlation_s`` model only.
    shape_window_m, shape_path_step_m, shape_every_m, shape_point_sigma_m, shape_search_m : float
        The shape-point feature (:func:`shape_point_log_likelihood`; 0 window: off, the default): the
        dead-reckoned path over the last ``shape_window_m`` (a point every ``shape_path_step_m``) against
        the map database's raw shape points beside it, with the map's accuracy class
        ``shape_point_sigma_m`` (2 m for a commercial navigation map) as the per-point noise, the
        path's rotation and cross shift marginalized; evaluated on a 0.5 m grid of ``s`` over the
        cloud (at most ``shape_search_m`` either side of its mean), every ``shape_every_m`` with the
        weight ``shape_every_m / shape_window_m``.
    grid_s_trend_m : float
        If > 0 (off by default), the grid log-likelihood minus its smooth dependence on ``s``
        (:func:`remove_longitudinal_trend`, knots every ``grid_s_trend_m``): the grid then weighs the
        particles' lateral offset and heading only, not their arc length. Why it exists: on the shipped
        scenes (2 m shape-point noise) the grid term's preferred ``s`` lies within 1 m of the map-relative
        truth in only 5 % of the frames (analysis/diag_longitudinal.py) and beats the truth by about
        0.7 nats per frame -- at 10 frames/s that drags ``s`` with map noise. Why it is off:
        measured with ``gps_correlation_s = 60`` and the shape feature (250 m) over 10 worlds x 2 PF
        seeds, the longitudinal median/GPS ratio went 1.00 -> 0.87 and 1.01 -> 0.98 (mean per PF seed),
        but the road course at 0-30 m got worse (1.03 -> 1.08 m, 0.92 -> 1.07 m): the grid's local choice
        of ``s`` is the one that lays the noisy map's curve onto the road ahead, which is what the road
        course needs -- with noise-free shape points (offset only) the same change costs the road course
        nothing (0.32 -> 0.32 m) (reports/localization/longitudinal.md).
    junction_sigma_m, junction_detect_sigma_m : float
        Along-road std [m] of a junction node in the map (its own error, the map's accuracy class for
        nodes; 0 turns the junction fixes off) and of the template's resolution
        (:mod:`roadpred.localization.junction_match`).
    junction_prior_floor_m : float
        The cloud's ``s`` std is taken as at least this when a junction fix is fused [m] (the GPS class:
        between junctions ``s`` is known to GPS level, whatever the cloud's spread says).
    junction_search_m, junction_step_m : float
        Half-width and step of the template's sweep of along-road shifts [m].
    junction_apply_min_m, junction_apply_max_m : float
        A junction is tried while its node lies this far ahead of the cloud's mean (negative: behind) [m];
        the first clear detection is used, once per junction.
    junction_min_edge, junction_min_contrast : float
        A detection needs the side road's edges at least this occupied at the peak, and the peak this
        far above the best score farther than a road width from it.
    junction_gate_sigma : float
        A detection whose shift is more than this many standard deviations of the innovation
        (``hypot(cloud's s std floored at junction_prior_floor_m, junction_sigma_m,
        junction_detect_sigma_m)``) is not fused (another structure beside the road, a driveway or a
        partly seen mouth, peaked; :func:`~roadpred.localization.junction_match.innovation_sigma`); the
        junction stays open for later frames. 3 sigma is the usual chi-square gate (a true shift passes
        with 99.7 %), not a value fitted to a scene.
    decorrelation_m : float
        If > 0, the grid log-likelihood of an update is scaled by ``min(1, travelled / decorrelation_m)``
        (successive frames see mostly the same grid and map errors, so their evidence is not
        independent). Off by default: measured on scenes A and D (3 seeds each), 10 m made the
        longitudinal error smaller on A (median 0.7-1.3 m instead of 0.3-2.2 m) but the road course
        at 0-30 m worse (0.36-0.42 m instead of 0.23 m).
    """

    n_particles: int = 1000
    station_start_m: float = -20.0
    station_stop_m: float = 40.0
    station_step_m: float = 2.5
    band_offsets_m: tuple[float, ...] = (0.25, 0.75, 1.25)
    surface_margin_m: float = 1.0
    surface_weight: float = 1.0
    temperature: float = 0.1
    gps_sigma_scale: float = 3.0
    init_heading_std_rad: float = 0.03
    noise_s_m: float = 0.05
    noise_s_rel: float = 0.003
    noise_d_m: float = 0.04
    noise_psi_rad: float = 0.002
    ess_fraction: float = 0.5
    inject_fraction: float = 0.02
    max_abs_heading_rad: float = 0.3
    lateral_margin_m: float = 1.5
    decorrelation_m: float = 0.0
    gps_gate_sigma: float = 5.0
    table_step_m: float = 0.25
    trajectory_window_m: float = 150.0
    trajectory_step_m: float = 10.0
    trajectory_every_m: float = 10.0
    trajectory_sigma_m: float = 2.0
    gps_correlation_s: float = 0.0
    map_offset_sigma_m: float = 3.0
    shape_window_m: float = 0.0
    shape_path_step_m: float = 2.5
    shape_every_m: float = 10.0
    shape_point_sigma_m: float = 2.0
    shape_search_m: float = 30.0
    grid_s_trend_m: float = 0.0
    junction_sigma_m: float = 1.0
    junction_detect_sigma_m: float = 0.5
    junction_prior_floor_m: float = 3.0
    junction_search_m: float = 12.0
    junction_step_m: float = 0.5
    junction_apply_min_m: float = -15.0
    junction_apply_max_m: float = 25.0
    junction_min_edge: float = 0.25
    junction_min_contrast: float = 0.25
    junction_gate_sigma: float = 3.0

    def __post_init__(self) -> None:
        if int(self.n_particles) != self.n_particles or self.n_particles < 10:
            raise ValueError(f"MatchingConfig.n_particles must be an integer >= 10, got {self.n_particles!r}")
        if not self.station_stop_m > self.station_start_m or not self.station_step_m > 0.0:
            raise ValueError("MatchingConfig stations need station_stop_m > station_start_m and station_step_m > 0")
        if len(self.band_offsets_m) == 0:
            raise ValueError("MatchingConfig.band_offsets_m must name at least one offset")
        for name in ("temperature", "gps_sigma_scale", "table_step_m", "max_abs_heading_rad", "gps_gate_sigma",
                     "trajectory_step_m", "trajectory_every_m", "trajectory_sigma_m", "shape_path_step_m",
                     "shape_every_m", "shape_point_sigma_m", "shape_search_m", "junction_step_m",
                     "junction_search_m", "junction_gate_sigma"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"MatchingConfig.{name} must be finite and > 0, got {value!r}")
        for name in ("surface_margin_m", "surface_weight", "init_heading_std_rad", "noise_s_m", "noise_s_rel",
                     "noise_d_m", "noise_psi_rad", "lateral_margin_m", "decorrelation_m", "trajectory_window_m",
                     "gps_correlation_s", "map_offset_sigma_m", "shape_window_m", "grid_s_trend_m",
                     "junction_sigma_m", "junction_detect_sigma_m", "junction_prior_floor_m", "junction_min_edge",
                     "junction_min_contrast"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"MatchingConfig.{name} must be finite and >= 0, got {value!r}")
        if not self.junction_apply_max_m > self.junction_apply_min_m:
            raise ValueError("MatchingConfig needs junction_apply_max_m > junction_apply_min_m")
        if not 0.0 < self.ess_fraction <= 1.0:
            raise ValueError(f"MatchingConfig.ess_fraction must be in (0, 1], got {self.ess_fraction!r}")
        if not 0.0 <= self.inject_fraction < 0.5:
            raise ValueError(f"MatchingConfig.inject_fraction must be in [0, 0.5), got {self.inject_fraction!r}")

    @property
    def stations_m(self) -> np.ndarray:
        """(J,) feature stations relative to the ego [m]."""
        return np.arange(self.station_start_m, self.station_stop_m + 1e-9, self.station_step_m)
