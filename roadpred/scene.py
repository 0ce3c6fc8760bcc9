"""Scene files: frozen, typed, validated configuration of one simulated sequence.

A scene file (``scenes/*.toml``) has one ``[scene]`` table (name, seed) and optional tables for each
part of the simulation; every key not given takes the default documented here. Loading validates
everything at once: an unknown key, a wrong type or an out-of-range value raises
:class:`~roadpred.errors.ConfigError` with one line naming the file, the key, the bad value and what is
allowed.

Only the simulation (``roadpred.world``, ``roadpred.sensors``) and the bench read this module. The
estimators never do: the import-linter contract in ``pyproject.toml`` forbids it.

A *mix* file (``[mix]`` plus ``[[variant]]`` tables) describes a training set: several variants, each a
base scene file with overrides and a weight, and a seed range that must not contain the seeds of the
evaluation scenes. :func:`load_mix` loads it; :meth:`MixConfig.draw` picks ``(scene, seed)`` pairs.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from roadpred.config import Section, validate
from roadpred.errors import PATH_NAME_PATTERN, PATH_NAME_RULE, ConfigError

#: Smallest curve radius a rural two-lane road is built with (German RAL design class EKL 4 allows
#: ~80 m at 50-70 km/h); anything tighter is refused as "beyond what a rural road allows".
MIN_RURAL_RADIUS_M = 80.0

#: a name that becomes a file or folder name (roadpred.errors.check_path_name's rule)
PathName = Annotated[str, Field(min_length=1, max_length=100, pattern=rf"^{PATH_NAME_PATTERN}$",
                                description=PATH_NAME_RULE)]
#: most simulation ticks one drive may take (road length / ego speed / tick): past this the drive
#: and its dense traffic record grow beyond what one machine finishes in minutes
MAX_DRIVE_TICKS = 250_000


class _Section(Section):
    """A table of a scene or mix file (:class:`roadpred.config.Section`)."""


PositiveLength = Annotated[float, Field(gt=0.0)]


class PieceConfig(_Section):
    """One piece of an explicit road layout.

    ``straight``: zero curvature. ``arc``: constant curvature ``1/radius_m`` (positive radius turns
    left). ``clothoid``: curvature changes linearly from the previous piece's end curvature to
    ``1/end_radius_m`` (``inf`` = straight).
    """

    #: straight, arc (constant radius) or clothoid (curvature linear in length)
    kind: Literal["straight", "arc", "clothoid"]
    #: length of the piece [m]
    length_m: Annotated[float, Field(gt=0.0, le=20000.0)]
    #: arc radius, or a clothoid's start radius [m]; negative = right-hand curve
    radius_m: float | None = None
    #: a clothoid's end radius [m] (inf = straight)
    end_radius_m: float | None = None

    @model_validator(mode="after")
    def _check(self) -> PieceConfig:
        if self.kind == "arc":
            _check_radius(self.radius_m, "radius_m", allow_inf=False)
            if self.end_radius_m is not None:
                raise ValueError("end_radius_m is for clothoids only; an arc takes radius_m")
        elif self.kind == "clothoid":
            _check_radius(self.end_radius_m, "end_radius_m", allow_inf=True)
            if self.radius_m is not None:
                raise ValueError("radius_m is for arcs only; a clothoid takes end_radius_m")
        elif self.radius_m is not None or self.end_radius_m is not None:
            raise ValueError("a straight piece takes no radius")
        return self

    @property
    def end_curvature_1pm(self) -> float | None:
        """Curvature at the piece's end [1/m]; ``None`` for a straight."""
        if self.kind == "arc":
            return 1.0 / self.radius_m
        if self.kind == "clothoid":
            return 0.0 if math.isinf(self.end_radius_m) else 1.0 / self.end_radius_m
        return 0.0


def _check_radius(value: float | None, key: str, *, allow_inf: bool) -> None:
    if value is None:
        raise ValueError(f"{key} is required")
    if math.isinf(value) and allow_inf:
        return
    if not math.isfinite(value) or abs(value) < MIN_RURAL_RADIUS_M:
        raise ValueError(
            f"{key} = {value} is beyond what a rural road allows: |radius| must be >= {MIN_RURAL_RADIUS_M:g} m"
            + (" (or inf for straight)" if allow_inf else "")
        )


class RoadConfig(_Section):
    """Road geometry: a rural two-lane road, one lane per direction, right-hand traffic."""

    #: road length [m]
    length_m: Annotated[float, Field(ge=100.0, le=20000.0)] = 1000.0
    #: width of each of the two lanes [m]
    lane_width_m: Annotated[float, Field(ge=2.75, le=3.75)] = 3.25
    #: paved strip outside each edge line [m]; the road border is its outer edge
    shoulder_m: Annotated[float, Field(ge=0.0, le=1.5)] = 0.25
    #: smallest radius the generator draws [m] (rural roads: >= 80 m)
    min_radius_m: Annotated[float, Field(ge=MIN_RURAL_RADIUS_M, le=5000.0)] = 150.0
    #: largest radius the generator draws [m]
    max_radius_m: Annotated[float, Field(ge=MIN_RURAL_RADIUS_M, le=20000.0)] = 1200.0
    #: share of the length drawn as straights
    straight_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.35
    #: peak-to-mean height of the gentle elevation profile [m]; 0 = flat
    elevation_amplitude_m: Annotated[float, Field(ge=0.0, le=30.0)] = 2.0
    #: largest longitudinal grade (rise / run)
    max_grade: Annotated[float, Field(ge=0.0, le=0.08)] = 0.05
    #: explicit layout; when given, the generator is off and the pieces are used as they are
    pieces: Annotated[tuple[PieceConfig, ...], Field(strict=False)] | None = None

    @model_validator(mode="after")
    def _check(self) -> RoadConfig:
        if self.max_radius_m < self.min_radius_m:
            raise ValueError(
                f"max_radius_m = {self.max_radius_m} must be >= min_radius_m = {self.min_radius_m}"
            )
        if self.pieces is not None and len(self.pieces) == 0:
            raise ValueError("pieces must list at least one piece (or be left out for a generated road)")
        if self.pieces is not None:
            hit = layout_self_overlap(self.pieces, self.road_width_m)
            if hit is not None:
                raise ValueError(
                    f"road pieces overlap themselves near s = {hit[1]:.0f} m: the centreline comes within "
                    f"{self.road_width_m:g} m (the road width) of its part at s = {hit[0]:.0f} m; allowed: "
                    "layouts whose parts stay at least one road width apart"
                )
        return self

    @property
    def road_width_m(self) -> float:
        """Paved width between the two road borders [m]."""
        return 2.0 * (self.lane_width_m + self.shoulder_m)


