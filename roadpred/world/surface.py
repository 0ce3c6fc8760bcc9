"""What the road surface and its verges look like along the road: repairs, sealing, verge kinds, snow banks.

All positions are road (Frenet) coordinates: station ``s`` along the centreline and lateral offset
(left positive) from it, as in :mod:`roadpred.world.road`. The layout is drawn from its own random
stream (the ``"surface"`` component of :mod:`roadpred.rng`), so adding it changed no other draw.

Carriageway features (:class:`SurfaceFeatures`, thick polylines, every point at least
:data:`EDGE_MARGIN_M` inside the road border so that the label boundary stays the border):

- ``repair``: repaired strips of newer asphalt, either a whole lane (centre joint to the edge) or a
  utility trench 0.5..1.5 m wide, 10..100 m long (assumption: no published length distribution found);
- ``patch``: rectangular asphalt patches 0.5..4 m long and 0.5..2.5 m wide, lateral position uniform
  (the LTPP Distress Identification Manual, FHWA-HRT-13-092, 2014, distress 7, counts any replaced
  area over 0.1 m^2 as a patch; sizes are an assumption);
- ``crack_seal``: sealed cracks, bitumen overbands 5..10 cm wide (overband "band-aid" sealing, Smith and
  Romine 1999, FHWA-RD-99-147, 75..125 mm; recalled, to verify), transverse ones meandering across
  one or both lanes, longitudinal ones meandering near the centre joint;
- ``tar_line``: sealed joints, 3..8 cm wide: around every patch and repaired strip
  (``SurfaceConfig.tar_lines``), along the centre paving joint, and, on a concrete course, every
  transverse slab joint (``slab_length_m``; German concrete roads are jointed at about 5 m, ZTV
  Beton-StB: slab length at most 25 times the slab thickness; FHWA TA 5040.30 recommends at most
  4.6 m for plain jointed slabs; recalled, to verify) and the longitudinal centre joint.

Verges (:class:`VergeSegments`): each side is cut into segments of 20..200 m (assumption), each grass,
gravel or soil with the probabilities of ``RoadsideConfig.verge_gravel_fraction`` /
``verge_soil_fraction`` (grass the rest), so the expected share of each kind is its fraction.

Snow banks (:class:`SnowBanks`): where plowed snow lies (``RoadsideConfig.snow_banks``, or by default
where ``weather.snow_cover >= SNOW_BANK_COVER``), a low ridge on each verge in runs of 30..300 m
covering about :data:`SNOW_BANK_SHARE` of the length, 0.3..0.8 m high and 0.8..2 m wide at its
foot, 0.1..0.5 m outside the border (assumption: windrows a side-casting plow leaves), cut at junction
mouths.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.scene.road import RoadsideConfig, SurfaceConfig, WeatherConfig
from roadpred.world.junctions import JunctionFootprints

#: carriageway feature kinds (index = ``SurfaceFeatures.kind``)
FEATURE_KINDS = ("repair", "patch", "crack_seal", "tar_line")
#: verge kinds (index = ``VergeSegments.kind``)
VERGE_KINDS = ("grass", "gravel", "soil")
#: least distance of every feature point from the road border [m]
EDGE_MARGIN_M = 0.1
#: weather.snow_cover from which snow banks stand on the verges (when ``snow_banks`` is left out): the
#: renderer's lying-snow model (roadpred.sensors.nir.weather.snow_starts) covers the verge wholly from
#: 0.5 on, a continuous blanket that needs plowing
SNOW_BANK_COVER = 0.5
#: share of each side's length a snow bank runs along (the rest: gaps where the plow lifted)
SNOW_BANK_SHARE = 0.85
#: lateral step of a meandering transverse crack [m] and of a longitudinal one along s [m]
CRACK_STEP_M = 0.3
LONGITUDINAL_STEP_M = 1.0


@dataclass(frozen=True, eq=False)
class SurfaceFeatures:
    """Thick polylines on the carriageway, one row per feature.

    Attributes
    ----------
    kind : (K,) int          index into :data:`FEATURE_KINDS`
    width_m : (K,) float     full width of the band across its centre polyline [m]
    start : (K + 1,) int     feature ``i``'s points are ``s_m[start[i]:start[i + 1]]`` (at least two)
    s_m, lateral_m : (P,) float [m]   centre-polyline points in road coordinates
    """

    kind: np.ndarray
    width_m: np.ndarray
    start: np.ndarray
    s_m: np.ndarray
    lateral_m: np.ndarray

    def __len__(self) -> int:
        return len(self.kind)

    def polyline(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Stations (N,) and lateral offsets (N,) [m] of feature ``i``'s centre polyline."""
        sl = slice(int(self.start[i]), int(self.start[i + 1]))
        return self.s_m[sl], self.lateral_m[sl]

    def count(self, kind: str) -> int:
        return int((self.kind == FEATURE_KINDS.index(kind)).sum())


