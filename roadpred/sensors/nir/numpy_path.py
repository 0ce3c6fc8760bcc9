"""The old NIR path (``NirRenderer(shading="numpy")``): pyrender's label and attribute passes, shading in numpy.

Kept for the side-by-side benchmark (``benchmarks/perf_nir.py``) and the equivalence tests against the GL
shading (:mod:`roadpred.sensors.nir.passes`, ``tests/sensors/test_nir_gl.py``): same labels and depth,
the same formulas (:func:`roadpred.sensors.nir.photometry.shade`, :mod:`roadpred.sensors.nir.weather`).
"""

from __future__ import annotations

import math

import numpy as np

from roadpred.records.camera import EgoPose
from roadpred.sensors.nir import meshes as mm
from roadpred.sensors.nir import photometry as ph
from roadpred.sensors.nir import weather as nw
from roadpred.sensors.nir.passes import COARSE_TILE_CELL_M, TEXTURE_FADE_M


class PyrenderPasses:
    """A pyrender scene of the static chunks and agent boxes, and its two passes.

    Parameters
    ----------
    pyrender : module
        Imported by the caller after the GL backend was chosen.
    chunks : list of meshes.StaticChunk
    boxes : list of (trimesh.Trimesh, class id), one per agent (in the box's own frame)
    intrinsics : dict
        ``pyrender.IntrinsicsCamera`` keyword arguments (:meth:`CameraModel.pyrender_intrinsics`).
    """

    def __init__(self, pyrender, chunks: list, boxes: list, intrinsics: dict) -> None:
        self._pr = pyrender
        self._material = pyrender.MetallicRoughnessMaterial(baseColorFactor=[1.0, 1.0, 1.0, 1.0],
                                                            metallicFactor=0.0, roughnessFactor=1.0,
                                                            alphaMode="OPAQUE")
        self.scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[0.0, 0.0, 0.0])
        self._seg_map: dict = {}
        self._chunk_nodes = []
        for chunk in chunks:
            node = self.scene.add(self._mesh(chunk.mesh))
            self._seg_map[node] = (chunk.class_id + 1, 0, 0)
            self._chunk_nodes.append(node)
        self._agents = []
        for box, cid in boxes:
            node = self.scene.add(self._mesh(box))
            node.mesh.is_visible = False
            self._seg_map[node] = (cid + 1, 0, 0)
            self._agents.append(node)
        self._cam_node = self.scene.add(pyrender.IntrinsicsCamera(**intrinsics))

    def _mesh(self, mesh):
        colours = np.asarray(mesh.visual.vertex_colors, dtype=np.float32) / 255.0
        primitive = self._pr.Primitive(positions=np.asarray(mesh.vertices, dtype=np.float32),
                                       indices=np.asarray(mesh.faces, dtype=np.uint32), color_0=colours,
                                       material=self._material, mode=4)
        return self._pr.Mesh([primitive])

    def update(self, cam_pose: np.ndarray, visible: np.ndarray, agent_poses: list) -> None:
        """Camera pose (4, 4), chunk visibility (C,) bool and the active agents' (index, pose (4, 4))."""
        self.scene.set_pose(self._cam_node, cam_pose)
        for node, shown in zip(self._chunk_nodes, visible, strict=True):
            node.mesh.is_visible = bool(shown)
        for node in self._agents:
            node.mesh.is_visible = False
        for a, m in agent_poses:
            self.scene.set_pose(self._agents[a], m)
            self._agents[a].mesh.is_visible = True

    def label_pass(self, renderer) -> tuple[np.ndarray, np.ndarray]:
        """Class code (H, W) uint8 (0 = nothing) and depth (H, W) float32 [m] (pyrender ``SEG``)."""
        flags = self._pr.RenderFlags.SEG | self._pr.RenderFlags.SKIP_CULL_FACES
        colour, depth = renderer.render(self.scene, flags=flags, seg_node_map=self._seg_map)
        return colour[..., 0], depth

    def attribute_pass(self, renderer) -> np.ndarray:
        """(H, W, 4) uint8 vertex attributes, multisampled (pyrender ``FLAT``)."""
        flags = self._pr.RenderFlags.FLAT | self._pr.RenderFlags.SKIP_CULL_FACES | self._pr.RenderFlags.RGBA
        colour, _ = renderer.render(self.scene, flags=flags)
        return colour


