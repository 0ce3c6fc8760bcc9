"""Weather in the NIR image: wet road, lying snow, fog (attenuation and headlight backscatter),
falling snow and rain. Pure numpy functions called by :class:`roadpred.sensors.nir.renderer.NirRenderer`.

Intensities come only from ``scene.weather`` (:class:`roadpred.scene.road.WeatherConfig`), never from the
scene's name. Weather changes what the camera sees, never the labels or the depth: the road under snow
is still road, a flake in front of a car does not make it sky.

- **Wet road** (``wetness`` w): water in the surface texture darkens it (Lekner & Dorf 1988: light
  scattered by the surface escapes the water only below the critical angle, the rest is reflected
  back and partly absorbed): the wet/dry albedo ratio of a surface of albedo A is
  ``(1 - r_e) (1 - r_i) / (1 - r_i A)`` with ``r_e`` the Lambertian mean reflectance of water
  (:data:`WATER_MEAN_REFLECTANCE`, from Fresnel's equations) and ``r_i = 1 - (1 - r_e) / n^2`` its
  internal one (about 0.52 for asphalt, 0.58 for paint); it is applied in proportion to w to
  the diffuse and the retroreflected light of the road surface (both are light scattered in the
  texture). Markings carry their own measured coefficients: their retroreflection is the run's
  effective coefficient for the sequence's weather (:func:`marking_retro_mcd`, encoded in the
  mesh), so only their diffuse part darkens here. This is the *damp* road whose water sits inside
  the surface texture (a road after rain; w = 1 is EN 1436's condition of wetness).
- **Water film in rain** (``rain`` r, with ``wetness`` w): falling rain keeps a film of depth
  ``h = w * DAMP_FILM_MM + r * RAIN_FILM_MM`` on the road (a steady rain of ~25 mm/h keeps about
  1 mm on a 2.5 % cross-fall, after Gallaway). Where the film tops the macrotexture
  (``TEXTURE_DEPTH_MM``) the road is a flat water surface: light reaches the surface and comes back
  to the camera only through it, so the asphalt's diffuse and retroreflected light and the paint's
  diffuse light are scaled by the Fresnel transmission of water squared, ``T(theta)^2`` at the
  pixel's incidence angle (camera and lamps nearly co-located) — about 0.3 at 10 m and under 0.05 at
  40 m for a camera 1.3 m up. A marking's retroreflection in the film is its measured RR, which
  already holds the water surface at EN 1436's 30 m geometry (illumination 1.24 deg, observation
  2.29 deg above the road: ``T_ref^2`` = :data:`RR_TRANSMISSION`); so the film scales it only by
  ``min(T(theta)^2 / T_ref^2, 1)``: dimmer beyond the measuring geometry, never brighter than RR
  nearer (how RR changes at steeper angles is not measured). The fraction of the surface under a
  continuous film is a smooth step in ``h / TEXTURE_DEPTH_MM`` (0 below 0.2, 1 from 1.0), so a
  damp road (B-like) is untouched and a sweep over ``rain`` changes smoothly.
  Mirror images of oncoming lights on the wet road are in :mod:`~roadpred.sensors.nir.lights`.
- **Wheel tracks in the wet**: the tracks of both lanes (as for lying snow: ``WHEEL_TRACK_*``) dry
  first once the rain stops (tyres squeeze and spray the water out), so on a damp road without
  rain they hold ``1 - TRACK_DRYING`` of the wetness (lighter); in rain the ruts collect water: the
  film in them is deeper by ``rain * RUT_DEPTH_MM`` (darker, a mirror sooner).
- **Lying snow** (``snow_cover`` c): a world-anchored smooth noise field decides where snow lies;
  the verge is covered where the field exceeds about ``1 - 2c``, the road ``1 - c``, except
  in the wheel tracks of both lanes (cleared by traffic), so markings (outside the tracks) vanish
  first. Snow's albedo and R_L are the look's materials (``snow_albedo``, ``snow_retro_mcd``,
  :mod:`roadpred.sensors.nir.materials`).
- **Fog** (extinction ``sigma`` [1/m]): lamp -> surface -> camera light is attenuated by
  ``exp(-sigma (d_lamp + d_camera))`` (inside :func:`roadpred.sensors.nir.photometry.shade`), and the beam
  scattered back along each pixel's ray adds the veil ``int sigma p E(s) exp(-sigma (r + s)) ds``
  (:func:`fog_veil`, on a coarse pixel grid, then upsampled).
- **Falling snow and rain** (``snow``, ``rain``): particles in a box that travels with the camera,
  world-anchored so they fall and stream past between frames (a pure function of seed and frame
  time); each is lit by the headlamps, depth-tested against the scene and splatted (rain drops as
  short motion-blur streaks). Rain also blurs the image slightly (water on the windscreen).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from roadpred.records.camera import camera_position_ego, world_to_ego

#: width of the soft edge of lying snow in units of the uniform snow field
SNOW_EDGE_SOFT = 0.08
#: wheel tracks kept clear of lying snow: offset from the lane centre, half width, soft edge [m]
WHEEL_TRACK_OFFSET_M = 0.8
WHEEL_TRACK_HALF_M = 0.3
WHEEL_TRACK_EDGE_M = 0.25
#: backscatter phase function of fog droplets near 180 deg [1/sr]
FOG_BACKSCATTER_PER_SR = 0.03
#: water film [mm]: held in the texture of a damp road at wetness 1; kept by steady rain at rain 1
DAMP_FILM_MM = 0.1
RAIN_FILM_MM = 1.2
#: mean texture depth of an asphalt surface course [mm] (a film deeper than this is a flat mirror)
TEXTURE_DEPTH_MM = 0.8
#: refractive index of water (NIR)
WATER_INDEX = 1.333
#: wheel tracks in the wet: share of the wetness they lose first when the rain has stopped; rut
#: depth that fills with water in rain at intensity 1 [mm]
TRACK_DRYING = 0.5
RUT_DEPTH_MM = 3.0
#: rain intensity from which the tracks no longer dry (the rain re-wets them)
TRACK_DRYING_RAIN = 0.1
#: EN 1436 30 m measuring geometry: illumination and observation angles above the road [deg]
EN1436_ILLUMINATION_DEG = 1.24
EN1436_OBSERVATION_DEG = 2.29
#: most samples along one rain streak
STREAK_SAMPLES = 24
#: range the fog veil is integrated to where a ray hits nothing [m]
FOG_SKY_RANGE_M = 150.0


@dataclass(frozen=True)
class Weather:
    """The weather intensities the renderer uses (see :class:`roadpred.scene.road.WeatherConfig`)."""

    wetness: float = 0.0
    rain: float = 0.0
    snow: float = 0.0
    snow_cover: float = 0.0
    fog_density_per_m: float = 0.0

    @classmethod
    def from_config(cls, cfg) -> Weather:
        """From a scene's ``weather`` section (validated there)."""
        return cls(wetness=float(cfg.wetness), rain=float(cfg.rain), snow=float(cfg.snow),
                   snow_cover=float(cfg.snow_cover), fog_density_per_m=float(cfg.fog_density_per_m))

    @property
    def is_clear(self) -> bool:
        return not any((self.wetness, self.rain, self.snow, self.snow_cover, self.fog_density_per_m))


