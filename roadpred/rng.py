"""One seeded random stream per component, split from a single seed.

The entry point (the command line, the bench, a test) turns the scene's seed into a
:class:`numpy.random.SeedSequence` and spawns one child per component, always in the order of
:data:`COMPONENTS`. Components receive their own ``numpy.random.Generator`` as a required ``rng``
argument; none creates randomness of its own. New components are appended at the end of the tuple, so
the streams of existing components never change when one is added.
"""

from __future__ import annotations

import numpy as np

COMPONENTS: tuple[str, ...] = (
    "road",
    "elevation",
    "markings",
    "roadside",
    "traffic",
    "ego",
    "camera",
    "render",
    "radar",
    "odometry",
    "gnss",
    "map",
    "training",
    "driver",
    "body",
    "calibration",
    "timing",
    "junctions",
    "surface",
)


def component_seeds(seed: int) -> dict[str, np.random.SeedSequence]:
    """Spawn one :class:`~numpy.random.SeedSequence` per component from ``seed``.

    Parameters
    ----------
    seed : int
        Non-negative scene seed.
    """
    if not isinstance(seed, int | np.integer) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    children = np.random.SeedSequence(int(seed)).spawn(len(COMPONENTS))
    return dict(zip(COMPONENTS, children, strict=True))


def component_rngs(seed: int) -> dict[str, np.random.Generator]:
    """One independent ``Generator`` per component name in :data:`COMPONENTS`."""
    return {name: np.random.default_rng(ss) for name, ss in component_seeds(seed).items()}
