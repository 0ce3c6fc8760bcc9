"""Junctions along the road: side roads and driveways that meet the main road (exact truth).

Each junction is one row of :class:`Junctions`: the station ``s_m`` where its axis meets the main
road's *centreline* (where a map puts the node), the ``side`` (+1 left, -1 right of the driving
direction), the angle of its axis to the main road, its paved width, how far it is built out beyond
the main road's border and the radius of its mouth's rounded corners. Side roads are public roads
with their own carriageway (in the map database, with a node at the junction); driveways are field
and farm accesses (narrow, unmarked; a commercial map does not hold them).

Geometry (:func:`junction_geometry`): the axis is a straight line in the world from the centreline
point at ``s_m``, heading ``heading(s_m) + side * angle``; its two edges are parallel at half the
width. Each edge meets the main road's border at a corner that is rounded with a curve tangent to
the border and to the edge (a quadratic Bezier through the corner, tangent lengths ``r / tan(phi/2)``
for the corner angle ``phi``: a circular fillet's). The *mouth* is the stretch of the border between
the two tangent points; there the edge line is interrupted (:mod:`roadpred.world.markings`) and no
guardrail, curb or post stands (:mod:`roadpred.world.roadside`).

**The truth road course ignores the junctions**: ``World.road_course`` (left/right border, ego lane
centre) stays the main road's border continued straight across every mouth (the main road's edge
line continued, as a driver and a navigation system read it). The bench scores against that; the
rendered label image shows the side road's pavement as road (class 1) beside it.

Placement (:func:`sample_junctions`): a renewal process along the road, each gap ``min_spacing_m``
plus an exponential, so the realised rate per km is exactly the configured one; each junction is a
side road or a driveway in proportion to the two rates. A side road that would come back near the
main road (a tight bend, a hairpin) or cross a neighbour on the same side is shortened.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.errors import ConfigError
from roadpred.scene.road import JunctionsConfig

#: junction kinds (index = ``Junctions.kind``)
JUNCTION_KINDS = ("side_road", "driveway")
#: corner radius of each kind when a record is built without one [m] (JunctionsConfig defaults)
DEFAULT_CORNER_RADIUS_M = (10.0, 5.0)
#: no junction within this distance of either end of the road [m]
END_MARGIN_M = 30.0
#: how far the side road's pavement reaches into the main road's shoulder [m] (no gap at the border)
MOUTH_OVERLAP_M = 0.05


@dataclass(frozen=True, eq=False)
class Junctions:
    """The junctions of one world, sorted by station (all arrays (J,)).

    Attributes
    ----------
    kind : int, index into :data:`JUNCTION_KINDS`
    s_m : float [m]        station on the main road's centreline where the junction's axis meets it
    side : int             +1 left / -1 right of the driving direction (increasing ``s``)
    angle_rad : float      angle between the junction's axis (leaving the main road) and the main
                           road's direction at ``s_m``; pi/2 = at right angles, less = leaning forward
    width_m : float [m]    paved width of the side road or driveway
    length_m : float [m]   how far it is built out from the main road's border (along its axis)
    corner_radius_m : float [m]  radius of the mouth's rounded corners (default: the kind's,
                           :data:`DEFAULT_CORNER_RADIUS_M`)
    """

    kind: np.ndarray
    s_m: np.ndarray
    side: np.ndarray
    angle_rad: np.ndarray
    width_m: np.ndarray
    length_m: np.ndarray
    corner_radius_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.corner_radius_m is None:
            radius = np.asarray(DEFAULT_CORNER_RADIUS_M, dtype=float)[np.asarray(self.kind, dtype=np.int64)]
            object.__setattr__(self, "corner_radius_m", radius)

    def __len__(self) -> int:
        return len(self.s_m)

    def of_kind(self, name: str) -> np.ndarray:
        """Boolean mask (J,) of the junctions of one kind."""
        if name not in JUNCTION_KINDS:
            raise ValueError(f"unknown junction kind {name!r}; allowed: {', '.join(JUNCTION_KINDS)}")
        return self.kind == JUNCTION_KINDS.index(name)

    @staticmethod
    def empty() -> Junctions:
        z = np.zeros(0)
        return Junctions(kind=np.zeros(0, np.int64), s_m=z, side=np.zeros(0, np.int64), angle_rad=z,
                         width_m=z, length_m=z, corner_radius_m=z)


# --------------------------------------------------------------------------------------- sampling
def _drawn(cfg: JunctionsConfig, road_length_m: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Stations and attributes of the renewal process (before the geometric checks)."""
    rate_m = (cfg.side_roads_per_km + cfg.driveways_per_km) / 1000.0
    stations: list[float] = []
    if rate_m > 0.0:
        mean_excess = 1.0 / rate_m - cfg.min_spacing_m  # > 0 (JunctionsConfig checks it)
        s = END_MARGIN_M + float(rng.exponential(1.0 / rate_m))
        while s <= road_length_m - END_MARGIN_M:
            stations.append(s)
            s += cfg.min_spacing_m + float(rng.exponential(mean_excess))
    n = len(stations)
    p_side = cfg.side_roads_per_km / max(cfg.side_roads_per_km + cfg.driveways_per_km, 1e-12)
    kind = np.where(rng.random(n) < p_side, 0, 1).astype(np.int64)
    side = np.where(rng.random(n) < 0.5, 1, -1).astype(np.int64)
    angle = np.deg2rad(rng.uniform(cfg.angle_min_deg, cfg.angle_max_deg, n))
    u = rng.random(n)
    width = np.where(kind == 0, cfg.side_road_width_min_m + u * (cfg.side_road_width_max_m - cfg.side_road_width_min_m),
                     cfg.driveway_width_min_m + u * (cfg.driveway_width_max_m - cfg.driveway_width_min_m))
    length = rng.uniform(cfg.length_min_m, cfg.length_max_m, n)
    radius = np.where(kind == 0, cfg.side_road_corner_radius_m, cfg.driveway_corner_radius_m)
    return dict(kind=kind, s_m=np.array(stations, dtype=float), side=side, angle_rad=angle, width_m=width,
                length_m=length, corner_radius_m=radius.astype(float))


