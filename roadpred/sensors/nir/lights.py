"""Other road users' headlamps in the NIR image: glare with bloom, and their mirror image on a wet road.

A headlamp is far too small and bright to render as geometry: it is a point source of intensity
``I`` [cd] towards the camera (its own low-beam pattern, evaluated in the oncoming vehicle's frame:
the ego sits on its oncoming side, mostly above the cutoff). The illuminance it makes at the camera is
``E = I exp(-sigma d) / d^2`` [lx]; spread over the image by the lens's point-spread function (a
sharp core plus a wide stray-light halo), it adds the equivalent luminance ``E fx fy PSF(pixel)``
[cd m^-2] (``fx fy`` converts illuminance to luminance per pixel solid angle). The core saturates the
sensor; the halo is the bloom around oncoming lights.

On a wet road the water film mirrors each lamp at the road plane: the mirror image is drawn where the
camera sees the road, smeared vertically (the film is not flat), with reflectance ``0.2 * wetness``.
Neither changes labels or depth. Every lamp sits on its housing in the agent's mesh: both read
:func:`roadpred.sensors.nir.agent_meshes.lamp_points`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from roadpred.sensors.nir.agent_meshes import lamp_points

#: water-film reflectance of a fully wet road at grazing angles
WET_MIRROR_REFLECTANCE = 0.2


@dataclass(frozen=True)
class Psf:
    """Point-spread function: a Gaussian core of ``core_px`` and a halo ``(1 + (r / halo_px)^2)^-1.5``
    carrying ``halo_fraction`` of the energy, faded out by ``radius_px``; ``stretch_v`` elongates the
    core and halo vertically."""

    core_px: float = 0.8
    halo_px: float = 3.0
    halo_fraction: float = 0.03
    radius_px: int = 40
    stretch_v: float = 1.0

    def patch(self) -> np.ndarray:
        """(2R+1, 2R+1) float32, summing to 1."""
        r = np.arange(-self.radius_px, self.radius_px + 1, dtype=float)
        y, x = np.meshgrid(r / self.stretch_v, r, indexing="ij")
        rho2 = x * x + y * y
        core = np.exp(-0.5 * rho2 / self.core_px ** 2)
        # the halo fades to 0 at the patch's inscribed circle, so no patch edge shows in the image
        window = np.clip(1.0 - (x * x + (y * self.stretch_v) ** 2) / self.radius_px ** 2, 0.0, 1.0) ** 2
        halo = (1.0 + rho2 / self.halo_px ** 2) ** -1.5 * window
        psf = (1.0 - self.halo_fraction) * core / core.sum() + self.halo_fraction * halo / halo.sum()
        return (psf / psf.sum()).astype(np.float32)

    def scaled(self, factor: float) -> Psf:
        """The same PSF for an image ``factor`` times as wide (sizes in pixels scale with it)."""
        return Psf(self.core_px * factor, self.halo_px * factor, self.halo_fraction,
                   max(2, int(round(self.radius_px * factor))), self.stretch_v)


def oncoming_lamps(kind: np.ndarray, poses: np.ndarray, length_m: np.ndarray, width_m: np.ndarray,
                   ego_heading_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """World positions (M, 3) [m] and yaw (M,) of the headlamps of agents driving towards the ego.

    Parameters
    ----------
    kind : (K,) int                 agent kinds (index into AGENT_KINDS)
    poses : (K, 4)                  ``x, y, z, yaw`` of each box's bottom centre [m, rad]
    length_m, width_m : (K,) float
    ego_heading_rad : float
    """
    out, yaws = [], []
    for k, (x, y, z, yaw), length, width in zip(kind, poses, length_m, width_m, strict=True):
        if math.cos(yaw - ego_heading_rad) > -0.3:
            continue
        c, s = math.cos(yaw), math.sin(yaw)
        for fx, fy, fz in lamp_points(int(k), float(length), float(width))[0]:  # on the mesh's housings
            out.append((x + c * fx - s * fy, y + s * fx + c * fy, z + fz))
            yaws.append(yaw)
    return np.array(out, dtype=float).reshape(-1, 3), np.array(yaws, dtype=float)


def intensity_towards(lamps_world: np.ndarray, yaw_rad: np.ndarray, target_world: np.ndarray, beam) -> np.ndarray:
    """Intensity (M,) [cd] of each lamp (aimed along its yaw, level) towards ``target_world`` (3,)."""
    rel = target_world[None, :] - lamps_world
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    x = rel[:, 0] * c + rel[:, 1] * s
    y = -rel[:, 0] * s + rel[:, 1] * c
    ahead = x > 0.05
    inv_x = 1.0 / np.where(ahead, x, 1.0)
    i = beam.intensity_cd((y * inv_x).astype(np.float32), (rel[:, 2] * inv_x).astype(np.float32))
    return np.where(ahead, i, 0.0)


def add_psf(radiance: np.ndarray, centres_px: np.ndarray, energy: np.ndarray, psf: np.ndarray) -> None:
    """Add ``energy`` (M,) [cd m^-2 px] spread by ``psf`` (2R+1, 2R+1) at ``centres_px`` (M, 2) in place."""
    h, w = radiance.shape
    r = psf.shape[0] // 2
    for (u, v), e in zip(np.rint(centres_px).astype(int), energy, strict=True):
        u0, u1, v0, v1 = max(0, u - r), min(w, u + r + 1), max(0, v - r), min(h, v + r + 1)
        if u0 >= u1 or v0 >= v1:
            continue
        radiance[v0:v1, u0:u1] += np.float32(e) * psf[v0 - (v - r): v1 - (v - r), u0 - (u - r): u1 - (u - r)]


#: NIR intensity of a tail lamp towards the rear [cd] (red lamps emit little in the NIR band; brake
#: and incandescent lamps more)
TAIL_LAMP_CD = 3.0


def tail_lamps(kind: np.ndarray, poses: np.ndarray, length_m: np.ndarray, width_m: np.ndarray,
               ego_heading_rad: float) -> np.ndarray:
    """World positions (M, 3) [m] of the tail lamps of agents driving away from the ego (same arguments
    as :func:`oncoming_lamps`)."""
    out = []
    for k, (x, y, z, yaw), length, width in zip(kind, poses, length_m, width_m, strict=True):
        if math.cos(yaw - ego_heading_rad) < 0.3:
            continue
        c, s = math.cos(yaw), math.sin(yaw)
        for fx, fy, fz in lamp_points(int(k), float(length), float(width))[1]:  # on the mesh's housings
            out.append((x + c * fx - s * fy, y + s * fx + c * fy, z + fz))
    return np.array(out, dtype=float).reshape(-1, 3)


def _pixel_index(pixels: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Nearest pixel (row, column) int arrays of ``pixels`` (M, 2) [px], clipped into ``shape`` (H, W)."""
    h, w = shape
    u = np.clip(np.rint(np.nan_to_num(pixels[:, 0])), 0, w - 1).astype(int)
    v = np.clip(np.rint(np.nan_to_num(pixels[:, 1])), 0, h - 1).astype(int)
    return v, u


