"""A commercial-style map database made from the true road (and its side roads).

How a vendor's map comes about, and the errors it keeps (parameters: :class:`roadpred.scene.sensing.MapConfig`,
their sources: docs/realism.md):

1. **The digitized line.** The centreline as the vendor captured it, densely (every
   :data:`DENSE_STEP_M`): the true centreline plus a *smooth* error process along the road, per axis
   (east, north) a second-order Gauss-Markov process (critically damped; autocorrelation
   ``(1 + u/L) exp(-u/L)`` at lag ``u``, std ``offset_sigma_m``, correlation length
   ``L = offset_correlation_m``). It is the georeferencing and digitizing error of imagery and probe
   traces: metres of absolute error that change slowly, and -- unlike a first-order process -- with a
   continuous heading, so the map's shape is smooth at the spacing of its shape points. Sampled exactly
   (:func:`smooth_error`), stationary from the first metre.
2. **Simplification.** The dense line is stored as the vertices that Douglas-Peucker keeps with the
   tolerance ``simplify_tolerance_m`` (:func:`douglas_peucker`): sparse on straights, denser in curves,
   as vendors store shape points; a vertex is added where two kept ones lie more than
   ``max_spacing_m`` apart.
3. **Junction nodes.** Each side road (``Junctions`` of kind ``side_road``; driveways are not in a
   commercial map) meets the main road at a node: a vertex of the main road at the station where the
   side road's axis meets the centreline, displaced by the shared smooth error there plus its own
   error ``node_noise_m`` per axis (instead of the point jitter). Its stub: shape points along the side
   road's axis every :data:`STUB_STEP_M` up to ``min(stub_length_m, built length)``, with the node's
   smooth error and the point jitter; its width rounded to the map's 0.25 m.
4. **Point jitter.** Every other stored vertex gets an independent error ``noise_m`` per axis.

Meta-information: lane count, lane width (rounded to the map's 0.25 m), road class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.geo import UTM_ZONE, local_to_utm
from roadpred.records.streams import MapDatabase, SideRoadStub
from roadpred.scene.sensing import MapConfig
from roadpred.world.junctions import Junctions
from roadpred.world.road import Road

DENSE_STEP_M = 1.0
"""Station step [m] of the vendor's digitized line before simplification."""
STUB_STEP_M = 25.0
"""Spacing [m] of a side-road stub's shape points."""
SIDE_ROAD = 0
"""``Junctions.kind`` of a side road (``roadpred.world.junctions.JUNCTION_KINDS``)."""


@dataclass(frozen=True, eq=False)
class MapErrors:
    """Truth of the drawn map errors (tests and the bench only).

    Attributes
    ----------
    s_m : (P,) float [m]          station of each stored shape point on the true centreline
    offset_m : (P, 2) float [m]   the smooth error at each point
    noise_m : (P, 2) float [m]    the point's own error (jitter, or the node error at a junction node)
    dense_s_m : (D,) float [m], dense_offset_m : (D, 2) float [m]
        The smooth error on the dense station grid (for the correlation test and the bench).
    node_point_index : (J,) int   shape point of each side-road node; ``node_s_m`` (J,) its station
    """

    s_m: np.ndarray
    offset_m: np.ndarray
    noise_m: np.ndarray
    dense_s_m: np.ndarray
    dense_offset_m: np.ndarray
    node_point_index: np.ndarray
    node_s_m: np.ndarray

    def displacement_at(self, s_m) -> np.ndarray:
        """Displacement (..., 2) [m] of the map against the true road at stations ``s_m``: smooth error and
        the stored points' own errors, linearly interpolated between the shape points."""
        total = self.offset_m + self.noise_m
        s = np.asarray(s_m, dtype=float)
        return np.stack([np.interp(s, self.s_m, total[:, 0]), np.interp(s, self.s_m, total[:, 1])], axis=-1)