def _placed(cfg: JunctionsConfig, road_length_m: float) -> dict[str, np.ndarray]:
    rows = sorted(cfg.placed, key=lambda p: p.s_m)
    for i, p in enumerate(rows):
        if not 0.0 < p.s_m < road_length_m:
            raise ConfigError(f"junctions.placed: s_m = {p.s_m:g} m is off the road; allowed: 0 < s_m < "
                              f"{road_length_m:g} m (road.length_m)")
        if i and p.s_m - rows[i - 1].s_m < 1e-6:
            raise ConfigError(f"junctions.placed: two junctions at s_m = {p.s_m:g} m; allowed: distinct stations")
    return dict(kind=np.array([JUNCTION_KINDS.index(p.kind) for p in rows], dtype=np.int64),
                s_m=np.array([p.s_m for p in rows], dtype=float),
                side=np.array([1 if p.side == "left" else -1 for p in rows], dtype=np.int64),
                angle_rad=np.deg2rad(np.array([p.angle_deg for p in rows], dtype=float)),
                width_m=np.array([p.width_m for p in rows], dtype=float),
                length_m=np.array([p.length_m for p in rows], dtype=float),
                corner_radius_m=np.array([p.corner_radius_m for p in rows], dtype=float))


def sample_junctions(cfg: JunctionsConfig, road_length_m: float, rng: np.random.Generator,
                     road=None) -> Junctions:
    """Draw the junctions of a road of ``road_length_m`` [m] (``cfg.enabled`` false: none).

    Parameters
    ----------
    cfg : JunctionsConfig    rates, ranges, spacing; ``cfg.placed``: exactly these junctions
    road_length_m : float [m]
    rng : numpy.random.Generator   the ``junctions`` stream
    road : roadpred.world.road.Road, optional
        With the road, each side road is shortened where it would come within the main road's
        width of the main road elsewhere or cross a neighbour on the same side (fits the geometry).
    """
    if not cfg.enabled:
        return Junctions.empty()
    cols = _placed(cfg, road_length_m) if cfg.placed is not None else _drawn(cfg, road_length_m, rng)
    if road is not None and len(cols["s_m"]):
        cols["length_m"] = _fitted_lengths(road, cols)
    for a in cols.values():
        a.setflags(write=False)
    return Junctions(**cols)


