"""Lane markings as geometry with per-segment retroreflection dry, wet and in rain.

Markings are painted strips along the road, each a run ``[s_start, s_end]`` at a lateral offset (its
centre line) with a width and three coefficients of retroreflected luminance [mcd m^-2 lx^-1], as
EN 1436:2007+A1:2008 classifies road markings: ``R_L`` dry (classes R2..R5), ``RW`` in the condition
of wetness (measured 1 min after pouring water over the marking; RW1..RW6) and ``RR`` in the condition
of continuous wetting (a rain of 20 mm/h; RR1..RR6); the class minima are :data:`R_CLASSES`,
:data:`RW_CLASSES`, :data:`RR_CLASSES`. Lanes are measured between marking centres (so the edge lines
sit at ``+-lane_width_m``, the centre line at 0). Solid lines are cut into 3 m runs so that wear can
vary along them.

Marking systems (:data:`SYSTEMS`): *flat* paint or thermoplastic with drop-on glass beads, whose
beads drown in a water film (typically RW/RR class 0..1), and *structured* (profiled or agglomerate,
German "Typ II" of ZTV M 13), whose raised elements stay above the film and keep RW and RR. Each line
is laid in stretches of 100..400 m; a stretch is structured with probability
``MarkingsConfig.structured_share`` and draws its new coefficients uniformly inside its system's
ranges.

Wear, two separate measured effects:

- *retroreflection* falls with age along an exponential wear curve
  ``R(t) = R_new exp(-t (aadt / 5000) / tau)``, whose time constant ``tau`` of each system is set by
  its service life: the years a marking of ``REFERENCE_NEW_MCD`` takes to reach the in-service minimum
  ``IN_SERVICE_MIN_MCD`` (EN 1436 class R2, the replacement level of ZTV M 13 and of most US agencies)
  at 5000 vehicles/day; RW and RR fall with the same factor (their ratio to R_L is held: the beads
  wear off in all three conditions alike). The marking age is ``MarkingsConfig.age_years``, or when
  left out 1 year on a ``good`` road and a flat marking's service life on a ``worn`` one (a worn
  road is an old marking due for renewal). Each run scatters about the curve by a log-normal factor
  of ``RUN_SPREAD`` (the along-line variation of mobile retroreflectometer surveys).
- *paint area* is lost in patches: a slowly varying *paint remaining* field ``p(s)`` in [0, 1] per
  line (cubic interpolation of random knots every 15..60 m) decides which runs are gone (gaps,
  partial removal of dashes). ``good`` roads have ``p ~ 0.85..1``; ``worn`` roads have mean
  ``p ~ 1 - wear`` with long faded stretches; ``none`` has no paint at all. The paint that remains
  retroreflects as the wear curve says (``p`` does not scale it).

The pipeline can only learn about wear by looking at the rendered image. How the renderer uses the
three coefficients under the scene's weather: :func:`roadpred.sensors.nir.weather.marking_retro_mcd`.

Junctions: the solid edge line is interrupted across every junction mouth (between the tangent points
of its rounded corners, :mod:`roadpred.world.junctions`), as the German marking rules prescribe: the
edge line (Fahrbahnbegrenzung, StVO sign 295) ends where a side road or field access leaves (RMS-1
1993: interrupted at junctions and accesses; across a minor side road it may instead continue as a
broken line, which is not modelled). The paint is drawn first and cut afterwards, so a world without
junctions is unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.special import ndtri

from roadpred.scene.road import MarkingsConfig
from roadpred.world.junctions import JunctionFootprints

LINE_NAMES = ("right_edge", "centre", "left_edge")
SOLID_RUN_M = 3.0

#: EN 1436:2007+A1:2008 class minima of white markings [mcd m^-2 lx^-1]: R_L dry (Table 3), RW in the
#: condition of wetness (Table 4), RR in the condition of continuous wetting (Table 5); class 0 = no
#: requirement (below class 1)
R_CLASSES = {"R0": 0.0, "R1": 80.0, "R2": 100.0, "R3": 150.0, "R4": 200.0, "R5": 300.0}
RW_CLASSES = {"RW0": 0.0, "RW1": 25.0, "RW2": 35.0, "RW3": 50.0, "RW4": 75.0, "RW5": 100.0, "RW6": 150.0}
RR_CLASSES = {"RR0": 0.0, "RR1": 25.0, "RR2": 35.0, "RR3": 50.0, "RR4": 75.0, "RR5": 100.0, "RR6": 150.0}
#: in-service minimum of R_L (EN 1436 class R2; ZTV M 13 and most US agencies renew below it)
IN_SERVICE_MIN_MCD = 100.0
#: R_L of a new marking on which the service lives are quoted
REFERENCE_NEW_MCD = 300.0
#: traffic at which the service lives are quoted [vehicles/day]
REFERENCE_AADT = 5000.0
#: log-normal spread (sigma of ln R) of a run's coefficients about the wear curve
RUN_SPREAD = 0.15
#: length of a stretch laid with one marking system [m]
STRETCH_M = (100.0, 400.0)
#: default marking age of a good road [years]
GOOD_AGE_YEARS = 1.0


@dataclass(frozen=True)
class MarkingSystem:
    """A marking system's new coefficients (ranges [mcd m^-2 lx^-1]) and service life [years]."""

    name: str
    dry_new_mcd: tuple[float, float]
    wet_new_mcd: tuple[float, float]
    rain_new_mcd: tuple[float, float]
    service_life_years: float

    @property
    def tau_years(self) -> float:
        """Time constant of the exponential wear curve at :data:`REFERENCE_AADT` [years]."""
        return self.service_life_years / float(np.log(REFERENCE_NEW_MCD / IN_SERVICE_MIN_MCD))


