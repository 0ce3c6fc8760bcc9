"""Low-polygon scene meshes of a :class:`~roadpred.world.world.World` for the NIR renderer.

Every mesh is a :class:`trimesh.Trimesh` (built with ``process=False``, so vertices are exactly the
ones given) whose vertex colours do not hold a colour but the *material attributes* the NIR shading in
:mod:`roadpred.sensors.nir.renderer` needs (decode them with :func:`decode_attributes`):

=======  ==================================================================================
R        diffuse NIR reflectance (albedo) ``rho`` in [0, 1], ``R = round(255 rho)``
G        coefficient of retroreflected luminance ``R_L`` [mcd m^-2 lx^-1] in log encoding,
         ``G = round(255 ln(1 + R_L / RETRO_KNEE_MCD) / ln(1 + RETRO_MAX_MCD / RETRO_KNEE_MCD))``
         (steps of 3.3 % above the knee, so grounds of ~10 mcd and sheeting of ~30000 both fit)
B        surface normal code: 0 = up (the ground), 1..254 = a vertical face whose outward normal
         has the world azimuth ``(B - 1) / 254 * 2 pi`` (CCW from east), 255 = "faces the
         lamps" (moving objects, whose azimuth changes every frame)
A        ground: lateral offset from the centreline, ``A = round(128 + LATERAL_CODE_PER_M * lateral_m)``
         clipped to 0..255 (+-8 m; lying snow keeps the wheel tracks clear); other surfaces 255
=======  ==================================================================================

Static geometry is cut into chunks of :data:`CHUNK_M` metres of road station so the renderer can
hide chunks far from the camera; each chunk holds one mesh per class id (docs/frames.md), because the label
pass colours whole meshes.

Geometry (lateral offsets from the centreline, left positive, as in :mod:`roadpred.world.road`):

- road surface: one quad strip between the two road borders, vertices exactly on
  ``Road.curve_points('left_border' / 'right_border')`` every ``ds_m`` at the centreline height (no
  cross slope), so projected borders and the label boundary agree; asphalt, or concrete
  (``world.surface.course``);
- surface features (:mod:`roadpred.world.surface`: repairs, patches, crack sealing, tar lines and the
  joints of a concrete course): thin bands :data:`FEATURE_LIFT_M` above the road (below the
  markings), label "road", ground code and lateral alpha; every point at least
  ``surface.EDGE_MARGIN_M`` inside the border, more than a lift's parallax (``h |lateral| / H`` <
  3 cm), so the label boundary stays the border;
- markings: one strip per run, :data:`MARKING_LIFT_M` above the road, label "road";
- verge and field: strips from each border outwards, coplanar with the road at the border (the
  label boundary is the border itself), out to :data:`FIELD_M` (less on the inside of tight curves,
  so the strip does not fold over itself); the verge in segments of its kind (grass, gravel, soil,
  ``world.surface.verges``) cut on the road's station grid;
- snow banks (``world.surface.banks``): a ridge on the verge, sloped faces coded as vertical faces of
  reduced albedo (:func:`_snow_banks`), a flat ground-coded crest, label background;
- guardrails: a vertical band 0.45..0.75 m; curbs: a vertical face on the border plus a top strip;
- posts (box plus a reflector box near the top), signs (pole plus plate with retroreflection),
  trees (trunk and crown boxes, class background), buildings (boxes); all are yaw-aligned with the
  road at their station and stand on the centreline height there;
- junctions (:mod:`roadpred.world.junctions`): each side road's and driveway's pavement is one grid
  mesh, label "road", asphalt; its first row lies on the main road's border across the mouth
  (``MOUTH_OVERLAP_M`` inside it, so there is no gap), every vertex at the terrain height of its own
  station plus :data:`MARKING_LIFT_M` (above the coplanar verge and field: no z-fight); its alpha code
  is the offset from the junction's axis (lying snow keeps its wheel tracks clear too);
- vehicles and VRUs: one low-poly mesh per agent inside its box (:mod:`roadpred.sensors.nir.agent_meshes`),
  built once and moved every frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from roadpred.sensors.nir import weather as nw
from roadpred.sensors.nir.materials import Materials
from roadpred.world.junctions import frenet_near, junction_geometry
from roadpred.world.roadside import KINDS, LINEAR_KINDS
from roadpred.world.surface import FEATURE_KINDS, VERGE_KINDS

#: road-station length of one static chunk [m]
CHUNK_M = 50.0
#: height of marking strips above the road surface [m] (depth-buffer safe to ~300 m)
MARKING_LIFT_M = 0.01
#: height of each surface feature kind above the road [m], below the markings. Depth-buffer safety: a
#: lift ``h`` seen from the camera height ``H`` (~1.3 m) at range ``z`` separates the two surfaces by
#: ``~h z / H`` along the ray, 0.35 m for the 1.5 mm between layers at 300 m, against a 24-bit depth
#: step of ``z^2 / (znear 2^24)`` = 0.018 m there (znear 0.3 m). Features of one layer that overlap
#: carry identical attributes, so their z-fight cannot show.
FEATURE_LIFT_M = {"repair": 0.003, "patch": 0.0045, "crack_seal": 0.006, "tar_line": 0.006}
#: lateral extent of the terrain beyond each road border [m]
FIELD_M = 60.0
#: largest retroreflection coefficient the G channel encodes [mcd m^-2 lx^-1] (retroreflective sheeting)
RETRO_MAX_MCD = 40000.0
#: below this the G channel's steps are even in R_L, above it even in log R_L [mcd m^-2 lx^-1]
RETRO_KNEE_MCD = 10.0
#: ``ln(1 + RETRO_MAX_MCD / RETRO_KNEE_MCD)``: decoding is ``R_L = knee (exp(G / 255 RETRO_LOG_SPAN) - 1)``
RETRO_LOG_SPAN = float(np.log1p(RETRO_MAX_MCD / RETRO_KNEE_MCD))
#: alpha code steps per metre of lateral offset (ground only)
LATERAL_CODE_PER_M = 16.0
#: normal code of surfaces assumed to face the lamps
FACING_CODE = 255

CLASS_BACKGROUND, CLASS_ROAD, CLASS_VEHICLE, CLASS_SKY, CLASS_VRU, CLASS_INFRA = range(6)


@dataclass(frozen=True, eq=False)
class StaticChunk:
    """One mesh of static geometry: all of one class within one station chunk.

    ``mesh`` vertices are world (ENU) coordinates [m]; ``centre`` (3,) and ``radius_m`` bound it.
    """

    class_id: int
    chunk: int
    mesh: trimesh.Trimesh
    centre: np.ndarray
    radius_m: float


# ---------------------------------------------------------------------------------------- encoding
def encode_attributes(albedo: np.ndarray, retro_mcd: np.ndarray, normal_code: np.ndarray,
                      lateral_m: np.ndarray | None = None) -> np.ndarray:
    """Vertex colours (N, 4) uint8 from albedo (N,) [0..1], retro (N,) [mcd m^-2 lx^-1], code (N,) int
    and, for the ground, the lateral offset (N,) [m] from the centreline (else alpha 255)."""
    n = len(normal_code)
    out = np.empty((n, 4), dtype=np.uint8)
    out[:, 0] = np.rint(np.clip(np.broadcast_to(albedo, (n,)), 0.0, 1.0) * 255.0)
    retro = np.clip(np.broadcast_to(retro_mcd, (n,)), 0.0, RETRO_MAX_MCD)
    out[:, 1] = np.rint(np.log1p(retro / RETRO_KNEE_MCD) * (255.0 / RETRO_LOG_SPAN))
    out[:, 2] = normal_code
    out[:, 3] = 255 if lateral_m is None else np.rint(np.clip(128.0 + LATERAL_CODE_PER_M * lateral_m, 0.0, 255.0))
    return out


def decode_lateral(alpha: np.ndarray) -> np.ndarray:
    """Lateral offset [m] (float32) of ground pixels from the alpha code (uint8)."""
    return (alpha.astype(np.float32) - np.float32(128.0)) * np.float32(1.0 / LATERAL_CODE_PER_M)


def decode_attributes(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Albedo (H, W) float32 [0..1], retro (H, W) float32 [mcd m^-2 lx^-1], code (H, W) uint8 from (H, W, 3) uint8."""
    albedo = rgb[..., 0].astype(np.float32) * np.float32(1.0 / 255.0)
    g = rgb[..., 1].astype(np.float32) * np.float32(RETRO_LOG_SPAN / 255.0)
    return albedo, np.float32(RETRO_KNEE_MCD) * np.expm1(g), rgb[..., 2]