def smooth_error(n: int, step_m: float, sigma_m: float, correlation_m: float, rng: np.random.Generator,
                 dims: int = 2) -> np.ndarray:
    """(n, dims) samples [m] every ``step_m`` of a stationary second-order Gauss-Markov process.

    The critically damped process ``e'' = -2 beta e' - beta^2 e + w`` (``beta = 1 / correlation_m``) has
    the autocorrelation ``sigma^2 (1 + beta u) exp(-beta u)`` and the stationary covariance of
    ``(e, e')`` ``diag(sigma^2, beta^2 sigma^2)``; it is sampled with its exact transition over
    ``step_m`` (``Phi = exp(-beta h) [[1 + beta h, h], [-beta^2 h, 1 - beta h]]``, ``Q = P - Phi P Phi^T``).
    """
    out = np.zeros((n, dims))
    if sigma_m <= 0.0 or n == 0:
        return out
    b, h = 1.0 / correlation_m, step_m
    p = np.diag([sigma_m ** 2, (b * sigma_m) ** 2])
    phi = np.exp(-b * h) * np.array([[1.0 + b * h, h], [-b * b * h, 1.0 - b * h]])
    q = p - phi @ p @ phi.T
    lq = np.linalg.cholesky(0.5 * (q + q.T) + 1e-15 * np.eye(2))
    w = rng.normal(size=(n, dims, 2))
    x = np.linalg.cholesky(p) @ w[0].T  # (2, dims): stationary start
    out[0] = x[0]
    for k in range(1, n):
        x = phi @ x + lq @ w[k].T
        out[k] = x[0]
    return out


def douglas_peucker(points: np.ndarray, tolerance_m: float) -> np.ndarray:
    """Indices (K,) of the vertices Douglas-Peucker keeps of a polyline (N, 2) [m], first and last included.

    Iterative (a stack of spans); a span is split at its farthest point from the chord while that
    distance exceeds ``tolerance_m``.
    """
    n = len(points)
    keep = np.zeros(n, dtype=bool)
    keep[[0, n - 1]] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = points[i], points[j]
        ab = b - a
        r = points[i + 1:j] - a
        length = np.hypot(*ab)
        if length > 0:
            dist = np.abs(ab[0] * r[:, 1] - ab[1] * r[:, 0]) / length
        else:
            dist = np.hypot(r[:, 0], r[:, 1])
        k = int(np.argmax(dist))
        if dist[k] > tolerance_m:
            m = i + 1 + k
            keep[m] = True
            stack.extend([(i, m), (m, j)])
    return np.flatnonzero(keep)


def _cap_spacing(idx: np.ndarray, s: np.ndarray, max_spacing_m: float) -> np.ndarray:
    """Add dense indices so that no two kept vertices are more than ``max_spacing_m`` apart."""
    out = [int(idx[0])]
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        gap = s[b] - s[a]
        if gap > max_spacing_m:
            parts = int(np.ceil(gap / max_spacing_m))
            extra = np.searchsorted(s, s[a] + gap * np.arange(1, parts) / parts)
            out.extend(int(e) for e in extra if a < e < b)
        out.append(int(b))
    return np.unique(out)


def side_road_junctions(junctions: Junctions | None, road_length_m: float) -> np.ndarray:
    """Indices of the side roads (not driveways) of ``junctions`` inside the road, by station."""
    if junctions is None or len(junctions) == 0:
        return np.zeros(0, dtype=np.intp)
    sel = (np.asarray(junctions.kind) == SIDE_ROAD) & (junctions.s_m > 0.0) & (junctions.s_m < road_length_m)
    idx = np.flatnonzero(sel)
    return idx[np.argsort(junctions.s_m[idx], kind="stable")]


