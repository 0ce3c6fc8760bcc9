"""A worked example of your own road-course method in the bench (``roadpred.bench.plugins``).

``YawRateCourse`` predicts the road ahead from the vehicle's own motion only: the circle it is driving
now, curvature ``kappa = yaw_rate / speed`` from the odometry of the last frame (mean of the wheel
speeds, mean yaw rate), so ``y(x) = kappa x^2 / 2`` (small-angle arc) at every look-ahead distance. It
uses no camera and no map, so it fails (the bench then counts the digital-map fallback) only when
there is no odometry or the car is nearly standing.

Run it in a suite from the repository root::

    [suite]
    variants = ["no_optical_map", "python:examples.yaw_rate_course:YawRateCourse"]

(``examples/tiny_plugin.toml``), e.g. ``python -m roadpred.bench.runner --suite examples/tiny_plugin.toml --out DIR``.
"""

from __future__ import annotations

import numpy as np

from roadpred.bench.plugins import MethodCourse


class YawRateCourse:
    """Constant-curvature prediction from odometry (module docstring)."""

    needs_images = False  #: the bench renders no NIR images for this method
    min_speed_mps = 1.0

    def reset(self, info, lookahead_m: np.ndarray) -> None:
        """Start a sequence; ``lookahead_m`` (M,) [m] are the distances to predict at."""
        self.x_m = np.asarray(lookahead_m, dtype=float)

    def step(self, frame) -> MethodCourse:
        """The course (M,) [m] of the current circle; ``failed`` without usable odometry."""
        odo = frame.odometry
        if len(odo.t_s) == 0:
            return MethodCourse(np.full(len(self.x_m), np.nan), np.zeros(len(self.x_m), bool), failed=True)
        speed_mps = float(np.mean(odo.wheel_speeds_mps))
        if speed_mps < self.min_speed_mps:
            return MethodCourse(np.full(len(self.x_m), np.nan), np.zeros(len(self.x_m), bool), failed=True)
        kappa = float(np.mean(odo.yaw_rate_rps)) / speed_mps
        return MethodCourse(0.5 * kappa * self.x_m**2, np.ones(len(self.x_m), bool))