def azimuth_code(azimuth_rad: np.ndarray) -> np.ndarray:
    """Normal code 1..254 of vertical faces with outward world azimuth ``azimuth_rad`` (N,)."""
    turns = np.mod(np.asarray(azimuth_rad, dtype=float) / (2.0 * np.pi), 1.0)
    return (1 + np.rint(turns * 254.0).astype(np.int64) % 254).astype(np.uint8)


def code_azimuth(code: np.ndarray) -> np.ndarray:
    """Inverse of :func:`azimuth_code` for codes 1..254 -> azimuth [rad]."""
    return (code.astype(np.float32) - 1.0) * np.float32(2.0 * np.pi / 254.0)


# ------------------------------------------------------------------------------------- primitives
@dataclass
class _Soup:
    """Triangles accumulated per (class, chunk): vertices (N, 3), faces (M, 3), colours (N, 4)."""

    vertices: list
    faces: list
    colours: list
    count: int = 0

    def add(self, vertices: np.ndarray, faces: np.ndarray, colours: np.ndarray) -> None:
        self.vertices.append(vertices)
        self.faces.append(faces + self.count)
        self.colours.append(colours)
        self.count += len(vertices)


def strip(first: np.ndarray, second: np.ndarray, facing: str = "up") -> tuple[np.ndarray, np.ndarray]:
    """A quad strip between two (K, 3) polylines -> vertices (2K, 3), faces (2(K-1), 3) or twice that.

    The label pass culls back faces whatever the material says, so the winding matters:
    ``facing="up"`` orients every triangle counter-clockwise seen from above (ground strips);
    ``facing="both"`` emits every triangle in both windings (vertical bands seen from either side).
    """
    k = len(first)
    vertices = np.concatenate([first, second])
    i = np.arange(k - 1)
    faces = np.concatenate([np.stack([i, i + 1, k + i], 1), np.stack([i + 1, k + i + 1, k + i], 1)])
    if facing == "both":
        return vertices, np.concatenate([faces, faces[:, ::-1]])
    return vertices, _face_up(vertices, faces)


