"""The NIR camera's timing: the auto-exposure loop, motion blur over the exposure, rolling shutter.

Pure numpy / OpenCV functions used by :class:`roadpred.sensors.nir.renderer.NirRenderer` (its ``render``),
testable without GL.

**Exposure.** The sensor reaches full scale at the luminance ``L_fs = K / (t_exp * gain)``
[cd m^-2] (``t_exp`` [s] the integration time, ``gain`` the analogue gain). ``K`` [cd m^-2 s] is per
sequence: ``NirLook.exposure_cd`` is the full-scale luminance at the reference setting
(:data:`REFERENCE_EXPOSURE_S`, :data:`REFERENCE_GAIN`, the defaults' maximum sensitivity), so with
the default limits a dark rural scene runs at the maximum exposure and gain, as night automotive
cameras do, at the full scale the fixed exposure had before.

**Metering** (:func:`meter`), on the pre-sensor luminance, over the lower half of the image (the
road ahead; sky, horizon lamps and the upper scene left out): the *average* rule puts the mean of
log luminance at mid grey (:data:`MID_GREY`, 18 % of full scale), and the *highlight* rule keeps
the :data:`HIGHLIGHT_PERCENTILE` th percentile at or below :data:`HIGHLIGHT_LEVEL` of full scale; the
desired ``L_fs`` is the larger (the darker exposure) of the two, so at most about 2 % of the
metering window reaches full scale (bright markings close to the car, lamps).

**Loop** (:func:`exposure_from_history`): a damped, finite-memory filter. The exposure of frame
``k`` is the weighted geometric mean of the desired ``L_fs`` of frames ``k-1 .. k-M``
(:data:`AE_MEMORY` frames, weights decaying by :data:`AE_DECAY` per frame; frames before 0 take
frame 0's value), clamped to what the limits allow. Exposure time is raised first, gain only once
the time is at its maximum (exposure priority: gain adds noise). The exposure of every frame is
thus a pure function of (seed, frame): the renderer re-renders the few earlier frames' luminance
when their metering is not cached (the first frame of a chunk, random access). The metering reads
the luminance (no feedback through clipping): a loop with an ideal, unsaturated light meter.

**Noise with gain.** At gain ``g`` full scale is reached with ``full_well_e * REFERENCE_GAIN / g``
electrons (``NirLook.full_well_e`` holds at the reference gain), so a short, low-gain exposure of a
bright scene has less relative shot noise; the read noise [e-] is kept.

**Motion** (:func:`motion_maps`, :func:`blur_and_shutter`): the camera moves during the exposure
(the ego's speed and yaw, pitch and roll rates: a twist ``(v, w)`` in the mid-exposure camera frame,
from the truth pose at ``t_mid +- TWIST_HALF_S``). A pixel ``q`` with depth ``z`` (sky: at infinity)
seen at time offset ``tau`` shows what the mid-exposure image shows at ``pi(P - tau (v + w x P))``
with ``P = z * ray(q)`` and ``pi`` the pinhole projection (first order in ``tau``; the static scene
assumption: road users are treated as static over the exposure, their own motion in 20 ms is a few
pixels at most). Motion blur averages the luminance sampled (``cv2.remap``, bilinear) at
``n`` points evenly spread along each pixel's path over ``[-t_exp / 2, t_exp / 2]`` (exact maps at
both ends, the samples on the straight line between them; ``n`` from the longest path, up to
:data:`MAX_BLUR_SAMPLES`). With a rolling shutter of line time ``l``, row ``r`` is exposed around
``t_mid + (r - H / 2) l``: its time offset is added to every sample, and labels and depth are warped
with the same map at the row's mid-exposure (nearest neighbour), so they stay aligned with the
image. Without a rolling shutter, labels and depth are the mid-exposure instant's, unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from roadpred.records.camera import CameraModel

#: exposure time [s] and analogue gain at which ``NirLook.exposure_cd`` is the full-scale luminance
REFERENCE_EXPOSURE_S = 0.020
REFERENCE_GAIN = 8.0
#: average rule: the mean of log luminance of the metering window goes to this fraction of full scale
MID_GREY = 0.18
#: highlight rule: this percentile of the window's luminance ...
HIGHLIGHT_PERCENTILE = 98.0
#: ... stays at or below this fraction of full scale
HIGHLIGHT_LEVEL = 0.9
#: luminance floor of the log mean [cd m^-2] (unlit pixels: around the sensor's noise floor)
METER_FLOOR_CD = 0.01
#: frames of metering the exposure depends on, and the weight decay per frame back
AE_MEMORY = 4
AE_DECAY = 0.5
#: half the interval the ego's twist is differenced over [s]
TWIST_HALF_S = 0.025
#: at most this many luminance samples along the motion during one exposure
MAX_BLUR_SAMPLES = 16
#: sample spacing along the longest motion path [px]
BLUR_STEP_PX = 1.5


@dataclass(frozen=True)
class ExposureLimits:
    """What the camera can set: exposure time [s] and analogue gain ranges (from ``CameraConfig``)."""

    min_exposure_s: float = 20e-6
    max_exposure_s: float = 0.020
    min_gain: float = 1.0
    max_gain: float = 8.0

    @classmethod
    def from_config(cls, cfg, height_px: int) -> ExposureLimits:
        """From a ``CameraConfig``: the maximum time is also bounded by the frame period less the
        rolling-shutter readout (``height_px`` lines of ``rolling_shutter_line_us``)."""
        period = 1.0 / cfg.frame_rate_hz - height_px * cfg.rolling_shutter_line_us * 1e-6
        t_max = min(cfg.max_exposure_ms * 1e-3, max(period, cfg.min_exposure_ms * 1e-3))
        return cls(cfg.min_exposure_ms * 1e-3, t_max, cfg.min_gain, cfg.max_gain)


@dataclass(frozen=True)
class Exposure:
    """One frame's setting: ``t_exp_s`` [s], ``gain``, and the full-scale luminance ``full_scale_cd`` [cd m^-2]."""

    t_exp_s: float
    gain: float
    full_scale_cd: float

    def to_dict(self) -> dict[str, float]:
        return {"t_exp_s": self.t_exp_s, "gain": self.gain, "full_scale_cd": self.full_scale_cd}


