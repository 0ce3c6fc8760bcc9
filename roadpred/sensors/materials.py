"""The NIR materials of a sequence: diffuse reflectance at ~850 nm and retroreflection of every surface.

The renderer's meshes carry these values in their vertex attributes (:mod:`roadpred.sensors.meshes`);
:func:`sample_materials` draws one sequence's set (domain randomization inside the measured ranges,
``docs/realism.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Materials:
    """Diffuse NIR reflectance ``*_albedo`` [0..1] and retroreflection ``*_retro_mcd`` of each surface.

    Drawn per sequence by :func:`sample_materials`; these defaults are mid values.
    """

    # road surfaces
    asphalt_albedo: float = 0.10
    asphalt_retro_mcd: float = 12.0
    asphalt_new_albedo: float = 0.06
    bitumen_albedo: float = 0.04
    concrete_albedo: float = 0.35
    paint_albedo: float = 0.55
    # verges and terrain
    verge_albedo: float = 0.40
    verge_retro_mcd: float = 6.0
    gravel_albedo: float = 0.30
    soil_albedo: float = 0.25
    field_albedo: float = 0.30
    snow_albedo: float = 0.8
    snow_retro_mcd: float = 15.0
    # roadside objects
    guardrail_albedo: float = 0.45
    curb_albedo: float = 0.35
    post_albedo: float = 0.65
    reflector_albedo: float = 0.40
    sign_albedo: float = 0.50
    trunk_albedo: float = 0.20
    crown_albedo: float = 0.50
    building_albedo: float = 0.30
    # road users
    vehicle_albedo: float = 0.30
    vehicle_glass_albedo: float = 0.08
    tyre_albedo: float = 0.05
    plate_albedo: float = 0.7
    plate_retro_mcd: float = 400.0
    vehicle_reflector_retro_mcd: float = 1000.0
    vru_albedo: float = 0.35


def sample_materials(rng: np.random.Generator, scene=None) -> Materials:
    """Draw a sequence's materials within realistic ranges (domain randomization).

    ``scene`` (:class:`roadpred.scene.Scene`, optional): what the world says about its surfaces
    (vegetation, surface age); None: the ranges of any scene.
    """
    u = rng.uniform
    return Materials(
        asphalt_albedo=u(0.06, 0.16), asphalt_retro_mcd=u(6.0, 20.0), paint_albedo=u(0.45, 0.7),
        verge_albedo=u(0.25, 0.55), verge_retro_mcd=u(3.0, 12.0), field_albedo=u(0.2, 0.45),
        guardrail_albedo=u(0.3, 0.6), curb_albedo=u(0.25, 0.45), post_albedo=u(0.5, 0.8),
        reflector_albedo=u(0.3, 0.5), sign_albedo=u(0.4, 0.6), trunk_albedo=u(0.12, 0.3),
        crown_albedo=u(0.35, 0.65), building_albedo=u(0.2, 0.45), vehicle_albedo=u(0.15, 0.5),
        vru_albedo=u(0.2, 0.5),
    )
