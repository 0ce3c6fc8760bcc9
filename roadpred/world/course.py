"""Ground-truth road course: lateral offsets of road curves in the ego frame at look-ahead distances.

For a curve given as a polyline ordered in the driving direction, transformed into the ego frame
(x forward, y left, horizontal), the road course at look-ahead ``x_k`` is the lateral offset ``y``
where the curve first crosses the line ``x = x_k`` going forward from beside the ego. The curve is
followed from its point nearest the ego's lateral axis while its ``x`` keeps increasing; where it
turns back (a bend of more than 90 degrees) or ends (road end), the remaining look-ahead distances
are invalid. Linear interpolation between the 0.1 m samples is exact to ~ds^2/(8R) (< 0.02 mm at
R = 80 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: default look-ahead distances [m]: 0..100 m in 1 m steps (docs/frames.md)
DEFAULT_LOOKAHEAD_M = np.arange(0.0, 101.0, 1.0)
COURSE_CURVES = ("left_border", "right_border", "ego_lane_centre", "trajectory")


def to_ego_frame(points_xy: np.ndarray, ego_x_m: float, ego_y_m: float, ego_heading_rad: float) -> np.ndarray:
    """World points (N, 2) [m] -> ego frame (N, 2) [m] (x forward, y left)."""
    c, s = np.cos(ego_heading_rad), np.sin(ego_heading_rad)
    d = np.asarray(points_xy, dtype=float) - np.array([ego_x_m, ego_y_m])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)


def course_of_polyline(points_ego: np.ndarray, lookahead_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Road course of one curve.

    Parameters
    ----------
    points_ego : (N, 2) float [m]
        The curve in the ego frame, ordered in the driving direction, starting behind the ego.
    lookahead_m : (M,) float [m]
        Increasing look-ahead distances.

    Returns
    -------
    lateral_m : (M,) float [m], NaN where invalid
    valid : (M,) bool
    """
    x, y = points_ego[:, 0], points_ego[:, 1]
    lateral = np.full(len(lookahead_m), np.nan)
    valid = np.zeros(len(lookahead_m), bool)
    if len(x) < 2:
        return lateral, valid
    # start at the last sample behind the ego's lateral axis (x <= 0) before the first point ahead
    ahead = np.nonzero(x > 0.0)[0]
    if len(ahead) == 0 or ahead[0] == 0:
        return lateral, valid
    i0 = ahead[0] - 1
    dx = np.diff(x[i0:])
    turn = np.nonzero(dx <= 0.0)[0]
    i1 = i0 + (turn[0] if len(turn) else len(dx))  # last index of the monotonic stretch
    xs, ys = x[i0 : i1 + 1], y[i0 : i1 + 1]
    if len(xs) < 2:
        return lateral, valid
    valid = (lookahead_m >= xs[0]) & (lookahead_m <= xs[-1])
    lateral[valid] = np.interp(lookahead_m[valid], xs, ys)
    return lateral, valid


@dataclass(frozen=True, eq=False)
class RoadCourse:
    """Ground-truth road course of one frame.

    Attributes
    ----------
    x_m : (M,) float [m]          look-ahead distances
    lateral_m : dict[str, (M,)]   per curve of :data:`COURSE_CURVES`, NaN where invalid
    valid : dict[str, (M,) bool]
    """

    x_m: np.ndarray
    lateral_m: dict[str, np.ndarray]
    valid: dict[str, np.ndarray]

    def to_dict(self) -> dict:
        """JSON-ready: ``{"x_m": [...], "<curve>": [y or null, ...]}``."""
        out: dict = {"x_m": [float(v) for v in self.x_m]}
        for name, lat in self.lateral_m.items():
            out[name] = [None if not ok else round(float(v), 6) for v, ok in zip(lat, self.valid[name], strict=True)]
        return out