def sensor_constant(exposure_cd: float) -> float:
    """``K`` [cd m^-2 s] of a sequence whose full scale at the reference setting is ``exposure_cd``."""
    return float(exposure_cd) * REFERENCE_EXPOSURE_S * REFERENCE_GAIN


def meter(radiance: np.ndarray) -> float:
    """The desired full-scale luminance of one frame, as ``log(L_fs / (cd m^-2))`` (see the module docstring).

    ``radiance``: (H, W) float32 [cd m^-2], before the sensor; the metering window is rows ``H // 2 ..``.
    """
    window = radiance[radiance.shape[0] // 2:]
    mean_log = float(np.mean(np.log(np.maximum(window, np.float32(METER_FLOOR_CD)), dtype=np.float64)))
    highlight = float(np.percentile(window, HIGHLIGHT_PERCENTILE))
    return max(mean_log - math.log(MID_GREY), math.log(max(highlight, METER_FLOOR_CD) / HIGHLIGHT_LEVEL))


def history_frames(frame: int, memory: int = AE_MEMORY) -> list[int]:
    """The frames whose metering sets ``frame``'s exposure, nearest first: ``max(frame - j, 0)``, j = 1..M."""
    return [max(frame - j, 0) for j in range(1, memory + 1)]


def setting_for(full_scale_cd: float, k: float, limits: ExposureLimits) -> Exposure:
    """The (exposure time, gain) that reach ``full_scale_cd`` [cd m^-2] with sensor constant ``k``:
    time first (up to its maximum), then gain; clamped to the limits (the returned ``full_scale_cd``
    is what the setting gives)."""
    product = k / full_scale_cd  # t_exp * gain [s]
    t_exp = min(max(product / limits.min_gain, limits.min_exposure_s), limits.max_exposure_s)
    gain = min(max(product / t_exp, limits.min_gain), limits.max_gain)
    return Exposure(t_exp_s=t_exp, gain=gain, full_scale_cd=k / (t_exp * gain))


def exposure_from_history(log_desired: Sequence[float], k: float, limits: ExposureLimits,
                          decay: float = AE_DECAY) -> Exposure:
    """The exposure from the desired ``log L_fs`` of the previous frames (nearest first, length M):
    their weighted mean (weights ``decay^j``, normalized), then :func:`setting_for`."""
    w = decay ** np.arange(len(log_desired), dtype=np.float64)
    target = math.exp(float(np.dot(w, np.asarray(log_desired, dtype=np.float64)) / w.sum()))
    return setting_for(target, k, limits)


# ------------------------------------------------------------------------------------------ motion
@dataclass(frozen=True)
class Twist:
    """The camera's motion in its own (OpenCV: x right, y down, z forward) mid-exposure frame:
    velocity ``v_mps`` (3,) [m/s] and angular rate ``w_radps`` (3,) [rad/s]."""

    v_mps: np.ndarray
    w_radps: np.ndarray


def _rotvec(r: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.ascontiguousarray(r, dtype=np.float64))[0].ravel()


def twist_between(pose_minus: np.ndarray, pose_mid: np.ndarray, pose_plus: np.ndarray, dt_s: float) -> Twist:
    """The twist from three (4, 4) camera-to-world poses (OpenCV axes) ``dt_s`` [s] before, at, after mid."""
    r_mid = pose_mid[:3, :3]
    v = r_mid.T @ (pose_plus[:3, 3] - pose_minus[:3, 3]) / (2.0 * dt_s)
    w = (_rotvec(r_mid.T @ pose_plus[:3, :3]) - _rotvec(r_mid.T @ pose_minus[:3, :3])) / (2.0 * dt_s)
    return Twist(v_mps=v, w_radps=w)


class FlowTerms(NamedTuple):
    """Per-pixel constants of :func:`motion_maps` (H, W) float32: the ray ``(ru, rv, 1)`` at unit depth
    and ``a = v / z + w x ray``, the rate [1/s] at which the point moves in units of its depth."""

    ru: np.ndarray
    rv: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    az: np.ndarray


def flow_terms(depth: np.ndarray, camera: CameraModel, twist: Twist) -> FlowTerms:
    """:class:`FlowTerms` of ``depth`` (H, W) float32 [m] (0 = sky: at infinity, rotation only)."""
    f32 = np.float32
    h, w = depth.shape
    ru = ((np.arange(w) - camera.cx) / camera.fx).astype(f32)[None, :]
    rv = ((np.arange(h) - camera.cy) / camera.fy).astype(f32)[:, None]
    inv_z = np.where(depth > 0, f32(1.0) / np.maximum(depth, f32(1e-3)), f32(0.0)).astype(f32)
    (vx, vy, vz), (wx, wy, wz) = (f32(c) for c in twist.v_mps), (f32(c) for c in twist.w_radps)
    ax = vx * inv_z + (wy - wz * rv)
    ay = vy * inv_z + (wz * ru - wx)
    az = vz * inv_z + (wx * rv - wy * ru)
    return FlowTerms(np.broadcast_to(ru, (h, w)), np.broadcast_to(rv, (h, w)), ax, ay, az)


def motion_maps(depth: np.ndarray | FlowTerms, camera: CameraModel, twist: Twist, tau_s: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Where the mid-exposure image shows what pixel ``q`` sees at time offset ``tau_s``.

    depth : (H, W) float32 [m]   camera z, 0 = sky (taken at infinity); or its :func:`flow_terms`
    tau_s : (H, 1) or (H, W) [s] time offset per row or pixel (broadcast)
    Returns ``(map_x, map_y)`` (H, W) float32 [px] for ``cv2.remap``: ``pi(P + tau (v + w x P))``,
    the point of ``q`` moved back to the mid-exposure camera (first order in ``tau``).
    """
    t = depth if isinstance(depth, FlowTerms) else flow_terms(depth, camera, twist)
    tau = np.asarray(tau_s, dtype=np.float32)
    inv = np.float32(1.0) / np.maximum(np.float32(1.0) + tau * t.az, np.float32(1e-3))
    map_x = (t.ru + tau * t.ax) * inv * np.float32(camera.fx) + np.float32(camera.cx)
    map_y = (t.rv + tau * t.ay) * inv * np.float32(camera.fy) + np.float32(camera.cy)
    return map_x.astype(np.float32, copy=False), map_y.astype(np.float32, copy=False)


def row_offsets(height_px: int, line_s: float) -> np.ndarray:
    """(H, 1) [s]: each row's exposure mid-point after the frame's, ``(r - H / 2) * line_s``."""
    return ((np.arange(height_px, dtype=np.float64) - 0.5 * height_px) * line_s)[:, None]


def blur_samples(terms: FlowTerms, camera: CameraModel, t_exp_s: float) -> int:
    """Samples along the motion of one exposure: the longest path over the image [px] (first order,
    ``|d map / d tau| t_exp``) / BLUR_STEP_PX, within 1 .. MAX_BLUR_SAMPLES (1: no visible motion)."""
    if terms.ax.size == 0:
        return 1
    jx = (terms.ax - terms.ru * terms.az) * np.float32(camera.fx)
    jy = (terms.ay - terms.rv * terms.az) * np.float32(camera.fy)
    longest = float(np.sqrt(np.max(jx * jx + jy * jy))) * t_exp_s
    return int(min(max(math.ceil(longest / BLUR_STEP_PX), 1), MAX_BLUR_SAMPLES))


def blur_and_shutter(radiance: np.ndarray, label: np.ndarray, depth: np.ndarray, camera: CameraModel,
                     twist: Twist, t_exp_s: float, line_s: float = 0.0, blur: bool = True
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Motion blur over ``t_exp_s`` [s] and rolling shutter of line time ``line_s`` [s] (0: global).

    radiance (H, W) float32 [cd m^-2], label (H, W) uint8, depth (H, W) float32 [m] of the mid-exposure
    instant. Returns the blurred (and row-shifted) luminance and, with a rolling shutter, labels and depth
    warped with each row's mid-exposure map (nearest neighbour); else label and depth unchanged.
    """
    import cv2

    if not (blur and t_exp_s > 0.0) and line_s <= 0.0:
        return radiance, label, depth
    terms = flow_terms(depth, camera, twist)
    rows = row_offsets(depth.shape[0], line_s) if line_s > 0.0 else np.zeros((depth.shape[0], 1))
    n = blur_samples(terms, camera, t_exp_s) if blur and t_exp_s > 0.0 else 1
    if n == 1 and line_s <= 0.0:
        return radiance, label, depth
    if n == 1:
        acc = cv2.remap(radiance, *motion_maps(terms, camera, twist, rows), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
    else:  # exact maps at the exposure's start and end; the samples evenly between them (a straight path)
        x0, y0 = motion_maps(terms, camera, twist, rows - 0.5 * t_exp_s)
        x1, y1 = motion_maps(terms, camera, twist, rows + 0.5 * t_exp_s)
        x1 -= x0
        y1 -= y0
        acc = np.zeros_like(radiance, dtype=np.float32)
        mx, my, sample = np.empty_like(x0), np.empty_like(y0), np.empty_like(acc)
        for alpha in ((np.arange(n) + 0.5) / n).astype(np.float32):
            np.multiply(x1, alpha, out=mx)
            mx += x0
            np.multiply(y1, alpha, out=my)
            my += y0
            cv2.remap(radiance, mx, my, cv2.INTER_LINEAR, dst=sample, borderMode=cv2.BORDER_REPLICATE)
            acc += sample
        acc *= np.float32(1.0 / n)
    if line_s <= 0.0:
        return acc, label, depth
    mx, my = motion_maps(terms, camera, twist, rows)
    label = cv2.remap(label, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    depth = cv2.remap(depth, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    return acc, label, depth


def camera_twist(world, camera: CameraModel, t_s: float, half_s: float = TWIST_HALF_S) -> Twist:
    """The camera's twist at ``t_s`` [s] from the truth body pose at ``t_s -+ half_s`` (the renderer is the world)."""
    from roadpred.sensors.truth import body_pose_at

    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenGL camera axes -> OpenCV
    poses = [camera.opengl_pose(body_pose_at(world, t_s + d)) @ flip for d in (-half_s, 0.0, half_s)]
    return twist_between(*poses, half_s)


def straight_twist(camera: CameraModel, speed_mps: float) -> Twist:
    """The twist of a camera driving straight ahead at ``speed_mps`` [m/s] (an interactive ego: no yaw rate known)."""
    from roadpred.records.camera import camera_to_ego_rotation

    v = camera_to_ego_rotation(camera).T @ np.array([float(speed_mps), 0.0, 0.0])
    return Twist(v_mps=v, w_radps=np.zeros(3))


def exposed_look(look, exposure: Exposure):
    """``look`` (a ``NirLook``) as :func:`roadpred.sensors.nir.photometry.expose` needs it for ``exposure``:
    its full scale, and the electrons at full scale at this gain."""
    from dataclasses import replace

    return replace(look, exposure_cd=exposure.full_scale_cd,
                   full_well_e=look.full_well_e * REFERENCE_GAIN / exposure.gain)


class ExposureLoop:
    """The auto-exposure state of one renderer: the metering (desired ``log L_fs``) of recent frames,
    and, for an interactive ego, the history of its own calls.

    ``k``: :func:`sensor_constant`; ``enabled`` False: every frame at the maximum time and gain.
    """

    def __init__(self, k: float, limits: ExposureLimits, enabled: bool = True, cache_size: int = 64) -> None:
        self.k, self.limits, self.enabled = float(k), limits, bool(enabled)
        self.cache_size = int(cache_size)
        self._cache: dict[int, float] = {}
        self._interactive: list[float] = []

    def fixed(self) -> Exposure:
        return setting_for(self.k / (self.limits.max_exposure_s * self.limits.max_gain), self.k, self.limits)

    def prepare(self, frame: int, meter_frame) -> None:
        """Meter (``meter_frame(j) -> log L_fs``) the earlier frames ``frame``'s exposure needs and has no cache of."""
        if self.enabled:
            for j in sorted(set(history_frames(frame)) - {frame} - set(self._cache)):
                self._store(j, meter_frame(j))

    def exposure(self, frame: int, log_desired: float) -> Exposure:
        """``frame``'s exposure, given its own metering (cached for the frames after it)."""
        if not self.enabled:
            return self.fixed()
        past = [log_desired if j == frame else self._cache[j] for j in history_frames(frame)]
        self._store(frame, log_desired)
        return exposure_from_history(past, self.k, self.limits)

    def exposure_interactive(self, log_desired: float) -> Exposure:
        """The exposure of the next interactive frame from the previous calls' metering (none yet: its own)."""
        if not self.enabled:
            return self.fixed()
        past = self._interactive[::-1] or [log_desired]
        past = (past + [past[-1]] * AE_MEMORY)[:AE_MEMORY]
        self._interactive = (self._interactive + [log_desired])[-AE_MEMORY:]
        return exposure_from_history(past, self.k, self.limits)

    def _store(self, frame: int, value: float) -> None:
        self._cache[int(frame)] = float(value)
        while len(self._cache) > self.cache_size:
            self._cache.pop(next(iter(self._cache)))