def _face_up(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``faces`` (M, 3) with every triangle turned counter-clockwise seen from above."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    up = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    faces[up < 0] = faces[up < 0][:, ::-1]
    return faces


def grid_mesh(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ground triangles of a (R, C, 3) grid of points -> vertices (R C, 3), faces (2 (R-1)(C-1), 3) facing up."""
    rows, cols = points.shape[:2]
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)])
    vertices = points.reshape(-1, 3)
    return vertices, _face_up(vertices, faces)


def junction_meshes(world, materials: Materials, ds_m: float) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
    """The pavement of every junction: ``(station [m], vertices (N, 3), faces (M, 3), colours (N, 4))``."""
    road, jn, cl = world.road, world.junctions, world.road.centreline
    out = []
    for i in range(len(jn)):
        g = junction_geometry(road, jn, i, step_m=ds_m)
        flat = g.grid.reshape(-1, 2)
        s, _ = frenet_near(road, flat, float(jn.s_m[i]), float(jn.length_m[i]) + 60.0)
        pts = np.column_stack([flat, cl.height(s) + MARKING_LIFT_M]).reshape(*g.grid.shape[:2], 3)
        v, f = grid_mesh(pts)
        col = encode_attributes(materials.asphalt_albedo, materials.asphalt_retro_mcd, np.zeros(len(v), np.uint8),
                                g.lateral_of(v[:, :2]))
        out.append((float(jn.s_m[i]), v, f, col))
    return out


_BOX_FACES = (  # corner indices (x, y, z bits) of each face, CCW seen from outside; then its local normal
    ((0, 2, 6, 4), (-1, 0, 0)), ((1, 5, 7, 3), (1, 0, 0)),
    ((0, 4, 5, 1), (0, -1, 0)), ((2, 3, 7, 6), (0, 1, 0)),
    ((0, 1, 3, 2), (0, 0, -1)), ((4, 6, 7, 5), (0, 0, 1)),
)


def boxes(centre_bottom: np.ndarray, yaw_rad: np.ndarray, extents: np.ndarray,
          albedo: np.ndarray, retro_mcd: np.ndarray, facing: bool = False
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K yaw-rotated boxes standing on their bottom centre, 24 vertices (4 per face) and 12 faces each.

    Parameters
    ----------
    centre_bottom : (K, 3) float [m]   centre of the bottom face
    yaw_rad : (K,) float               rotation about z of the box's x (length) axis, CCW from east
    extents : (K, 3) float [m]         length (x), width (y), height (z)
    albedo, retro_mcd : (K,) float
    facing : bool                      code the side faces as "faces the lamps" instead of azimuths

    Returns
    -------
    vertices (24K, 3), faces (12K, 3), colours (24K, 4) uint8
    """
    k = len(centre_bottom)
    bits = np.array([[(c >> 0) & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], dtype=float)
    local = (bits - [0.5, 0.5, 0.0])[None] * extents[:, None, :]  # (K, 8, 3)
    c, s = np.cos(yaw_rad)[:, None], np.sin(yaw_rad)[:, None]
    corners = np.stack([c * local[..., 0] - s * local[..., 1], s * local[..., 0] + c * local[..., 1],
                        local[..., 2]], axis=-1) + centre_bottom[:, None, :]
    quad_idx = np.array([q for q, _ in _BOX_FACES])  # (6, 4)
    vertices = corners[:, quad_idx.ravel(), :].reshape(k * 24, 3)
    base = np.arange(k)[:, None, None] * 24 + np.arange(6)[None, :, None] * 4
    tri = np.array([[0, 2, 1], [0, 3, 2]])  # outward (the corner order above is inward)
    faces = (base[..., None] + tri[None, None]).reshape(k * 12, 3)
    codes = np.zeros((k, 6), dtype=np.uint8)
    for f, (_, n) in enumerate(_BOX_FACES):
        if n[2] == 0:
            codes[:, f] = FACING_CODE if facing else azimuth_code(yaw_rad + np.arctan2(n[1], n[0]))
    colours = encode_attributes(np.repeat(albedo, 24), np.repeat(retro_mcd, 24), np.repeat(codes, 4, axis=1).ravel())
    return vertices, faces, colours


# ------------------------------------------------------------------------------------------ builder
def _stations(s0: float, s1: float, ds_m: float) -> np.ndarray:
    n = max(1, int(np.ceil((s1 - s0) / ds_m - 1e-9)))
    return np.linspace(s0, s1, n + 1)


def _line_fn(cl):
    """``line(lateral, s, lift=0)``: points (N, 3) [m] at lateral offsets (scalar or (N,)) from ``cl``
    at stations ``s`` (N,), ``lift`` [m] above the centreline height there."""
    def line(lateral: float | np.ndarray, s: np.ndarray, lift: float = 0.0) -> np.ndarray:
        xy = cl.offset_points(lateral, s)
        return np.column_stack([xy, cl.height(s) + lift])
    return line


def _kind_runs(kinds: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs ``(i0, i1, kind)`` of equal consecutive ``kinds`` (N,): intervals ``i0..i1 - 1``."""
    cut = np.flatnonzero(np.diff(kinds)) + 1
    edges = np.concatenate([[0], cut, [len(kinds)]])
    return [(int(a), int(b), int(kinds[a])) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def _verge_material(m: Materials, kind: str) -> tuple[float, float]:
    """Albedo and retroreflection [mcd m^-2 lx^-1] of a verge kind (gravel and soil: assumed rough
    mineral surfaces retroreflecting as the road's aggregate does)."""
    if kind == "gravel":
        return m.gravel_albedo, m.gravel_retro_mcd
    if kind == "soil":
        return m.soil_albedo, m.soil_retro_mcd
    return m.verge_albedo, m.verge_retro_mcd


def _road_and_terrain(world, m: Materials, ds_m: float, soup, line) -> None:
    """Road strip (asphalt or concrete), verge strips per kind segment and the field, chunk by chunk.

    Verge kind boundaries snap to the road's station grid (each ``ds_m`` interval takes the kind at its
    middle), so every verge vertex on the border is a road-strip vertex: the border stays exact.
    """
    road, cl = world.road, world.road.centreline
    length, half = road.length_m, road.half_width_m
    kmax = float(np.abs(cl.curvature_1pm).max())
    field_m = min(FIELD_M, 0.8 / kmax - half) if kmax > 0 else FIELD_M
    field_m = max(field_m, world.roadside.verge_width_m + 1.0)
    verge = world.roadside.verge_width_m
    road_albedo, road_retro = ((m.concrete_albedo, m.concrete_retro_mcd) if world.surface.course == "concrete"
                               else (m.asphalt_albedo, m.asphalt_retro_mcd))
    for c in range(int(np.ceil(length / CHUNK_M))):
        s = _stations(c * CHUNK_M, min(length, (c + 1) * CHUNK_M), ds_m)
        mid = float(s[0] + 1e-6)
        v, f = strip(line(-half, s), line(half, s))
        lat = np.repeat([-half, half], len(s))
        soup(CLASS_ROAD, mid).add(v, f, encode_attributes(road_albedo, road_retro,
                                                          np.zeros(len(v), np.uint8), lat))
        for side in (-1.0, 1.0):
            kinds = world.surface.verges.kind_at(int(side), 0.5 * (s[:-1] + s[1:]))
            parts = [(s[a: b + 1], half, half + verge, *_verge_material(m, VERGE_KINDS[k]))
                     for a, b, k in _kind_runs(kinds)]
            parts.append((s, half + verge, half + field_m, m.field_albedo, m.field_retro_mcd))
            for ss, inner, outer, albedo, retro in parts:
                v, f = strip(line(side * inner, ss), line(side * outer, ss))
                lat = np.repeat([side * inner, side * outer], len(ss))
                soup(CLASS_BACKGROUND, mid).add(v, f, encode_attributes(albedo, retro, np.zeros(len(v), np.uint8), lat))


def _feature_pieces(s: np.ndarray, lat: np.ndarray, ds_m: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """A feature's centre polyline (N,) resampled every ``ds_m`` along the road and cut at chunk ends
    when it runs along the road (its station span exceeds its lateral one); else as it is."""
    if not s[-1] - s[0] > abs(lat[-1] - lat[0]):
        return [(s, lat)]
    cuts = np.arange(np.ceil(s[0] / CHUNK_M) * CHUNK_M, s[-1], CHUNK_M)
    bounds = np.concatenate([[s[0]], cuts[cuts > s[0]], [s[-1]]])
    out = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if b - a > 1e-6:
            ss = _stations(float(a), float(b), ds_m)
            out.append((ss, np.interp(ss, s, lat)))
    return out


def _surface_features(world, m: Materials, ds_m: float, soup, line) -> None:
    """Repairs, patches, crack sealing and tar lines as thin bands lifted :data:`FEATURE_LIFT_M` above
    the road (label road; ground normal code and the lateral alpha code, so wet road and lying snow
    act on them as on the road)."""
    ft = world.surface.features
    for i in range(len(ft)):
        kind = FEATURE_KINDS[int(ft.kind[i])]
        fresh = kind in ("repair", "patch")
        albedo, retro = ((m.asphalt_new_albedo, m.asphalt_new_retro_mcd) if fresh
                         else (m.bitumen_albedo, m.bitumen_retro_mcd))
        half_w = 0.5 * float(ft.width_m[i])
        for s, lat in _feature_pieces(*ft.polyline(i), ds_m):
            ds, dl = np.gradient(s), np.gradient(lat)
            norm = np.maximum(np.hypot(ds, dl), 1e-9)
            ns, nl = -dl / norm * half_w, ds / norm * half_w  # the band's half width, normal to it
            lat_r, lat_l = lat - nl, lat + nl
            v, f = strip(line(lat_r, s - ns, FEATURE_LIFT_M[kind]), line(lat_l, s + ns, FEATURE_LIFT_M[kind]))
            soup(CLASS_ROAD, float(s.min())).add(v, f, encode_attributes(
                albedo, retro, np.zeros(len(v), np.uint8), np.concatenate([lat_r, lat_l])))


def _snow_banks(world, m: Materials, ds_m: float, soup, line) -> None:
    """Snow banks: inner and outer slopes, flat crest, end caps; label background.

    The normal code holds only "up" and vertical faces, so a slope rising ``beta`` from the ground is
    coded as a vertical face with the slope's azimuth and albedo ``rho sin(beta)``: its cosine to a lamp
    at elevation ``eps`` seen from it is ``sin(beta) cos(eps) cos(dazimuth) + cos(beta) sin(eps)``, and
    the dropped term is small (``eps`` a few degrees beyond 10 m). Retroreflection is the snow's.
    """
    bk, cl, half = world.surface.banks, world.road.centreline, world.road.half_width_m
    for i in range(len(bk)):
        side, w, h = float(bk.side[i]), float(bk.width_m[i]), float(bk.height_m[i])
        lats = side * (half + float(bk.offset_m[i]) + w * np.array([0.0, 0.35, 0.65, 1.0]))  # feet and crest
        rho_slope = m.snow_albedo * float(np.sin(np.arctan2(h, 0.35 * w)))
        for c0 in np.arange(float(bk.s_start[i]), float(bk.s_end[i]), CHUNK_M):
            s = _stations(c0, min(c0 + CHUNK_M, float(bk.s_end[i])), ds_m)
            if s[-1] - s[0] < 1e-6:
                continue
            heading = cl.heading(s)
            sp = soup(CLASS_BACKGROUND, float(s[0]))
            for a, b, az in ((0, 1, heading - side * 0.5 * np.pi), (2, 3, heading + side * 0.5 * np.pi)):
                za, zb = (0.0, h) if a == 0 else (h, 0.0)
                v, f = strip(line(lats[a], s, za), line(lats[b], s, zb), "both")
                sp.add(v, f, encode_attributes(rho_slope, m.snow_retro_mcd, np.concatenate([azimuth_code(az)] * 2)))
            v, f = strip(line(lats[1], s, h), line(lats[2], s, h))
            sp.add(v, f, encode_attributes(m.snow_albedo, m.snow_retro_mcd, np.zeros(len(v), np.uint8),
                                           np.repeat(lats[1:3], len(s))))
        for s_end, back in ((float(bk.s_start[i]), np.pi), (float(bk.s_end[i]), 0.0)):
            s = np.full(4, s_end)
            v = line(lats, s, 0.0) + np.array([0.0, 0.0, 1.0]) * np.array([0.0, h, h, 0.0])[:, None]
            f = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]])
            code = azimuth_code(np.full(4, cl.heading(s[:1])[0] + back))
            soup(CLASS_BACKGROUND, s_end).add(v, f, encode_attributes(m.snow_albedo, m.snow_retro_mcd, code))


#: the mid-value materials (frozen), the default of :func:`build_static_chunks`
DEFAULT_MATERIALS = Materials()


def build_static_chunks(world, materials: Materials = DEFAULT_MATERIALS, ds_m: float = 2.0) -> list[StaticChunk]:
    """All static geometry of ``world`` as meshes grouped by (class, station chunk).

    Parameters
    ----------
    world : roadpred.world.world.World
    materials : Materials
    ds_m : float [m]
        Station step of the road, verge, marking and guardrail strips (chord error ``ds^2 / 8R``,
        3 mm for 2 m on a 150 m radius).
    """
    if not ds_m > 0.0:
        raise ValueError(f"ds_m must be > 0 m, got {ds_m}")
    length = world.road.length_m
    soups: dict[tuple[int, int], _Soup] = {}

    def soup(class_id: int, s: float) -> _Soup:
        key = (class_id, int(min(max(s, 0.0), length - 1e-9) // CHUNK_M))
        if key not in soups:
            soups[key] = _Soup([], [], [])
        return soups[key]

    line = _line_fn(world.road.centreline)
    m = materials
    _road_and_terrain(world, m, ds_m, soup, line)
    for station, v, f, col in junction_meshes(world, m, ds_m):
        soup(CLASS_ROAD, station).add(v, f, col)
    _surface_features(world, m, ds_m, soup, line)
    _markings(world, m, ds_m, soup, line)
    _snow_banks(world, m, ds_m, soup, line)
    _linear_features(world, m, ds_m, soup, line)
    _objects(world, m, soup)
    chunks = []
    for (class_id, chunk), sp in sorted(soups.items()):
        vertices = np.concatenate(sp.vertices)
        mesh = trimesh.Trimesh(vertices=vertices, faces=np.concatenate(sp.faces),
                               vertex_colors=np.concatenate(sp.colours), process=False)
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        chunks.append(StaticChunk(class_id=class_id, chunk=chunk, mesh=mesh, centre=0.5 * (lo + hi),
                                  radius_m=float(0.5 * np.linalg.norm(hi - lo))))
    return chunks


def _markings(world, m: Materials, ds_m: float, soup, line) -> None:
    """One strip per marking run, :data:`MARKING_LIFT_M` above the road, label road."""
    mk = world.markings
    # each run's coefficient for the sequence's weather (dry R_L -> RW -> RR, weather.marking_retro_mcd)
    mk_retro = nw.marking_retro_mcd(mk.retro_mcd, mk.wet_mcd, mk.rain_mcd, world.scene.weather.wetness,
                                    world.scene.weather.rain)
    for i in range(len(mk)):
        s = _stations(float(mk.s_start[i]), float(mk.s_end[i]), ds_m)
        lat, w = float(mk.lateral_m[i]), float(mk.width_m[i])
        v, f = strip(line(lat - 0.5 * w, s, MARKING_LIFT_M), line(lat + 0.5 * w, s, MARKING_LIFT_M))
        soup(CLASS_ROAD, float(s[0])).add(
            v, f, encode_attributes(m.paint_albedo, float(mk_retro[i]), np.zeros(len(v), np.uint8),
                                    np.repeat([lat - 0.5 * w, lat + 0.5 * w], len(s))))


def _linear_features(world, m: Materials, ds_m: float, soup, line) -> None:
    """Guardrails (a vertical band 0.45 m up to their height) and curbs (a vertical face and a top strip)."""
    cl = world.road.centreline
    lin = world.roadside.linear
    for i in range(len(lin)):
        for c0 in np.arange(float(lin.s_start[i]), float(lin.s_end[i]), CHUNK_M):
            s = _stations(c0, min(c0 + CHUNK_M, float(lin.s_end[i])), ds_m)
            if len(s) < 2 or s[-1] - s[0] < 1e-6:
                continue
            lat, side = float(lin.lateral_m[i]), float(lin.side[i])
            out_az = cl.heading(s) + side * 0.5 * np.pi  # the face looking at the road points inwards
            code = np.concatenate([azimuth_code(out_az + np.pi)] * 2)
            if LINEAR_KINDS[int(lin.kind[i])] == "guardrail":
                v, f = strip(line(lat, s, 0.45), line(lat, s, float(lin.height_m[i])), "both")
                col = encode_attributes(m.guardrail_albedo, 0.0, code)
            else:
                h = float(lin.height_m[i])
                v, f = strip(line(lat, s), line(lat, s, h), "both")
                v2, f2 = strip(line(lat, s, h), line(lat + side * 0.15, s, h))
                f = np.concatenate([f, f2 + len(v)])
                v = np.concatenate([v, v2])
                col = encode_attributes(m.curb_albedo, 0.0, np.concatenate([code, np.zeros(len(v2), np.uint8)]),
                                        np.concatenate([np.full(len(code), 255.0), np.full(len(v2), lat)]))
            soup(int(lin.class_id[i]), float(s[0])).add(v, f, col)


def _objects(world, m: Materials, soup) -> None:
    """Posts, signs, trees and buildings as yaw-aligned boxes standing on the centreline height."""
    cl = world.road.centreline
    lin = world.roadside.linear
    obj = world.roadside.objects
    if len(obj):
        xy = cl.offset_points(obj.lateral_m, obj.s)
        base = np.column_stack([xy, cl.height(obj.s)])
        yaw = cl.heading(obj.s)
        on_rail = np.zeros(len(obj), bool)
        for i in np.flatnonzero(lin.kind == LINEAR_KINDS.index("guardrail")):
            on_rail |= (obj.side == lin.side[i]) & (obj.s >= lin.s_start[i]) & (obj.s <= lin.s_end[i])
        for i in range(len(obj)):
            kind = KINDS[int(obj.kind[i])]
            L, W, H = float(obj.length_m[i]), float(obj.width_m[i]), float(obj.height_m[i])  # noqa: N806
            parts = []  # (bottom centre offset z, extents, albedo, retro)
            if kind == "post":
                z0 = 0.75 if (on_rail[i] and H < 0.75) else 0.0
                parts += [(z0, (L, W, H), m.post_albedo, 0.0),
                          (z0 + H - 0.25, (L + 0.02, W + 0.02, 0.18), m.reflector_albedo, float(obj.retro_mcd[i]))]
            elif kind == "sign":
                plate = min(0.8, 0.5 * H)
                parts += [(0.0, (0.08, 0.08, H - plate), m.post_albedo, 0.0),
                          (H - plate, (max(L, 0.04), W, plate), m.sign_albedo, float(obj.retro_mcd[i]))]
            elif kind == "tree":
                trunk = float(np.clip(0.06 * H, 0.2, 0.6))
                parts += [(0.0, (trunk, trunk, 0.35 * H), m.trunk_albedo, 0.0),
                          (0.3 * H, (L, W, 0.7 * H), m.crown_albedo, 0.0)]
            else:  # building
                parts += [(0.0, (L, W, H), m.building_albedo, 0.0)]
            for z0, ext, albedo, retro in parts:
                v, f, col = boxes(base[i: i + 1] + [0.0, 0.0, z0], yaw[i: i + 1], np.array([ext]),
                                  np.array([albedo]), np.array([retro]))
                soup(int(obj.class_id[i]), float(obj.s[i])).add(v, f, col)