@dataclass(frozen=True, eq=False)
class VergeSegments:
    """Verge kinds in segments along each side (all arrays (V,)); segments of a side tile ``[0, length]``.

    ``side``: +1 left / -1 right; ``kind``: index into :data:`VERGE_KINDS`; ``s_start``, ``s_end`` [m].
    """

    side: np.ndarray
    kind: np.ndarray
    s_start: np.ndarray
    s_end: np.ndarray

    def __len__(self) -> int:
        return len(self.side)

    def kind_at(self, side: int, s: np.ndarray) -> np.ndarray:
        """Verge kind (N,) int on ``side`` at stations ``s`` (N,) [m]; grass where no segment lies."""
        s = np.asarray(s, dtype=float)
        sel = np.flatnonzero(self.side == side)
        out = np.zeros(s.shape, dtype=np.int64)
        if len(sel) == 0:
            return out
        j = np.clip(np.searchsorted(self.s_start[sel], s, side="right") - 1, 0, len(sel) - 1)
        inside = (s >= self.s_start[sel][j]) & (s <= self.s_end[sel][j])
        return np.where(inside, self.kind[sel][j], 0)

    def length_of(self, kind: str, side: int | None = None) -> float:
        sel = self.kind == VERGE_KINDS.index(kind)
        if side is not None:
            sel &= self.side == side
        return float((self.s_end[sel] - self.s_start[sel]).sum())


@dataclass(frozen=True, eq=False)
class SnowBanks:
    """Plowed snow ridges on the verges, one run per row (all arrays (B,)).

    ``side`` +1 / -1; ``s_start``, ``s_end`` [m]; ``offset_m``: distance of the inner foot outside the
    road border [m]; ``width_m``: foot width across [m]; ``height_m``: crest height [m].
    """

    side: np.ndarray
    s_start: np.ndarray
    s_end: np.ndarray
    offset_m: np.ndarray
    width_m: np.ndarray
    height_m: np.ndarray

    def __len__(self) -> int:
        return len(self.side)


@dataclass(frozen=True, eq=False)
class Surface:
    """The road's course material and everything laid out on the carriageway and its verges."""

    course: str
    features: SurfaceFeatures
    verges: VergeSegments
    banks: SnowBanks

    @staticmethod
    def empty() -> Surface:
        """A uniform asphalt road with grass verges (the world before this layout existed)."""
        z, zi = np.zeros(0), np.zeros(0, np.int64)
        return Surface(course="asphalt", features=SurfaceFeatures(zi, z, np.zeros(1, np.int64), z, z),
                       verges=VergeSegments(zi, zi, z, z), banks=SnowBanks(zi, z, z, z, z, z))

    def hashed_arrays(self) -> list[tuple[str, np.ndarray]]:
        """``(name, array)`` of the layout for :meth:`roadpred.world.world.World.geometry_sha256`."""
        out = [("surface.course", np.array([["asphalt", "concrete"].index(self.course)]))]
        for group in ("features", "verges", "banks"):
            rec = getattr(self, group)
            out += [(f"surface.{group}.{k}", v) for k, v in vars(rec).items()]
        return out


def snow_banks_on(cfg: RoadsideConfig, weather: WeatherConfig) -> bool:
    """Whether snow banks stand on the verges: ``cfg.snow_banks``, or by default lying snow of at least
    :data:`SNOW_BANK_COVER`."""
    return bool(cfg.snow_banks) if cfg.snow_banks is not None else weather.snow_cover >= SNOW_BANK_COVER


# ------------------------------------------------------------------------------------------ layout
class _Rows:
    """Features accumulated as (kind, width, s (N,), lateral (N,)); each band kept within ``+-limit_m``
    [m] laterally and ``[0, length_m]`` along the road."""

    def __init__(self, limit_m: float, length_m: float) -> None:
        self.limit, self.length = limit_m, length_m
        self.rows: list[tuple[int, float, np.ndarray, np.ndarray]] = []

    def add(self, kind: str, width_m: float, s: np.ndarray, lateral: np.ndarray) -> None:
        lim = self.limit - 0.5 * width_m
        self.rows.append((FEATURE_KINDS.index(kind), float(width_m), np.clip(np.asarray(s, float), 0.0, self.length),
                          np.clip(np.asarray(lateral, float), -lim, lim)))

    def band(self, kind: str, s0: float, s1: float, lat0: float, lat1: float, rng: np.random.Generator,
             tar_lines: bool) -> None:
        """A rectangle ``[s0, s1] x [lat0, lat1]`` (clipped inside the border), with tar lines on its edges."""
        lat0, lat1 = max(lat0, -self.limit), min(lat1, self.limit)
        self.add(kind, lat1 - lat0, np.array([s0, s1]), np.full(2, 0.5 * (lat0 + lat1)))
        if tar_lines:
            w = float(rng.uniform(0.03, 0.08))
            for lat in (lat0 + 0.5 * w, lat1 - 0.5 * w):
                self.add("tar_line", w, np.array([s0, s1]), np.full(2, lat))
            for s in (s0 + 0.5 * w, s1 - 0.5 * w):
                self.add("tar_line", w, np.full(2, s), np.array([lat0, lat1]))

    def features(self) -> SurfaceFeatures:
        n = [len(r[2]) for r in self.rows]
        cat = (lambda i: np.concatenate([r[i] for r in self.rows]) if self.rows else np.zeros(0))  # noqa: E731
        return SurfaceFeatures(**_frozen(
            kind=np.array([r[0] for r in self.rows], dtype=np.int64), width_m=np.array([r[1] for r in self.rows]),
            start=np.concatenate([[0], np.cumsum(n)]).astype(np.int64), s_m=cat(2), lateral_m=cat(3)))