def layout_self_overlap(pieces: tuple[PieceConfig, ...], min_gap_m: float,
                        step_m: float = 1.0) -> tuple[float, float] | None:
    """First place where an explicit layout comes back within ``min_gap_m`` of itself, or None.

    The centreline is integrated from the pieces' curvature (heading ``k0 s + dk s^2 / 2`` per piece,
    positions by the midpoint rule every ``step_m``); two samples closer than ``min_gap_m`` [m] whose
    stations differ by more than ``4 min_gap_m`` (a rural radius >= 80 m cannot bring those together)
    are an overlap. Returns their stations ``(s_earlier, s_later)`` [m], the later one smallest.
    """
    from scipy.spatial import cKDTree

    heading, k_prev, s0 = 0.0, 0.0, 0.0
    s_parts, h_parts, ds_parts = [], [], []
    for p in pieces:
        k1 = p.end_curvature_1pm
        k0 = k_prev if p.kind == "clothoid" else k1
        n = max(1, int(math.ceil(p.length_m / step_m)))
        step = p.length_m / n
        u = (np.arange(n) + 0.5) * step  # sub-step midpoints
        h_parts.append(heading + k0 * u + 0.5 * (k1 - k0) / p.length_m * u * u)
        s_parts.append(s0 + u + 0.5 * step)  # station at each sub-step's end
        ds_parts.append(np.full(n, step))
        heading += 0.5 * (k0 + k1) * p.length_m
        s0 += p.length_m
        k_prev = k1
    s, h, ds = np.concatenate(s_parts), np.concatenate(h_parts), np.concatenate(ds_parts)
    xy = np.stack([np.cumsum(ds * np.cos(h)), np.cumsum(ds * np.sin(h))], axis=1)
    pairs = cKDTree(xy).query_pairs(min_gap_m, output_type="ndarray")
    if len(pairs) == 0:
        return None
    far = np.abs(s[pairs[:, 1]] - s[pairs[:, 0]]) > 4.0 * min_gap_m
    if not far.any():
        return None
    i, j = pairs[far].min(axis=1), pairs[far].max(axis=1)
    k = int(np.argmin(j))
    return float(s[i[k]]), float(s[j[k]])


class MarkingsConfig(_Section):
    """Lane markings: edge lines and a centre line, with a quality."""

    #: good: complete and bright; worn: gaps, partial removal, low retroreflection; none: unmarked road
    quality: Literal["good", "worn", "none"] = "good"
    #: solid lines at both outer lane edges
    edge_lines: bool = True
    #: the line between the two lanes
    centre_line: Literal["dashed", "solid", "none"] = "dashed"
    #: painted line width [m]
    line_width_m: Annotated[float, Field(ge=0.08, le=0.30)] = 0.12
    #: dash length of a dashed line [m]
    dash_m: Annotated[float, Field(ge=1.0, le=20.0)] = 6.0
    #: gap between dashes [m]
    gap_m: Annotated[float, Field(ge=1.0, le=30.0)] = 12.0
    #: fraction of paint area lost on a worn road (gaps and shortened dashes), 0..1
    wear: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5
    #: share of the road length marked with a structured (profiled, agglomerate, German "Typ II")
    #: system, which keeps its wet and rain retroreflection; the rest is flat paint or thermoplastic
    #: with drop-on beads (roadpred/world/markings.py, EN 1436 classes)
    structured_share: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    #: years since the markings were applied (retroreflection falls along a published wear curve);
    #: left out: 1 year on a good road, a flat marking's service life (2 years) on a worn one
    age_years: Annotated[float, Field(ge=0.0, le=15.0)] | None = None
    #: annual average daily traffic that wore the markings [vehicles/day] (the wear curve's time
    #: constant scales with 5000 / aadt)
    aadt: Annotated[float, Field(ge=100.0, le=100000.0)] = 5000.0


class RoadsideConfig(_Section):
    """What stands beside the road."""

    #: grass verge beside the shoulder [m]
    verge_width_m: Annotated[float, Field(ge=0.5, le=15.0)] = 3.0
    #: share of the length with curbs on a side
    curb_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    #: height of curbs where there are curbs [m]
    curb_height_m: Annotated[float, Field(ge=0.05, le=0.3)] = 0.12
    #: share of the length with guardrail on a side
    guardrail_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.15
    #: delineator post spacing on both sides [m]; none when left out
    post_spacing_m: Annotated[float, Field(ge=10.0, le=250.0)] | None = 50.0
    #: trees per km (both sides)
    trees_per_km: Annotated[float, Field(ge=0.0, le=600.0)] = 80.0
    #: traffic signs per km
    signs_per_km: Annotated[float, Field(ge=0.0, le=100.0)] = 6.0
    #: buildings per km
    buildings_per_km: Annotated[float, Field(ge=0.0, le=60.0)] = 2.0
    #: state of the verge and field vegetation: green (growing season) or dry (dormant, straw-coloured)
    vegetation: Literal["green", "dry"] = "green"
    #: share of the verge length (each side, in segments of 20..200 m) that is a gravel shoulder instead of grass
    verge_gravel_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.15
    #: share of the verge length that is bare soil (field edges, fresh works); gravel + soil <= 1, grass the rest
    verge_soil_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.05
    #: plowed snow banks on the verges: true, false, or left out = where the weather has lying snow (snow_cover >= 0.5)
    snow_banks: bool | None = None

    @model_validator(mode="after")
    def _check_verge(self) -> RoadsideConfig:
        total = self.verge_gravel_fraction + self.verge_soil_fraction
        if total > 1.0 + 1e-9:
            raise ValueError(f"verge_gravel_fraction + verge_soil_fraction = {total:g} must be <= 1 (grass takes the rest)")
        return self


