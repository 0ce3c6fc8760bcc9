"""The road: centreline plus cross-section (two lanes, one per direction, paved shoulders).

Cross-section, as signed lateral offsets from the centreline (left of the driving direction of
increasing ``s`` positive), for lane width ``w`` and shoulder ``b``:

======================  ==============
left road border        ``+(w + b)``
left (oncoming) lane    ``+w/2``
centre line             ``0``
right (ego) lane        ``-w/2``
right road border       ``-(w + b)``
======================  ==============

Right-hand traffic: the ego drives in the right lane in the direction of increasing ``s``; oncoming
traffic uses the left lane in the opposite direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.world.geometry import Centreline

#: curve names accepted by :meth:`Road.offset_of`
CURVES = ("left_border", "right_border", "ego_lane_centre", "oncoming_lane_centre", "centre_line")


@dataclass(frozen=True, eq=False)
class Road:
    """Centreline and cross-section of the simulated road.

    Attributes
    ----------
    centreline : Centreline
    lane_width_m : float
    shoulder_m : float
        Paved strip outside each edge line; the road border is its outer edge.
    """

    centreline: Centreline
    lane_width_m: float
    shoulder_m: float

    @property
    def half_width_m(self) -> float:
        """Distance from centreline to either road border [m]."""
        return self.lane_width_m + self.shoulder_m

    @property
    def length_m(self) -> float:
        return self.centreline.length_m

    def offset_of(self, curve: str) -> float:
        """Signed lateral offset [m] of a named curve from the centreline."""
        offsets = {
            "left_border": self.half_width_m,
            "right_border": -self.half_width_m,
            "ego_lane_centre": -0.5 * self.lane_width_m,
            "oncoming_lane_centre": 0.5 * self.lane_width_m,
            "centre_line": 0.0,
        }
        if curve not in offsets:
            raise ValueError(f"unknown curve {curve!r}; allowed: {', '.join(CURVES)}")
        return offsets[curve]

    def curve_points(self, curve: str, s: np.ndarray | None = None) -> np.ndarray:
        """Points of a named curve at arc lengths ``s`` (default: the dense grid) -> (M, 2) [m]."""
        return self.centreline.offset_points(self.offset_of(curve), s)

    def to_frenet(self, points: np.ndarray, s_hint: np.ndarray | None = None, window_m: float = 30.0):
        """Project world points (M, 2) [m] onto the centreline -> (s (M,) [m], lateral (M,) [m]).

        Nearest dense sample (within ``window_m`` of ``s_hint`` when given), refined on the segment.
        """
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        c = self.centreline
        xy = np.stack([c.x, c.y], axis=1) if s_hint is None else None  # with hints: only each window
        s_out = np.empty(len(pts))
        lat_out = np.empty(len(pts))
        for i, p in enumerate(pts):
            if s_hint is not None:
                lo = int(np.searchsorted(c.s, s_hint[i] - window_m))
                hi = int(np.searchsorted(c.s, s_hint[i] + window_m)) + 1
                seg = np.stack([c.x[lo:hi], c.y[lo:hi]], axis=1)
            else:
                lo = 0
                seg = xy
            j = lo + int(np.argmin(((seg - p) ** 2).sum(axis=1)))
            h = c.heading_rad[j]
            t = np.array([np.cos(h), np.sin(h)])
            n = np.array([-np.sin(h), np.cos(h)])
            d = p - np.array([c.x[j], c.y[j]])
            ds = float(d @ t)
            # curvature correction of the lateral offset is negligible at the 0.1 m grid
            s_out[i] = np.clip(c.s[j] + ds, 0.0, c.length_m)
            lat_out[i] = float(d @ n) - 0.5 * c.curvature_1pm[j] * ds * ds
        return s_out, lat_out
