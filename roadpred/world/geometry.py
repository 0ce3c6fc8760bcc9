"""Road centreline: straights, clothoids and arcs with continuous heading and curvature.

The layout is drawn first (:func:`sample_layout` -> a tuple of :class:`Piece`) and then built
deterministically (:func:`build_centreline`). Positions of every piece are evaluated with the Fresnel
integrals of the ``pyclothoids`` library (Bertolazzi's Clothoids, exact for straights and arcs too);
heading and curvature are the closed forms ``theta(s) = theta0 + k0 s + dk s^2 / 2``,
``kappa(s) = k0 + dk s``.

The built :class:`Centreline` keeps dense samples (``ds`` = 0.1 m by default) and evaluates any arc
length with a cubic Hermite spline through them using the exact tangents, so positions between samples
are accurate to ~1e-9 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pyclothoids import Clothoid
from scipy.interpolate import CubicHermiteSpline

from roadpred.errors import ConfigError
from roadpred.scene.road import PieceConfig, RoadConfig

#: dense sampling step of the centreline [m]
DEFAULT_DS_M = 0.1


@dataclass(frozen=True)
class Piece:
    """One layout piece: curvature runs linearly from ``k0`` to ``k1`` [1/m] over ``length_m``."""

    kind: str
    length_m: float
    k0: float
    k1: float

    @property
    def dk(self) -> float:
        """Curvature rate [1/m^2]."""
        return (self.k1 - self.k0) / self.length_m


# ---------------------------------------------------------------------------------------------- layout
def layout_from_pieces(pieces: tuple[PieceConfig, ...]) -> tuple[Piece, ...]:
    """Turn an explicit layout into pieces; clothoids start at the previous piece's curvature.

    Raises
    ------
    ValueError
        If the curvature jumps between pieces (a straight or arc that does not start where the
        previous piece ended): real roads use a clothoid transition there.
    """
    out: list[Piece] = []
    k_prev: float | None = None
    for i, p in enumerate(pieces):
        k_end = p.end_curvature_1pm
        if p.kind == "clothoid":
            k0 = 0.0 if k_prev is None else k_prev
            out.append(Piece("clothoid", p.length_m, k0, k_end))
        else:
            if k_prev is not None and abs(k_prev - k_end) > 1e-12:
                raise ConfigError(
                    f"road.pieces.{i}: curvature jumps from {k_prev:.5f} to {k_end:.5f} 1/m; "
                    "insert a clothoid piece between them"
                )
            out.append(Piece(p.kind, p.length_m, k_end, k_end))
        k_prev = k_end
    return tuple(out)


def sample_layout(cfg: RoadConfig, rng: np.random.Generator) -> tuple[Piece, ...]:
    """Draw a rural-road layout of at least ``cfg.length_m``.

    Straights alternate with curves; each curve is clothoid-in, arc, clothoid-out, and sometimes the
    out-clothoid leads directly into a curve of the other sense (an S-bend). Radii are drawn
    log-uniformly in ``[min_radius_m, max_radius_m]``; the arc's heading change is 15..100 degrees;
    transition lengths follow the design rule ``A = sqrt(R L)`` with ``A`` in ``[R/3, R]`` (RAL).
    """
    if cfg.pieces is not None:
        return layout_from_pieces(cfg.pieces)
    pieces: list[Piece] = []
    total = 0.0
    k_now = 0.0
    log_r = (np.log(cfg.min_radius_m), np.log(cfg.max_radius_m))
    while total < cfg.length_m:
        if k_now == 0.0 and rng.random() < cfg.straight_fraction:
            length = float(rng.uniform(60.0, 300.0))
            pieces.append(Piece("straight", length, 0.0, 0.0))
            total += length
            continue
        radius = float(np.exp(rng.uniform(*log_r)))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        if k_now != 0.0:
            sign = -np.sign(k_now)  # S-bend continues into the other sense
        k = sign / radius
        a_param = float(rng.uniform(radius / 3.0, radius / 1.5))
        l_in = float(np.clip(a_param**2 / radius, 20.0, 150.0))
        pieces.append(Piece("clothoid", l_in, k_now, k))
        sweep = np.deg2rad(rng.uniform(15.0, 100.0))
        l_arc = float(max(10.0, sweep * radius - l_in))
        pieces.append(Piece("arc", l_arc, k, k))
        total += l_in + l_arc
        if rng.random() < 0.2:
            k_now = k  # next piece: transition straight into the opposite curve
            continue
        l_out = float(np.clip(rng.uniform(radius / 3.0, radius / 1.5) ** 2 / radius, 20.0, 150.0))
        pieces.append(Piece("clothoid", l_out, k, 0.0))
        total += l_out
        k_now = 0.0
    return trim_layout(tuple(pieces), cfg.length_m)


def trim_layout(pieces: tuple[Piece, ...], length_m: float) -> tuple[Piece, ...]:
    """Cut a layout to exactly ``length_m`` (the road may then end inside a curve)."""
    out: list[Piece] = []
    total = 0.0
    for p in pieces:
        keep = min(p.length_m, length_m - total)
        if keep <= 1e-9:
            break
        out.append(p if keep == p.length_m else Piece(p.kind, keep, p.k0, p.k0 + p.dk * keep))
        total += keep
    return tuple(out)


# ------------------------------------------------------------------------------------------ centreline
@dataclass(frozen=True, eq=False)
class Centreline:
    """Dense samples of the road centreline in the world frame (ENU, metres).

    Attributes
    ----------
    s : (N,) float [m]
        Arc length, strictly increasing, from 0 to ``length_m``.
    x, y : (N,) float [m]
        Position.
    heading_rad : (N,) float [rad]
        Direction of travel (of increasing ``s``), CCW from east, unwrapped.
    curvature_1pm : (N,) float [1/m]
        Signed curvature, positive turning left.
    z : (N,) float [m]
        Road surface height at the centreline.
    grade : (N,) float
        dz/ds.
    """

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading_rad: np.ndarray
    curvature_1pm: np.ndarray
    z: np.ndarray
    grade: np.ndarray

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    def _spline(self) -> CubicHermiteSpline:
        cached = self.__dict__.get("_xy_spline")
        if cached is None:
            pts = np.stack([self.x, self.y], axis=1)
            tangents = np.stack([np.cos(self.heading_rad), np.sin(self.heading_rad)], axis=1)
            cached = CubicHermiteSpline(self.s, pts, tangents, axis=0)
            object.__setattr__(self, "_xy_spline", cached)
        return cached

    def _table(self, name: str) -> np.ndarray:
        """A private writable copy of a sample array, for ``np.interp``: numpy copies a read-only
        table on every call, which made each lookup O(N) (the fields themselves stay read-only)."""
        cached = self.__dict__.get("_tables", {})
        if name not in cached:
            cached[name] = np.array(getattr(self, name))
            object.__setattr__(self, "_tables", cached)
        return cached[name]

    def interp(self, name: str, s: np.ndarray) -> np.ndarray:
        """``np.interp(s, self.s, self.<name>)`` in O(log N) per point (e.g. ``interp("grade", s)``)."""
        return np.interp(s, self._table("s"), self._table(name))

    def position(self, s: np.ndarray) -> np.ndarray:
        """Centreline points at arc lengths ``s`` (M,) [m] -> (M, 2) [m] (clamped to the road)."""
        return self._spline()(np.clip(np.asarray(s, dtype=float), 0.0, self.length_m))

    def heading(self, s: np.ndarray) -> np.ndarray:
        """Heading at ``s`` (M,) [m] -> (M,) [rad]."""
        return self.interp("heading_rad", s)

    def curvature(self, s: np.ndarray) -> np.ndarray:
        """Curvature at ``s`` (M,) [m] -> (M,) [1/m]."""
        return self.interp("curvature_1pm", s)

    def height(self, s: np.ndarray) -> np.ndarray:
        """Surface height at ``s`` (M,) [m] -> (M,) [m]."""
        return self.interp("z", s)

    def offset_points_window(self, lateral_m: float, window: slice) -> np.ndarray:
        """``offset_points(lateral_m)[window]`` computed on the window's samples alone -> (M, 2) [m]."""
        xy = np.stack([self.x[window], self.y[window]], axis=1)
        h = self.heading_rad[window]
        normal = np.stack([-np.sin(h), np.cos(h)], axis=1)
        return xy + np.asarray(lateral_m, dtype=float).reshape(-1, 1) * normal

    def offset_points(self, lateral_m: float | np.ndarray, s: np.ndarray | None = None) -> np.ndarray:
        """Points at signed lateral offsets (left positive) from the centreline -> (M, 2) [m]."""
        if s is None:
            xy = np.stack([self.x, self.y], axis=1)
            h = self.heading_rad
        else:
            xy = self.position(s)
            h = self.heading(s)
        normal = np.stack([-np.sin(h), np.cos(h)], axis=1)
        return xy + np.asarray(lateral_m, dtype=float).reshape(-1, 1) * normal