def _stub_local(road: Road, junctions: Junctions, j: int, node_xy: np.ndarray, cfg: MapConfig,
                shared: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Local shape points (K, 2) [m] of side road ``j``'s stub: node first, then along its axis."""
    heading = float(road.centreline.heading(np.array([junctions.s_m[j]]))[0])
    direction = heading + float(junctions.side[j]) * float(junctions.angle_rad[j])
    u = np.array([np.cos(direction), np.sin(direction)])
    # the axis is built out length_m from the main border; from the centreline that is farther
    reach = min(cfg.stub_length_m, float(junctions.length_m[j]) + road.half_width_m / max(
        np.sin(float(junctions.angle_rad[j])), 0.2))
    dist = np.unique(np.r_[np.arange(STUB_STEP_M, reach, STUB_STEP_M), reach])
    dist = dist[dist >= 2.0]
    if dist.size == 0:
        dist = np.array([max(reach, 2.0)])
    true_xy = road.centreline.position(np.array([junctions.s_m[j]]))[0] + dist[:, None] * u
    pts = true_xy + shared + rng.normal(0.0, cfg.noise_m, size=(dist.size, 2))
    return np.vstack([node_xy, pts])


def build_map_database(road: Road, cfg: MapConfig, rng: np.random.Generator,
                       junctions: Junctions | None = None) -> tuple[MapDatabase, MapErrors]:
    """The map database of ``road`` (and the side roads among ``junctions``) with its drawn errors (module docstring)."""
    length = road.centreline.length_m
    dense_s = np.r_[np.arange(0.0, length, DENSE_STEP_M), length]
    offset_dense = smooth_error(dense_s.size, DENSE_STEP_M, cfg.offset_sigma_m, cfg.offset_correlation_m, rng)
    digitized = road.centreline.position(dense_s) + offset_dense
    idx = _cap_spacing(douglas_peucker(digitized, cfg.simplify_tolerance_m), dense_s, cfg.max_spacing_m)
    sides = side_road_junctions(junctions, length)
    s_nodes = junctions.s_m[sides] if sides.size else np.zeros(0)
    s_pts = np.r_[dense_s[idx], s_nodes]
    is_node = np.r_[np.zeros(idx.size, bool), np.ones(s_nodes.size, bool)]
    order = np.argsort(s_pts, kind="stable")
    s_pts, is_node = s_pts[order], is_node[order]
    # a shape point within 0.5 m of a node gives way to it (the node is the vertex there)
    near = np.zeros(s_pts.size, bool)
    for s_n in s_nodes:
        near |= (~is_node) & (np.abs(s_pts - s_n) < 0.5) & (s_pts > 0.0) & (s_pts < length)
    s_pts, is_node = s_pts[~near], is_node[~near]
    offset = np.stack([np.interp(s_pts, dense_s, offset_dense[:, k]) for k in range(2)], axis=1)
    jitter = rng.normal(0.0, cfg.noise_m, size=(s_pts.size, 2))
    node_err = rng.normal(0.0, cfg.node_noise_m, size=(s_pts.size, 2))
    own = np.where(is_node[:, None], node_err, jitter)
    pts = road.centreline.position(s_pts) + offset + own
    node_idx = np.flatnonzero(is_node)
    stubs = []
    for k, j in zip(node_idx, sides, strict=True):
        local = _stub_local(road, junctions, int(j), pts[k], cfg, offset[k], rng)
        e, n = local_to_utm(local[:, 0], local[:, 1], cfg.utm_origin_easting_m, cfg.utm_origin_northing_m)
        stubs.append(SideRoadStub(node_index=int(k), easting_m=e, northing_m=n,
                                  width_m=round(float(junctions.width_m[j]) * 4) / 4))
    e, n = local_to_utm(pts[:, 0], pts[:, 1], cfg.utm_origin_easting_m, cfg.utm_origin_northing_m)
    db = MapDatabase(easting_m=e, northing_m=n, lane_count=2, lane_width_m=round(road.lane_width_m * 4) / 4,
                     road_class="rural_two_lane", utm_zone=UTM_ZONE, side_roads=tuple(stubs))
    return db, MapErrors(s_m=s_pts, offset_m=offset, noise_m=own, dense_s_m=dense_s, dense_offset_m=offset_dense,
                         node_point_index=node_idx, node_s_m=s_pts[node_idx])
