"""A commercial-style map database made from the true road.

Shape points of the road centreline are placed the way map makers do: sparse on straights, denser in
curves, with the spacing that keeps the chord (sagitta) error within a tolerance, ``sqrt(8 tol R)``,
clipped to ``[min_spacing_m, max_spacing_m]`` and jittered by +-30 %. Each point is then displaced by
white noise (``noise_m`` per axis) plus a slowly varying systematic offset (a Gauss-Markov process
along the road with correlation length 300 m and std ``offset_sigma_m`` per axis) - the digitizing
error of the provider. Meta-information: lane count, lane width (rounded to the map's 0.25 m), road
class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d

from roadpred.geo import UTM_ZONE, local_to_utm
from roadpred.scene import MapConfig
from roadpred.sensors.records import MapDatabase
from roadpred.world.road import Road

OFFSET_CORRELATION_M = 300.0


@dataclass(frozen=True, eq=False)
class MapErrors:
    """Truth of the drawn map errors (tests only): station of each point, offset and noise (P, 2) [m]."""

    s_m: np.ndarray
    offset_m: np.ndarray
    noise_m: np.ndarray


def shape_point_stations(road: Road, cfg: MapConfig, rng: np.random.Generator) -> np.ndarray:
    """Stations [m] of the shape points along the centreline, first and last included."""
    c = road.centreline
    step = float(np.median(np.diff(c.s)))
    kappa = maximum_filter1d(np.abs(c.curvature_1pm), size=max(1, int(20.0 / step)) | 1, mode="nearest")
    spacing = np.clip(np.sqrt(8.0 * cfg.chord_tolerance_m / np.maximum(kappa, 1e-9)), cfg.min_spacing_m,
                      cfg.max_spacing_m)
    stations = [0.0]
    while True:
        s = stations[-1]
        nxt = s + float(np.interp(s, c.s, spacing)) * float(rng.uniform(0.7, 1.3))
        if nxt >= c.length_m - 0.5 * cfg.min_spacing_m:
            break
        stations.append(nxt)
    stations.append(c.length_m)
    return np.array(stations)


def build_map_database(road: Road, cfg: MapConfig, rng: np.random.Generator) -> tuple[MapDatabase, MapErrors]:
    s = shape_point_stations(road, cfg, rng)
    xy = road.centreline.position(s)
    # systematic offset: Gauss-Markov along the road, sampled at the irregular stations
    offset = np.zeros((len(s), 2))
    if cfg.offset_sigma_m > 0:
        offset[0] = cfg.offset_sigma_m * rng.normal(size=2)
        for k in range(1, len(s)):
            phi = np.exp(-(s[k] - s[k - 1]) / OFFSET_CORRELATION_M)
            offset[k] = phi * offset[k - 1] + cfg.offset_sigma_m * np.sqrt(1 - phi * phi) * rng.normal(size=2)
    noise = rng.normal(0.0, cfg.noise_m, size=(len(s), 2))
    pts = xy + offset + noise
    e, n = local_to_utm(pts[:, 0], pts[:, 1], cfg.utm_origin_easting_m, cfg.utm_origin_northing_m)
    db = MapDatabase(easting_m=e, northing_m=n, lane_count=2, lane_width_m=round(road.lane_width_m * 4) / 4,
                     road_class="rural_two_lane", utm_zone=UTM_ZONE)
    return db, MapErrors(s_m=s, offset_m=offset, noise_m=noise)