def _piece_samples(pieces: tuple[Piece, ...], ds: float):
    """Exact samples of all pieces on a common grid of step ``ds`` (plus the end point)."""
    s = grid_length(pieces, ds)
    x = np.empty_like(s)
    y = np.empty_like(s)
    th = np.empty_like(s)
    kap = np.empty_like(s)
    x0 = y0 = th0 = 0.0
    s_start = 0.0
    for i, p in enumerate(pieces):
        s_end = s_start + p.length_m
        last = i == len(pieces) - 1
        # the samples in [s_start, s_end) (the last piece: [s_start, end]); s is sorted, so a slice
        sel = slice(int(np.searchsorted(s, s_start, side="left")),
                    len(s) if last else int(np.searchsorted(s, s_end, side="left")))
        u = s[sel] - s_start
        c = Clothoid.StandardParams(x0, y0, th0, p.k0, p.dk, p.length_m)
        x[sel] = [c.X(v) for v in u]
        y[sel] = [c.Y(v) for v in u]
        th[sel] = th0 + p.k0 * u + 0.5 * p.dk * u * u
        kap[sel] = p.k0 + p.dk * u
        x0, y0, th0 = c.XEnd, c.YEnd, c.ThetaEnd
        s_start = s_end
    return s, x, y, th, kap


