"""Low-poly meshes of the road users (cars, vans, trucks, pedestrians, cyclists) for the NIR renderer.

Every agent of :mod:`roadpred.world.traffic` gets one :class:`trimesh.Trimesh` in its own frame (x
forward, y left, z up, the bottom centre of its ``length x width x height`` box at the origin), built
once and moved every frame like the box it replaces. Every vertex lies inside that box, so the traffic
model's footprint, the radar's scatterers and the labels agree; the whole mesh carries the agent's
class id (the label pass colours whole meshes), so labels stay exact.

Each mesh is a union of convex parts (:func:`agent_parts`), each part the convex hull of a few corner
points (closed, wound outwards: the label pass culls back faces). Parts that touch the outside never
share a plane with another part's outer face (housings, plates and reflectors stand 5-15 mm proud of
the body), so no face fights another in the depth buffer. The vertex colours encode the materials
as in :mod:`roadpred.sensors.nir.meshes` (:func:`~roadpred.sensors.nir.meshes.encode_attributes`): albedo,
retroreflection, and normal code 0 ("up") for faces within ~25 deg of horizontal (roofs, bonnets, as
the old box's top) or :data:`~roadpred.sensors.nir.meshes.FACING_CODE` (faces the lamps) for the rest.

Parts per kind (lengths along the body scale with the box, parts of fixed size such as tyres, lamps and
plates do not; rows of docs/realism.md give the figures):

- car and van: four tyres (octagonal prisms), the lower body (a chamfered side profile extruded
  across the width), the cabin with glass (a trapezoid greenhouse narrowing upwards, roof slab in
  body paint), headlamp and tail-lamp housings, front and rear licence plates (520 x 110 mm, EU) and
  two rear reflex reflectors in the bumper (ECE R48: 250-900 mm above the road, outer edge within
  400 mm of the side);
- truck: cab with windscreen and side windows, bumper with headlamps and front plate, chassis,
  box body, two or three axles, the rear under-run guard (ECE R58: lower edge at most 550 mm above
  the road, section at least 100 mm, within 300 mm of the rear) with the rear reflectors on it, tail
  lamps, rear plate and amber side marker reflectors (ECE R48: the first within 3 m of the front,
  at most 3 m apart, the last within 1 m of the rear);
- pedestrian: legs in mid stride, torso, arms, neck, head (no retroreflective strips);
- cyclist: two wheels as rings of thin bars, a diamond frame of thin bars, handlebar, front and rear
  lamps, a rear reflector, and the rider (legs on the pedals, torso leaning forward, arms, head).

Body paint is drawn per agent (:func:`paint_albedo`, from the seeded generator the renderer passes:
:func:`roadpred.sensors.nir.look.render_stream` sub-key 5): a colour by the fleet's colour shares, then
its NIR reflectance within that colour's measured range (:data:`PAINT_COLOURS`).

The lamps of :mod:`roadpred.sensors.nir.lights` sit on the housings built here: both read
:func:`lamp_points`.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from roadpred.sensors.nir import meshes as mm
from roadpred.sensors.nir.materials import ALBEDO_RANGES, Materials
from roadpred.world.traffic import AGENT_KINDS

#: mesh kinds built here (``van``: for a traffic model that has vans; roadpred.world.traffic has none yet)
KINDS = ("car", "van", "truck", "pedestrian", "cyclist")
#: fleet colour shares and NIR (~850 nm) diffuse reflectance range of each colour's paint:
#: (colour, share, (low, high)); shares: Axalta Global Automotive Color Popularity Report 2019 (recalled;
#: to verify); reflectances: Levinson et al. 2011, Applied Energy 88:4343 (spectral reflectance of
#: conventional car paints) and Levinson, Berdahl & Akbari 2005, Sol. Energy Mater. Sol. Cells 89:319
#: (pigments at 850 nm: TiO2 white high, carbon black low, red iron oxide and organic reds high,
#: blues mid) (recalled; to verify)
PAINT_COLOURS = (
    ("white", 0.38, (0.65, 0.85)),
    ("black", 0.19, (0.04, 0.10)),
    ("grey", 0.15, (0.15, 0.35)),
    ("silver", 0.10, (0.45, 0.65)),
    ("blue", 0.07, (0.25, 0.55)),
    ("red", 0.07, (0.40, 0.70)),
    ("other", 0.04, (0.30, 0.60)),
)
#: sub-key of :func:`roadpred.sensors.nir.look.render_stream` whose per-agent generators draw the paint
PAINT_STREAM_KEY = 5
#: faces whose normal is within this of straight up get the "up" code (roofs), the rest "faces the lamps"
UP_NORMAL_Z = 0.9
#: front lamp (headlamp) centre height above the road per kind [m] (ECE R48 dipped beam: 500-1200 mm)
HEAD_LAMP_HEIGHT_M = {"car": 0.65, "van": 0.8, "truck": 0.95, "pedestrian": None, "cyclist": 1.0}
#: tail-lamp centre height per kind [m] (ECE R48 rear position lamps: 350-1500 mm)
TAIL_LAMP_HEIGHT_M = {"car": 0.8, "van": 0.9, "truck": 1.2, "pedestrian": None, "cyclist": 0.8}
#: lateral inset of the lamp centres from the box's side [m] (cars, vans, trucks)
HEAD_LAMP_INSET_M, TAIL_LAMP_INSET_M = 0.2, 0.15
#: lamp housing half extents: height, width [m]
LAMP_HALF_H_M, LAMP_HALF_W_M = 0.07, 0.14
#: how far the body's front and rear faces stand inside the box (the housings reach the box) [m]
BODY_INSET_M = 0.015
#: hub height / tyre radius of an octagonal tyre standing on a flat (touching the road)
ROLL_FLAT = float(np.cos(np.pi / 8))
#: the cyclist's front lamp (on the handlebar) and rear lamp (under the saddle): x [m] in the agent frame
CYCLE_HEAD_X_M, CYCLE_TAIL_X_M = 0.42, -0.33


# ----------------------------------------------------------------------------------------- lamps
def lamp_points(kind: str | int, length_m: float, width_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Front (headlamp) and tail-lamp centres (M, 3) [m] in the agent frame, on the housings' outer faces.

    ``kind``: a name of :data:`KINDS` or an index into ``roadpred.world.traffic.AGENT_KINDS``.
    Pedestrians carry none ((0, 3) arrays); cyclists one each, on the bike's axis.
    """
    name = AGENT_KINDS[int(kind)] if not isinstance(kind, str) else kind
    head_h, tail_h = HEAD_LAMP_HEIGHT_M[name], TAIL_LAMP_HEIGHT_M[name]
    if head_h is None:
        return np.zeros((0, 3)), np.zeros((0, 3))
    if name == "cyclist":
        return np.array([[CYCLE_HEAD_X_M, 0.0, head_h]]), np.array([[CYCLE_TAIL_X_M, 0.0, tail_h]])
    head_y, tail_y = 0.5 * width_m - HEAD_LAMP_INSET_M, 0.5 * width_m - TAIL_LAMP_INSET_M
    head = np.array([[0.5 * length_m, side * head_y, head_h] for side in (1.0, -1.0)])
    tail = np.array([[-0.5 * length_m, side * tail_y, tail_h] for side in (1.0, -1.0)])
    return head, tail


