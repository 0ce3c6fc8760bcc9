"""The one place where UTM map coordinates and the local world frame meet.

Scenes live in a local ENU frame (x east, y north, metres) whose origin sits at a fixed UTM position
of the scene (zone 32U, around Ulm by default). Over a few kilometres we treat UTM as a plain
translation of the local frame: grid convergence (< 1 deg) and the UTM scale factor (~0.9996) are
ignored on both sides, the simulation and the estimators, so they cancel exactly.
"""

from __future__ import annotations

import numpy as np

UTM_ZONE = "32U"


def local_to_utm(x_m, y_m, origin_easting_m: float, origin_northing_m: float):
    """Local ENU ``(x_m, y_m)`` [m] -> UTM ``(easting_m, northing_m)`` [m] (arrays of equal shape)."""
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"x_m and y_m must have the same shape, got {x.shape} and {y.shape}")
    return x + float(origin_easting_m), y + float(origin_northing_m)


def utm_to_local(easting_m, northing_m, origin_easting_m: float, origin_northing_m: float):
    """UTM easting/northing [m] -> local ENU ``(x_m, y_m)`` [m]: a translation by the origin.

    Works on scalars and on arrays of any (equal) shape; returns float arrays of that shape.
    """
    e = np.asarray(easting_m, dtype=float)
    n = np.asarray(northing_m, dtype=float)
    if e.shape != n.shape:
        raise ValueError(f"easting_m and northing_m must have the same shape, got {e.shape} and {n.shape}")
    return e - float(origin_easting_m), n - float(origin_northing_m)
