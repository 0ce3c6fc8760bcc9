"""Optics of the NIR camera: the point-spread of windscreen and lens applied to the whole image.

Every point of the scene is imaged not into one pixel but spread by the point-spread function (PSF)
of the optical path in front of the sensor. :class:`NirRenderer` applies it to the luminance image
[cd m^-2] after the lights and weather (the windscreen drops included) and before the sensor
(:func:`roadpred.sensors.nir.photometry.expose`). Its radial profile [px^-2], ``r`` in pixels:

``PSF(r) = (1 - g_lens - g_ws) G(r; sigma_core) + g_lens T(r; a_lens) + g_ws T(r; a_ws)``

- **core** ``G``: a Gaussian of ``sigma_core`` [px]: the lens' blur and the pixels' crosstalk (at
  850 nm silicon absorbs over ~19 um, deeper than the photodiode, so carriers diffuse sideways);
- **veiling-glare tail** of the lens ``T(r; a) ∝ (1 + (r/a)^2)^-1 exp(-(r/R)^2)``: surface scatter of
  polished glass falls as ``theta^-2`` (a Harvey-type tail), rolled off at the image diagonal ``R``;
  its weight ``g_lens`` is set so that the share of the PSF beyond ``VGI_SPOT_DEG`` equals the
  drawn veiling glare index (ISO 9358: the relative illuminance in the image of a small black spot in
  a uniform bright field);
- **windscreen scatter** ``T(r; a_ws)``, weighted so that the share beyond 2.5 deg equals the drawn
  haze (ASTM D1003: the share of transmitted light deviated by more than 2.5 deg).

Every bright source therefore blooms: oncoming headlamps (whose own PSF in :mod:`~roadpred.sensors.nir.lights` is now a
point, :data:`LAMP_POINT_PSF`, so the glare is not counted twice), signs and markings near the car,
snow in the beam. Light spread beyond the image border is lost (zero border); light from sources
outside the field of view is not modelled. Sensor blooming (charge spilling from saturated pixels
along a CCD's columns, and the vertical smear of interline transfer) does not occur in a CMOS sensor:
each pixel is read out on its own and drains excess charge through its reset gate; it is not
modelled. The saturated core of a lamp is what clips (:func:`expose`).

Implementation: the tails are fitted once (non-negative least squares on the radial profile) by a
sum of Gaussians half an octave apart; each is blurred on a pyramid level where its sigma is at
least :data:`MIN_LEVEL_SIGMA` pixels (area downsampling, separable Gaussian, bilinear upsampling; the
variance the resampling adds is subtracted), so the cost stays a few ms per 640x480 frame
(``benchmarks/perf_optics.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls
from scipy.special import exp1

#: the renderer's stream sub-key of the per-sequence optics draw (:func:`roadpred.sensors.nir.look.render_stream`)
OPTICS_STREAM_KEY = 7
#: radius of the black spot of the ISO 9358 veiling glare measurement [deg] (recalled; to verify)
VGI_SPOT_DEG = 1.0
#: the haze angle of ASTM D1003 [deg]
HAZE_ANGLE_DEG = 2.5
#: smallest sigma [px of a level] a Gaussian is blurred with on a downsampled pyramid level
MIN_LEVEL_SIGMA = 2.0
#: smallest pyramid level size [px]
MIN_LEVEL_PX = 8
#: the point-spread oncoming headlamps and tail lamps get in :mod:`~roadpred.sensors.nir.lights` (``Psf`` arguments at
#: 640 px): a point, the optics (this module) spread it
LAMP_POINT_PSF = {"core_px": 0.3, "halo_fraction": 0.0, "radius_px": 2}


@dataclass(frozen=True)
class Optics:
    """The optical path's parameters (ranges and sources in docs/realism.md).

    core_px : Gaussian sigma of the core [px at 640 px image width]
    veiling_glare_index : ISO 9358 veiling glare index of the lens (fraction)
    lens_tail_deg : knee ``a`` of the lens' tail [deg]
    windscreen_haze : ASTM D1003 haze of the windscreen (fraction)
    windscreen_tail_deg : knee ``a`` of the windscreen's scatter [deg]
    """

    core_px: float = 0.5
    veiling_glare_index: float = 0.02
    lens_tail_deg: float = 0.15
    windscreen_haze: float = 0.008
    windscreen_tail_deg: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.core_px <= 5.0:
            raise ValueError(f"core_px must be within (0, 5] px, got {self.core_px}")
        for name in ("veiling_glare_index", "windscreen_haze"):
            if not 0.0 <= getattr(self, name) < 0.3:
                raise ValueError(f"{name} must be within [0, 0.3), got {getattr(self, name)}")
        for name in ("lens_tail_deg", "windscreen_tail_deg"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0 deg, got {getattr(self, name)}")


def sample_optics(rng: np.random.Generator) -> Optics:
    """Draw a sequence's optics within the cited ranges (docs/realism.md)."""
    u = rng.uniform
    return Optics(core_px=u(0.4, 0.6), veiling_glare_index=u(0.01, 0.03), windscreen_haze=u(0.003, 0.02))


