"""A commercial-style map database made from the true road.

Shape points of the road centreline are placed the way map makers do: sparse on straights, denser in
curves, with the spacing that keeps the chord (sagitta) error within a tolerance, ``sqrt(8 tol R)``
for the tightest radius of the segment, clipped to ``[min_spacing_m, max_spacing_m]`` and shortened
by up to 30 % at random. Each point is then displaced by
white noise (``noise_m`` per axis) plus a slowly varying systematic offset (a Gauss-Markov process
along the road with correlation length 300 m and std ``offset_sigma_m`` per axis) - the digitizing
error of the provider. Meta-information: lane count, lane width (rounded to the map's 0.25 m), road
class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    """Stations [m] of the shape points along the centreline, first and last included.

    Each step is the longest that keeps the chord error of the segment within the tolerance, judged
    by the largest curvature *over the whole segment* (``sqrt(8 tol / kappa_max)``), clipped to
    ``[min_spacing_m, max_spacing_m]`` and shortened by a random factor in [0.7, 1] (irregular spacing).
    """
    c = road.centreline
    kappa = np.abs(c.curvature_1pm)
    stations = [0.0]
    while True:
        s = stations[-1]
        step = cfg.max_spacing_m
        for _ in range(4):  # shrink until the segment's own curvature allows the step
            sel = (c.s >= s) & (c.s <= s + step)
            kmax = float(kappa[sel].max()) if sel.any() else 0.0
            allowed = np.sqrt(8.0 * cfg.chord_tolerance_m / kmax) if kmax > 0 else cfg.max_spacing_m
            new_step = float(np.clip(allowed, cfg.min_spacing_m, cfg.max_spacing_m))
            if new_step >= step:
                break
            step = new_step
        nxt = s + step * float(rng.uniform(0.7, 1.0))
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
