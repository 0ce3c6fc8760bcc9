"""The lane-marking detector's parameters (:mod:`roadpred.perception.lanes` describes the method)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_validator

from roadpred.checked import (
    Integer,
    NonNegative,
    NonNegativeInt,
    Positive,
    PositiveInt,
    Real,
    Reals,
    checked_config,
)


@checked_config
class LaneConfig:
    """Parameters of the lane-marking detector (module docstring). Lengths [m], angles [rad].

    Checked when built (:mod:`roadpred.checked`): a bad value raises a one-line
    :class:`~roadpred.errors.ConfigError` (a ``ValueError``) naming the field.
    """

    # Bird's-eye view and ridge filter
    #: nearest row of the bird's-eye view ahead of the ego [m] (just above the bottom image row)
    x_min_m: Positive = 5.5
    #: farthest row of the bird's-eye view [m]
    x_max_m: Positive = 60.0
    #: the view spans +-half_width_m across [m] (both markings of the ego lane and the next line)
    half_width_m: Positive = 7.0
    #: column spacing of the bird's-eye view [m] (a quarter of a marking's width)
    cell_m: Positive = 0.03
    #: smallest row spacing [m]; farther rows are one image row's ground footprint apart
    row_min_m: Positive = 0.1
    #: width of the ridge filter's centre box [cells] (a marking's width plus a margin)
    centre_cells: PositiveInt = 5
    #: width of each of the ridge filter's side boxes [cells]
    side_cells: PositiveInt = 4
    #: gap between the ridge filter's centre and side boxes [cells]
    gap_cells: NonNegativeInt = 1
    #: a candidate is a row-wise local maximum within +-peak_radius_cells [cells]
    peak_radius_cells: NonNegativeInt = 2
    #: smallest ridge response of a candidate [grey levels]
    min_response: NonNegative = 8.0
    #: a candidate's response also exceeds k_noise x the frame's robust response sigma
    k_noise: NonNegative = 5.0
    #: the centre mean must be at least min_ratio x the brighter side's mean (a relative contrast)
    min_ratio: Annotated[Real, Field(ge=1.0)] = 1.25
    # Fitting
    #: floor of the robust residual scale of the lane fit [m]; also the optical map's variance floor
    sigma_floor_m: Positive = 0.03
    #: Tukey-biweight iterations of the lane fit
    robust_iterations: NonNegativeInt = 4
    #: fits repeated after re-intersecting the points with the estimated tilted ground plane
    tilt_iterations: NonNegativeInt = 3
    #: largest ground tilt (pitch) the fit accepts [rad]
    max_tilt_rad: Positive = 0.03
    #: residual scale the priors assume before the robust scale is known [m]
    prior_scale_m: Positive = 0.05
    #: prior sigma of the lane width about the map's on acquisition [m]
    width_prior_sigma_m: Positive = 0.3
    #: prior sigma of the lane width about the track's while tracking [m]
    width_track_sigma_m: Positive = 0.05
    #: prior sigma of the ground tilt about 0 on acquisition [rad]
    tilt_prior_sigma_rad: Positive = 0.01
    #: prior sigma of the ground tilt about the track's while tracking [rad]
    tilt_track_sigma_rad: Positive = 0.002
    #: prior sigma of the curvature rate about 0 [1/m^2] (2e-4: a clothoid parameter A = 70 m)
    curvature_rate_sigma: Positive = 2e-4
    #: inliers for the evidence: |normal residual| <= inlier_tol_m + inlier_tol_growth x [m]
    inlier_tol_m: Positive = 0.1
    #: growth of the inlier tolerance with the distance x [m per m]
    inlier_tol_growth: NonNegative = 0.003
    # Acquisition (RANSAC)
    #: RANSAC hypotheses per line (3 points each)
    ransac_hypotheses: PositiveInt = 300
    #: RANSAC inlier tolerance ransac_tol_m + ransac_tol_growth x [m]
    ransac_tol_m: Positive = 0.12
    #: growth of the RANSAC inlier tolerance with the distance x [m per m]
    ransac_tol_growth: NonNegative = 0.004
    #: each later RANSAC point lies within +-(ransac_cone x the x step + 0.2 m) of the previous [m per m]
    ransac_cone: Positive = 0.25
    #: most lines the sequential RANSAC extracts
    max_lines: Annotated[Integer, Field(ge=2)] = 5
    #: road length a RANSAC line's inliers must cover [m]
    min_line_cover_m: NonNegative = 3.0
    # Tracking
    #: frames the last successful lane model is tracked without a new one [frames]
    max_track_gap: NonNegativeInt = 5
    #: tracking corridor about the track's markings: track_corridor_m + track_corridor_growth x [m]
    track_corridor_m: Positive = 0.3
    #: growth of the tracking corridor with the distance x [m per m]
    track_corridor_growth: NonNegative = 0.005
    #: a marking's inliers beyond its first gap longer than this are dropped [m] (dashes: 12 m gaps)
    max_marking_gap_m: Positive = 15.0
    # Failure
    #: road length each marking must cover [m] (half a 6 m dash)
    min_cover_m: NonNegative = 3.0
    #: span each marking's inliers must reach [m] (most of one dash)
    min_span_m: NonNegative = 5.0
    #: road length both markings must cover together [m]
    min_total_cover_m: NonNegative = 15.0
    #: span each marking must reach on acquisition (no track to confirm the lane) [m]
    acquire_min_span_m: NonNegative = 8.0
    #: road length both markings must cover together on acquisition [m]
    acquire_min_total_cover_m: NonNegative = 20.0
    #: largest inlier residual RMS of a good fit [m]
    max_rms_m: Positive = 0.035
    #: the fitted lane width must lie within this fraction of the map's lane width
    lane_width_tolerance: Positive = 0.25
    #: distances ahead where the markings are compared with the track's [m] (as many as max_jump_m)
    consistency_x_m: Reals = (10.0, 25.0)
    #: largest change of the markings from the track's at each of consistency_x_m [m]
    max_jump_m: Reals = (0.5, 1.0)
    #: largest change of the lane width from the track's [m]
    max_width_jump_m: Positive = 0.3
    # Optical map
    #: the ego lane, counted from the right (0: the rightmost lane)
    ego_lane_from_right: NonNegativeInt = 0
    #: paved shoulder added outside the outermost markings to give the road borders [m]
    shoulder_m: NonNegative = 0.25
    #: the optical map is valid from this far before the nearest inlier [m]
    near_extrapolation_m: NonNegative = 8.0
    #: angular error of the optical map's borders [rad] (variance term (sigma_angle_rad x)^2)
    sigma_angle_rad: NonNegative = 0.005

    @model_validator(mode="after")
    def _check_across_fields(self) -> LaneConfig:
        if not self.x_min_m < self.x_max_m:
            raise ValueError(f"needs x_min_m < x_max_m, got {self.x_min_m!r}, {self.x_max_m!r}")
        if len(self.consistency_x_m) != len(self.max_jump_m):
            raise ValueError(f"consistency_x_m and max_jump_m must have the same length, got "
                             f"{len(self.consistency_x_m)} and {len(self.max_jump_m)}")
        return self

    @property
    def filter_half_cells(self) -> int:
        """Half extent of the ridge filter [cells]: centre half + gap + side."""
        return self.centre_cells // 2 + self.gap_cells + self.side_cells


#: the checked configs of this module, (section name, class), for a reference table
CONFIG_SECTIONS = (("lanes", LaneConfig),)