#: flat paint / thermoplastic with drop-on beads: new R5 dry, RW0..RW1, RR0 (the beads drown)
FLAT = MarkingSystem("flat", (300.0, 450.0), (15.0, 35.0), (10.0, 25.0), 2.0)
#: structured / profiled / agglomerate ("Typ II"): new R4..R5 dry, RW3..RW5, RR2..RR4
STRUCTURED = MarkingSystem("structured", (250.0, 400.0), (50.0, 150.0), (35.0, 100.0), 5.0)
SYSTEMS = (FLAT, STRUCTURED)


def wear_factor(age_years: float, system: MarkingSystem, aadt: float = REFERENCE_AADT) -> float:
    """Retroreflection left after ``age_years`` [years] of ``aadt`` [vehicles/day] traffic, 0..1."""
    if age_years < 0.0 or aadt <= 0.0:
        raise ValueError(f"marking age must be >= 0 and aadt > 0, got {age_years!r}, {aadt!r}")
    return float(np.exp(-age_years * (aadt / REFERENCE_AADT) / system.tau_years))


def marking_age_years(cfg: MarkingsConfig) -> float:
    """The markings' age [years]: ``cfg.age_years``, else 1 year (good) or a flat marking's service life."""
    if cfg.age_years is not None:
        return float(cfg.age_years)
    return FLAT.service_life_years if cfg.quality == "worn" else GOOD_AGE_YEARS


@dataclass(frozen=True, eq=False)
class Markings:
    """All paint on the road, one row per run.

    Attributes
    ----------
    line : (M,) int
        Index into :data:`LINE_NAMES`.
    lateral_m : (M,) float [m]
        Offset of the run's centre line from the road centreline (left positive).
    s_start, s_end : (M,) float [m]
        Extent along the road centreline.
    width_m : (M,) float [m]
    retro_mcd : (M,) float [mcd m^-2 lx^-1]
        R_L dry of the run at its age (EN 1436 dry condition).
    wet_mcd : (M,) float [mcd m^-2 lx^-1]
        RW, the condition of wetness, at its age.
    rain_mcd : (M,) float [mcd m^-2 lx^-1]
        RR, continuous wetting (20 mm/h), at its age.
    new_retro_mcd : (M,) float [mcd m^-2 lx^-1]
        R_L dry the run had when new.
    system : (M,) int
        Index into :data:`SYSTEMS` (0 flat, 1 structured).
    """

    line: np.ndarray
    lateral_m: np.ndarray
    s_start: np.ndarray
    s_end: np.ndarray
    width_m: np.ndarray
    retro_mcd: np.ndarray
    wet_mcd: np.ndarray
    rain_mcd: np.ndarray
    new_retro_mcd: np.ndarray
    system: np.ndarray

    def __len__(self) -> int:
        return len(self.line)

    def painted_length_m(self, line: str | None = None) -> float:
        sel = np.ones(len(self), bool) if line is None else self.line == LINE_NAMES.index(line)
        return float((self.s_end[sel] - self.s_start[sel]).sum())