# ------------------------------------------------------------------------------------- primitives
def _hull(points) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of ``points`` (N, 3): vertices (N, 3) (interior ones unreferenced), faces (F, 3) wound
    outwards (counter-clockwise seen from outside)."""
    v = np.asarray(points, dtype=float)
    hull = ConvexHull(v)
    faces = hull.simplices.astype(np.int64)
    n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    inward = np.einsum("ij,ij->i", n, hull.equations[:, :3]) < 0.0
    faces[inward] = faces[inward][:, ::-1]
    return v, faces


def _box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box between corners ``lo`` and ``hi`` (3,) [m]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    bits = np.array([[(c >> 0) & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], dtype=float)
    return _hull(lo + bits * (hi - lo))


def _prism_y(profile_xz, y0: float, y1: float) -> tuple[np.ndarray, np.ndarray]:
    """A convex side profile (K, 2) of (x, z) [m] extruded across ``y0..y1`` [m]."""
    p = np.asarray(profile_xz, float)
    return _hull(np.concatenate([np.column_stack([p[:, 0], np.full(len(p), y), p[:, 1]]) for y in (y0, y1)]))


def _wheel(x: float, y: float, z: float, radius: float, width: float, sides: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A tyre: regular ``sides``-gon prism about the y axis through (x, y, z), ``width`` across [m]."""
    a = (np.arange(sides) + 0.5) * 2.0 * np.pi / sides
    return _prism_y(np.column_stack([x + radius * np.cos(a), z + radius * np.sin(a)]), y - 0.5 * width, y + 0.5 * width)


