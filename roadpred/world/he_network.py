"""highway-env's road network for one generated road: two polyline lanes with O(1) projection.

The generated road becomes a highway-env ``RoadNetwork`` of two lanes, one per direction (ego
direction ``fwd``; ``onc`` reversed), each a polyline lane through the exact lane centre every metre.
highway-env's frame has y pointing down: world ``(x, y, heading)`` maps to ``(x, -y, -heading)``
(:func:`to_he`). highway-env's polyline lane projects a point by a Python loop over all its samples;
:class:`FastPolyLane` finds the nearest sample through a grid of cells (KD-tree fallback) and then
projects on its segment, in O(1) per lookup whatever the lane's length; :class:`IndexedRoad` answers
highway-env's neighbour queries from vehicles sorted along each lane. Used by the traffic simulation
(:mod:`roadpred.world.traffic`).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import LineType, PolyLaneFixedWidth
from highway_env.road.road import Road as HeRoad
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.objects import Landmark
from scipy.spatial import cKDTree

from roadpred.world.ego import speed_profile
from roadpred.world.road import Road

#: the curve-limited speed of the lanes: ``v^2 |kappa| <= CURVE_LAT_ACCEL_MPS2`` [m/s^2]
CURVE_LAT_ACCEL_MPS2 = 3.0


#: cell size of the lane's sample grid [m]: a point whose nearest sample is closer than this is
#: projected from the samples of its 3 x 3 cells alone (exact); farther points use the KD-tree
GRID_CELL_M = 4.0


class FastPolyLane(PolyLaneFixedWidth):
    """highway-env polyline lane with O(1) lookups (same results as highway-env's O(N) loops).

    ``local_coordinates``: the nearest sample (among the samples of the 3 x 3 grid cells around the
    point when one of them is closer than a cell, which makes it the nearest of all; else by KD-tree),
    then the segment projection (cached per position). ``heading_at`` / ``position``: the sample index
    by bisection instead of highway-env's ``argwhere`` over all samples (the same index, so
    bit-identical headings), the heading of each sample computed once.
    """

    def __init__(self, lane_points, width: float, speed_limit: float):
        super().__init__(lane_points, width=width, line_types=(LineType.CONTINUOUS, LineType.STRIPED),
                         speed_limit=speed_limit)
        poses = self.curve.poses
        p = np.array([q.position for q in poses], dtype=float)
        t = np.array([q.normal for q in poses], dtype=float)
        n = np.array([q.orthonormal for q in poses], dtype=float)
        self._tree = cKDTree(p)
        self._px, self._py = p[:, 0].tolist(), p[:, 1].tolist()
        self._tx, self._ty = t[:, 0].tolist(), t[:, 1].tolist()
        self._nx, self._ny = n[:, 0].tolist(), n[:, 1].tolist()
        self._s = np.asarray(self.curve.s_samples, dtype=float)[: len(poses)].tolist()
        self._grid = sample_grid(p, GRID_CELL_M)
        self._cache: dict[tuple[float, float], tuple[float, float]] = {}
        self._headings: list = [None] * len(poses)
        samples = np.asarray(self.curve.s_samples).tolist()
        n_samples = len(samples)

        def segment_index(lon: float) -> int:
            """highway-env's ``_get_idx_segment_for_lon``: the last sample <= lon (clamped to 0..n-1)."""
            k = bisect.bisect_right(samples, lon)  # = np.searchsorted(side="right"), NaN at the end too
            return n_samples - 1 if k >= n_samples else max(0, k - 1)

        self.curve._get_idx_segment_for_lon = segment_index  # instance override of the O(N) method

    def heading_at(self, longitudinal: float) -> float:
        idx = self.curve._get_idx_segment_for_lon(longitudinal)
        h = self._headings[idx]
        if h is None:  # highway-env's own expression, evaluated once per sample
            dx, dy = self.curve.poses[idx].normal
            h = self._headings[idx] = np.arctan2(dy, dx)
        return h

    def local_coordinates(self, position: np.ndarray) -> tuple[float, float]:
        key = (float(position[0]), float(position[1]))
        hit = self._cache.get(key)
        if hit is None:
            if len(self._cache) > 4096:  # positions change every tick; old entries are dead
                self._cache.clear()
            hit = self._cache[key] = self._project(key)
        return hit

    def _nearest(self, x: float, y: float) -> int:
        """Index of the sample nearest to (x, y)."""
        g = GRID_CELL_M
        best, i = g * g, -1
        px, py = self._px, self._py
        for j in self._grid.get((math.floor(x / g), math.floor(y / g)), ()):
            dx, dy = x - px[j], y - py[j]
            d = dx * dx + dy * dy
            if d < best:
                best, i = d, j
        # closer than a cell: no sample outside the 3 x 3 cells can be nearer
        return i if i >= 0 else int(self._tree.query((x, y))[1])

    def _project(self, position: tuple[float, float]) -> tuple[float, float]:
        i = self._nearest(*position)
        dx, dy = position[0] - self._px[i], position[1] - self._py[i]
        lon = self._s[i] + dx * self._tx[i] + dy * self._ty[i]
        lat = dx * self._nx[i] + dy * self._ny[i]
        return float(lon), float(lat)


def sample_grid(points: np.ndarray, cell_m: float) -> dict[tuple[int, int], tuple[int, ...]]:
    """For every grid cell, the samples in it and its 8 neighbours (ascending indices)."""
    cells = np.floor(points / cell_m).astype(np.int64)
    grid: dict[tuple[int, int], list[int]] = {}
    for j, (cx, cy) in enumerate(cells.tolist()):
        for ox in (-1, 0, 1):
            for oy in (-1, 0, 1):
                grid.setdefault((cx + ox, cy + oy), []).append(j)
    return {k: tuple(v) for k, v in grid.items()}