class SurfaceConfig(_Section):
    """The road's surface course and what time and repairs have left on it."""

    #: material of the surface course
    course: Literal["asphalt", "concrete"] = "asphalt"
    #: years since the surface course was laid (asphalt lightens as its binder oxidizes and wears off)
    age_years: Annotated[float, Field(ge=0.0, le=40.0)] = 8.0
    #: asphalt patches (repairs of 0.5..4 m by 0.5..2.5 m) per km of road
    patches_per_km: Annotated[float, Field(ge=0.0, le=200.0)] = 6.0
    #: repaired strips (a lane's width or a 0.5..1.5 m trench, 10..100 m long, newer asphalt) per km of road
    repairs_per_km: Annotated[float, Field(ge=0.0, le=20.0)] = 1.0
    #: sealed transverse (meandering) cracks per km of road, thin dark bitumen bands
    crack_sealing_per_km: Annotated[float, Field(ge=0.0, le=300.0)] = 15.0
    #: share of the length with a sealed meandering longitudinal crack near the centre joint
    longitudinal_sealing_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.15
    #: share of the length where the centre paving joint is sealed (a straight bitumen line)
    paving_joint_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.3
    #: sealed joints (bitumen lines) around the edges of patches and repaired strips
    tar_lines: bool = True
    #: slab length of a concrete course [m]: a sealed transverse joint at every slab end
    slab_length_m: Annotated[float, Field(ge=3.5, le=7.5)] = 5.0


class TrafficConfig(_Section):
    """Other road users, driven by highway-env."""

    #: oncoming vehicles per km of road
    oncoming_per_km: Annotated[float, Field(ge=0.0, le=30.0)] = 4.0
    #: vehicles ahead of the ego in its own lane
    preceding: Annotated[int, Field(ge=0, le=4)] = 1
    #: desired speed of other vehicles [km/h]
    speed_kmh: Annotated[float, Field(ge=20.0, le=130.0)] = 80.0
    #: pedestrians and cyclists on the shoulder
    vru_per_km: Annotated[float, Field(ge=0.0, le=30.0)] = 1.0


class EgoConfig(_Section):
    """The ego vehicle's drive along its lane."""

    #: cruise speed on straights [km/h]; curves are taken slower
    speed_kmh: Annotated[float, Field(ge=10.0, le=130.0)] = 85.0
    #: the speed profile keeps the lateral acceleration below this [m/s^2]
    max_lateral_accel_mps2: Annotated[float, Field(gt=0.0, le=3.0)] = 2.5
    #: largest acceleration of the speed profile [m/s^2]
    max_accel_mps2: Annotated[float, Field(gt=0.0, le=4.0)] = 1.2
    #: largest deceleration of the speed profile [m/s^2]
    max_decel_mps2: Annotated[float, Field(gt=0.0, le=6.0)] = 2.0
    #: arc length along the road where the drive starts [m]
    start_m: Annotated[float, Field(ge=0.0)] = 20.0
    #: road left ahead of the last frame [m], so look-ahead reaches 100 m
    end_margin_m: Annotated[float, Field(ge=0.0)] = 110.0
    #: simulation tick for truth and traffic [s] (rounded so that camera frames fall on ticks)
    tick_s: Annotated[float, Field(ge=0.005, le=0.1)] = 0.02


class CameraConfig(_Section):
    """The NIR camera (read by the renderer; the pipeline reads the saved calibration)."""

    #: camera frame rate [Hz]
    frame_rate_hz: Annotated[float, Field(gt=0.0, le=60.0)] = 10.0
    #: image width [px]
    width_px: Annotated[int, Field(ge=16, le=4096)] = 640
    #: image height [px]
    height_px: Annotated[int, Field(ge=16, le=4096)] = 480
    #: horizontal field of view [deg]
    hfov_deg: Annotated[float, Field(gt=5.0, lt=150.0)] = 48.0
    #: height of the optical centre above the ground [m]
    mount_height_m: Annotated[float, Field(gt=0.2, le=4.0)] = 1.3
    #: forward position of the optical centre from the rear axle [m]
    mount_x_m: Annotated[float, Field(ge=-2.0, le=5.0)] = 1.6
    #: downward pitch [deg]
    pitch_deg: Annotated[float, Field(ge=-20.0, le=20.0)] = 1.5
    #: auto-exposure loop (roadpred/sensors/nir/exposure.py); false: fixed at the maximum time and gain
    auto_exposure: bool = True
    #: shortest exposure time [ms]
    min_exposure_ms: Annotated[float, Field(ge=0.001, le=10.0)] = 0.02
    #: longest exposure time [ms] (also bounded by the frame period less the rolling-shutter readout)
    max_exposure_ms: Annotated[float, Field(ge=0.01, le=100.0)] = 20.0
    #: lowest analogue gain
    min_gain: Annotated[float, Field(ge=1.0, le=64.0)] = 1.0
    #: highest analogue gain
    max_gain: Annotated[float, Field(ge=1.0, le=64.0)] = 8.0
    #: motion blur from the ego's motion during the exposure
    motion_blur: bool = True
    #: rolling shutter line time [us]: row r is exposed (r - H/2) line times after the frame's mid-point; 0 = global shutter
    rolling_shutter_line_us: Annotated[float, Field(ge=0.0, le=100.0)] = 0.0

    @model_validator(mode="after")
    def _check(self) -> CameraConfig:
        _check_ordered(self, ("min_exposure_ms", "max_exposure_ms"), ("min_gain", "max_gain"))
        return self


class WeatherConfig(_Section):
    """Weather intensities, each 0 (none) .. 1 (extreme); fog as extinction coefficient."""

    #: damp road 0..1: water in the surface texture (lower albedo and retroreflection, mirror images of lights)
    wetness: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    #: rain intensity 0..1: falling drops, windscreen drops and blur, and a water film on the road (1.2 mm at 1)
    rain: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    #: snowfall intensity 0..1: lit flakes in the air
    snow: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    #: snow lying on verge, road and markings, 0..1
    snow_cover: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    #: fog extinction coefficient [1/m] (meteorological visibility ~ 3 / value)
    fog_density_per_m: Annotated[float, Field(ge=0.0, le=0.2)] = 0.0


class GnssConfig(_Section):
    """Consumer GPS with slowly wandering error."""

    #: fix rate [Hz]
    rate_hz: Annotated[float, Field(ge=0.5, le=20.0)] = 5.0
    #: std of the slowly wandering (Gauss-Markov) error per axis [m]
    drift_sigma_m: Annotated[float, Field(ge=0.0, le=20.0)] = 3.0
    #: correlation time of that error [s]
    drift_tau_s: Annotated[float, Field(gt=0.0, le=3600.0)] = 60.0
    #: white noise per fix and axis [m]
    white_sigma_m: Annotated[float, Field(ge=0.0, le=10.0)] = 0.5
    #: rate of outages (no fix for a few seconds) [1/min]
    outages_per_min: Annotated[float, Field(ge=0.0, le=10.0)] = 0.2


