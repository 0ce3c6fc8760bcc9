"""The digital map as a table sampled along its arc length, for vectorized look-ups in map matching."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.localization.digital_map import DigitalMap


@dataclass(frozen=True, eq=False)
class MapTable:
    """The digital map sampled every ``step_m`` from s = 0 (all arrays (M,)): centreline ``x_m``,
    ``y_m`` [m], unwrapped ``heading_rad``, ``curvature_1pm``; for vectorized look-ups."""

    step_m: float
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_1pm: np.ndarray

    @classmethod
    def from_map(cls, digital_map: DigitalMap, step_m: float) -> MapTable:
        n = max(2, int(np.floor(digital_map.length_m / step_m)) + 1)
        s = np.minimum(np.arange(n) * step_m, digital_map.length_m)
        x, y, heading, kappa = digital_map.evaluate(s)
        return cls(float(step_m), x, y, np.unwrap(heading), kappa)

    @property
    def s_m(self) -> np.ndarray:
        return np.arange(self.x_m.size) * self.step_m

    def index(self, s_m) -> np.ndarray:
        """Nearest table index (int) of arc lengths ``s_m`` (any shape), clipped to the table."""
        return np.clip(np.rint(np.asarray(s_m) / self.step_m), 0, self.x_m.size - 1).astype(np.intp)

    def heading_at(self, s_m) -> np.ndarray:
        """Road heading (linear interpolation) at ``s_m`` (any shape) [rad]."""
        return np.interp(s_m, self.s_m, self.heading_rad)

    def poses(self, s_m, d_m, psi_rad) -> np.ndarray:
        """Local-frame ego poses (N, 3) ``(x_m, y_m, heading_rad)`` of map states (N,) (interpolated)."""
        grid = self.s_m
        x, y = np.interp(s_m, grid, self.x_m), np.interp(s_m, grid, self.y_m)
        th = np.interp(s_m, grid, self.heading_rad)
        return np.stack([x - d_m * np.sin(th), y + d_m * np.cos(th), th + psi_rad], axis=-1)
