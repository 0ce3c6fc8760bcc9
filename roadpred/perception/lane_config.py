"""The lane-marking detector's parameters (:mod:`roadpred.perception.lanes` describes the method)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LaneConfig:
    """Parameters of the lane-marking detector (module docstring). Lengths [m], angles [rad]."""

    # Bird's-eye view and ridge filter
    x_min_m: float = 5.5
    x_max_m: float = 60.0
    half_width_m: float = 7.0
    cell_m: float = 0.03
    row_min_m: float = 0.1
    centre_cells: int = 5
    side_cells: int = 4
    gap_cells: int = 1
    peak_radius_cells: int = 2
    min_response: float = 8.0
    k_noise: float = 5.0
    min_ratio: float = 1.25
    # Fitting
    sigma_floor_m: float = 0.03
    robust_iterations: int = 4
    tilt_iterations: int = 3
    max_tilt_rad: float = 0.03
    prior_scale_m: float = 0.05  # residual scale [m] the priors assume before the robust scale is known
    width_prior_sigma_m: float = 0.3
    width_track_sigma_m: float = 0.05
    tilt_prior_sigma_rad: float = 0.01
    tilt_track_sigma_rad: float = 0.002
    curvature_rate_sigma: float = 2e-4  # [1/m^2] prior sigma of the curvature rate (clothoid A = 70 m)
    inlier_tol_m: float = 0.1  # inliers for the evidence: |normal residual| <= 0.1 m + 0.3 % of x
    inlier_tol_growth: float = 0.003
    # Acquisition (RANSAC)
    ransac_hypotheses: int = 300
    ransac_tol_m: float = 0.12
    ransac_tol_growth: float = 0.004
    ransac_cone: float = 0.25
    max_lines: int = 5
    min_line_cover_m: float = 3.0
    # Tracking
    max_track_gap: int = 5
    track_corridor_m: float = 0.3
    track_corridor_growth: float = 0.005
    max_marking_gap_m: float = 15.0
    # Failure
    min_cover_m: float = 3.0
    min_span_m: float = 5.0
    min_total_cover_m: float = 15.0
    acquire_min_span_m: float = 8.0
    acquire_min_total_cover_m: float = 20.0
    max_rms_m: float = 0.035
    lane_width_tolerance: float = 0.25
    consistency_x_m: tuple[float, ...] = (10.0, 25.0)
    max_jump_m: tuple[float, ...] = (0.5, 1.0)
    max_width_jump_m: float = 0.3
    # Optical map
    ego_lane_from_right: int = 0
    shoulder_m: float = 0.25
    near_extrapolation_m: float = 8.0
    sigma_angle_rad: float = 0.005

    def __post_init__(self) -> None:
        for name in ("x_min_m", "x_max_m", "half_width_m", "cell_m", "row_min_m", "sigma_floor_m",
                     "max_tilt_rad", "prior_scale_m", "width_prior_sigma_m", "width_track_sigma_m",
                     "tilt_prior_sigma_rad", "tilt_track_sigma_rad", "curvature_rate_sigma", "inlier_tol_m",
                     "ransac_tol_m",
                     "ransac_cone", "track_corridor_m",
                     "max_rms_m", "max_marking_gap_m", "lane_width_tolerance", "max_width_jump_m"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"LaneConfig.{name} must be finite and > 0, got {value!r}")
        for name in ("min_response", "k_noise", "inlier_tol_growth", "ransac_tol_growth",
                     "track_corridor_growth", "min_line_cover_m", "min_cover_m", "min_span_m",
                     "min_total_cover_m", "acquire_min_span_m", "acquire_min_total_cover_m",
                     "shoulder_m", "near_extrapolation_m", "sigma_angle_rad"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"LaneConfig.{name} must be finite and >= 0, got {value!r}")
        if not (np.isfinite(self.min_ratio) and self.min_ratio >= 1.0):
            raise ValueError(f"LaneConfig.min_ratio must be finite and >= 1, got {self.min_ratio!r}")
        if not self.x_min_m < self.x_max_m:
            raise ValueError(f"LaneConfig needs x_min_m < x_max_m, got {self.x_min_m}, {self.x_max_m}")
        for name in ("centre_cells", "side_cells", "gap_cells", "peak_radius_cells", "robust_iterations",
                     "tilt_iterations", "ransac_hypotheses", "max_lines", "max_track_gap",
                     "ego_lane_from_right"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"LaneConfig.{name} must be an integer >= 0, got {value!r}")
        if self.centre_cells < 1 or self.side_cells < 1 or self.ransac_hypotheses < 1 or self.max_lines < 2:
            raise ValueError("LaneConfig needs centre_cells >= 1, side_cells >= 1, ransac_hypotheses >= 1, "
                             "max_lines >= 2")
        if len(self.consistency_x_m) != len(self.max_jump_m):
            raise ValueError("LaneConfig.consistency_x_m and max_jump_m must have the same length")

    @property
    def filter_half_cells(self) -> int:
        """Half extent of the ridge filter [cells]: centre half + gap + side."""
        return self.centre_cells // 2 + self.gap_cells + self.side_cells