def ground_xy(nr, depth: np.ndarray, ray_ego: np.ndarray, pose: EgoPose) -> tuple[np.ndarray, np.ndarray]:
    """World x, y (N,) float32 [m] of ground points at ``depth`` (N,) along ``ray_ego`` (3, N).

    Pitch is neglected: textures and snow only have to stick to the ground, not to the millimetre.
    """
    f32 = np.float32
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    cam = (nr.camera.mount_x_m, nr.camera.mount_y_m)
    cx, cy = pose.x_m + c * cam[0] - s * cam[1], pose.y_m + s * cam[0] + c * cam[1]
    rx, ry = depth * ray_ego[0], depth * ray_ego[1]
    return f32(cx) + f32(c) * rx - f32(s) * ry, f32(cy) + f32(s) * rx + f32(c) * ry


def ground_texture(nr, wx: np.ndarray, wy: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """World-anchored albedo factor (N,) float32 of ground points at world ``wx, wy`` (N,) [m]."""
    f32 = np.float32
    look = nr.look
    k = f32(1.0 / look.fine_cell_m)
    fine = nr._tex_fine[(wy * k).astype(np.int32) & 511, (wx * k).astype(np.int32) & 511]
    k = f32(1.0 / COARSE_TILE_CELL_M)
    coarse = nr._tex_coarse[(wy * k).astype(np.int32) & 511, (wx * k).astype(np.int32) & 511]
    fade = f32(1.0) / (f32(1.0) + np.square(depth * f32(1.0 / TEXTURE_FADE_M)))
    return np.maximum(f32(1.0) + f32(look.texture_fine) * fine * fade + f32(look.texture_coarse) * coarse, f32(0.2))


def snow_field(nr, wx: np.ndarray, wy: np.ndarray) -> np.ndarray:
    """World-anchored smooth noise (N,) float32, uniform on [0, 1], deciding where snow lies."""
    k = np.float32(1.0 / COARSE_TILE_CELL_M)
    return nr._tex_snow[(wy * k).astype(np.int32) & 511, (wx * k).astype(np.int32) & 511]


def shade_numpy(nr, pose: EgoPose, label: np.ndarray, depth: np.ndarray, attributes: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Luminance, albedo and retroreflection (H, W) float32 of the hit pixels of ``nr`` (a
    :class:`~roadpred.sensors.nir.renderer.NirRenderer`) from its label pass (``label``, ``depth`` (H, W)) and
    attribute pass (``attributes`` (H, W, 4) uint8)."""
    f32 = np.float32
    shape = depth.shape
    hit = np.flatnonzero(depth.ravel() > 0)
    d = depth.ravel()[hit]
    rgba = attributes.reshape(-1, 4)[hit]
    albedo, retro, code = mm.decode_attributes(rgba[:, :3])
    ray = nr._geometry.ray_ego[:, hit]
    ground = np.flatnonzero(code == 0)
    dg, rg = d[ground], ray[:, ground]
    wx, wy = ground_xy(nr, dg, rg, pose)
    texture = ground_texture(nr, wx, wy, dg)
    lit_albedo, lit_retro = albedo.copy(), retro.copy()
    ga, gr = albedo[ground] * texture, retro[ground] * texture
    weather = nr.weather
    on_road = label.ravel()[hit][ground] == mm.CLASS_ROAD
    normal_lut = nr._normal_lut(pose)
    if weather.wetness > 0.0 or weather.rain > 0.0:
        paint = albedo[ground] > f32(nw.paint_albedo_threshold(nr.look.materials))
        in_track = nw.wheel_tracks(mm.decode_lateral(rgba[ground, 3]), nr.world.road.lane_width_m)
        wa, wr = nw.wet_road(ga, gr, paint, nw.track_wetness(weather.wetness, weather.rain, in_track))
        cos_incidence = (normal_lut[:, 0] @ rg) / np.sqrt(np.einsum("kn,kn->n", rg, rg))
        wa, wr = nw.water_film(wa, wr, paint, cos_incidence, nw.track_film_mm(weather.wetness, weather.rain, in_track))
        ga, gr = np.where(on_road, wa, ga), np.where(on_road, wr, gr)
    if weather.snow_cover > 0.0:
        cover = nw.snow_coverage(snow_field(nr, wx, wy), mm.decode_lateral(rgba[ground, 3]), on_road,
                                 weather.snow_cover, nr.world.road.lane_width_m)
        ga = ga + cover * (f32(nr.look.materials.snow_albedo) - ga)
        gr = gr + cover * (f32(nr.look.materials.snow_retro_mcd) - gr)
    lit_albedo[ground], lit_retro[ground] = ga, gr
    normal = normal_lut[:, code]
    lum = ph.shade(d, lit_albedo, lit_retro, normal, code == mm.FACING_CODE, ray,
                nr._geometry.lamps_cam_ego, nr.look.beam, extinction_per_m=weather.fog_density_per_m)
    out = []
    for values in (lum, albedo, retro):
        full = np.zeros(depth.size, dtype=np.float32)
        full[hit] = values
        out.append(full.reshape(shape))
    return out[0], out[1], out[2]