def _tail_norm(a: float, big_r: float) -> float:
    """``int_0^inf 2 pi r (1 + r^2/a^2)^-1 exp(-r^2/R^2) dr`` [px^2]."""
    return math.pi * a * a * math.exp(a * a / big_r ** 2) * float(exp1(a * a / big_r ** 2))


def tail_share_beyond(rho: float, a: float, big_r: float) -> float:
    """Share of the tail ``T(r; a)`` (rolled off at ``big_r``) beyond radius ``rho`` (all in px)."""
    return float(exp1((a * a + rho * rho) / big_r ** 2) / exp1(a * a / big_r ** 2))


def tail_density(r: np.ndarray, a: float, big_r: float) -> np.ndarray:
    """``T(r; a)`` [px^-2], integrating to 1 over the plane; ``r`` [px]."""
    r = np.asarray(r, dtype=float)
    return (1.0 + (r / a) ** 2) ** -1.0 * np.exp(-((r / big_r) ** 2)) / _tail_norm(a, big_r)


def gaussian_density(r: np.ndarray, sigma: float) -> np.ndarray:
    """Radial 2-D Gaussian [px^-2], integrating to 1; ``r`` and ``sigma`` [px]."""
    r = np.asarray(r, dtype=float)
    return np.exp(-0.5 * (r / sigma) ** 2) / (2.0 * math.pi * sigma * sigma)