def water_transmission(cos_incidence: np.ndarray, index: float = WATER_INDEX) -> np.ndarray:
    """Fresnel transmittance (N,) float32 of unpolarized light from air into water.

    ``cos_incidence`` (N,) cosine of the angle between the ray and the surface normal.
    """
    ci = np.clip(np.abs(cos_incidence).astype(np.float64), 1e-6, 1.0)
    st = np.sqrt(1.0 - ci * ci) / index
    ct = np.sqrt(np.maximum(1.0 - st * st, 0.0))
    rs = ((ci - index * ct) / (ci + index * ct)) ** 2
    rp = ((ct - index * ci) / (ct + index * ci)) ** 2
    return (1.0 - 0.5 * (rs + rp)).astype(np.float32)


def _mean_reflectance(index: float, n: int = 4096) -> float:
    """Reflectance of a water surface to Lambertian light, ``int R(theta) sin(2 theta) dtheta`` (midpoint rule)."""
    theta = (np.arange(n) + 0.5) * (0.5 * np.pi / n)
    r = 1.0 - water_transmission(np.cos(theta), index).astype(np.float64)
    return float((r * np.sin(2.0 * theta)).sum() * (0.5 * np.pi / n))


#: Lambertian mean reflectance of a water surface from above (r_e) and from inside (r_i)
WATER_MEAN_REFLECTANCE = _mean_reflectance(WATER_INDEX)
WATER_INTERNAL_REFLECTANCE = 1.0 - (1.0 - WATER_MEAN_REFLECTANCE) / WATER_INDEX**2
#: (T_in T_out) of the water surface at EN 1436's 30 m geometry (the geometry RR is measured in)
RR_TRANSMISSION = float(water_transmission(np.array([math.sin(math.radians(EN1436_ILLUMINATION_DEG))]))[0]
                        * water_transmission(np.array([math.sin(math.radians(EN1436_OBSERVATION_DEG))]))[0])