class OdometryConfig(_Section):
    """Wheel speeds and yaw rate from the vehicle bus."""

    #: bus message rate [Hz]
    rate_hz: Annotated[float, Field(ge=10.0, le=200.0)] = 50.0
    #: white noise of each wheel speed [m/s]
    wheel_speed_sigma_mps: Annotated[float, Field(ge=0.0, le=1.0)] = 0.03
    #: per-wheel tyre-radius scale error, drawn once per sequence with this sigma (relative)
    wheel_scale_sigma: Annotated[float, Field(ge=0.0, le=0.05)] = 0.003
    #: speed quantum of the bus signal [m/s]
    wheel_speed_quantum_mps: Annotated[float, Field(ge=0.0, le=0.5)] = 0.01
    #: white noise of the yaw rate [rad/s]
    yaw_rate_sigma_rps: Annotated[float, Field(ge=0.0, le=0.1)] = 0.002
    #: constant yaw-rate bias drawn once per sequence with this sigma [rad/s]
    yaw_rate_bias_sigma_rps: Annotated[float, Field(ge=0.0, le=0.05)] = 0.002
    #: quantum of the yaw-rate signal [rad/s]
    yaw_rate_quantum_rps: Annotated[float, Field(ge=0.0, le=0.01)] = 0.0002
    #: rear track width [m]
    track_width_m: Annotated[float, Field(ge=1.0, le=2.5)] = 1.6
    #: wheelbase [m]
    wheelbase_m: Annotated[float, Field(ge=1.5, le=4.5)] = 2.8


class RadarConfig(_Section):
    """Imaging automotive radar (77 GHz) behind the front bumper."""

    #: scan rate [Hz]
    rate_hz: Annotated[float, Field(ge=1.0, le=50.0)] = 20.0
    #: largest range [m]
    max_range_m: Annotated[float, Field(ge=10.0, le=300.0)] = 150.0
    #: half the azimuth field of view [deg]
    half_fov_deg: Annotated[float, Field(gt=0.0, le=90.0)] = 45.0
    #: mount position ahead of the rear axle [m]
    mount_x_m: Annotated[float, Field(ge=-1.0, le=6.0)] = 3.7
    #: mount height above the ground [m]
    mount_height_m: Annotated[float, Field(ge=0.1, le=2.0)] = 0.5
    #: range noise [m]
    range_sigma_m: Annotated[float, Field(ge=0.0, le=2.0)] = 0.15
    #: azimuth noise [deg]
    azimuth_sigma_deg: Annotated[float, Field(ge=0.0, le=5.0)] = 0.5
    #: Doppler (radial velocity) noise [m/s]
    velocity_sigma_mps: Annotated[float, Field(ge=0.0, le=2.0)] = 0.1
    #: SNR [dB] of a 0 dBsm target at 1 m (sets the link budget: SNR = C + RCS - 40 log10 R - loss)
    snr_at_1m_db: Annotated[float, Field(ge=40.0, le=160.0)] = 94.0
    #: probability of false alarm per resolution cell, and the number of cells in a scan
    false_alarm_prob: Annotated[float, Field(gt=0.0, le=1e-2)] = 1e-6
    #: range-azimuth-Doppler cells per scan (false alarms: n_cells * false_alarm_prob)
    n_cells: Annotated[int, Field(ge=1000, le=10_000_000)] = 1_000_000
    #: spacing of scatterers along guardrails, curbs and the verge edge [m]
    scatterer_spacing_m: Annotated[float, Field(ge=0.2, le=10.0)] = 1.0


class MapConfig(_Section):
    """Commercial-style map database quality (roadpred/sensors/mapdb.py; docs/realism.md cites each value).

    The map's error is a smooth process along the road (absolute accuracy ``offset_sigma_m``, correlated
    over ``offset_correlation_m``), plus a small independent error per stored point (``noise_m``); the
    vendor stores the digitized line simplified by Douglas-Peucker (``simplify_tolerance_m``). Side
    roads are nodes of the main road with a short stub of their own shape points.
    """

    #: UTM position (zone 32U) of the scene's local origin [m]
    utm_origin_easting_m: Annotated[float, Field(ge=166_000.0, le=834_000.0)] = 572_000.0
    utm_origin_northing_m: Annotated[float, Field(ge=0.0, le=9_400_000.0)] = 5_364_000.0
    #: Douglas-Peucker tolerance of the vendor's shape points [m]: the stored polyline stays within it of
    #: the digitized line (no published vendor value found; a few metres, within the 5 m relative accuracy
    #: class of navigation maps)
    simplify_tolerance_m: Annotated[float, Field(gt=0.0, le=5.0)] = 1.0
    #: longest distance between two stored shape points [m] (a point is added on long straights; 50 m
    #: keeps the Hermite spline through Douglas-Peucker points within 0.4 m of a noise-free road on scene
    #: A, 200 m let it overshoot by 3 m next to curves)
    max_spacing_m: Annotated[float, Field(ge=2.0, le=1000.0)] = 50.0
    #: independent error of each stored shape point, per axis [m] (digitizing jitter on ortho-imagery)
    noise_m: Annotated[float, Field(ge=0.0, le=10.0)] = 0.5
    #: absolute accuracy: std per axis of the smooth map error along the road [m]. 4.0 m: a 95 % radius of
    #: 9.8 m, between the 5 m (ADAS-grade) and 15 m (navigation-grade) absolute accuracy vendors specify
    offset_sigma_m: Annotated[float, Field(ge=0.0, le=20.0)] = 4.0
    #: correlation length 1/beta of the smooth error (second-order Gauss-Markov, autocorrelation
    #: (1 + u/L) exp(-u/L)) [m]; 200 m: the 5 m relative accuracy (95 %) of a navigation map over a
    #: link of ~100 m with the absolute accuracy above
    offset_correlation_m: Annotated[float, Field(ge=20.0, le=5000.0)] = 200.0
    #: own error of a junction node, per axis [m], beside the shared smooth error (where the digitizer
    #: puts the meeting point of two road axes in a flared mouth)
    node_noise_m: Annotated[float, Field(ge=0.0, le=10.0)] = 1.0
    #: length of each side road's stub stored in the map [m] (its first shape points)
    stub_length_m: Annotated[float, Field(ge=5.0, le=500.0)] = 50.0


