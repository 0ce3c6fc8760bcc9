"""The uniforms of the NIR renderer's GL passes (:mod:`roadpred.sensors.nir.passes`) from its models.

Pure functions from the camera, the look, the weather and the frame's pose to the values the GLSL of
:mod:`roadpred.sensors.nir.glsl` reads; float64 where a quantity is large (world positions), reduced
to small numbers here before the GL's float32.
"""

from __future__ import annotations

import math

import numpy as np

from roadpred.sensors.nir.passes import COARSE_TILE_CELL_M, TEXTURE_FADE_M


def pixel_ray_basis(camera) -> np.ndarray:
    """(3, 3) columns ``ray_0, ray_u, ray_v`` with the ego-axes ray of pixel (column, row) at unit camera
    depth ``ray_0 + column * ray_u + row * ray_v`` (as :func:`~roadpred.sensors.nir.photometry.shade_geometry`)."""
    from roadpred.records.camera import camera_to_ego_rotation

    r = camera_to_ego_rotation(camera)
    ray_u, ray_v = r[:, 0] / camera.fx, r[:, 1] / camera.fy
    return np.column_stack([r[:, 2] - camera.cx * ray_u - camera.cy * ray_v, ray_u, ray_v])


def beam_uniform(beam) -> np.ndarray:
    """The (11,) float32 ``beam`` uniform of :data:`~roadpred.sensors.nir.glsl.RADIANCE` from a :class:`LowBeam`."""
    t = lambda deg: math.tan(math.radians(deg))  # noqa: E731
    return np.array([t(beam.cutoff_deg), t(beam.step_deg), t(beam.rise_deg), 1.0 / t(beam.edge_deg),
                     1.0 / t(beam.sigma_h_deg), 1.0 / t(beam.sigma_v_deg), beam.foreground_fraction,
                     1.0 / t(beam.foreground_sigma_v_deg), 1.0 / t(beam.foreground_sigma_h_deg), beam.above_fraction,
                     beam.peak_cd], dtype=np.float32)


def radiance_uniforms(look, weather, camera, pose, normal_lut: np.ndarray, lamps_cam_ego: np.ndarray,
                      lane_width_m: float, znear_m: float, zfar_m: float) -> dict:
    """The uniforms of :data:`~roadpred.sensors.nir.glsl.SHADE` for one frame (all but the texture units).

    Parameters
    ----------
    look : NirLook; weather : weather.Weather; camera : CameraModel; pose : EgoPose
    normal_lut : (3, 256) float32   unit normal in ego axes of each normal code (0 = the ground)
    lamps_cam_ego : (L, 3) [m] lamps minus camera, ego axes (L <= 4)
    lane_width_m : float [m]
    znear_m, zfar_m : float [m]   the clipping planes of the label pass
    """
    from roadpred.sensors.nir import meshes as mm
    from roadpred.sensors.nir import photometry as ph
    from roadpred.sensors.nir import weather as nw
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    cam = (camera.mount_x_m, camera.mount_y_m)
    cam_world = (pose.x_m + c * cam[0] - s * cam[1], pose.y_m + s * cam[0] + c * cam[1])
    film_mm = nw.film_depth_mm(weather.wetness, weather.rain)
    verge_start, road_start = nw.snow_starts(weather.snow_cover)
    lamps = np.zeros((4, 3), np.float32)
    lamps[:len(lamps_cam_ego)] = lamps_cam_ego
    return {
        "clip": (znear_m, zfar_m), "road_code": (mm.CLASS_ROAD + 1) / 255.0,
        "n_lamps": len(lamps_cam_ego), "lamps": lamps,
        "beam": beam_uniform(look.beam),
        "observation": (math.radians(ph.OBSERVATION_DEG[0]), 1.0 / math.radians(ph.OBSERVATION_DEG[1])),
        "extinction": weather.fog_density_per_m, "retro_code": (mm.RETRO_KNEE_MCD, mm.RETRO_LOG_SPAN),
        "lateral_per_m": mm.LATERAL_CODE_PER_M, "normals": np.ascontiguousarray(normal_lut.T),
        "cam_world": cam_world, "cos_sin_heading": (c, s),
        "texture_k": [1.0 / look.fine_cell_m, 1.0 / COARSE_TILE_CELL_M, look.texture_fine, look.texture_coarse,
                      1.0 / TEXTURE_FADE_M],
        "wet": [weather.wetness, nw.paint_albedo_threshold(look.materials), film_mm, weather.rain * nw.RUT_DEPTH_MM,
                nw.WATER_INDEX, nw.track_drying(weather.rain),
                (1.0 - nw.WATER_MEAN_REFLECTANCE) * (1.0 - nw.WATER_INTERNAL_REFLECTANCE), nw.WATER_INTERNAL_REFLECTANCE,
                1.0 / nw.RR_TRANSMISSION, 1.0 / nw.TEXTURE_DEPTH_MM],
        "snow": [verge_start, road_start, 1.0 / nw.SNOW_EDGE_SOFT,
                 0.5 * lane_width_m, look.materials.snow_albedo, look.materials.snow_retro_mcd,
                 nw.WHEEL_TRACK_OFFSET_M, nw.WHEEL_TRACK_HALF_M, nw.WHEEL_TRACK_EDGE_M],
    }


def particle_uniforms(kind, t_s: float, pose, camera, ego_speed_mps: float, beam, lamps_ego: np.ndarray,
                      sigma_per_m: float, znear_m: float, zfar_m: float) -> dict:
    """The uniforms of the particle pass (:data:`~roadpred.sensors.nir.glsl.PARTICLE_VERTEX`) for ``kind`` at frame time ``t_s``.

    The arguments of :func:`~roadpred.sensors.nir.weather.add_particles` (``kind`` : weather.Particles, ``pose`` : EgoPose,
    ``camera`` : CameraModel, ``lamps_ego`` (L, 3) [m] with L <= 4), and the label pass's clipping planes
    [m]. The box position is reduced to small numbers here in float64 (:func:`~roadpred.sensors.nir.weather.particle_box_offset`).
    """
    from roadpred.records import camera as cm
    from roadpred.sensors.nir import weather as nw

    centre = nw.particle_box_centre(kind, pose, camera)
    lamps = np.zeros((4, 3), np.float32)
    lamps_ego = np.asarray(lamps_ego, float).reshape(-1, 3)
    lamps[:len(lamps_ego)] = lamps_ego
    streak = nw.particle_velocity_ego(kind, ego_speed_mps) * kind.streak_s if kind.streak_s > 0.0 else np.zeros(3)
    return {
        "box": np.asarray(kind.box_m, float), "offset": nw.particle_box_offset(kind, t_s, centre),
        "world_to_ego": cm.ego_to_world_matrix(pose)[:3, :3].T, "centre_ego": cm.world_to_ego(centre[None], pose)[0],
        "ego_to_cam": cm.ego_to_camera_rotation(camera), "cam_t": cm.ego_to_camera_translation(camera),
        "focal": (camera.fx, camera.fy), "principal": (camera.cx, camera.cy), "streak_back": streak,
        "streaked": int(kind.streak_s > 0.0), "n_lamps": len(lamps_ego), "lamps": lamps,
        "cam_ego": cm.camera_position_ego(camera), "extinction": float(sigma_per_m),
        "coverage_k": 0.5 * kind.diameter_m * camera.fx, "albedo_pi": kind.albedo / math.pi,
        "beam": beam_uniform(beam), "clip": (znear_m, zfar_m),
    }