def wet_darkening(albedo: np.ndarray) -> np.ndarray:
    """Wet/dry reflectance ratio (N,) float32 of a fully wetted surface of dry ``albedo`` (N,) [0..1]
    (Lekner & Dorf 1988)."""
    f32 = np.float32
    ri = f32(WATER_INTERNAL_REFLECTANCE)
    return f32((1.0 - WATER_MEAN_REFLECTANCE) * (1.0 - WATER_INTERNAL_REFLECTANCE)) / (f32(1.0) - ri * albedo)


def track_drying(rain: float) -> float:
    """Share of the wetness the wheel tracks have lost at ``rain`` intensity 0..1 (none in rain)."""
    return TRACK_DRYING * max(0.0, 1.0 - float(rain) / TRACK_DRYING_RAIN)


def track_wetness(wetness: float, rain: float, in_track: np.ndarray) -> np.ndarray:
    """Wetness (N,) float32 of road points ``in_track`` (N,) 0..1 (1 inside a wheel track)."""
    return np.float32(wetness) * (np.float32(1.0) - np.float32(track_drying(rain)) * in_track)


def track_film_mm(wetness: float, rain: float, in_track: np.ndarray) -> np.ndarray:
    """Water film depth (N,) float32 [mm] of road points ``in_track`` (N,) 0..1 (ruts fill in rain)."""
    return np.float32(film_depth_mm(wetness, rain)) + np.float32(rain * RUT_DEPTH_MM) * in_track


