"""The digital map: a continuous road model from sparse map shape points (paper, "Digital Mapping").

A map database stores a road as irregular, sparse shape points in UTM with meta-information (lane
count, lane width). Around the GPS position the paper interpolates them with a cubic Hermite spline;
this module builds that spline and answers the questions the later modules ask of it: where is the
road at arc length ``s``, where is a point relative to it (``project``), where are its borders and
lanes, and what is its road course ``y(x)`` in the ego frame.

Conventions
-----------
* Frames: UTM easting/northing [m] -> local ENU [m] by :func:`utm_to_local`, a pure translation:
  the local frame is the UTM grid plane shifted to the scene origin. Grid convergence (the rotation
  of grid north against true north, nearly constant across a scene) and the UTM scale factor
  (0.9996..1.001) are ignored. The simulated world is defined on this plane, so there it is exact;
  for real data a few km across it scales distances by < 0.1 % (< 10 cm per 100 m), below a map
  database's own error.
* Spline: :class:`scipy.interpolate.CubicHermiteSpline` over the cumulative chord length ``t``
  [m] of the shape points (C1 in ``t``, so the heading is continuous; curvature jumps at knots, as
  for every cubic Hermite spline).
* Tangent directions (:func:`hermite_tangents`): the three-point non-uniform finite difference in
  ``t`` (Bessel's tangent, the derivative of the parabola through three neighbours). For chord
  parametrization its direction equals the tangent of the circle through the three points, so it
  is exact on circular arcs and second-order accurate elsewhere. End tangents mirror the neighbour's
  tangent about the end chord (again circle-exact).
* Tangent magnitudes: ``1 / cos^2(theta / 4)`` for an interval turning by ``theta``, the cubic that
  best fits a circular arc; at interior knots the mean of the two intervals. Measured on circles
  R = 200 m with 10..60 m irregular spacing: 4.5 mm maximum radial error (unit magnitudes: 12 mm;
  plain Bessel magnitudes: 35 mm).
* Arc length ``s`` [m] from the first shape point: Gauss-Legendre integration of ``|C'(t)|`` on a
  table of 16 sub-steps per interval, inverted with a Hermite interpolant using ``dt/ds = 1/|C'|``.
* Offsets [m] are lateral, positive to the left of the road's direction; the centreline is the
  middle of the carriageway. Right-hand traffic: the lanes of the driving direction lie right of
  the centreline; on a two-lane road the ego-lane centre is at ``-lane_width_m / 2``.
* Ego frame (road course): x forward, y left [m], from an ego pose ``(x_m, y_m, heading_rad)`` in
  the local frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.spatial import cKDTree

from roadpred.geo import utm_to_local
from roadpred.records.streams import RoadMeta

MIN_SPACING_M = 1e-3
"""Consecutive shape points closer than this are duplicates."""
_SUBSTEPS = 16
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(6)


def _check_points(points, name: str = "points") -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {pts.shape}")
    if not np.isfinite(pts).all():
        bad = np.flatnonzero(~np.isfinite(pts).all(axis=1))
        raise ValueError(f"{name} contain NaN or inf at rows {bad[:10].tolist()}")
    return pts


def chord_parameter(points) -> np.ndarray:
    """Cumulative chord length ``t`` (N,) [m] of shape points (N, 2) [m], starting at 0.

    Raises ``ValueError`` for fewer than 2 points, non-finite values or consecutive duplicates
    (closer than :data:`MIN_SPACING_M`).
    """
    pts = _check_points(points)
    if pts.shape[0] < 2:
        raise ValueError(f"a road needs at least 2 shape points, got {pts.shape[0]}")
    h = np.hypot(*np.diff(pts, axis=0).T)
    dup = np.flatnonzero(h < MIN_SPACING_M)
    if dup.size:
        raise ValueError(
            f"duplicate shape points: points {dup[0]} and {dup[0] + 1} are {h[dup[0]]:.3g} m apart"
        )
    return np.concatenate([[0.0], np.cumsum(h)])


def hermite_tangents(points, t) -> np.ndarray:
    """Derivatives ``dC/dt`` (N, 2) at the shape points for the chord-parametrized spline.

    Directions from Bessel's three-point formula (circle-exact, see module docstring), magnitudes
    ``1/cos^2(theta/4)``. Raises ``ValueError`` where the road reverses on itself (a U-turn between
    two shape points, whose tangent is undefined).
    """
    pts = _check_points(points)
    t = np.asarray(t, dtype=float)
    if t.shape != (pts.shape[0],) or not np.all(np.diff(t) > 0.0):
        raise ValueError(f"t must be strictly increasing with shape ({pts.shape[0]},), got shape {t.shape}")
    d = np.diff(pts, axis=0)
    h = np.diff(t)[:, None]
    u = d / h
    n = pts.shape[0]
    tangents = np.empty_like(pts)
    if n == 2:
        tangents[:] = u[0]
        return tangents
    m = (h[1:] * u[:-1] + h[:-1] * u[1:]) / (h[:-1] + h[1:])
    norm = np.hypot(m[:, 0], m[:, 1])
    if np.min(norm) < 1e-6:
        i = int(np.argmin(norm)) + 1
        raise ValueError(f"shape points reverse direction at point {i}: the road's tangent is undefined")
    tangents[1:-1] = m / norm[:, None]
    tangents[0] = 2.0 * (tangents[1] @ u[0]) * u[0] - tangents[1]
    tangents[-1] = 2.0 * (tangents[-2] @ u[-1]) * u[-1] - tangents[-2]
    cross = tangents[:-1, 0] * tangents[1:, 1] - tangents[:-1, 1] * tangents[1:, 0]
    theta = np.arctan2(cross, np.sum(tangents[:-1] * tangents[1:], axis=1))
    gain = 1.0 / np.cos(0.25 * theta) ** 2
    magnitude = np.concatenate([[gain[0]], 0.5 * (gain[:-1] + gain[1:]), [gain[-1]]])
    return tangents * magnitude[:, None]


def select_window(positions, centre, radius_m: float) -> np.ndarray:
    """Indices (K,) of the consecutive shape points that cover a disc around a GPS position.

    The run of consecutive segments that come within ``radius_m`` of ``centre`` and contains the
    segment nearest to it; returned as the point indices from that run's first to last point, so
    the spline through them reaches (at least) the disc's border along the road.

    Parameters
    ----------
    positions : (N, 2) float
        Shape points in the local frame [m], N >= 2, in road order.
    centre : (2,) float
        GPS position in the local frame [m].
    radius_m : float
        Window radius [m], > 0.

    Raises ``ValueError`` when no part of the road comes within ``radius_m`` of ``centre``.
    """
    pts = _check_points(positions, "positions")
    if pts.shape[0] < 2:
        raise ValueError(f"positions need at least 2 shape points, got {pts.shape[0]}")
    c = np.asarray(centre, dtype=float)
    if c.shape != (2,) or not np.isfinite(c).all():
        raise ValueError(f"centre must be a finite (2,) position, got {centre!r}")
    if not np.isfinite(radius_m) or radius_m <= 0.0:
        raise ValueError(f"radius_m must be finite and > 0, got {radius_m!r}")
    a, b = pts[:-1], pts[1:]
    ab = b - a
    len2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    w = np.clip(np.sum((c - a) * ab, axis=1) / len2, 0.0, 1.0)
    dist = np.hypot(*(a + w[:, None] * ab - c).T)
    nearest = int(np.argmin(dist))
    if dist[nearest] > radius_m:
        raise ValueError(
            f"no road within radius_m={radius_m} of centre {c.tolist()} (nearest {dist[nearest]:.1f} m)"
        )
    inside = dist <= radius_m
    first = nearest
    while first > 0 and inside[first - 1]:
        first -= 1
    last = nearest
    while last < inside.size - 1 and inside[last + 1]:
        last += 1
    return np.arange(first, last + 2)


def polyline_road_course(polyline, ego_pose, x_lookahead_m) -> tuple[np.ndarray, np.ndarray]:
    """Road course of a polyline: its lateral offset ``y(x)`` in the ego frame.

    The polyline is walked in its order; for each look-ahead ``x`` the first segment whose ego-frame
    x coordinates bracket ``x`` gives ``y`` by linear interpolation.

    Parameters
    ----------
    polyline : (K, 2) float
        Curve points in the local frame [m], ordered in driving direction, starting behind the ego.
    ego_pose : (3,) float
        ``(x_m, y_m, heading_rad)`` of the ego in the local frame.
    x_lookahead_m : (M,) float
        Longitudinal distances ahead of the ego [m].

    Returns
    -------
    lateral_m : (M,) float
        ``y`` in the ego frame (x forward, y left) [m]; NaN where not valid.
    valid : (M,) bool
        True where the curve reaches that ``x``.
    """
    line = _check_points(polyline, "polyline")
    pose = np.asarray(ego_pose, dtype=float)
    if pose.shape != (3,) or not np.isfinite(pose).all():
        raise ValueError(f"ego_pose must be a finite (3,) (x_m, y_m, heading_rad), got {ego_pose!r}")
    xs = np.asarray(x_lookahead_m, dtype=float)
    if xs.ndim != 1 or not np.isfinite(xs).all():
        raise ValueError(f"x_lookahead_m must be a finite 1-D array, got shape {xs.shape}")
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx, dy = line[:, 0] - pose[0], line[:, 1] - pose[1]
    ex, ey = c * dx + s * dy, -s * dx + c * dy
    lateral = np.full(xs.shape, np.nan)
    if line.shape[0] < 2:
        return lateral, np.zeros(xs.shape, dtype=bool)
    diff = ex[None, :] - xs[:, None]
    ahead = diff >= 0.0
    change = ahead[:, 1:] != ahead[:, :-1]
    change[:, 0] |= diff[:, 0] == 0.0  # the curve starts exactly at x
    valid = change.any(axis=1)
    i = np.argmax(change, axis=1)[valid]
    rows = np.flatnonzero(valid)
    d0, d1 = diff[rows, i], diff[rows, i + 1]
    denom = d0 - d1
    frac = np.divide(d0, denom, out=np.zeros_like(d0), where=denom != 0.0)
    lateral[rows] = ey[i] + frac * (ey[i + 1] - ey[i])
    return lateral, valid


JUNCTION_CHORD_HALF_M = 10.0
"""Half-length [m] of the chord that gives the road's direction at a junction node
(:data:`roadpred.localization.junction_match.SECANT_HALF_M` says why)."""


@dataclass(frozen=True, eq=False)
class MapSideRoad:
    """A side road of the map database in the local frame (a junction node of the road).

    Attributes
    ----------
    node_index : int
        Index of the road's shape point that is the junction node.
    points : (K, 2) float [m]
        The side road's shape points from the node outwards (the first is the node).
    width_m : float
        Its paved width from the map [m].
    """

    node_index: int
    points: np.ndarray
    width_m: float


@dataclass(frozen=True, eq=False)
class MapJunctions:
    """Junction nodes of a digital map, in road order (all arrays (J,)).

    Attributes
    ----------
    s_m : float [m]          arc length of each node on the map's centreline
    side : int               +1 the side road leaves to the left, -1 to the right (of increasing ``s``)
    angle_rad : float        angle (0, pi) between the road's direction at the node (the chord over +-10 m,
                             :data:`JUNCTION_CHORD_HALF_M`) and the stub's first segment
    width_m : float [m]      the side road's width
    reach_m : float [m]      length of the stub (how far the map knows the side road)
    x_m, y_m : float [m]     the node's position (a shape point of the road)
    """

    s_m: np.ndarray
    side: np.ndarray
    angle_rad: np.ndarray
    width_m: np.ndarray
    reach_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray

    def __len__(self) -> int:
        return len(self.s_m)


class DigitalMap:
    """Cubic Hermite road model through shape points, with meta-information and junction nodes.

    Parameters
    ----------
    points : (N, 2) float
        Centreline shape points in the local frame [m], N >= 2, in road order.
    meta : RoadMeta, optional
        Lane count and width (default two lanes of 3.5 m).
    side_roads : sequence of MapSideRoad, optional
        Side roads whose nodes are shape points of ``points`` (:attr:`junctions` describes them along
        the road).
    """

    def __init__(self, points, meta: RoadMeta | None = None, side_roads=()) -> None:
        self.meta = meta if meta is not None else RoadMeta()
        self.points = _check_points(points).copy()
        self.knot_t = chord_parameter(self.points)
        self._spline = CubicHermiteSpline(
            self.knot_t, self.points, hermite_tangents(self.points, self.knot_t)
        )
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        self._build_arc_length()
        self.side_roads = tuple(side_roads)
        self.junctions = self._junctions()

    def _junctions(self) -> MapJunctions:
        rows = []
        for k, road in enumerate(self.side_roads):
            if not 0 <= road.node_index < len(self.points):
                raise ValueError(f"side road {k}: node_index {road.node_index} is not a shape point")
            pts = _check_points(road.points, f"side road {k} points")
            if pts.shape[0] < 2:
                raise ValueError(f"side road {k} needs >= 2 points, got {pts.shape[0]}")
            s = float(self.knot_s_m[road.node_index])
            # the road's direction at the node: the chord of the shape points' polyline over
            # +-JUNCTION_CHORD_HALF_M, not the spline's tangent, which kinks (and overshoots next to the
            # node) where a vendor vertex lies a metre from it
            heading = self._polyline_chord_heading(road.node_index)
            d = pts[1] - pts[0]
            rel = float(np.angle(np.exp(1j * (np.arctan2(d[1], d[0]) - heading))))
            reach = float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))
            node = self.points[road.node_index]
            rows.append((s, 1 if rel >= 0 else -1, abs(rel), float(road.width_m), reach, node[0], node[1]))
        arr = np.array(rows, dtype=float).reshape(-1, 7)
        order = np.argsort(arr[:, 0], kind="stable")
        arr = arr[order]
        return MapJunctions(s_m=arr[:, 0], side=arr[:, 1].astype(np.int64), angle_rad=arr[:, 2], width_m=arr[:, 3],
                            reach_m=arr[:, 4], x_m=arr[:, 5], y_m=arr[:, 6])

    def _polyline_chord_heading(self, k: int, half_m: float = JUNCTION_CHORD_HALF_M) -> float:
        """Direction [rad] of the chord between the points ``half_m`` before and after shape point ``k`` along
        the shape points' polyline (clipped to its ends)."""
        seg = np.hypot(*np.diff(self.points, axis=0).T)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        at = np.clip([arc[k] - half_m, arc[k] + half_m], 0.0, arc[-1])
        x, y = np.interp(at, arc, self.points[:, 0]), np.interp(at, arc, self.points[:, 1])
        return float(np.arctan2(y[1] - y[0], x[1] - x[0]))

    @classmethod
    def from_utm(cls, easting_m, northing_m, origin_easting_m: float, origin_northing_m: float, meta=None):
        """Build from UTM shape points (N,) [m] and a local-frame origin [m]."""
        x, y = utm_to_local(easting_m, northing_m, origin_easting_m, origin_northing_m)
        if x.ndim != 1:
            raise ValueError(f"easting_m and northing_m must be 1-D (N,), got shape {x.shape}")
        return cls(np.column_stack([x, y]), meta)

    def _build_arc_length(self) -> None:
        t = self.knot_t
        frac = np.linspace(0.0, 1.0, _SUBSTEPS + 1)[:-1]
        table = np.concatenate([(t[:-1, None] + np.diff(t)[:, None] * frac).ravel(), t[-1:]])
        h = np.diff(table)
        nodes = table[:-1, None] + 0.5 * h[:, None] * (_GAUSS_X + 1.0)
        speed = np.hypot(*np.moveaxis(self._d1(nodes), -1, 0))
        s_table = np.concatenate([[0.0], np.cumsum(0.5 * h * (speed @ _GAUSS_W))])
        speed_table = np.hypot(*self._d1(table).T)
        if np.min(speed_table) < 1e-3:
            k = int(np.argmin(speed_table)) // _SUBSTEPS
            raise ValueError(f"shape points too irregular: the spline folds between points {k} and {k + 1}")
        self._t_table, self._s_table = table, s_table
        self._t_of_s = CubicHermiteSpline(s_table, table, 1.0 / speed_table)
        self._s_of_t = CubicHermiteSpline(table, s_table, speed_table)
        self.knot_s_m = s_table[::_SUBSTEPS].copy()
        self._tree = cKDTree(self._spline(table))

    @property
    def length_m(self) -> float:
        """Arc length of the road model from the first to the last shape point [m]."""
        return float(self._s_table[-1])

    def parameter_at(self, s_m) -> np.ndarray:
        """Chord parameter ``t`` [m] at arc length ``s_m`` (any shape) [m]."""
        s = self._check_s(s_m)
        return self._t_of_s(s)

    def arc_length_at(self, t) -> np.ndarray:
        """Arc length ``s`` [m] at chord parameter ``t`` (any shape) [m], clipped to the road."""
        return self._s_of_t(np.clip(np.asarray(t, dtype=float), 0.0, self.knot_t[-1]))

    def _check_s(self, s_m) -> np.ndarray:
        s = np.asarray(s_m, dtype=float)
        if not np.isfinite(s).all():
            raise ValueError("s_m must be finite")
        tol = 1e-9 * max(1.0, self.length_m)
        if s.size and (s.min() < -tol or s.max() > self.length_m + tol):
            raise ValueError(
                f"s_m must lie in [0, {self.length_m:.3f}] m, got [{s.min():.3f}, {s.max():.3f}]"
            )
        return np.clip(s, 0.0, self.length_m)

    def _geometry(self, t):
        p, d1, d2 = self._spline(t), self._d1(t), self._d2(t)
        speed = np.hypot(d1[..., 0], d1[..., 1])
        heading = np.arctan2(d1[..., 1], d1[..., 0])
        curvature = (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / speed**3
        return p, d1 / speed[..., None], heading, curvature

    def evaluate(self, s_m):
        """Road geometry at arc lengths ``s_m`` (any shape S) [m] in [0, length_m].

        Returns
        -------
        x_m, y_m : (S) float
            Centreline position in the local frame [m].
        heading_rad : (S) float
            Direction of the road, counter-clockwise from local x [rad] in (-pi, pi].
        curvature_1pm : (S) float
            Signed curvature [1/m], positive turning left.
        """
        p, _, heading, curvature = self._geometry(self.parameter_at(s_m))
        return p[..., 0], p[..., 1], heading, curvature

    def offset_points(self, s_m, offset_m: float) -> np.ndarray:
        """Points (S..., 2) [m] at lateral ``offset_m`` (left positive) from the centreline at ``s_m``."""
        x, y, heading, _ = self.evaluate(s_m)
        return np.stack([x - offset_m * np.sin(heading), y + offset_m * np.cos(heading)], axis=-1)

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Nearest point on the centreline for each of ``points`` (N, 2) [m].

        A k-d tree over 16 samples per interval gives the start, then safeguarded Newton steps on
        ``(C(t) - p) . C'(t) = 0`` within the neighbouring samples. Points beyond an end project onto
        that end (s = 0 or length_m).

        Returns
        -------
        s_m : (N,) float
            Arc length of the nearest centreline point [m].
        lateral_m : (N,) float
            Signed offset, positive left of the road direction [m] (the component across the road
            tangent at ``s_m``).
        """
        pts = _check_points(points)
        _, k = self._tree.query(pts)
        table = self._t_table
        lo = table[np.maximum(k - 1, 0)]
        hi = table[np.minimum(k + 1, table.size - 1)]
        t = table[k]
        for _ in range(12):
            r = self._spline(t) - pts
            d1, d2 = self._d1(t), self._d2(t)
            f = np.sum(r * d1, axis=1)
            fp = np.sum(d1 * d1, axis=1) + np.sum(r * d2, axis=1)
            step = np.where(fp > 0.0, -f / np.where(fp > 0.0, fp, 1.0), np.where(f > 0.0, lo - t, hi - t))
            t = np.clip(t + step, lo, hi)
            if np.max(np.abs(step), initial=0.0) < 1e-10:
                break
        c, tangent, _, _ = self._geometry(t)
        r = pts - c
        lateral = tangent[:, 0] * r[:, 1] - tangent[:, 1] * r[:, 0]
        return self._s_of_t(t), lateral

    def road_course(
        self, ego_pose_in_map, offsets_m, x_lookahead_m, step_m: float = 0.5
    ) -> tuple[np.ndarray, np.ndarray]:
        """Road course ``y(x)`` in the ego frame of curves at lateral offsets from the centreline.

        Offsets are relative to the ego's direction of travel along the road (left positive, e.g.
        ``meta.lane_centre_offset_m()`` for the ego lane), so they mean the same whichever way the
        shape points are ordered. The offset curve is sampled every ``step_m`` from a few metres
        behind the ego (its projection onto the road) to the window's end in the driving direction,
        and :func:`polyline_road_course` picks the first crossing of each ``x``.

        Parameters
        ----------
        ego_pose_in_map : (3,) float
            ``(x_m, y_m, heading_rad)`` of the ego in the local frame.
        offsets_m : float or (K,) float
            Lateral offsets [m].
        x_lookahead_m : (M,) float
            Look-ahead distances [m].
        step_m : float
            Sampling step along the road [m] (linear-interpolation error ~ step^2 * curvature / 8).

        Returns
        -------
        lateral_m : (M,) or (K, M) float
            NaN where not valid.
        valid : (M,) or (K, M) bool
        """
        pose = np.asarray(ego_pose_in_map, dtype=float)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ValueError(
                f"ego_pose_in_map must be a finite (3,) (x_m, y_m, heading_rad), got {ego_pose_in_map!r}"
            )
        if not np.isfinite(step_m) or step_m <= 0.0:
            raise ValueError(f"step_m must be finite and > 0, got {step_m!r}")
        offsets = np.asarray(offsets_m, dtype=float)
        if offsets.ndim > 1 or not np.isfinite(offsets).all():
            raise ValueError(f"offsets_m must be a finite float or (K,) array, got {offsets_m!r}")
        s0 = float(self.project(pose[None, :2])[0][0])
        _, _, road_heading, _ = self.evaluate(s0)
        direction = 1.0 if np.cos(pose[2] - road_heading) >= 0.0 else -1.0
        back_m = 5.0 + float(np.max(np.abs(offsets), initial=0.0))
        end = self.length_m if direction > 0 else 0.0
        start = float(np.clip(s0 - direction * back_m, 0.0, self.length_m))
        count = max(2, int(np.ceil(abs(end - start) / step_m)) + 1)
        s = np.linspace(start, end, count)
        courses = [
            polyline_road_course(self.offset_points(s, direction * d), pose, x_lookahead_m)
            for d in np.atleast_1d(offsets)
        ]
        lateral = np.array([c[0] for c in courses])
        valid = np.array([c[1] for c in courses])
        if offsets.ndim == 0:
            return lateral[0], valid[0]
        return lateral, valid