def _bar(p0, p1, t_a: float, t_b: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A straight bar from ``p0`` to ``p1`` (3,) [m] with a rectangular section ``t_a x t_b`` [m].

    The ``t_b`` side runs along y for bars in the x-z plane (lateral width), else along z.
    """
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    ref = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    a = np.cross(d, ref)
    a /= np.linalg.norm(a)
    b = np.cross(a, d)
    ha, hb = 0.5 * t_a, 0.5 * (t_a if t_b is None else t_b)
    pts = [p + sa * ha * a + sb * hb * b for p in (p0, p1) for sa in (-1, 1) for sb in (-1, 1)]
    return _hull(pts)


def _head(centre, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """A head: an icosahedron (20 faces) of circumradius ``radius`` [m] about ``centre`` (3,)."""
    ico = trimesh.creation.icosahedron()
    v = np.asarray(ico.vertices, float)
    v = v / np.linalg.norm(v, axis=1, keepdims=True) * radius + np.asarray(centre, float)
    return _hull(v)


# ----------------------------------------------------------------------------------------- paint
def paint_ranges() -> list[tuple[float, float, float]]:
    """(share, low, high) of each :data:`PAINT_COLOURS` colour, its range clipped into the cited vehicle
    paint range ``materials.ALBEDO_RANGES["vehicle_albedo"]`` (so no draw leaves it)."""
    lo_all, hi_all = ALBEDO_RANGES["vehicle_albedo"]
    out = []
    for _, share, (lo, hi) in PAINT_COLOURS:
        lo_c, hi_c = min(max(lo, lo_all), hi_all), max(min(hi, hi_all), lo_all)
        out.append((share, lo_c, max(lo_c, hi_c)))
    return out


def paint_albedo(rng: np.random.Generator) -> float:
    """One vehicle's body paint NIR reflectance: a colour by :data:`PAINT_COLOURS` share, then uniform
    within its (clipped, :func:`paint_ranges`) range: two draws from ``rng``."""
    ranges = paint_ranges()
    shares = np.array([share for share, _, _ in ranges])
    k = int(np.searchsorted(np.cumsum(shares) / shares.sum(), rng.random(), side="right"))
    _, lo, hi = ranges[min(k, len(ranges) - 1)]
    return float(rng.uniform(lo, hi))


# ----------------------------------------------------------------------------------------- parts
def _lamps_and_plates(name: str, length: float, width: float, m: Materials, paint: float) -> list:
    """Headlamp and tail-lamp housings, licence plates and rear reflectors of a car or van."""
    half_l, half_w = 0.5 * length, 0.5 * width
    head, tail = lamp_points(name, length, width)
    lamp = (LAMP_HALF_H_M, LAMP_HALF_W_M)
    parts = []
    for p in head:
        parts.append((*_box([half_l - 0.10, p[1] - lamp[1], p[2] - lamp[0]], [half_l, p[1] + lamp[1], p[2] + lamp[0]]),
                      m.vehicle_glass_albedo, 0.0))
    for p in tail:
        parts.append((*_box([-half_l, p[1] - 0.6 * lamp[1], p[2] - lamp[0]], [-half_l + 0.10, p[1] + 0.6 * lamp[1],
                                                                              p[2] + lamp[0]]),
                      m.vehicle_glass_albedo, 0.0))
    plate_front_z, plate_rear_z = 0.38, 0.55  # plate centres [m] (EU: lower edge >= 0.3 m, upper <= 1.2 m)
    for x0, x1, z in ((half_l - 0.05, half_l - 0.005, plate_front_z), (-half_l + 0.005, -half_l + 0.05, plate_rear_z)):
        parts.append((*_box([x0, -0.26, z - 0.055], [x1, 0.26, z + 0.055]), m.plate_albedo, m.plate_retro_mcd))
    for side in (1.0, -1.0):  # rear reflex reflectors in the bumper
        y = side * (half_w - 0.15)
        parts.append((*_box([-half_l + 0.005, y - 0.05, 0.47], [-half_l + 0.05, y + 0.05, 0.52]),
                      m.reflector_albedo, m.vehicle_reflector_retro_mcd))
    return parts


def car_parts(length: float, width: float, height: float, m: Materials, paint: float, van: bool = False) -> list:
    """Parts ``(vertices (V, 3), faces (F, 3), albedo, retro_mcd)`` of a car (or a van: a taller one-box body)."""
    half_l, half_w = 0.5 * length, 0.5 * width
    r, tw = (0.34, 0.21) if van else (0.31, 0.2)
    zc = 0.18  # ground clearance of the body [m]
    zb = (0.5 if van else 0.62) * height  # belt line [m]
    xf, xr = half_l - BODY_INSET_M, -half_l + BODY_INSET_M
    parts = []
    axle_f, axle_r = half_l - 0.19 * length, -half_l + 0.21 * length
    for x in (axle_f, axle_r):
        for side in (1.0, -1.0):
            parts.append((*_wheel(x, side * (half_w - 0.01 - 0.5 * tw), r * ROLL_FLAT, r, tw), m.tyre_albedo, 0.0))
    nose = 0.1 * length if van else 0.055 * length
    lower = [(xr + 0.12, zc), (xf - 0.2, zc), (xf, zc + 0.2), (xf, zb - 0.1), (xf - nose, zb), (xr + 0.1, zb),
             (xr, zb - 0.1), (xr, zc + 0.1)]
    parts.append((*_prism_y(lower, -(half_w - 0.02), half_w - 0.02), paint, 0.0))
    roof_z = height - 0.05
    if van:
        front_bot, rear_bot, front_top, rear_top = xf - nose - 0.05, xr + 0.02, xf - nose - 0.6, xr + 0.05
    else:
        front_bot, rear_bot = half_l - 0.36 * length, -half_l + 0.13 * length
        front_top, rear_top = front_bot - 0.22 * length, rear_bot + 0.1 * length
    wb, wt = half_w - 0.06, half_w - (0.08 if van else 0.2)
    cabin = [(x, s * w, z) for x, z, w in ((front_bot, zb - 0.02, wb), (rear_bot, zb - 0.02, wb),
                                           (front_top, roof_z, wt), (rear_top, roof_z, wt)) for s in (1.0, -1.0)]
    parts.append((*_hull(cabin), m.vehicle_glass_albedo, 0.0))
    roof = [(x, s * (wt + 0.01), z) for x in (front_top + 0.01, rear_top - 0.01) for z in (roof_z, height)
            for s in (1.0, -1.0)]
    parts.append((*_hull(roof), paint, 0.0))
    if van:  # the cargo sides above the belt: body paint over the rear part of the greenhouse
        parts.append((*_box([xr + 0.03, -(half_w - 0.055), zb - 0.02], [front_bot - 1.2, half_w - 0.055, roof_z - 0.01]),
                      paint, 0.0))
    return parts + _lamps_and_plates("van" if van else "car", length, width, m, paint)


def truck_parts(length: float, width: float, height: float, m: Materials, paint: float, box_paint: float) -> list:
    """Parts of a rigid truck: cab, bumper, chassis, box body, axles, under-run guard, lamps, reflectors."""
    half_l, half_w = 0.5 * length, 0.5 * width
    cab_len, cab_top = 2.3, height - 0.3
    cab_x0 = half_l - cab_len
    glass, plate, refl = m.vehicle_glass_albedo, m.plate_albedo, m.vehicle_reflector_retro_mcd
    parts = [
        (*_box([cab_x0, -(half_w - 0.02), 0.45], [half_l - 0.02, half_w - 0.02, cab_top]), paint, 0.0),  # cab
        (*_box([half_l - 0.1, -(half_w - 0.15), 1.7], [half_l - 0.01, half_w - 0.15, cab_top - 0.4]), glass, 0.0),
        (*_box([half_l - 0.3, -(half_w - 0.03), 0.45], [half_l - 0.01, half_w - 0.03, 1.15]), paint, 0.0),
        (*_box([-half_l + 0.25, -0.5, 0.55], [cab_x0 + 0.1, 0.5, 1.1]), m.tyre_albedo, 0.0),  # chassis
        (*_box([-half_l + BODY_INSET_M, -(half_w - 0.015), 1.1], [cab_x0 - 0.15, half_w - 0.015, height]), box_paint, 0.0),
        (*_box([-half_l + 0.2, -(half_w - 0.1), 0.42], [-half_l + 0.3, half_w - 0.1, 0.55]), m.guardrail_albedo, 0.0),  # R58 guard
        (*_box([half_l - 0.04, -0.26, 0.5], [half_l - 0.005, 0.26, 0.61]), plate, m.plate_retro_mcd),
        (*_box([-half_l + 0.005, -0.26, 0.9], [-half_l + 0.05, 0.26, 1.01]), plate, m.plate_retro_mcd),
    ]
    for side in (1.0, -1.0):
        parts.append((*_box([half_l - 1.4, side * (half_w - 0.1), 1.8], [half_l - 0.3, side * (half_w - 0.01),
                                                                          cab_top - 0.6]), glass, 0.0))
        parts.append((*_bar([-half_l + 0.25, side * 0.45, 0.5], [-half_l + 0.25, side * 0.45, 1.1], 0.08), m.guardrail_albedo, 0.0))
        y = side * (half_w - 0.3)
        parts.append((*_box([-half_l + 0.17, y - 0.06, 0.445], [-half_l + 0.21, y + 0.06, 0.525]), m.reflector_albedo, refl))
    axles = [half_l - 1.3] + ([-half_l + 2.0, -half_l + 3.35] if length >= 10.0 else [-half_l + 2.4])
    for x in axles:
        for side in (1.0, -1.0):
            parts.append((*_wheel(x, side * (half_w - 0.2), 0.5 * ROLL_FLAT, 0.5, 0.3), m.tyre_albedo, 0.0))
    head, tail = lamp_points("truck", length, width)
    for p in head:
        parts.append((*_box([half_l - 0.1, p[1] - LAMP_HALF_W_M, p[2] - LAMP_HALF_H_M],
                            [half_l, p[1] + LAMP_HALF_W_M, p[2] + LAMP_HALF_H_M]), glass, 0.0))
    for p in tail:
        parts.append((*_box([-half_l, p[1] - 0.1, p[2] - LAMP_HALF_H_M], [-half_l + 0.1, p[1] + 0.1, p[2] + LAMP_HALF_H_M]),
                      glass, 0.0))
    # amber side marker reflectors (ECE R48): from 2 m behind the front to 0.8 m before the rear, <= 3 m apart
    xs = np.linspace(half_l - 2.0, -half_l + 0.8, int(np.ceil((length - 2.8) / 3.0)) + 1)
    for x in xs:
        z = 0.8 if x > cab_x0 else 1.16
        for side in (1.0, -1.0):
            y_in, y_out = side * (half_w - 0.03), side * half_w
            parts.append((*_box([x - 0.04, min(y_in, y_out), z - 0.03], [x + 0.04, max(y_in, y_out), z + 0.03]),
                          m.reflector_albedo, refl))
    return parts


def pedestrian_parts(length: float, width: float, height: float, m: Materials) -> list:
    """Parts of a walking figure facing +x: legs in mid stride, torso, arms, neck, head (clothing albedo)."""
    h, a = height, m.vru_albedo
    hip, shoulder = 0.52 * h, 0.81 * h
    stride = min(0.5 * length - 0.07, 0.16)
    head_r = min(0.11, 0.065 * h)
    return [
        (*_bar([0.0, 0.09, hip], [stride, 0.1, 0.016], 0.13), a, 0.0),
        (*_bar([0.0, -0.09, hip], [-stride + 0.02, -0.1, 0.016], 0.13), a, 0.0),
        (*_box([-0.11, -0.17, hip - 0.05], [0.11, 0.17, shoulder]), a, 0.0),
        (*_bar([0.0, 0.2, shoulder - 0.03], [-0.6 * stride, 0.21, 0.47 * h], 0.08), a, 0.0),
        (*_bar([0.0, -0.2, shoulder - 0.03], [0.6 * stride, -0.21, 0.47 * h], 0.08), a, 0.0),
        (*_bar([0.0, 0.0, shoulder - 0.05], [0.0, 0.0, h - 1.6 * head_r], 0.1), a, 0.0),
        (*_head([0.0, 0.0, h - head_r], head_r), a, 0.0),
    ]


def cyclist_parts(length: float, width: float, height: float, m: Materials, paint: float) -> list:
    """Parts of a cyclist facing +x: wheel rings and frame of thin bars, lamps, reflector, rider."""
    r_ring, hub_z, t = 0.32, 0.345, 0.035  # 700c wheel: tyre centreline radius, hub height, tyre width [m]
    hub_x = min(0.52, 0.5 * length - 0.38)
    parts = []
    for x in (-hub_x, hub_x):
        ang = np.arange(9) * 2.0 * np.pi / 8
        ring = np.column_stack([x + r_ring * np.cos(ang), np.zeros(9), hub_z + r_ring * np.sin(ang)])
        parts += [(*_bar(ring[i], ring[i + 1], t, t), m.tyre_albedo, 0.0) for i in range(8)]
    bb, seat, head_top, head_bot = (-0.05, 0.0, 0.30), (-0.2, 0.0, 0.85), (0.36, 0.0, 0.86), (0.4, 0.0, 0.72)
    rear_hub, front_hub = (-hub_x, 0.0, hub_z), (hub_x, 0.0, hub_z)
    for p0, p1 in ((rear_hub, bb), (bb, seat), (seat, head_top), (head_top, head_bot), (bb, head_bot),
                   (head_bot, front_hub), (seat, rear_hub), (head_top, (0.35, 0.0, 0.98))):
        parts.append((*_bar(p0, p1, 0.03), paint, 0.0))
    parts.append((*_bar((0.35, -0.22, 0.99), (0.35, 0.22, 0.99), 0.03), paint, 0.0))  # handlebar
    head, tail = lamp_points("cyclist", length, width)
    hx, _, hz = head[0]
    tx, _, tz = tail[0]
    parts.append((*_box([hx - 0.06, -0.04, hz - 0.04], [hx, 0.04, hz + 0.04]), m.vehicle_glass_albedo, 0.0))
    parts.append((*_bar((seat[0], 0.0, seat[2]), (tx + 0.03, 0.0, tz), 0.025), paint, 0.0))  # lamp bracket
    parts.append((*_box([tx, -0.03, tz - 0.03], [tx + 0.05, 0.03, tz + 0.03]), m.vehicle_glass_albedo, 0.0))
    parts.append((*_box([tx + 0.01, -0.04, tz - 0.12], [tx + 0.05, 0.04, tz - 0.06]), m.reflector_albedo,
                  m.vehicle_reflector_retro_mcd))
    h, a = height, m.vru_albedo
    head_r = min(0.11, 0.065 * h)
    shoulder, hip = (0.18, 0.0, h - 0.33), (-0.17, 0.0, 0.97)
    for side in (1.0, -1.0):
        knee, foot = (0.12, side * 0.13, 0.62 if side > 0 else 0.52), (0.0 if side > 0 else -0.1, side * 0.15, 0.2)
        parts.append((*_bar((hip[0], side * 0.1, hip[2]), knee, 0.12), a, 0.0))
        parts.append((*_bar(knee, foot, 0.1), a, 0.0))
        parts.append((*_bar((shoulder[0], side * 0.18, shoulder[2]), (0.35, side * 0.2, 1.0), 0.08), a, 0.0))
    parts.append((*_bar(hip, shoulder, 0.22, 0.34), a, 0.0))  # torso, leaning forward
    parts.append((*_head((shoulder[0] + 0.07, 0.0, h - head_r), head_r), a, 0.0))
    return parts


def agent_parts(kind: str, length_m: float, width_m: float, height_m: float, materials: Materials,
                rng: np.random.Generator | None = None) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """The convex parts ``(vertices (V, 3) [m], faces (F, 3), albedo, retro_mcd)`` of one agent of ``kind``
    (:data:`KINDS`) in its own frame; ``rng``: draws the body paint (:func:`paint_albedo`; None: the
    sequence's ``materials.vehicle_albedo``)."""
    if kind not in KINDS:
        raise ValueError(f"agent kind must be one of {', '.join(KINDS)}, got {kind!r}")
    m = materials
    paint = paint_albedo(rng) if rng is not None else m.vehicle_albedo
    if kind in ("car", "van"):
        return car_parts(length_m, width_m, height_m, m, paint, van=kind == "van")
    if kind == "truck":
        box_paint = paint_albedo(rng) if rng is not None else m.vehicle_albedo
        return truck_parts(length_m, width_m, height_m, m, paint, box_paint)
    if kind == "pedestrian":
        return pedestrian_parts(length_m, width_m, height_m, m)
    return cyclist_parts(length_m, width_m, height_m, m, paint)


def agent_mesh(kind: str | int, length_m: float, width_m: float, height_m: float, materials: Materials,
               rng: np.random.Generator | None = None) -> trimesh.Trimesh:
    """One agent's mesh in its own frame (x forward, bottom centre at the origin), vertex colours encoded.

    ``kind``: a name of :data:`KINDS` or an index into ``roadpred.world.traffic.AGENT_KINDS``. Every
    triangle has its own three vertices (flat attributes per face); the normal code is 0 for faces
    pointing up (``n_z > UP_NORMAL_Z``) and :data:`~roadpred.sensors.nir.meshes.FACING_CODE` otherwise.
    """
    name = AGENT_KINDS[int(kind)] if not isinstance(kind, str) else kind
    verts, cols = [], []
    for v, f, albedo, retro in agent_parts(name, length_m, width_m, height_m, materials, rng):
        tri = v[f]  # (F, 3, 3)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        up = n[:, 2] > UP_NORMAL_Z * np.linalg.norm(n, axis=1)
        code = np.repeat(np.where(up, 0, mm.FACING_CODE).astype(np.uint8), 3)
        verts.append(tri.reshape(-1, 3))
        cols.append(mm.encode_attributes(np.full(len(code), albedo), np.full(len(code), retro), code))
    vertices = np.concatenate(verts)
    faces = np.arange(len(vertices), dtype=np.int64).reshape(-1, 3)
    return trimesh.Trimesh(vertices=vertices, faces=faces, vertex_colors=np.concatenate(cols), process=False)