# --------------------------------------------------------------------- error sources of a real drive
# Each section below is one error source of issue 18 (docs/realism.md cites every parameter's range);
# ``enabled = false`` turns the source off alone (the error budget, bench/sweeps/error_budget.toml).


def _check_ordered(section: BaseModel, *pairs: tuple[str, str]) -> None:
    """Raise a ValueError naming the first ``(low key, high key)`` pair whose high value is below its low."""
    for lo, hi in pairs:
        if getattr(section, hi) < getattr(section, lo):
            raise ValueError(f"{hi} = {getattr(section, hi):g} must be >= {lo} = {getattr(section, lo):g}")


class DriverConfig(_Section):
    """The human driver's lateral position in the lane (roadpred/world/driver.py).

    Each sequence draws one driver: SDLP, curve-cutting gain and oncoming shift uniform within
    ``[..._min, ..._max]`` (docs/realism.md gives the measurements); the time constants are fixed.
    """

    #: stochastic lane keeping, curve cutting and the shift away from oncoming vehicles; off: the
    #: ego drives the exact lane centre
    enabled: bool = True
    #: standard deviation of lateral position on straights (SDLP, slow drift and fine corrections
    #: together), low end of the per-driver draw [m] (alert drivers on the road: 0.15-0.25 m)
    sdlp_min_m: Annotated[float, Field(ge=0.1, le=0.4)] = 0.15
    #: SDLP, high end of the per-driver draw [m]
    sdlp_max_m: Annotated[float, Field(ge=0.1, le=0.4)] = 0.25
    #: standard deviation of the fine corrective motion, part of the SDLP [m]
    correction_sd_m: Annotated[float, Field(ge=0.0, le=0.1)] = 0.03
    #: correlation time (autocorrelation 1/e) of the slow lateral drift [s]
    drift_time_s: Annotated[float, Field(ge=2.0, le=20.0)] = 6.0
    #: correlation time of the fine corrective motion [s]
    correction_time_s: Annotated[float, Field(ge=0.5, le=3.0)] = 1.5
    #: curve cutting: inward offset per lateral acceleration of the lane centre, low end of the
    #: per-driver draw [m per m/s^2] (0.2-0.5 m inward at ~2 m/s^2 in curves below 300 m radius)
    curve_cut_min_s2: Annotated[float, Field(ge=0.0, le=0.3)] = 0.10
    #: curve-cutting gain, high end of the per-driver draw [m per m/s^2]
    curve_cut_max_s2: Annotated[float, Field(ge=0.0, le=0.3)] = 0.20
    #: preview of the curve cutting: the driver cuts to the curvature this far ahead, smoothed over
    #: the same time [s]
    preview_s: Annotated[float, Field(ge=0.3, le=3.0)] = 1.0
    #: shift to the right while an oncoming vehicle passes, low end of the per-driver draw [m]
    oncoming_shift_min_m: Annotated[float, Field(ge=0.0, le=0.5)] = 0.10
    #: oncoming shift, high end of the per-driver draw [m]
    oncoming_shift_max_m: Annotated[float, Field(ge=0.0, le=0.5)] = 0.30
    #: duration of that shift: sigma of its Gaussian time course about the meeting instant [s]
    #: (onset ~2 s before the meeting, back ~2 s after)
    meeting_time_s: Annotated[float, Field(ge=0.3, le=3.0)] = 1.0

    @model_validator(mode="after")
    def _check(self) -> DriverConfig:
        _check_ordered(self, ("sdlp_min_m", "sdlp_max_m"), ("curve_cut_min_s2", "curve_cut_max_s2"),
                       ("oncoming_shift_min_m", "oncoming_shift_max_m"))
        if self.correction_sd_m > self.sdlp_min_m:
            raise ValueError(f"correction_sd_m = {self.correction_sd_m} must be <= sdlp_min_m = {self.sdlp_min_m} "
                             "(the fine motion is part of the SDLP)")
        return self


class BodyConfig(_Section):
    """Motion of the car body (sprung mass) on its suspension (roadpred/world/body.py).

    Each ``*_min`` / ``*_max`` pair is the range one value is drawn from per sequence (uniform; the
    roughness level log-uniform); the validated bounds are the cited ranges (docs/realism.md).
    """

    #: pitch and roll from acceleration, braking, cornering and road roughness; off: the body
    #: follows the road plane exactly
    enabled: bool = True
    #: body bounce (heave) natural frequency, lowest draw [Hz]; passenger cars 1-1.5 Hz (Gillespie
    #: 1992 ch. 5), 1.75 Hz measured on cars over a bumpy road (TRL SR12)
    bounce_freq_min_hz: Annotated[float, Field(ge=1.0, le=1.75)] = 1.0
    #: body bounce natural frequency, highest draw [Hz]
    bounce_freq_max_hz: Annotated[float, Field(ge=1.0, le=1.75)] = 1.5
    #: body pitch natural frequency, lowest draw [Hz]; close to the bounce frequency (Gillespie 1992 ch. 5)
    pitch_freq_min_hz: Annotated[float, Field(ge=1.0, le=1.75)] = 1.0
    #: body pitch natural frequency, highest draw [Hz]
    pitch_freq_max_hz: Annotated[float, Field(ge=1.0, le=1.75)] = 1.5
    #: body roll natural frequency, lowest draw [Hz]; 1.3-2.0 Hz from the roll gradients below with a
    #: sprung-mass roll inertia of a mid-size car (derived, see docs/realism.md)
    roll_freq_min_hz: Annotated[float, Field(ge=1.0, le=2.5)] = 1.3
    #: body roll natural frequency, highest draw [Hz]
    roll_freq_max_hz: Annotated[float, Field(ge=1.0, le=2.5)] = 2.0
    #: damping ratio of each body mode, lowest draw; passenger cars 0.2-0.4 (Gillespie 1992 ch. 5),
    #: 0.2-0.6 (NVIDIA DriveWorks suspension model)
    damping_ratio_min: Annotated[float, Field(ge=0.2, le=0.6)] = 0.2
    #: damping ratio of each body mode, highest draw
    damping_ratio_max: Annotated[float, Field(ge=0.2, le=0.6)] = 0.4
    #: steady-state body pitch per g of longitudinal specific force, lowest draw [deg/g] (braking
    #: nose down, accelerating and uphill nose up); load transfer over 1-1.5 Hz suspensions with
    #: 0-50 % anti-dive (derived, see docs/realism.md)
    pitch_gradient_min_deg_per_g: Annotated[float, Field(ge=0.5, le=4.0)] = 1.0
    #: steady-state body pitch per g, highest draw [deg/g]
    pitch_gradient_max_deg_per_g: Annotated[float, Field(ge=0.5, le=4.0)] = 2.5
    #: steady-state body roll per g of lateral acceleration (outwards), lowest draw [deg/g];
    #: passenger cars 3-7 deg/g (Gillespie 1992 ch. 8)
    roll_gradient_min_deg_per_g: Annotated[float, Field(ge=3.0, le=7.0)] = 3.0
    #: steady-state body roll per g, highest draw [deg/g]
    roll_gradient_max_deg_per_g: Annotated[float, Field(ge=3.0, le=7.0)] = 7.0
    #: road roughness: ISO 8608 displacement PSD level Gd(n0) at n0 = 0.1 cycles/m (waviness 2),
    #: lowest draw [m^3]; 16e-6 is the class A mean, classes A-C span up to 512e-6
    roughness_gd_n0_min_m3: Annotated[float, Field(ge=1e-6, le=512e-6)] = 16e-6
    #: ISO 8608 roughness level, highest draw [m^3]; 64e-6 is the class B mean
    roughness_gd_n0_max_m3: Annotated[float, Field(ge=1e-6, le=512e-6)] = 64e-6

    @model_validator(mode="after")
    def _check(self) -> BodyConfig:
        _check_ordered(self, ("bounce_freq_min_hz", "bounce_freq_max_hz"), ("pitch_freq_min_hz", "pitch_freq_max_hz"),
                       ("roll_freq_min_hz", "roll_freq_max_hz"), ("damping_ratio_min", "damping_ratio_max"),
                       ("pitch_gradient_min_deg_per_g", "pitch_gradient_max_deg_per_g"),
                       ("roll_gradient_min_deg_per_g", "roll_gradient_max_deg_per_g"),
                       ("roughness_gd_n0_min_m3", "roughness_gd_n0_max_m3"))
        return self