def _fitted_lengths(road, cols: dict[str, np.ndarray]) -> np.ndarray:
    """Lengths [m] shortened so that no side road returns to the main road or crosses a neighbour."""
    from scipy.spatial import cKDTree

    c = road.centreline
    tree = cKDTree(np.column_stack([c.x, c.y]))
    half = road.half_width_m
    length = np.array(cols["length_m"], dtype=float)
    n = len(length)
    origin, direction = [], []
    for i in range(n):
        o, e = _axis(road, float(cols["s_m"][i]), int(cols["side"][i]), float(cols["angle_rad"][i]))
        origin.append(o)
        direction.append(e)
        t = np.arange(half + 2.0, half / np.sin(cols["angle_rad"][i]) + length[i] + 0.5 * cols["width_m"][i], 0.5)
        pts = o + t[:, None] * e
        dist, j = tree.query(pts)
        near_far = (dist < half + 0.5 * cols["width_m"][i] + 1.0) & (np.abs(c.s[j] - cols["s_m"][i]) > 3.0 * half)
        if near_far.any():
            length[i] = max(5.0, float(t[np.argmax(near_far)]) - half / np.sin(cols["angle_rad"][i]) - 5.0)
    for i in range(n):
        for k in range(i + 1, n):
            if cols["side"][k] != cols["side"][i]:
                continue
            # the two axes cross at o_i + a e_i = o_k + b e_k
            m = np.column_stack([direction[i], -direction[k]])
            if abs(np.linalg.det(m)) < 1e-9:
                continue
            a, b = np.linalg.solve(m, origin[k] - origin[i])
            reach_i = half / np.sin(cols["angle_rad"][i]) + length[i] + cols["width_m"][i]
            reach_k = half / np.sin(cols["angle_rad"][k]) + length[k] + cols["width_m"][k]
            if 0.0 < a < reach_i and 0.0 < b < reach_k:
                clear = cols["width_m"][i] + cols["width_m"][k]
                length[i] = max(5.0, min(length[i], a - half / np.sin(cols["angle_rad"][i]) - clear))
                length[k] = max(5.0, min(length[k], b - half / np.sin(cols["angle_rad"][k]) - clear))
    return length


