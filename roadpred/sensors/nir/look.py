"""The look of one NIR sequence (:class:`NirLook`: materials, beam, exposure, noise, textures) and the
renderer's random streams (:func:`render_stream` and its named sub-keys).

Every draw is a pure function of the scene seed and its sub-key (:mod:`roadpred.rng`), independent of
what else was drawn, so parallel workers and resumed runs render identical frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from roadpred.rng import component_seeds
from roadpred.sensors.nir.materials import Materials, sample_materials
from roadpred.sensors.nir.photometry import LowBeam


@dataclass(frozen=True)
class NirLook:
    """Everything that sets the grey values of one sequence; drawn by :func:`sample_look`.

    ``exposure_cd``: luminance [cd m^-2] that reaches full scale before vignetting at the reference
    exposure time and gain (:mod:`roadpred.sensors.nir.exposure`: the sensor's sensitivity; the
    auto-exposure loop sets each frame's full scale from it); ``gamma``: the
    encoding exponent is ``1 / gamma``; ``vignetting``: relative fall-off at the image corner;
    ``full_well_e`` and ``read_noise_e``: electrons at full scale and read noise [e-];
    ``black_level``: offset in full-scale units; ``texture_*``: relative albedo variation of the ground
    (white noise in cells of ``fine_cell_m``, faded with range, plus smooth noise correlated over
    ``coarse_cell_m``).
    """

    materials: Materials = field(default_factory=Materials)
    beam: LowBeam = field(default_factory=LowBeam)
    exposure_cd: float = 14.0
    gamma: float = 2.2
    vignetting: float = 0.35
    full_well_e: float = 4000.0
    read_noise_e: float = 12.0
    black_level: float = 0.003
    texture_fine: float = 0.15
    texture_coarse: float = 0.12
    fine_cell_m: float = 0.025
    coarse_cell_m: float = 1.7


def sample_look(rng: np.random.Generator, scene=None) -> NirLook:
    """Draw a sequence's look within realistic ranges (domain randomization); ``scene``: see
    :func:`roadpred.sensors.nir.materials.sample_materials`."""
    u = rng.uniform
    materials = sample_materials(rng, scene)
    beam = LowBeam(peak_cd=u(15000.0, 30000.0), cutoff_deg=u(-0.9, -0.4), sigma_h_deg=u(10.0, 16.0),
                   sigma_v_deg=u(2.0, 3.5), foreground_fraction=u(0.08, 0.18))
    return NirLook(materials=materials, beam=beam, exposure_cd=u(10.0, 20.0), gamma=u(2.0, 2.4),
                   vignetting=u(0.2, 0.45), full_well_e=u(2500.0, 6000.0), read_noise_e=u(6.0, 20.0),
                   black_level=u(0.001, 0.005), texture_fine=u(0.08, 0.2), texture_coarse=u(0.06, 0.18))


def render_stream(seed: int, *key: int) -> np.random.Generator:
    """A generator on the scene seed's ``"render"`` stream (:mod:`roadpred.rng`), sub-keyed by ``key``.

    Sub-keys: 0 the look, 1 per-frame noise (then the frame index), 2 texture tiles, 3 particles,
    4 windscreen drops (then the wiper cycle), 5 agent paint (then the agent index), 7 the optics (:mod:`~roadpred.sensors.nir.optics`).
    Each is a pure function of its arguments, independent of what else was drawn.
    """
    base = component_seeds(seed)["render"]
    return np.random.default_rng(np.random.SeedSequence(base.entropy, spawn_key=(*base.spawn_key, *key)))


def frame_rng(seed: int, frame: int) -> np.random.Generator:
    """The generator of frame ``frame``: a pure function of (seed, frame), independent of other frames."""
    return render_stream(seed, 1, int(frame))


def look_rng(seed: int) -> np.random.Generator:
    """The generator of the per-sequence look (materials, beam, exposure, noise levels)."""
    return render_stream(seed, 0)


def texture_rng(seed: int) -> np.random.Generator:
    """The generator of the per-sequence ground texture and snow tiles."""
    return render_stream(seed, 2)


def particle_rng(seed: int) -> np.random.Generator:
    """The generator of the falling particles' start offsets (their motion is deterministic in time)."""
    return render_stream(seed, 3)


def with_materials(look: NirLook, **changes: float) -> NirLook:
    """``look`` with some :class:`materials.Materials` fields replaced (tests, sweeps)."""
    return replace(look, materials=replace(look.materials, **changes))