class CalibrationConfig(_Section):
    """The camera's extrinsic calibration error left by a production calibration (unknown to the
    estimators: calib.json holds the nominal values; roadpred/sensors/calibration.py).

    Each error is drawn once per sequence from a zero-mean normal distribution with the sigma below
    (docs/realism.md gives the measurements): the actual camera is the nominal one plus the error.
    """

    #: a per-sequence error of pitch, yaw, roll, height and mount position; off: the nominal
    #: calibration is exact
    enabled: bool = True
    #: sigma of the pitch error (> 0 looks down) left by an end-of-line or online calibration [deg]
    pitch_sigma_deg: Annotated[float, Field(ge=0.0, le=0.6)] = 0.2
    #: sigma of the yaw error (> 0 looks left) [deg]
    yaw_sigma_deg: Annotated[float, Field(ge=0.0, le=0.6)] = 0.2
    #: sigma of the roll error about the optical axis (> 0 right side down) [deg]
    roll_sigma_deg: Annotated[float, Field(ge=0.0, le=1.0)] = 0.3
    #: sigma of the camera-height error (load, tyres, ride height against the calibrated value) [m]
    height_sigma_m: Annotated[float, Field(ge=0.0, le=0.05)] = 0.015
    #: sigma of the lateral and of the longitudinal mount-position error (CAD position) [m]
    position_sigma_m: Annotated[float, Field(ge=0.0, le=0.02)] = 0.005


class TimingConfig(_Section):
    """Sensor latency and jitter against the bus timestamps the estimators get
    (roadpred/sensors/timing.py).

    Each sensor's message is stamped ``latency + jitter`` after its true sample time: the latency
    is drawn once per sequence, uniform within ``[..._latency_min_s, ..._latency_max_s]``, the jitter
    per message from a normal distribution (``..._jitter_s``); stamps never go back. The camera's
    true time is the exposure mid-point.
    """

    #: per-sensor latency and jitter; off: every sensor is stamped at its true sample time
    enabled: bool = True
    #: camera frame stamp after the exposure mid-point (half the exposure + readout + transfer), low end [s]
    camera_latency_min_s: Annotated[float, Field(ge=0.0, le=0.1)] = 0.010
    #: camera latency, high end [s]
    camera_latency_max_s: Annotated[float, Field(ge=0.0, le=0.1)] = 0.035
    #: camera stamp jitter per frame (1 sigma) [s]
    camera_jitter_s: Annotated[float, Field(ge=0.0, le=0.01)] = 0.001
    #: wheel-speed / yaw-rate message stamp after the measurement (ECU filter + CAN), low end [s]
    odometry_latency_min_s: Annotated[float, Field(ge=0.0, le=0.1)] = 0.010
    #: odometry latency, high end [s]
    odometry_latency_max_s: Annotated[float, Field(ge=0.0, le=0.1)] = 0.040
    #: odometry stamp jitter per message (1 sigma) [s]
    odometry_jitter_s: Annotated[float, Field(ge=0.0, le=0.01)] = 0.001
    #: radar scan stamp after the scan's measurement (signal processing + bus), low end [s]
    radar_latency_min_s: Annotated[float, Field(ge=0.0, le=0.2)] = 0.020
    #: radar latency, high end [s]
    radar_latency_max_s: Annotated[float, Field(ge=0.0, le=0.2)] = 0.060
    #: radar stamp jitter per scan (1 sigma) [s]
    radar_jitter_s: Annotated[float, Field(ge=0.0, le=0.02)] = 0.002
    #: GPS fix arrival after its time of validity (solution + serial output), low end [s]
    gnss_latency_min_s: Annotated[float, Field(ge=0.0, le=0.5)] = 0.050
    #: GPS latency, high end [s]
    gnss_latency_max_s: Annotated[float, Field(ge=0.0, le=0.5)] = 0.200
    #: GPS stamp jitter per fix (1 sigma) [s]
    gnss_jitter_s: Annotated[float, Field(ge=0.0, le=0.05)] = 0.005

    @model_validator(mode="after")
    def _check(self) -> TimingConfig:
        _check_ordered(self, *((f"{s}_latency_min_s", f"{s}_latency_max_s") for s in ("camera", "odometry", "radar", "gnss")))
        return self