# --------------------------------------------------------------------------------------- geometry
def _axis(road, s_m: float, side: int, angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Origin (2,) [m] on the centreline at ``s_m`` and unit direction (2,) of a junction's axis."""
    c = road.centreline
    origin = c.position(np.array([s_m]))[0]
    phi = float(c.heading(np.array([s_m]))[0]) + side * angle_rad
    return origin, np.array([np.cos(phi), np.sin(phi)])


def frenet_near(road, points: np.ndarray, s_hint: float, window_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Station (N,) and lateral offset (N,) [m] of world points (N, 2) near station ``s_hint`` [m].

    :meth:`Road.to_frenet` for points that all lie within ``window_m`` of one station, vectorised:
    nearest dense centreline sample in ``[s_hint - window_m, s_hint + window_m]``, refined on its tangent.
    """
    c = road.centreline
    lo = int(np.searchsorted(c.s, s_hint - window_m))
    hi = int(np.searchsorted(c.s, s_hint + window_m)) + 1
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    from scipy.spatial import cKDTree

    j = lo + cKDTree(np.stack([c.x[lo:hi], c.y[lo:hi]], axis=1)).query(pts)[1]
    h = c.heading_rad[j]
    d = pts - np.stack([c.x[j], c.y[j]], axis=1)
    ds = d[:, 0] * np.cos(h) + d[:, 1] * np.sin(h)
    lat = -d[:, 0] * np.sin(h) + d[:, 1] * np.cos(h) - 0.5 * c.curvature_1pm[j] * ds * ds
    return np.clip(c.s[j] + ds, 0.0, c.length_m), lat


def _border_crossing(road, p0: np.ndarray, e: np.ndarray, s_hint: float, side: int, t_max: float) -> float:
    """Distance ``t`` [m] along ``p0 + t e`` where the line first reaches the border on ``side``."""
    t = np.arange(0.0, t_max, 0.1)
    _, lat = frenet_near(road, p0 + t[:, None] * e, s_hint, t_max + 10.0)
    excess = side * lat - road.half_width_m
    k = int(np.argmax(excess >= 0.0))
    if excess[k] < 0.0:
        raise ValueError(f"a junction's edge at s = {s_hint:.1f} m does not reach the road border")
    if k == 0:
        return 0.0
    return float(t[k - 1] + 0.1 * (-excess[k - 1]) / (excess[k] - excess[k - 1]))


@dataclass(frozen=True, eq=False)
class JunctionGeometry:
    """The paved area of one junction in world coordinates (ENU) [m].

    Attributes
    ----------
    origin : (2,) float [m]       centreline point at ``s_m`` (the axis' start; the map's node)
    direction : (2,) float        unit vector of the axis, leaving the main road
    grid : (R, C, 2) float [m]    the pavement as a grid of rows across the junction: row 0 lies on
                                  the main road's border across the mouth (``MOUTH_OVERLAP_M`` inside
                                  it), the last row is the far end; column 0 is the left edge (seen
                                  leaving the main road), column C-1 the right edge
    mouth_s : (2,) float [m]      stations of the mouth's two ends on the border (ascending)
    axis_border_t_m : float [m]   distance along the axis from ``origin`` to the border crossing
    """

    origin: np.ndarray
    direction: np.ndarray
    grid: np.ndarray
    mouth_s: np.ndarray
    axis_border_t_m: float

    @property
    def left_edge(self) -> np.ndarray:
        """(R, 2) [m] the left edge from the border out (corner curve, then straight)."""
        return self.grid[:, 0]

    @property
    def right_edge(self) -> np.ndarray:
        """(R, 2) [m] the right edge from the border out."""
        return self.grid[:, -1]

    def outline(self) -> np.ndarray:
        """(P, 2) [m] closed outline of the pavement: mouth, right edge, far end, left edge back."""
        g = self.grid
        return np.concatenate([g[0], g[1:, -1], g[-1, -2::-1], g[-2:0:-1, 0]])

    def lateral_of(self, points: np.ndarray) -> np.ndarray:
        """Signed offset [m] (left positive) of points (N, 2) from the axis."""
        normal = np.array([-self.direction[1], self.direction[0]])
        return (np.asarray(points) - self.origin) @ normal


def _corner_curve(b: np.ndarray, k: np.ndarray, e_pt: np.ndarray, n: int) -> np.ndarray:
    """Quadratic Bezier (n, 2) from ``b`` (on the border) through control ``k`` (the corner) to ``e_pt``."""
    u = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - u) ** 2 * b + 2 * u * (1 - u) * k + u**2 * e_pt


def junction_geometry(road, junctions: Junctions, i: int, step_m: float = 1.0) -> JunctionGeometry:
    """The paved area of junction ``i`` (:class:`JunctionGeometry`), rows about ``step_m`` [m] apart."""
    if not 0 <= i < len(junctions):
        raise ValueError(f"junction {i} out of range: this world has junctions 0..{len(junctions) - 1}")
    c = road.centreline
    s_m, side = float(junctions.s_m[i]), int(junctions.side[i])
    alpha, w = float(junctions.angle_rad[i]), float(junctions.width_m[i])
    radius = float(junctions.corner_radius_m[i])
    half = road.half_width_m
    inner = half - min(MOUTH_OVERLAP_M, road.shoulder_m)
    origin, e = _axis(road, s_m, side, alpha)
    normal = np.array([-e[1], e[0]])
    t_max = 3.0 * (half + w) / np.sin(alpha) + 5.0
    t_axis = _border_crossing(road, origin, e, s_m, side, t_max)
    t_far = t_axis + float(junctions.length_m[i])
    ends = []  # per edge (left, right): bottom point, corner curve, top point
    for sign in (1.0, -1.0):
        p0 = origin + sign * 0.5 * w * normal
        t_k = _border_crossing(road, p0, e, s_m, side, t_max)
        corner = p0 + t_k * e
        s_k = float(frenet_near(road, corner[None], s_m, t_max + 10.0)[0][0])
        tangent = np.array([np.cos(c.heading(np.array([s_k]))[0]), np.sin(c.heading(np.array([s_k]))[0])])
        # the border runs away from the mouth to lower stations on one edge, to higher on the other
        away = -1.0 if (p0 - origin) @ tangent < 0.0 else 1.0
        phi = float(np.arccos(np.clip(away * tangent @ e, -1.0, 1.0)))
        d = min(radius / np.tan(0.5 * phi), max(0.0, t_far - t_k - 1.0)) if radius > 0 else 0.0
        s_b = float(np.clip(s_k + away * d, 0.0, road.length_m))
        b = c.offset_points(side * inner, np.array([s_b]))[0]
        ends.append((b, corner, p0 + (t_k + d) * e, s_b, p0 + t_far * e))
    n_curve = max(3, int(np.ceil(max(np.linalg.norm(x[2] - x[0]) for x in ends) / step_m)) + 1)
    left = _corner_curve(ends[0][0], ends[0][1], ends[0][2], n_curve)
    right = _corner_curve(ends[1][0], ends[1][1], ends[1][2], n_curve)
    s_bottom = np.linspace(ends[0][3], ends[1][3], max(2, int(np.ceil(abs(ends[1][3] - ends[0][3]) / step_m)) + 1))
    bottom = c.offset_points(side * inner, s_bottom)
    u = np.linspace(0.0, 1.0, len(s_bottom))[None, :, None]
    v = np.linspace(0.0, 1.0, n_curve)[:, None, None]
    top = (1 - u[0]) * left[-1] + u[0] * right[-1]
    # Coons patch between the border (bottom), the straight cross-section (top) and the two corners
    mouth = ((1 - v) * bottom[None] + v * top[None] + (1 - u) * left[:, None] + u * right[:, None]
             - ((1 - u) * (1 - v) * bottom[0] + u * (1 - v) * bottom[-1] + (1 - u) * v * top[0] + u * v * top[-1]))
    n_body = max(2, int(np.ceil((t_far - t_axis) / step_m)) + 1)
    r = np.linspace(0.0, 1.0, n_body)[1:, None, None]
    body_left = left[-1] + r[:, 0] * (ends[0][4] - left[-1])
    body_right = right[-1] + r[:, 0] * (ends[1][4] - right[-1])
    body = (1 - u) * body_left[:, None] + u * body_right[:, None]
    grid = np.concatenate([mouth, body])
    mouth_s = np.sort(np.array([ends[0][3], ends[1][3]]))
    return JunctionGeometry(origin=origin, direction=e, grid=grid, mouth_s=mouth_s, axis_border_t_m=t_axis)


def junction_axis_points(road, junctions: Junctions, i: int, step_m: float = 1.0) -> np.ndarray:
    """The axis of junction ``i`` from its border crossing to its far end, every ``step_m`` -> (K, 2) [m].

    (The map database's side-road link runs along it from the centreline point ``t = 0``.)
    """
    if not step_m > 0.0:
        raise ValueError(f"step_m must be > 0 m, got {step_m}")
    origin, e = _axis(road, float(junctions.s_m[i]), int(junctions.side[i]), float(junctions.angle_rad[i]))
    half = road.half_width_m
    t0 = _border_crossing(road, origin, e, float(junctions.s_m[i]), int(junctions.side[i]),
                          3.0 * half / np.sin(float(junctions.angle_rad[i])) + 5.0)
    t = np.append(np.arange(t0, t0 + float(junctions.length_m[i]), step_m), t0 + float(junctions.length_m[i]))
    return origin + t[:, None] * e


# ----------------------------------------------------------------------------- footprints (s, lateral)
@dataclass(frozen=True, eq=False)
class JunctionFootprints:
    """Where the junctions lie in the main road's own coordinates, for markings and roadside.

    Attributes
    ----------
    side : (J,) int                 +1 left / -1 right
    mouth_start_m, mouth_end_m : (J,) float [m]   stations of each mouth on the border
    outline_sl : list of (P, 2) float [m]          each pavement outline as (station, lateral)
    """

    side: np.ndarray
    mouth_start_m: np.ndarray
    mouth_end_m: np.ndarray
    outline_sl: tuple[np.ndarray, ...]

    def __len__(self) -> int:
        return len(self.side)

    @staticmethod
    def empty() -> JunctionFootprints:
        return JunctionFootprints(side=np.zeros(0, np.int64), mouth_start_m=np.zeros(0), mouth_end_m=np.zeros(0),
                                  outline_sl=())

    def in_mouth(self, s: np.ndarray, side: np.ndarray | int, margin_m: float = 0.0) -> np.ndarray:
        """Boolean (N,): station ``s`` on ``side`` lies across a mouth (widened by ``margin_m``)."""
        s = np.asarray(s, dtype=float)
        out = np.zeros(s.shape, bool)
        for j in range(len(self)):
            out |= ((np.asarray(side) == self.side[j]) & (s >= self.mouth_start_m[j] - margin_m)
                    & (s <= self.mouth_end_m[j] + margin_m))
        return out

    def on_pavement(self, s: np.ndarray, lateral_m: np.ndarray, radius_m: np.ndarray | float = 0.0) -> np.ndarray:
        """Boolean (N,): a disc of ``radius_m`` at (``s``, ``lateral_m``) [m] touches a junction's pavement."""
        from matplotlib.path import Path

        pts = np.column_stack([np.asarray(s, float), np.asarray(lateral_m, float)])
        rad = np.broadcast_to(np.asarray(radius_m, float), (len(pts),))
        out = np.zeros(len(pts), bool)
        for poly in self.outline_sl:
            out |= Path(poly).contains_points(pts)
            a, b = poly, np.roll(poly, -1, axis=0)  # distance to every edge of the outline
            ab = b - a
            t = np.clip(((pts[:, None] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
            dist = np.linalg.norm(pts[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(axis=1)
            out |= dist < rad
        return out


def junction_footprints(road, junctions: Junctions, step_m: float = 1.0) -> JunctionFootprints:
    """Each junction's mouth stations and pavement outline in (station, lateral) of the main road."""
    if len(junctions) == 0:
        return JunctionFootprints.empty()
    starts, ends, outlines = [], [], []
    for i in range(len(junctions)):
        g = junction_geometry(road, junctions, i, step_m)
        starts.append(g.mouth_s[0])
        ends.append(g.mouth_s[1])
        poly = g.outline()
        s, lat = frenet_near(road, poly, float(junctions.s_m[i]), float(junctions.length_m[i]) + 60.0)
        outlines.append(np.column_stack([s, lat]))
    return JunctionFootprints(side=np.asarray(junctions.side, dtype=np.int64), mouth_start_m=np.array(starts),
                              mouth_end_m=np.array(ends), outline_sl=tuple(outlines))