def add_vehicle_lamps(radiance: np.ndarray, depth: np.ndarray, label: np.ndarray, camera, pose, agents: tuple,
                      beam, sigma_per_m: float, wetness: float, psfs: tuple[np.ndarray, np.ndarray]) -> None:
    """Add other road users' lamps to ``radiance`` (H, W) [cd m^-2] in place: tail lamps of vehicles driving
    away, glare of oncoming headlamps and, on a wet road, their mirror images.

    Parameters
    ----------
    depth : (H, W) float32 [m]      the scene's depth (0 = sky): a lamp behind a surface is hidden
    label : (H, W) uint8            class ids: mirror images only on the road and the verge
    camera : CameraModel; pose : EgoPose
    agents : (kind (K,), poses (K, 4), length_m (K,), width_m (K,))   as :func:`oncoming_lamps`
    beam : LowBeam                  the oncoming lamps' pattern
    sigma_per_m : float             fog extinction [1/m]; wetness : float 0..1
    psfs : (glare PSF, mirror PSF)  patches of :meth:`Psf.patch`
    """
    from roadpred.records.camera import camera_position_ego, ego_to_world_matrix
    from roadpred.sensors.nir import meshes as mm

    kind, poses, length_m, width_m = agents
    glare_psf, mirror_psf = psfs
    cam = (ego_to_world_matrix(pose) @ np.append(camera_position_ego(camera), 1.0))[:3]
    tails = tail_lamps(kind, poses, length_m, width_m, pose.heading_rad)
    if len(tails):  # preceding vehicles' tail lamps: weak point sources facing the ego
        dist = np.linalg.norm(tails - cam, axis=1)
        energy = TAIL_LAMP_CD * np.exp(-sigma_per_m * dist) / dist ** 2
        proj = camera.world_to_pixel(tails, pose)
        ok = proj.valid
        if ok.any():
            behind = depth[_pixel_index(proj.pixels, depth.shape)]
            ok &= (behind == 0) | (proj.depth_m < behind + 0.3)
            add_psf(radiance, proj.pixels[ok], energy[ok] * camera.fx * camera.fy, glare_psf)
    lamps, yaw = oncoming_lamps(kind, poses, length_m, width_m, pose.heading_rad)
    if not len(lamps):
        return
    dist = np.linalg.norm(lamps - cam, axis=1)
    energy = intensity_towards(lamps, yaw, cam, beam) * np.exp(-sigma_per_m * dist) / dist ** 2 * camera.fx * camera.fy
    proj = camera.world_to_pixel(lamps, pose)
    ok = proj.valid & (energy > 0)
    if ok.any():
        behind = depth[_pixel_index(proj.pixels, depth.shape)]
        ok &= (behind == 0) | (proj.depth_m < behind + 0.3)
        add_psf(radiance, proj.pixels[ok], energy[ok], glare_psf)
    if wetness <= 0.0:
        return
    mirror = lamps.copy()
    for i in range(len(lamps)):  # each lamp mirrored at the road height below it
        j = int(np.argmin(np.linalg.norm(poses[:, :2] - lamps[i, :2], axis=1)))
        mirror[i, 2] = 2.0 * poses[j, 2] - lamps[i, 2]
    mp = camera.world_to_pixel(mirror, pose)
    ok = mp.valid & (energy > 0)
    if not ok.any():
        return
    ok &= np.isin(label[_pixel_index(mp.pixels, depth.shape)], (mm.CLASS_ROAD, mm.CLASS_BACKGROUND))
    add_psf(radiance, mp.pixels[ok], energy[ok] * WET_MIRROR_REFLECTANCE * wetness, mirror_psf)