class JunctionPlaceConfig(_Section):
    """One explicitly placed junction (``junctions.placed``; tests and hand-made scenes)."""

    #: side_road (a public road, in the map) or driveway (a field or farm access, not in the map)
    kind: Literal["side_road", "driveway"] = "side_road"
    #: station on the main road's centreline where the junction's axis meets it [m]
    s_m: Annotated[float, Field(ge=0.0, le=20000.0)]
    #: which side of the driving direction it leaves to
    side: Literal["left", "right"] = "right"
    #: angle of its axis to the main road's direction [deg]; 90 = at right angles, < 90 leaning forward
    angle_deg: Annotated[float, Field(ge=45.0, le=135.0)] = 90.0
    #: paved width [m]
    width_m: Annotated[float, Field(ge=2.5, le=8.0)] = 5.5
    #: built-out length beyond the main road's border [m]
    length_m: Annotated[float, Field(ge=5.0, le=300.0)] = 50.0
    #: radius of the rounded corners where it meets the main road's border [m]
    corner_radius_m: Annotated[float, Field(ge=0.0, le=30.0)] = 10.0


class JunctionsConfig(_Section):
    """Junctions, side roads and driveways along the road, in the world and in the map database.

    Placement: a renewal process along the road (gaps ``min_spacing_m`` plus an exponential), so
    that the realised rate per km is the configured one; each junction is a side road or a driveway
    in proportion to the two rates, its side, angle, width and length drawn uniformly in the ranges.
    """

    #: side roads and driveways; off: a road without junctions
    enabled: bool = True
    #: public side roads per km of road (junctions with their own carriageway, in the map). Brief's
    #: range for German rural two-lane roads 0.5-2 /km; no measured figure found (docs/realism.md)
    side_roads_per_km: Annotated[float, Field(ge=0.0, le=3.0)] = 1.0
    #: driveways and field accesses per km. Fitzpatrick, Park & Schneider 2008 (TRR 2083, 2354 mi
    #: of Texas rural two-lane highways): base condition 3 /mi (1.9 /km); HSM 2010 ch. 10 base
    #: condition 5 /mi (3.1 /km); NYSDOT: above 24 /mi (15 /km) a road counts as suburban
    driveways_per_km: Annotated[float, Field(ge=0.0, le=15.0)] = 2.5
    #: narrowest side-road carriageway [m] (RASt 06: 4.75-5.0 m for a car meeting a truck slowly)
    side_road_width_min_m: Annotated[float, Field(ge=4.0, le=7.5)] = 5.0
    #: widest side-road carriageway [m] (RAL 2012 RQ 9, EKL 4: 6.0 m paved; 6.5 m with edge strips)
    side_road_width_max_m: Annotated[float, Field(ge=4.0, le=7.5)] = 6.5
    #: narrowest driveway [m] (RLW 2016 single-lane farm roads: 3.0 m)
    driveway_width_min_m: Annotated[float, Field(ge=2.5, le=6.0)] = 3.0
    #: widest driveway [m] (RLW 2016: 3.5 m single lane, widened to ~5 m at the mouth)
    driveway_width_max_m: Annotated[float, Field(ge=2.5, le=6.0)] = 5.0
    #: smallest angle of a junction's axis to the main road [deg] (RAL 2012: 80-100 deg preferred,
    #: 70-110 deg allowed; < 90 leans in the driving direction)
    angle_min_deg: Annotated[float, Field(ge=70.0, le=90.0)] = 80.0
    #: largest angle of a junction's axis to the main road [deg]
    angle_max_deg: Annotated[float, Field(ge=90.0, le=110.0)] = 100.0
    #: shortest built-out length drawn beyond the border [m] (what the camera sees of it)
    length_min_m: Annotated[float, Field(ge=5.0, le=300.0)] = 30.0
    #: longest built-out length drawn beyond the border [m]
    length_max_m: Annotated[float, Field(ge=5.0, le=300.0)] = 80.0
    #: corner radius of a side road's mouth [m] (RAL-K-1 / RAL 2012 three-centred corner curve,
    #: main radius 8-12 m for a truck turning)
    side_road_corner_radius_m: Annotated[float, Field(ge=0.0, le=30.0)] = 10.0
    #: corner radius of a driveway's mouth [m] (RLW: ~4-6 m rounding of a field access)
    driveway_corner_radius_m: Annotated[float, Field(ge=0.0, le=15.0)] = 5.0
    #: least distance between two junctions along the road [m]
    min_spacing_m: Annotated[float, Field(ge=10.0, le=2000.0)] = 40.0
    #: explicit junctions; when given, the sampler is off and exactly these are built
    placed: Annotated[tuple[JunctionPlaceConfig, ...], Field(strict=False)] | None = None

    @model_validator(mode="after")
    def _check(self) -> JunctionsConfig:
        _check_ordered(self, ("side_road_width_min_m", "side_road_width_max_m"),
                       ("driveway_width_min_m", "driveway_width_max_m"), ("length_min_m", "length_max_m"))
        per_m = (self.side_roads_per_km + self.driveways_per_km) / 1000.0
        if per_m * self.min_spacing_m >= 1.0:
            raise ValueError(
                f"side_roads_per_km + driveways_per_km = {per_m * 1000:g} /km cannot keep min_spacing_m = "
                f"{self.min_spacing_m:g} m; allowed: rates below {1000.0 / self.min_spacing_m:g} /km in all"
            )
        return self


class SceneMeta(_Section):
    #: scene name (letters, digits, _ . -, not starting with . or -); names outputs
    name: Annotated[str, Field(min_length=1, max_length=80, pattern=rf"^{PATH_NAME_PATTERN}$")]
    #: world seed: every random draw of the scene derives from it (roadpred/rng.py)
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)]
    #: free text
    description: str = ""


