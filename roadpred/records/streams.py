"""Sensor records: what the estimation pipeline reads, exactly as it would read a real car's recording.

Plain frozen dataclasses of numpy arrays. This module imports nothing from ``roadpred.world`` or
``roadpred.scene`` so that estimators may use it (the import-linter contract checks indirect imports
too). The simulation models in ``roadpred.sensors`` produce these records; nothing here holds truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WHEELS = ("FL", "FR", "RL", "RR")


@dataclass(frozen=True, eq=False)
class OdometryTrace:
    """Bus readings of wheel speeds and yaw rate.

    Attributes
    ----------
    t_s : (N,) float [s]
    wheel_speeds_mps : (N, 4) float [m/s], order :data:`WHEELS`
    yaw_rate_rps : (N,) float [rad/s], counter-clockwise positive
    track_width_m, wheelbase_m : float   vehicle geometry an estimator may know
    """

    t_s: np.ndarray
    wheel_speeds_mps: np.ndarray
    yaw_rate_rps: np.ndarray
    track_width_m: float
    wheelbase_m: float

    def window(self, t0_s: float, t1_s: float) -> OdometryTrace:
        """Readings with ``t0_s < t <= t1_s``."""
        sel = (self.t_s > t0_s + 1e-9) & (self.t_s <= t1_s + 1e-9)
        return OdometryTrace(self.t_s[sel], self.wheel_speeds_mps[sel], self.yaw_rate_rps[sel], self.track_width_m,
                             self.wheelbase_m)


@dataclass(frozen=True, eq=False)
class GnssTrace:
    """GPS fixes in UTM (zone :data:`roadpred.geo.UTM_ZONE`).

    Attributes
    ----------
    t_s : (N,) float [s]
    easting_m, northing_m : (N,) float [m]   NaN where ``valid`` is False (outage)
    valid : (N,) bool
    sigma_m : float   the receiver's stated 1-sigma horizontal accuracy
    """

    t_s: np.ndarray
    easting_m: np.ndarray
    northing_m: np.ndarray
    valid: np.ndarray
    sigma_m: float


@dataclass(frozen=True, eq=False)
class RadarScan:
    """One radar scan: detections in the radar frame (x forward, y left, at the mount point).

    Attributes
    ----------
    t_s : float [s]
    range_m, azimuth_rad, radial_velocity_mps, amplitude_db : (K,) float
        Azimuth counter-clockwise from the radar's boresight; radial velocity relative to the (moving)
        radar, positive moving away; amplitude is the measured SNR.
    """

    t_s: float
    range_m: np.ndarray
    azimuth_rad: np.ndarray
    radial_velocity_mps: np.ndarray
    amplitude_db: np.ndarray

    def __len__(self) -> int:
        return len(self.range_m)

    def xy(self) -> np.ndarray:
        """Detections as (K, 2) points [m] in the radar frame."""
        return np.stack([self.range_m * np.cos(self.azimuth_rad), self.range_m * np.sin(self.azimuth_rad)], axis=1)


@dataclass(frozen=True)
class RadarMount:
    """Where the radar sits on the ego (ego frame, metres) and what it covers."""

    x_m: float
    y_m: float
    z_m: float
    max_range_m: float
    half_fov_rad: float


@dataclass(frozen=True, eq=False)
class SideRoadStub:
    """A side road in the map database: its junction node on the main road and its first shape points.

    Attributes
    ----------
    node_index : int
        Index of the main road's shape point that is the junction node (the node splits the main road's
        edge, as in GDF level 0: both edges share it).
    easting_m, northing_m : (K,) float [m]
        The side road's shape points in UTM from the node outwards, K >= 2; the first is the node.
    width_m : float
        Paved width of the side road (map precision: 0.25 m).
    """

    node_index: int
    easting_m: np.ndarray
    northing_m: np.ndarray
    width_m: float

    def to_dict(self) -> dict:
        return {"node_index": int(self.node_index), "width_m": float(self.width_m),
                "shape_points": [[round(float(e), 3), round(float(n), 3)]
                                 for e, n in zip(self.easting_m, self.northing_m, strict=True)]}

    @classmethod
    def from_dict(cls, data: dict) -> SideRoadStub:
        pts = np.asarray(data["shape_points"], dtype=float).reshape(-1, 2)
        return cls(node_index=int(data["node_index"]), easting_m=pts[:, 0], northing_m=pts[:, 1],
                   width_m=float(data["width_m"]))


@dataclass(frozen=True, eq=False)
class MapDatabase:
    """A commercial-style map: sparse road-centreline shape points in UTM, with meta-information.

    Attributes
    ----------
    easting_m, northing_m : (P,) float [m]   shape points in driving order
    lane_count : int                       lanes across both directions
    lane_width_m : float                   nominal lane width (map precision: 0.25 m)
    road_class : str
    utm_zone : str
    side_roads : tuple of SideRoadStub     side roads meeting the road, in driving order (driveways and
                                           field accesses are not in a commercial map)

    ``map.json`` without ``side_roads`` (written before junctions existed) reads as a map without side
    roads; a ``side_roads`` entry whose node is not one of the shape points is refused.
    """

    easting_m: np.ndarray
    northing_m: np.ndarray
    lane_count: int
    lane_width_m: float
    road_class: str
    utm_zone: str
    side_roads: tuple[SideRoadStub, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.easting_m)
        for k, stub in enumerate(self.side_roads):
            if not 0 <= stub.node_index < n:
                raise ValueError(f"map side road {k}: node_index {stub.node_index} is not a shape point (0..{n - 1})")
            if len(stub.easting_m) < 2 or len(stub.easting_m) != len(stub.northing_m):
                raise ValueError(f"map side road {k}: needs >= 2 shape points, got {len(stub.easting_m)}")
            node = (self.easting_m[stub.node_index], self.northing_m[stub.node_index])
            if np.hypot(stub.easting_m[0] - node[0], stub.northing_m[0] - node[1]) > 0.01:
                raise ValueError(f"map side road {k}: its first shape point is not its node (shape point "
                                 f"{stub.node_index})")

    def to_dict(self) -> dict:
        return {
            "utm_zone": self.utm_zone,
            "road_class": self.road_class,
            "lane_count": self.lane_count,
            "lane_width_m": self.lane_width_m,
            "shape_points": [[round(float(e), 3), round(float(n), 3)]
                             for e, n in zip(self.easting_m, self.northing_m, strict=True)],
            "side_roads": [s.to_dict() for s in self.side_roads],
        }

    @classmethod
    def from_dict(cls, data: dict) -> MapDatabase:
        pts = np.asarray(data["shape_points"], dtype=float).reshape(-1, 2)
        stubs = tuple(SideRoadStub.from_dict(s) for s in data.get("side_roads", ()))
        return cls(easting_m=pts[:, 0], northing_m=pts[:, 1], lane_count=int(data["lane_count"]),
                   lane_width_m=float(data["lane_width_m"]), road_class=str(data["road_class"]),
                   utm_zone=str(data["utm_zone"]), side_roads=stubs)


@dataclass(frozen=True)
class RoadMeta:
    """Meta-information of a road from the map database.

    Attributes
    ----------
    lane_count : int
        Total number of lanes across both directions (>= 1), symmetric about the centreline.
    lane_width_m : float
        Width of one lane [m], > 0.
    """

    lane_count: int = 2
    lane_width_m: float = 3.5

    def __post_init__(self) -> None:
        if isinstance(self.lane_count, bool) or not isinstance(self.lane_count, int | np.integer):
            raise ValueError(f"RoadMeta.lane_count must be an integer >= 1, got {self.lane_count!r}")
        if self.lane_count < 1:
            raise ValueError(f"RoadMeta.lane_count must be an integer >= 1, got {self.lane_count!r}")
        if not np.isfinite(self.lane_width_m) or self.lane_width_m <= 0.0:
            raise ValueError(f"RoadMeta.lane_width_m must be finite and > 0, got {self.lane_width_m!r}")

    @property
    def left_border_offset_m(self) -> float:
        """Offset of the left road border, ``+lane_count * lane_width_m / 2`` [m]."""
        return 0.5 * self.lane_count * self.lane_width_m

    @property
    def right_border_offset_m(self) -> float:
        """Offset of the right road border, ``-lane_count * lane_width_m / 2`` [m]."""
        return -0.5 * self.lane_count * self.lane_width_m

    def lane_centre_offset_m(self, lane_from_right: int = 0) -> float:
        """Offset [m] of the centre of lane ``lane_from_right`` (0 = rightmost lane).

        ``-lane_count * w / 2 + (lane_from_right + 1/2) * w``: ``-w/2`` for the ego lane of a two-lane
        road, ``0`` for a single-lane road.
        """
        if not 0 <= lane_from_right < self.lane_count:
            raise ValueError(
                f"lane_from_right must be in [0, {self.lane_count - 1}], got {lane_from_right!r}"
            )
        return self.right_border_offset_m + (lane_from_right + 0.5) * self.lane_width_m