def wet_road(albedo: np.ndarray, retro_mcd: np.ndarray, paint: np.ndarray, wetness: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Albedo and retroreflection (N,) float32 of road points with water in the texture.

    ``wetness`` (N,) 0..1 per point (:func:`track_wetness`); on ``paint`` (N,) bool the
    retroreflection is the marking's own (already its coefficient for the weather) and stays.
    """
    loss = wetness * (np.float32(1.0) - wet_darkening(albedo))
    factor = np.float32(1.0) - loss
    return albedo * factor, np.where(paint, retro_mcd, retro_mcd * factor)


def film_depth_mm(wetness: float, rain: float) -> float:
    """Water film depth [mm] on the road for ``wetness`` and ``rain`` intensities 0..1."""
    return float(wetness) * DAMP_FILM_MM + float(rain) * RAIN_FILM_MM


def film_cover(depth_mm):
    """Fraction 0..1 of the road surface under a continuous water film of ``depth_mm`` (float or (N,) [mm])."""
    x = np.clip((np.asarray(depth_mm, dtype=np.float32) * np.float32(1.0 / TEXTURE_DEPTH_MM) - np.float32(0.2))
                / np.float32(0.8), 0.0, 1.0)
    out = x * x * (np.float32(3.0) - np.float32(2.0) * x)
    return float(out) if out.ndim == 0 else out


def has_film(wetness: float, rain: float) -> bool:
    """Whether any road point can lie under a film (the shader's ``FILM`` block is needed)."""
    return film_cover(film_depth_mm(wetness, rain)) > 0.0 or rain > 0.0


def water_film(albedo: np.ndarray, retro_mcd: np.ndarray, paint: np.ndarray, cos_incidence: np.ndarray,
               depth_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Albedo and retroreflection (N,) float32 of road points under a water film of ``depth_mm`` (N,) [mm].

    Light in and out passes the water surface (Fresnel transmission squared at the incidence angle
    ``cos_incidence`` (N,)); on ``paint`` (N,) bool the retroreflection is the measured RR (which holds
    the water surface at the EN 1436 geometry), scaled by ``min(T^2 / RR_TRANSMISSION, 1)``.
    """
    f32 = np.float32
    cover = film_cover(depth_mm)
    through = water_transmission(cos_incidence) ** 2
    scale = f32(1.0) - cover + cover * through
    paint_scale = f32(1.0) - cover + cover * np.minimum(through * f32(1.0 / RR_TRANSMISSION), f32(1.0))
    return albedo * scale, retro_mcd * np.where(paint, paint_scale, scale)


def marking_retro_mcd(dry_mcd: np.ndarray, wet_mcd: np.ndarray, rain_mcd: np.ndarray, wetness: float,
                      rain: float) -> np.ndarray:
    """A marking's effective retroreflection (M,) [mcd m^-2 lx^-1] under the sequence's weather.

    Linear in ``wetness`` from R_L dry (``dry_mcd`` (M,)) to RW (``wet_mcd``: wetness 1 is EN 1436's
    condition of wetness), then with the road's film cover (:func:`film_cover`) to RR (``rain_mcd``: a
    continuous film, EN 1436's 20 mm/h). The renderer encodes it in the marking's mesh; the film's
    geometry dependence is left to the shading (:func:`water_film`).
    """
    damp = dry_mcd + float(wetness) * (wet_mcd - dry_mcd)
    cover = film_cover(film_depth_mm(wetness, rain))
    return damp + cover * (rain_mcd - damp)


def paint_albedo_threshold(materials) -> float:
    """Albedo above which a road pixel is marking paint: halfway between the paint and the brighter
    road surface (asphalt or concrete) of ``materials`` (:class:`roadpred.sensors.nir.materials.Materials`)."""
    return 0.5 * (float(materials.paint_albedo) + max(float(materials.asphalt_albedo), float(materials.concrete_albedo)))


def wheel_tracks(lateral_m: np.ndarray, lane_width_m: float) -> np.ndarray:
    """Weight (N,) float32 of ground points at ``lateral_m`` (N,) [m] in a wheel track: 1 inside, 0 outside
    (a soft edge of ``WHEEL_TRACK_EDGE_M``; tracks at lane centre +- ``WHEEL_TRACK_OFFSET_M``)."""
    f32 = np.float32
    lane = np.abs(np.abs(lateral_m) - f32(0.5 * lane_width_m))
    return f32(1.0) - np.clip((np.abs(lane - f32(WHEEL_TRACK_OFFSET_M)) - f32(WHEEL_TRACK_HALF_M))
                              / f32(WHEEL_TRACK_EDGE_M), 0.0, 1.0)


def snow_starts(cover: float) -> tuple[float, float]:
    """Field values where lying snow starts on the verge and on the road for ``snow_cover`` 0..1.

    Coverage is ``clip((field - start) / SNOW_EDGE_SOFT, 0, 1)``: 0 everywhere for a covered fraction 0,
    1 everywhere for 1, a soft edge between; the verge is covered as if ``cover`` were twice as high.
    """
    def start(fraction: float) -> float:
        return (1.0 - fraction) * (1.0 + SNOW_EDGE_SOFT) - SNOW_EDGE_SOFT

    return start(min(1.0, 2.0 * cover)), start(cover)


def snow_coverage(field: np.ndarray, lateral_m: np.ndarray, on_road: np.ndarray, cover: float,
                  lane_width_m: float) -> np.ndarray:
    """Fraction (N,) float32 of each ground point covered by lying snow.

    Parameters
    ----------
    field : (N,) float32        world-anchored smooth noise, about uniform in [0, 1]
    lateral_m : (N,) float32    offset from the centreline [m]
    on_road : (N,) bool
    cover : float               ``snow_cover`` 0..1
    lane_width_m : float        lane width; wheel tracks at lane centre +- 0.8 m, 0.6 m wide
    """
    f32 = np.float32
    verge_start, road_start = snow_starts(cover)
    verge = np.clip((field - f32(verge_start)) * f32(1.0 / SNOW_EDGE_SOFT), 0.0, 1.0)
    road = np.clip((field - f32(road_start)) * f32(1.0 / SNOW_EDGE_SOFT), 0.0, 1.0)
    track = f32(1.0) - wheel_tracks(lateral_m, lane_width_m)  # 0 inside a track
    return np.where(on_road, road * track, verge).astype(np.float32)


def fog_veil(depth: np.ndarray, ray_ego: np.ndarray, lamps_cam_ego: np.ndarray, beam, sigma_per_m: float,
             n_samples: int = 16) -> np.ndarray:
    """Luminance [cd m^-2] of headlight light scattered back by fog along each ray, (N,) float32.

    Parameters
    ----------
    depth : (N,) float32 [m]     camera depth of the hit surface, 0 = sky (integrated to FOG_SKY_RANGE_M)
    ray_ego : (3, N) float32     ray per unit camera depth, ego axes
    lamps_cam_ego : (L, 3)       lamp positions relative to the camera [m]
    beam : LowBeam
    sigma_per_m : float          extinction coefficient [1/m]
    """
    f32 = np.float32
    ray_len = np.sqrt((ray_ego * ray_ego).sum(axis=0))  # metres of path per metre of camera depth
    far = np.where(depth > 0, depth, f32(FOG_SKY_RANGE_M) / ray_len)
    # log-spaced depths from 0.3 m to the surface; midpoint rule
    u = (np.arange(n_samples, dtype=np.float32) + f32(0.5)) / f32(n_samples)
    near = f32(0.3)
    ratio = np.maximum(far / near, f32(1.0001))
    z = near * ratio[None, :] ** u[:, None]  # (K, N)
    dz = z * np.log(ratio)[None, :] / f32(n_samples)
    px, py, pz = z * ray_ego[0], z * ray_ego[1], z * ray_ego[2]
    s = z * ray_len[None, :]
    veil = np.zeros(z.shape, dtype=np.float32)
    for lx, ly, lz in lamps_cam_ego:
        dx, dy, dz_ = px - lx, py - ly, pz - lz
        r2 = np.maximum(dx * dx + dy * dy + dz_ * dz_, f32(0.01))
        ahead = dx > f32(0.05)
        inv_x = f32(1.0) / np.where(ahead, dx, f32(1.0))
        intensity = np.where(ahead, beam.intensity_cd(dy * inv_x, dz_ * inv_x), f32(0.0))
        veil += intensity / r2 * np.exp(-f32(sigma_per_m) * (np.sqrt(r2) + s))
    return (f32(sigma_per_m * FOG_BACKSCATTER_PER_SR) * (veil * dz * ray_len[None, :]).sum(axis=0)).astype(np.float32)


@dataclass(frozen=True)
class Particles:
    """Falling particles: count per unit intensity, fall speed, size, albedo, box around the camera."""

    count: int
    fall_mps: float
    diameter_m: float
    albedo: float
    streak_s: float  # exposure time that smears a particle into a streak [s]
    box_m: tuple[float, float, float] = (40.0, 40.0, 12.0)


#: wind that drifts the falling particles (x, y, world axes) [m/s]
WIND_MPS = (1.0, 0.5)
SNOWFLAKES = Particles(count=60000, fall_mps=1.0, diameter_m=0.006, albedo=0.9, streak_s=0.0)
RAINDROPS = Particles(count=60000, fall_mps=8.0, diameter_m=0.003, albedo=0.6, streak_s=0.008)


def particle_positions(base: np.ndarray, kind: Particles, t_s: float, centre_world: np.ndarray,
                       wind_mps: tuple[float, float] = WIND_MPS) -> np.ndarray:
    """World positions (M, 3) [m] at time ``t_s`` of particles with start offsets ``base`` (M, 3) in [0, 1).

    Each falls at ``kind.fall_mps`` and drifts with the wind; positions wrap in a box of
    ``kind.box_m`` centred at ``centre_world`` (3,), so the box travels with the camera while each
    particle stays put in the world between wraps.
    """
    box = np.asarray(kind.box_m)
    velocity = np.array([wind_mps[0], wind_mps[1], -kind.fall_mps])
    p = base * box + velocity * t_s
    return np.mod(p - centre_world + 0.5 * box, box) - 0.5 * box + centre_world


def particle_box_offset(kind: Particles, t_s: float, centre_world: np.ndarray,
                        wind_mps: tuple[float, float] = WIND_MPS) -> np.ndarray:
    """(3,) float64 [m]: ``(velocity t_s - centre_world + box / 2) mod box``, so that a particle's offset from
    the box centre is ``(base * box + offset) mod box - box / 2`` (:func:`particle_positions` in small
    numbers, as the GL particle pass computes it in float32)."""
    box = np.asarray(kind.box_m)
    velocity = np.array([wind_mps[0], wind_mps[1], -kind.fall_mps])
    return np.mod(velocity * t_s - np.asarray(centre_world, float) + 0.5 * box, box)


def particle_box_centre(kind: Particles, pose, camera) -> np.ndarray:
    """World position (3,) [m] of the centre of ``kind``'s particle box: at camera height, ahead of the
    camera so most of the box lies in view."""
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    forward = np.array([c, s, 0.0])
    return np.array([pose.x_m, pose.y_m, pose.z_m + camera.mount_height_m]) + (
        camera.mount_x_m + 0.4 * kind.box_m[0] - 2.0) * forward


def particle_velocity_ego(kind: Particles, ego_speed_mps: float) -> np.ndarray:
    """(3,) [m/s] a particle's velocity relative to the camera, ego axes (the camera drives, it falls)."""
    return np.array([-ego_speed_mps, 0.0, -kind.fall_mps])


def splat(radiance: np.ndarray, pixels: np.ndarray, depth_m: np.ndarray, value: np.ndarray,
          scene_depth: np.ndarray) -> None:
    """Add ``value`` (M,) [cd m^-2] at ``pixels`` (M, 2) [px] in place, where the particle at camera
    depth ``depth_m`` (M,) is in front of the scene (``scene_depth`` (H, W), 0 = sky)."""
    h, w = radiance.shape
    ok = (depth_m > 0.3) & np.isfinite(pixels).all(axis=1)
    ok[ok] = (pixels[ok, 0] > -0.5) & (pixels[ok, 0] < w - 0.5) & (pixels[ok, 1] > -0.5) & (pixels[ok, 1] < h - 0.5)
    u = np.rint(pixels[ok, 0]).astype(np.int64)
    v = np.rint(pixels[ok, 1]).astype(np.int64)
    d, val = depth_m[ok], value[ok]
    behind = scene_depth[v, u]
    visible = (behind == 0) | (d < behind)
    add_samples(radiance, v[visible] * w + u[visible], val[visible])


def add_samples(radiance: np.ndarray, flat_index: np.ndarray, value: np.ndarray) -> None:
    """Add ``value`` (K,) [cd m^-2] at pixels ``flat_index`` (K,) int (``row * W + column``) to ``radiance``
    (H, W) float32 in place (summed per pixel in float64 first)."""
    h, w = radiance.shape
    if len(flat_index):
        radiance += np.bincount(flat_index, weights=value, minlength=h * w).reshape(h, w).astype(np.float32)


def add_particles(radiance: np.ndarray, depth: np.ndarray, base: np.ndarray, kind: Particles, t_s: float,
              pose, camera, ego_speed_mps: float, beam, lamps_ego: np.ndarray, sigma_per_m: float) -> None:
    """Splat the lit particles of ``kind`` into ``radiance`` (H, W) [cd m^-2] in place.

    Parameters
    ----------
    depth : (H, W) float32 [m]      the scene's depth (particles behind it are hidden), 0 = sky
    base : (M, 3) float             start offsets in [0, 1) (see :func:`particle_positions`)
    t_s : float [s]                 frame time
    pose : EgoPose; camera : CameraModel
    ego_speed_mps : float           the camera's speed (rain streaks)
    beam : LowBeam; lamps_ego : (L, 3) [m] the headlamps in the ego frame
    sigma_per_m : float             fog extinction
    """
    f32 = np.float32
    centre = particle_box_centre(kind, pose, camera)
    ego = world_to_ego(particle_positions(base, kind, t_s, centre), pose)
    rel_v = particle_velocity_ego(kind, ego_speed_mps)
    proj = camera.ego_to_pixel(ego)
    # keep particles whose image (streak end or start) can fall inside the image
    start = camera.ego_to_pixel(ego - rel_v * kind.streak_s) if kind.streak_s > 0.0 else proj
    keep = (proj.depth_m > 0.3) & (start.depth_m > 0.3) & (proj.valid | start.valid)
    ego, p0, p1 = ego[keep], proj.pixels[keep], start.pixels[keep]
    z0, z1 = proj.depth_m[keep], start.depth_m[keep]
    light = np.zeros(len(ego), dtype=np.float32)
    sigma = sigma_per_m
    cam_dist = np.linalg.norm(ego - camera_position_ego(camera), axis=1)
    for lamp in np.asarray(lamps_ego):
        rel = (ego - lamp).astype(np.float32)
        ahead = rel[:, 0] > 0.05
        inv_x = f32(1.0) / np.where(ahead, rel[:, 0], f32(1.0))
        r2 = np.maximum((rel * rel).sum(axis=1), f32(1e-4))
        intensity = np.where(ahead, beam.intensity_cd(rel[:, 1] * inv_x, rel[:, 2] * inv_x), 0.0)
        light += (intensity / r2 * np.exp(-sigma * (np.sqrt(r2) + cam_dist))).astype(np.float32)
    coverage = np.minimum(np.pi * (0.5 * kind.diameter_m * camera.fx / z0) ** 2, 1.0)
    value = light * (kind.albedo / np.pi) * coverage
    if kind.streak_s <= 0.0:
        splat(radiance, p0, z0, value, depth)
        return
    # motion blur over the exposure (the particle falls, the camera drives forward): samples along
    # the streak in the image, about one per pixel of its length, at most STREAK_SAMPLES
    length = np.linalg.norm(p1 - p0, axis=1)
    n = np.clip(np.ceil(length), 1, STREAK_SAMPLES).astype(np.int64)
    owner = np.repeat(np.arange(len(n)), n)
    first = np.cumsum(n) - n
    a = ((np.arange(owner.size) - first[owner]) / np.maximum(n[owner] - 1, 1))[:, None]
    splat(radiance, p0[owner] + a * (p1[owner] - p0[owner]), z0[owner] + a[:, 0] * (z1[owner] - z0[owner]),
             value[owner] / n[owner], depth)


def gaussian_blur(image: np.ndarray, sigma_px: float) -> np.ndarray:
    """Separable Gaussian blur (H, W) float32 (OpenCV)."""
    import cv2

    if sigma_px <= 0.05:
        return image
    k = 2 * int(math.ceil(3.0 * sigma_px)) + 1
    return cv2.GaussianBlur(image, (k, k), sigma_px)


#: windscreen drops: count at rain intensity 1, wiper period [s], drop radius range at 640 px width
WINDSCREEN_DROPS = 80
WIPER_PERIOD_S = 1.2
DROP_RADIUS_PX = (3.0, 11.0)


def windscreen_drops(seed_stream, t_s: float, rain: float, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """Drops on the windscreen at time ``t_s``: centres (N, 2) [px] and radii (N,) [px].

    Drops land at random times during a wiper cycle and are wiped at its end: cycle ``c`` draws its
    drops from ``seed_stream(4, c)`` (a pure function of the seed and the cycle), and a drop is
    visible once its landing time has passed, so every frame is a pure function of (seed, t).
    """
    h, w = shape
    cycle = int(math.floor(t_s / WIPER_PERIOD_S + 1e-9))
    rng = seed_stream(4, cycle)
    n = int(round(WINDSCREEN_DROPS * rain))
    land = rng.random(n) * WIPER_PERIOD_S
    centres = rng.random((n, 2)) * np.array([w, h])
    radii = rng.uniform(*DROP_RADIUS_PX, size=n) * (w / 640.0)
    seen = land <= t_s - cycle * WIPER_PERIOD_S
    return centres[seen], radii[seen]


def apply_windscreen_drops(radiance: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Each drop is an out-of-focus lens: inside its disc the scene appears strongly blurred and a
    little brighter (it gathers light from a wider cone), with a soft edge."""
    if len(radii) == 0:
        return radiance
    h, w = radiance.shape
    blurred = gaussian_blur(radiance, 0.012 * w)
    mask = np.zeros((h, w), np.float32)
    for (u, v), r in zip(centres, radii, strict=True):
        u0, u1 = max(0, int(u - r - 2)), min(w, int(u + r + 3))
        v0, v1 = max(0, int(v - r - 2)), min(h, int(v + r + 3))
        if u0 >= u1 or v0 >= v1:
            continue
        d = np.hypot(np.arange(u0, u1)[None, :] - u, np.arange(v0, v1)[:, None] - v)
        disc = np.clip(r + 1.0 - d, 0.0, 1.0).astype(np.float32)
        np.maximum(mask[v0:v1, u0:u1], disc, out=mask[v0:v1, u0:u1])
    # only the pixels under a drop change (elsewhere the blend is radiance * 1 + blurred * 0, exactly radiance)
    out = radiance.copy()
    inside = np.flatnonzero(mask)
    m = mask.ravel()[inside]
    out.ravel()[inside] = radiance.ravel()[inside] * (np.float32(1.0) - m) + blurred.ravel()[inside] * np.float32(1.15) * m
    return out