class SceneConfig(_Section):
    """One scene: every parameter of one simulated sequence."""

    scene: SceneMeta
    road: RoadConfig = RoadConfig()
    markings: MarkingsConfig = MarkingsConfig()
    roadside: RoadsideConfig = RoadsideConfig()
    surface: SurfaceConfig = SurfaceConfig()
    traffic: TrafficConfig = TrafficConfig()
    ego: EgoConfig = EgoConfig()
    camera: CameraConfig = CameraConfig()
    weather: WeatherConfig = WeatherConfig()
    gnss: GnssConfig = GnssConfig()
    odometry: OdometryConfig = OdometryConfig()
    radar: RadarConfig = RadarConfig()
    map: MapConfig = MapConfig()
    driver: DriverConfig = DriverConfig()
    body: BodyConfig = BodyConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    timing: TimingConfig = TimingConfig()
    junctions: JunctionsConfig = JunctionsConfig()

    @property
    def name(self) -> str:
        return self.scene.name

    @model_validator(mode="after")
    def _check_drive_ticks(self) -> SceneConfig:
        ticks = self.road.length_m / (self.ego.speed_kmh / 3.6) / self.ego.tick_s
        if ticks > MAX_DRIVE_TICKS:
            raise ValueError(
                f"road.length_m = {self.road.length_m:g} at ego.speed_kmh = {self.ego.speed_kmh:g} with ego.tick_s = "
                f"{self.ego.tick_s:g} is a drive of ~{ticks:,.0f} ticks; allowed: at most {MAX_DRIVE_TICKS:,} "
                "(raise ego.tick_s or ego.speed_kmh, or shorten the road)"
            )
        return self

    @property
    def seed(self) -> int:
        return self.scene.seed

    def with_seed(self, seed: int) -> SceneConfig:
        """The same scene under another seed (validated)."""
        data = self.model_dump()
        data["scene"]["seed"] = seed
        return scene_from_dict(data, source="--seed")

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON-safe except ``inf`` radii), as written into manifests."""
        return self.model_dump(mode="python", exclude_none=True)


#: the scene file's tables, in the order of docs/scenes.md (:mod:`roadpred.config_doc`)
SCENE_SECTIONS = (("scene", SceneMeta), ("road", RoadConfig), ("road.pieces", PieceConfig), ("markings", MarkingsConfig),
                  ("roadside", RoadsideConfig), ("surface", SurfaceConfig), ("traffic", TrafficConfig),
                  ("ego", EgoConfig), ("camera", CameraConfig), ("weather", WeatherConfig), ("gnss", GnssConfig),
                  ("odometry", OdometryConfig), ("radar", RadarConfig), ("map", MapConfig), ("driver", DriverConfig),
                  ("body", BodyConfig), ("calibration", CalibrationConfig), ("timing", TimingConfig),
                  ("junctions", JunctionsConfig), ("junctions.placed", JunctionPlaceConfig))


# --------------------------------------------------------------------------------------------- loading
def scene_from_dict(data: dict[str, Any], source: str = "<scene>") -> SceneConfig:
    """Validate plain data as a scene; errors name ``source``."""
    return validate(SceneConfig, data, source)


def read_toml(path: Path, kind: str = "file") -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or malformed file is a one-line :class:`ConfigError`."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {kind}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text {kind} (byte {exc.start} is not UTF-8); expected a TOML file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def load_scene(path: str | Path) -> SceneConfig:
    """Load and validate a scene file."""
    path = Path(path)
    data = read_toml(path)
    if "mix" in data:
        raise ConfigError(f"{path}: this is a training-mix file ([mix]); a scene file is needed here")
    return scene_from_dict(data, source=str(path))


# ------------------------------------------------------------------------------------------------ mixes
class VariantConfig(_Section):
    name: PathName
    #: scene file this variant starts from, relative to the mix file
    base: Annotated[str, Field(min_length=1)]
    #: relative share of the variant's sequences (finite, > 0)
    weight: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    #: tables merged over the base scene (same keys as a scene file, except [scene])
    override: dict[str, dict[str, Any]] = Field(default_factory=dict)


class MixMeta(_Section):
    name: PathName
    description: str = ""
    seed_min: Annotated[int, Field(ge=0)]
    seed_max: Annotated[int, Field(ge=0)]

    @model_validator(mode="after")
    def _check(self) -> MixMeta:
        if self.seed_max < self.seed_min:
            raise ValueError(f"seed_max = {self.seed_max} must be >= seed_min = {self.seed_min}")
        return self


class _MixFile(_Section):
    mix: MixMeta
    variant: Annotated[tuple[VariantConfig, ...], Field(min_length=1, strict=False)]


class MixConfig(BaseModel):
    """A training mix: resolved variants (validated scenes), weights and a seed range."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    name: str
    seed_min: int
    seed_max: int
    variants: tuple[tuple[str, float, SceneConfig], ...]

    @property
    def probabilities(self) -> np.ndarray:
        w = np.array([v[1] for v in self.variants], dtype=float)
        return w / w.sum()

    def draw(self, n: int, rng: np.random.Generator) -> list[tuple[str, SceneConfig]]:
        """Draw ``n`` (variant name, scene with a fresh seed from the range) pairs.

        Seeds are distinct while ``n`` does not exceed the size of the range.
        """
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        idx = rng.choice(len(self.variants), size=n, p=self.probabilities)
        span = self.seed_max - self.seed_min + 1
        offsets = rng.choice(span, size=n, replace=n > span) if n else np.zeros(0, dtype=np.int64)
        out = []
        for i, off in zip(idx, offsets, strict=True):
            name, _, scene = self.variants[int(i)]
            out.append((name, scene.with_seed(self.seed_min + int(off))))
        return out


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def load_mix(path: str | Path) -> MixConfig:
    """Load a training-mix file; every variant is validated as a full scene."""
    path = Path(path)
    data = read_toml(path)
    mix = validate(_MixFile, data, str(path))
    variants = []
    for v in mix.variant:
        base_path = (path.parent / v.base).resolve()
        base_data = read_toml(base_path)
        if "scene" in v.override:
            raise ConfigError(f"{path}: variant '{v.name}': override.scene is not allowed (seeds come from the mix)")
        merged = _deep_merge(base_data, v.override)
        merged.setdefault("scene", {})
        merged["scene"] = dict(merged["scene"], name=f"{mix.mix.name}.{v.name}")
        scene = scene_from_dict(merged, source=f"{path} (variant '{v.name}', base {v.base})")
        base_seed = int(base_data.get("scene", {}).get("seed", -1))
        if mix.mix.seed_min <= base_seed <= mix.mix.seed_max:
            raise ConfigError(
                f"{path}: seed range [{mix.mix.seed_min}, {mix.mix.seed_max}] contains the seed {base_seed} of "
                f"{v.base}; training seeds must be disjoint from evaluation seeds"
            )
        variants.append((v.name, v.weight, scene))
    return MixConfig(name=mix.mix.name, seed_min=mix.mix.seed_min, seed_max=mix.mix.seed_max,
                     variants=tuple(variants))