class IndexedRoad(HeRoad):
    """highway-env road whose per-tick searches cost O(N log N) instead of O(N^2); same results.

    * ``neighbour_vehicles`` during :meth:`act` (positions are fixed then): per lane, the vehicles on
      it are sorted once by longitudinal position and every query bisects; ties are broken exactly as
      highway-env's loop does (front: the last in list order, rear: the first).
    * collisions in :meth:`step`: only pairs closer than the largest reach (diagonal + speed * dt)
      can collide (highway-env's own pre-check), found with a KD-tree and handled in highway-env's
      pair order.

    ``stats`` counts the work: ``vehicle_steps`` (vehicles stepped, summed over ticks),
    ``neighbour_entries`` (vehicles projected into a neighbour index) and ``collision_pairs``.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._index: dict | None = None
        self.stats = {"vehicle_steps": 0, "neighbour_entries": 0, "collision_pairs": 0}

    def act(self) -> None:
        self._index = {}
        try:
            super().act()
        finally:
            self._index = None

    def _lane_index_of(self, lane_index) -> tuple[list[float], list[int], list]:
        entry = self._index.get(lane_index)
        if entry is None:
            lane = self.network.get_lane(lane_index)
            rows = []
            for order, v in enumerate(self.vehicles + self.objects):
                if isinstance(v, Landmark):
                    continue
                s_v, lat_v = lane.local_coordinates(v.position)
                if lane.on_lane(v.position, s_v, lat_v, margin=1):
                    rows.append((s_v, order, v))
            rows.sort(key=lambda r: (r[0], r[1]))
            self.stats["neighbour_entries"] += len(rows)
            entry = self._index[lane_index] = ([r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows])
        return entry

    def neighbour_vehicles(self, vehicle, lane_index=None):
        if self._index is None or self.neighbour_vehicles_connected_lanes:
            return super().neighbour_vehicles(vehicle, lane_index)
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        s = self.network.get_lane(lane_index).local_coordinates(vehicle.position)[0]
        svals, _, objs = self._lane_index_of(lane_index)
        j = bisect.bisect_left(svals, s)
        v_front = None
        k = j
        while k < len(svals) and v_front is None:  # smallest s_v >= s; among equal ones the last
            g = svals[k]
            while k < len(svals) and svals[k] == g:
                if objs[k] is not vehicle:
                    v_front = objs[k]
                k += 1
        v_rear = None
        if j > 0:  # largest s_v < s; among equal ones the first
            k = j - 1
            while k > 0 and svals[k - 1] == svals[j - 1]:
                k -= 1
            v_rear = objs[k]
        return v_front, v_rear

    def step(self, dt: float) -> None:
        for vehicle in self.vehicles:
            vehicle.step(dt)
        vs = self.vehicles
        self.stats["vehicle_steps"] += len(vs)
        if len(vs) > 1:
            pos = np.array([v.position for v in vs], dtype=float)
            reach = max(v.diagonal for v in vs) + max(abs(v.speed) for v in vs) * dt
            for i, j in sorted(cKDTree(pos).query_pairs(reach * (1.0 + 1e-6) + 1e-6)):
                vs[i].handle_collisions(vs[j], dt)
                self.stats["collision_pairs"] += 1
        for vehicle in vs:
            for other in self.objects:
                vehicle.handle_collisions(other, dt)


def lane_points(road: Road, curve: str, reverse: bool) -> tuple[list, np.ndarray, np.ndarray, np.ndarray]:
    """Lane polyline every metre: highway-env points (M,), lane arc length (M,) [m], |curvature| (M,)
    [1/m] and the centreline station (M,) [m] of each point (decreasing for a reversed lane)."""
    c = road.centreline
    s = np.arange(0.0, c.length_m + 1e-9, 1.0)
    if s[-1] < c.length_m:
        s = np.append(s, c.length_m)
    pts = road.curve_points(curve, s)
    kap = c.curvature(s)
    if reverse:  # contiguous copies: np.interp copies a strided table on every call (O(M) per lookup)
        pts, kap, s = (np.ascontiguousarray(a[::-1]) for a in (pts, kap, s))
    pts_he = [(float(px), float(-py)) for px, py in pts]
    lane_s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    return pts_he, lane_s, np.abs(kap), s


@dataclass(frozen=True, eq=False)
class LaneInfo:
    lane: FastPolyLane
    index: tuple[str, str, int]
    lane_s: np.ndarray  # (M,) lane arc length [m]
    vmax: np.ndarray  # (M,) curve-limited speed [m/s]
    station: np.ndarray  # (M,) centreline station of each lane sample [m]

    def station_of(self, lon: float) -> float:
        """Centreline station [m] of lane coordinate ``lon`` [m]."""
        return float(np.interp(lon, self.lane_s, self.station))


def build_lanes(road: Road) -> tuple[RoadNetwork, dict[str, LaneInfo]]:
    net = RoadNetwork()
    lanes = {}
    for name, curve, rev in (("fwd", "ego_lane_centre", False), ("onc", "oncoming_lane_centre", True)):
        pts, lane_s, kap, station = lane_points(road, curve, rev)
        lane = FastPolyLane(pts, width=road.lane_width_m, speed_limit=60.0)
        vmax = speed_profile(lane_s, kap, 60.0, CURVE_LAT_ACCEL_MPS2, 2.0, 2.5)
        net.add_lane(f"{name}0", f"{name}1", lane)
        lanes[name] = LaneInfo(lane, (f"{name}0", f"{name}1", 0), lane_s, vmax, station)
    return net, lanes


def to_he(x: float, y: float) -> np.ndarray:
    return np.array([x, -y], dtype=float)