def _new_coefficients(mid_m: np.ndarray, length_m: float, share: float, rng: np.random.Generator
                      ) -> tuple[np.ndarray, np.ndarray]:
    """System index (N,) int and new (R_L, RW, RR) (N, 3) [mcd] of runs at stations ``mid_m`` (N,) [m].

    The line is laid in stretches of :data:`STRETCH_M`, each structured with probability ``share``.
    """
    edges = [0.0]
    while edges[-1] < length_m:
        edges.append(edges[-1] + float(rng.uniform(*STRETCH_M)))
    n = len(edges) - 1
    structured = rng.random(n) < share
    lo = np.array([[s.dry_new_mcd[0], s.wet_new_mcd[0], s.rain_new_mcd[0]] for s in SYSTEMS])
    hi = np.array([[s.dry_new_mcd[1], s.wet_new_mcd[1], s.rain_new_mcd[1]] for s in SYSTEMS])
    system = structured.astype(np.int64)
    coeff = lo[system] + (hi[system] - lo[system]) * rng.random((n, 3))
    k = np.clip(np.searchsorted(np.array(edges), mid_m, side="right") - 1, 0, n - 1)
    return system[k], coeff[k]


def _paint_field(length_m: float, mean: float, spread: float, rng: np.random.Generator):
    """Smooth random paint-remaining field p(s) in [0, 1] over [0, length_m]."""
    knots = [0.0]
    while knots[-1] < length_m:
        knots.append(knots[-1] + float(rng.uniform(15.0, 60.0)))
    values = np.clip(mean + spread * rng.uniform(-1.0, 1.0, size=len(knots)), 0.0, 1.0)
    return PchipInterpolator(np.array(knots), values)


def _runs(kind: str, length_m: float, cfg: MarkingsConfig, rng: np.random.Generator):
    if kind == "solid":
        starts = np.arange(0.0, length_m, SOLID_RUN_M)
        ends = np.minimum(starts + SOLID_RUN_M, length_m)
    else:
        period = cfg.dash_m + cfg.gap_m
        phase = float(rng.uniform(0.0, period))
        starts = np.arange(phase - period, length_m, period)
        ends = starts + cfg.dash_m
        starts = np.clip(starts, 0.0, length_m)
        ends = np.clip(ends, 0.0, length_m)
    keep = ends - starts > 1e-6
    return starts[keep], ends[keep]


def _cut_mouths(arrays: dict[str, np.ndarray], footprints: JunctionFootprints) -> dict[str, np.ndarray]:
    """Edge-line runs with every junction mouth on their side cut out (a run may split in two)."""
    keep: list[tuple[int, float, float]] = []  # (row, s_start, s_end)
    for r in range(len(arrays["line"])):
        line = LINE_NAMES[int(arrays["line"][r])]
        pieces = [(float(arrays["s_start"][r]), float(arrays["s_end"][r]))]
        if line != "centre":
            side = 1 if line == "left_edge" else -1
            for j in np.flatnonzero(footprints.side == side):
                a, b = float(footprints.mouth_start_m[j]), float(footprints.mouth_end_m[j])
                pieces = [q for p0, p1 in pieces for q in ((p0, min(p1, a)), (max(p0, b), p1)) if q[1] - q[0] > 1e-6]
        keep += [(r, p0, p1) for p0, p1 in pieces]
    rows = np.array([k[0] for k in keep], dtype=np.int64)
    out = {k: v[rows] for k, v in arrays.items()}
    out["s_start"] = np.array([k[1] for k in keep], dtype=float)
    out["s_end"] = np.array([k[2] for k in keep], dtype=float)
    return out