class OpticsPsf:
    """The PSF of :class:`Optics` for one camera, and its application to luminance images.

    Parameters
    ----------
    optics : Optics
    width_px, height_px : int     the image size
    fx_px : float                 focal length [px] (angles to pixels: ``fx * pi / 180`` px per degree)
    """

    def __init__(self, optics: Optics, width_px: int, height_px: int, fx_px: float) -> None:
        self.optics = optics
        self.shape = (int(height_px), int(width_px))
        px_per_deg = float(fx_px) * math.pi / 180.0
        self.roll_off_px = math.hypot(width_px, height_px)
        self.core_sigma_px = optics.core_px * width_px / 640.0
        self.lens_a_px = optics.lens_tail_deg * px_per_deg
        self.ws_a_px = optics.windscreen_tail_deg * px_per_deg
        big_r = self.roll_off_px
        self.lens_weight = optics.veiling_glare_index / tail_share_beyond(VGI_SPOT_DEG * px_per_deg, self.lens_a_px, big_r)
        self.ws_weight = optics.windscreen_haze / tail_share_beyond(HAZE_ANGLE_DEG * px_per_deg, self.ws_a_px, big_r)
        self.core_weight = 1.0 - self.lens_weight - self.ws_weight
        if self.core_weight <= 0.5:
            raise ValueError(f"the optics' tails carry {1 - self.core_weight:.0%} of the light (at most 50% allowed)")
        self.tail_sigmas_px, self.tail_weights = self._fit_tails()
        self.n_levels = max(0, int(math.floor(math.log2(max(min(width_px, height_px) / MIN_LEVEL_PX, 1.0)))))
        #: {pyramid level: [(sigma [px of the level], energy weight)]} of the tail Gaussians
        self._levels: dict[int, list[tuple[float, float]]] = {}
        for sigma, weight in zip(self.tail_sigmas_px, self.tail_weights, strict=True):
            k = self._level_of(float(sigma))
            m = 2 ** k
            extra = 0.25 * m * m if k else 0.0  # variance of area-down and bilinear-up resampling [px^2]
            self._levels.setdefault(k, []).append((math.sqrt(sigma * sigma - extra) / m, float(weight)))

    def density(self, r: np.ndarray) -> np.ndarray:
        """The model's radial PSF [px^-2] at ``r`` [px] (core and both tails, before the Gaussian fit)."""
        big_r = self.roll_off_px
        return (self.core_weight * gaussian_density(r, self.core_sigma_px)
                + self.lens_weight * tail_density(r, self.lens_a_px, big_r)
                + self.ws_weight * tail_density(r, self.ws_a_px, big_r))

    def tail_density(self, r: np.ndarray) -> np.ndarray:
        """The two tails alone [px^-2] at ``r`` [px]."""
        big_r = self.roll_off_px
        return self.lens_weight * tail_density(r, self.lens_a_px, big_r) + self.ws_weight * tail_density(
            r, self.ws_a_px, big_r)

    def fitted_density(self, r: np.ndarray) -> np.ndarray:
        """The implemented radial PSF [px^-2]: the core plus the Gaussian sum fitted to the tails."""
        out = self.core_weight * gaussian_density(r, self.core_sigma_px)
        for sigma, weight in zip(self.tail_sigmas_px, self.tail_weights, strict=True):
            out = out + weight * gaussian_density(r, sigma)
        return out

    def _fit_tails(self) -> tuple[np.ndarray, np.ndarray]:
        """Sigmas [px] and energy weights of the Gaussians fitted to the tails (relative error, NNLS);
        the weights are rescaled to carry exactly the tails' energy."""
        start = max(1.0, 0.5 * min(self.lens_a_px, self.ws_a_px))
        sigmas = start * 2.0 ** (0.5 * np.arange(int(math.ceil(2 * math.log2(self.roll_off_px / start))) + 1))
        r = np.geomspace(0.5 * start, 1.5 * self.roll_off_px, 200)
        target = self.tail_density(r)
        basis = np.stack([gaussian_density(r, s) for s in sigmas], axis=1) / target[:, None]
        weights, _ = nnls(basis, np.ones_like(r))
        keep = weights > 0
        sigmas, weights = sigmas[keep], weights[keep]
        return sigmas, weights * (self.lens_weight + self.ws_weight) / weights.sum()

    def _level_of(self, sigma: float) -> int:
        """Pyramid level a Gaussian of ``sigma`` [px] is blurred on."""
        if sigma < 2.0 * MIN_LEVEL_SIGMA:
            return 0
        return min(self.n_levels, int(math.floor(math.log2(sigma / MIN_LEVEL_SIGMA))))

    def apply(self, radiance: np.ndarray) -> np.ndarray:
        """``radiance`` (H, W) float32 [cd m^-2] seen through the optics: a new (H, W) float32 array."""
        import cv2

        if radiance.shape != self.shape:
            raise ValueError(f"image must be {self.shape[0]}x{self.shape[1]} px, got {radiance.shape}")
        src = np.ascontiguousarray(radiance, dtype=np.float32)
        border = cv2.BORDER_CONSTANT
        out = cv2.GaussianBlur(src, (0, 0), self.core_sigma_px, borderType=border)
        out *= np.float32(self.core_weight)
        m_top = 2 ** max(self._levels)
        h, w = self.shape
        hp, wp = -(-h // m_top) * m_top, -(-w // m_top) * m_top
        level = np.zeros((hp, wp), np.float32)
        level[:h, :w] = src
        for k in range(max(self._levels) + 1):
            if k:  # the next level: 2x2 pixel means (the padded size divides by every level's factor)
                level = cv2.resize(level, (level.shape[1] // 2, level.shape[0] // 2), interpolation=cv2.INTER_AREA)
            if k not in self._levels:
                continue
            acc = np.zeros_like(level)
            for s, weight in self._levels[k]:
                acc += np.float32(weight) * cv2.GaussianBlur(level, (0, 0), s, borderType=border)
            if k:
                acc = cv2.resize(acc, (wp, hp), interpolation=cv2.INTER_LINEAR)
            out += acc[:h, :w]
        return out


def point_response(psf: OpticsPsf, row: int, col: int) -> np.ndarray:
    """(H, W) float32: the image of a unit point source at pixel (``row``, ``col``) through ``psf``."""
    img = np.zeros(psf.shape, np.float32)
    img[row, col] = 1.0
    return psf.apply(img)