def _frozen(**arrays) -> dict:
    for a in arrays.values():
        a.setflags(write=False)
    return arrays


def _runs(length_m: float, fraction: float, lo: float, hi: float, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Random runs of ``lo..hi`` m covering about ``fraction`` of ``[0, length_m]`` (gaps scaled to match)."""
    if fraction <= 0.0:
        return []
    if fraction >= 1.0:
        return [(0.0, length_m)]
    out, s = [], float(rng.uniform(0.0, 0.5 * (lo + hi) * (1.0 - fraction) / fraction))  # within a mean gap
    while s < length_m:
        run = float(rng.uniform(lo, hi))
        out.append((s, min(length_m, s + run)))
        s += run + run * (1.0 - fraction) / fraction * float(rng.uniform(0.5, 1.5))
    return out


def _repairs(rows: _Rows, cfg: SurfaceConfig, length_m: float, half_m: float, rng: np.random.Generator) -> None:
    """Repaired strips (lane-wide or trenches) and patches, each with its tar lines."""
    for _ in range(rng.poisson(cfg.repairs_per_km * length_m / 1000.0)):
        s0 = float(rng.uniform(0.0, length_m))
        s1 = min(length_m, s0 + float(rng.uniform(10.0, 100.0)))
        if rng.random() < 0.5:  # a whole lane, centre joint to the border
            side = 1.0 if rng.random() < 0.5 else -1.0
            lat0, lat1 = sorted((0.0, side * half_m))
        else:  # a trench
            w = float(rng.uniform(0.5, 1.5))
            c = float(rng.uniform(-half_m + 0.5 * w, half_m - 0.5 * w))
            lat0, lat1 = c - 0.5 * w, c + 0.5 * w
        rows.band("repair", s0, s1, lat0, lat1, rng, cfg.tar_lines)
    for _ in range(rng.poisson(cfg.patches_per_km * length_m / 1000.0)):
        s0 = float(rng.uniform(0.0, max(0.0, length_m - 4.0)))
        s1 = s0 + float(rng.uniform(0.5, 4.0))
        w = float(rng.uniform(0.5, 2.5))
        c = float(rng.uniform(-half_m + 0.5 * w, half_m - 0.5 * w))
        rows.band("patch", s0, s1, c - 0.5 * w, c + 0.5 * w, rng, cfg.tar_lines)


def _sealing(rows: _Rows, cfg: SurfaceConfig, length_m: float, half_m: float, rng: np.random.Generator) -> None:
    """Sealed cracks (transverse and longitudinal, meandering) and the sealed centre paving joint."""
    for _ in range(rng.poisson(cfg.crack_sealing_per_km * length_m / 1000.0)):
        s0 = float(rng.uniform(1.0, length_m - 1.0))
        both = rng.random() < 0.6  # across both lanes, else across one
        side = 1.0 if rng.random() < 0.5 else -1.0
        lat0, lat1 = (-half_m, half_m) if both else sorted((0.0, side * half_m))
        lat = np.linspace(lat0, lat1, max(2, int(np.ceil((lat1 - lat0) / CRACK_STEP_M)) + 1))
        slant = float(rng.uniform(-0.15, 0.15))  # ds per m of lateral
        walk = np.cumsum(rng.normal(0.0, 0.06, size=len(lat)))
        rows.add("crack_seal", float(rng.uniform(0.05, 0.10)), s0 + slant * (lat - lat0) + walk, lat)
    for a, b in _runs(length_m, cfg.longitudinal_sealing_fraction, 10.0, 60.0, rng):
        s = np.linspace(a, b, max(2, int(np.ceil((b - a) / LONGITUDINAL_STEP_M)) + 1))
        lat = float(rng.normal(0.0, 0.15)) + np.cumsum(rng.normal(0.0, 0.03, size=len(s)))
        rows.add("crack_seal", float(rng.uniform(0.05, 0.10)), s, np.clip(lat, -0.6, 0.6))
    for a, b in _runs(length_m, cfg.paving_joint_fraction, 50.0, 400.0, rng):
        lat = float(rng.uniform(-0.05, 0.05))
        rows.add("tar_line", float(rng.uniform(0.03, 0.08)), np.array([a, b]), np.full(2, lat))


def _concrete_joints(rows: _Rows, cfg: SurfaceConfig, length_m: float, half_m: float) -> None:
    """The sealed joints of a concrete course: transverse every slab, and the longitudinal centre joint."""
    w = 0.02  # sealed joint reservoir ~ 8..20 mm wide (assumption)
    for s in np.arange(cfg.slab_length_m, length_m, cfg.slab_length_m):
        rows.add("tar_line", w, np.full(2, s), np.array([-half_m, half_m]))
    rows.add("tar_line", w, np.array([0.0, length_m]), np.zeros(2))


def _verges(cfg: RoadsideConfig, length_m: float, rng: np.random.Generator) -> VergeSegments:
    """Verge kinds per side in segments of 20..200 m; consecutive segments of one kind merged."""
    p = np.array([1.0 - cfg.verge_gravel_fraction - cfg.verge_soil_fraction, cfg.verge_gravel_fraction,
                  cfg.verge_soil_fraction])
    p = np.clip(p, 0.0, None) / np.clip(p, 0.0, None).sum()
    rows: list[tuple[int, int, float, float]] = []
    for side in (-1, 1):
        s = 0.0
        while s < length_m:
            end = min(length_m, s + float(rng.uniform(20.0, 200.0)))
            kind = int(rng.choice(3, p=p))
            if rows and rows[-1][0] == side and rows[-1][1] == kind:
                rows[-1] = (side, kind, rows[-1][2], end)
            else:
                rows.append((side, kind, s, end))
            s = end
    col = (lambda i, dtype=float: np.array([r[i] for r in rows], dtype=dtype))  # noqa: E731
    return VergeSegments(**_frozen(side=col(0, np.int64), kind=col(1, np.int64), s_start=col(2), s_end=col(3)))


def _banks(on: bool, verge_width_m: float, length_m: float, rng: np.random.Generator,
           footprints: JunctionFootprints | None) -> SnowBanks:
    """Snow-bank runs per side (none when ``on`` is false), cut 2 m around every junction mouth."""
    rows = []
    for side in (-1, 1) if on else ():
        for a, b in _runs(length_m, SNOW_BANK_SHARE, 30.0, 300.0, rng):
            pieces = [(a, b)]
            if footprints is not None:
                for j in np.flatnonzero(footprints.side == side):
                    m0, m1 = float(footprints.mouth_start_m[j]) - 2.0, float(footprints.mouth_end_m[j]) + 2.0
                    pieces = [q for p0, p1 in pieces for q in ((p0, min(p1, m0)), (max(p0, m1), p1))
                              if q[1] - q[0] > 1.0]
            offset = float(rng.uniform(0.1, 0.5))
            width = min(float(rng.uniform(0.8, 2.0)), verge_width_m - offset)
            height = float(rng.uniform(0.3, 0.8))
            rows += [(side, p0, p1, offset, width, height) for p0, p1 in pieces if width > 0.3]
    col = (lambda i, dtype=float: np.array([r[i] for r in rows], dtype=dtype))  # noqa: E731
    return SnowBanks(**_frozen(side=col(0, np.int64), s_start=col(1), s_end=col(2), offset_m=col(3),
                               width_m=col(4), height_m=col(5)))


def build_surface(cfg: SurfaceConfig, roadside: RoadsideConfig, weather: WeatherConfig, length_m: float,
                  half_width_m: float, rng: np.random.Generator, footprints: JunctionFootprints | None = None
                  ) -> Surface:
    """Lay out the surface of a road of ``length_m`` [m] with borders at ``+-half_width_m`` [m].

    ``rng``: the world's ``"surface"`` stream; ``footprints``: junction mouths that snow banks leave open.
    Draw order is fixed (repairs and patches, sealing, verges, banks), so each config field moves only
    the draws after it.
    """
    limit = half_width_m - EDGE_MARGIN_M
    rows = _Rows(limit, length_m)
    _repairs(rows, cfg, length_m, limit, rng)
    _sealing(rows, cfg, length_m, limit, rng)
    if cfg.course == "concrete":
        _concrete_joints(rows, cfg, length_m, limit)
    verges = _verges(roadside, length_m, rng)
    banks = _banks(snow_banks_on(roadside, weather), roadside.verge_width_m, length_m, rng, footprints)
    return Surface(course=cfg.course, features=rows.features(), verges=verges, banks=banks)