def build_markings(cfg: MarkingsConfig, length_m: float, lane_width_m: float, rng: np.random.Generator,
                   footprints: JunctionFootprints | None = None) -> Markings:
    """Lay the paint of a road of ``length_m`` [m] from the marking config.

    ``footprints`` (:func:`roadpred.world.junctions.junction_footprints`): the edge line is cut out
    across each junction mouth on its side; ``None`` or none: the paint as drawn. The marking systems
    and new coefficients come from a child stream of ``rng`` (:meth:`numpy.random.Generator.spawn`),
    so the geometry draws of ``rng`` are those of a world without them.
    """
    coeff_rng = rng.spawn(1)[0]
    names = ("line", "lateral_m", "s_start", "s_end", "width_m", "retro_mcd", "wet_mcd", "rain_mcd",
             "new_retro_mcd", "system")
    cols: dict[str, list[np.ndarray]] = {k: [] for k in names}
    age = marking_age_years(cfg)
    wear = np.array([wear_factor(age, s, cfg.aadt) for s in SYSTEMS])
    if cfg.quality != "none":
        lines = []
        if cfg.edge_lines:
            lines += [(0, -lane_width_m, "solid"), (2, lane_width_m, "solid")]
        if cfg.centre_line != "none":
            lines.append((1, 0.0, cfg.centre_line))
        for idx, lateral, kind in sorted(lines):
            starts, ends = _runs(kind, length_m, cfg, rng)
            if cfg.quality == "good":
                field = _paint_field(length_m, 0.93, 0.07, rng)
            else:
                field = _paint_field(length_m, 1.0 - cfg.wear, 0.45, rng)
            mid = 0.5 * (starts + ends)
            p = np.clip(field(mid), 0.0, 1.0)
            # a run survives where paint remains; a worn dash may also lose its ends (partial removal)
            alive = rng.random(len(mid)) < np.clip(1.6 * p, 0.0, 1.0)
            cut = (1.0 - p) * rng.uniform(0.0, 0.9, size=len(mid)) * (cfg.quality == "worn")
            head = cut * rng.random(len(mid))
            s0 = starts + (ends - starts) * head
            s1 = ends - (ends - starts) * (cut - head)
            alive &= s1 - s0 > 0.2
            # the run's scatter about the wear curve (log-normal, the same factor dry, wet and in rain)
            spread = np.exp(RUN_SPREAD * ndtri(np.clip(rng.random(len(mid)), 1e-6, 1.0 - 1e-6)))
            system, new = _new_coefficients(mid, length_m, cfg.structured_share, coeff_rng)
            aged = new * (wear[system] * spread)[:, None]
            n = int(alive.sum())
            cols["line"].append(np.full(n, idx, dtype=np.int64))
            cols["lateral_m"].append(np.full(n, lateral))
            cols["s_start"].append(s0[alive])
            cols["s_end"].append(s1[alive])
            cols["width_m"].append(np.full(n, cfg.line_width_m))
            for k, name in enumerate(("retro_mcd", "wet_mcd", "rain_mcd")):
                cols[name].append(aged[alive, k])
            cols["new_retro_mcd"].append(new[alive, 0])
            cols["system"].append(system[alive])
    ints = ("line", "system")
    arrays = {k: (np.concatenate(v) if v else np.zeros(0, dtype=np.int64 if k in ints else float)) for k, v in cols.items()}
    if footprints is not None and len(footprints) and len(arrays["line"]):
        arrays = _cut_mouths(arrays, footprints)
    for a in arrays.values():
        a.setflags(write=False)
    return Markings(**arrays)