def build_elevation(s: np.ndarray, amplitude_m: float, max_grade: float, rng: np.random.Generator) -> np.ndarray:
    """A gentle height profile: a C2 cubic spline through random knots every 150..250 m.

    The profile is scaled down until its steepest grade is within ``max_grade``.
    Returns ``z`` (N,) [m] at the arc lengths ``s``.
    """
    from scipy.interpolate import CubicSpline

    if amplitude_m <= 0.0 or s[-1] <= 0.0:
        return np.zeros_like(s)
    knots = [0.0]
    while knots[-1] < s[-1]:
        knots.append(knots[-1] + float(rng.uniform(150.0, 250.0)))
    heights = rng.uniform(-amplitude_m, amplitude_m, size=len(knots))
    heights[0] = 0.0
    spline = CubicSpline(np.array(knots), heights, bc_type="natural")
    z = spline(s)
    grade = np.abs(spline(s, 1)).max()
    if grade > max_grade > 0.0:
        z = z * (max_grade / grade)
    elif max_grade == 0.0:
        z = np.zeros_like(s)
    return z


def build_centreline(
    pieces: tuple[Piece, ...],
    *,
    start_xy: tuple[float, float] = (0.0, 0.0),
    start_heading_rad: float = 0.0,
    z: np.ndarray | None = None,
    ds: float = DEFAULT_DS_M,
) -> Centreline:
    """Evaluate ``pieces`` densely from a start pose; ``z`` (N,) optional heights on the same grid."""
    if not pieces:
        raise ValueError("a road needs at least one piece")
    s, x, y, th, kap = _piece_samples(pieces, ds)
    cos_h, sin_h = np.cos(start_heading_rad), np.sin(start_heading_rad)
    xw = start_xy[0] + cos_h * x - sin_h * y
    yw = start_xy[1] + sin_h * x + cos_h * y
    heights = np.zeros_like(s) if z is None else np.asarray(z, dtype=float)
    if heights.shape != s.shape:
        raise ValueError(f"z must have shape {s.shape}, got {heights.shape}")
    grade = np.gradient(heights, s) if len(s) > 1 else np.zeros_like(s)
    for arr in (s, xw, yw, th, kap, heights, grade):
        arr.setflags(write=False)
    return Centreline(s=s, x=xw, y=yw, heading_rad=th + start_heading_rad, curvature_1pm=kap, z=heights, grade=grade)


def grid_length(pieces: tuple[Piece, ...], ds: float = DEFAULT_DS_M) -> np.ndarray:
    """The arc-length grid :func:`build_centreline` uses for ``pieces``."""
    total = float(sum(p.length_m for p in pieces))
    n = int(np.floor(total / ds + 1e-9))
    s = np.arange(n + 1, dtype=float) * ds
    if total - s[-1] > 1e-6:
        s = np.append(s, total)
    else:  # the grid reaches the end within rounding: end exactly at the total length
        s[-1] = total
    return s
