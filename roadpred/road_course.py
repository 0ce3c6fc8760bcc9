"""The road-course pipeline's output record per frame (:mod:`roadpred.pipeline`).

A :class:`FrameEstimate` holds the final road course (ego-lane centre, left and right border as
:class:`CourseEstimate` at the look-ahead distances), which source each distance came from
(:data:`SOURCES`), the pose used, the optical and digital courses it was fused from, and
:class:`FrameDiagnostics` (ms per stage, failure and degraded flags, faults).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.fusion.lane_fusion import FusedCourse
from roadpred.localization.localizer import LocalizationFrame
from roadpred.perception.optical_map import OpticalMap

SOURCES = ("none", "optical", "digital", "fused", "anchored")
"""Per-distance source codes of a course: 0 invalid, 1 optical map only, 2 digital map only, 3 both,
4 the digital map anchored to the optical map (:func:`roadpred.fusion.lane_fusion.anchor_digital`)."""
TRACKS = ("centre", "left", "right")


@dataclass(frozen=True, eq=False)
class CourseEstimate:
    """One track of the final road course at the look-ahead distances (M,).

    Attributes
    ----------
    lateral_m : (M,) float [m]
        Lateral offset in the ego frame (left positive); NaN where invalid.
    valid : (M,) bool
    var_m2 : (M,) float [m^2]
        Estimated variance (NaN where invalid).
    weight_optical : (M,) float in [0, 1]
        Weight of the optical map in the fusion.
    source : (M,) uint8
        Index into :data:`SOURCES`.
    """

    lateral_m: np.ndarray
    valid: np.ndarray
    var_m2: np.ndarray
    weight_optical: np.ndarray
    source: np.ndarray


@dataclass(frozen=True, eq=False)
class FrameDiagnostics:
    """How a frame went.

    Attributes
    ----------
    timings_ms : dict of str -> float
        Wall time per stage of :data:`roadpred.pipeline.STAGES` [ms] (0 for a stage that did not run).
    failed : bool
        The variant's optical source gave no usable optical map (always False for ``none``).
    degraded : bool
        Localization flagged the frame (``localization_faults``).
    faults : tuple of str
        Pipeline faults (subset of :data:`roadpred.pipeline.FAULTS`).
    localization_faults : tuple of str
    detected : bool
        Road detection ran on this frame.
    border_points : (2,) int
        New ground points of the left and right border this frame.
    tracked_points : (2,) int
        Tracked points (left, right) the shaping saw.
    detector : object or None
        The lane-marking detector's own diagnostics (``lane_based``; e.g. ``LaneDiagnostics``, whose
        ``reason`` says why a frame failed), else None.
    """

    timings_ms: dict
    failed: bool
    degraded: bool
    faults: tuple[str, ...]
    localization_faults: tuple[str, ...]
    detected: bool
    border_points: tuple[int, int]
    tracked_points: tuple[int, int]
    detector: object | None = None

    @property
    def flagged(self) -> bool:
        """Anything wrong with this frame (a pipeline fault, a failure, or degraded localization)."""
        return self.failed or self.degraded or bool(self.faults)


@dataclass(frozen=True, eq=False)
class FrameEstimate:
    """The pipeline's output for one camera frame.

    Attributes
    ----------
    index : int
    t_s : float [s]
    variant : str
    lookahead_m : (M,) float [m]
    centre, left, right : CourseEstimate
        Ego-lane centre, left and right road border (fused).
    pose : (3,) float
        Pose used for this frame, ``(x_m, y_m, heading_rad)`` in the local frame (NaN if none).
    pose_std : (3,) float
        Map-matching spread ``(s_m, d_m, psi_rad)`` (zeros for a reference pose).
    optical : OpticalMap or None
        This frame's optical map (None: no optical source, or it failed).
    digital : dict of str -> ((M,) float, (M,) bool)
        The digital map's ``centre``, ``left``, ``right`` tracks from ``pose`` (the fallback).
    localization : LocalizationFrame
    diagnostics : FrameDiagnostics
    """

    index: int
    t_s: float
    variant: str
    lookahead_m: np.ndarray
    centre: CourseEstimate
    left: CourseEstimate
    right: CourseEstimate
    pose: np.ndarray
    pose_std: np.ndarray
    optical: OpticalMap | None
    digital: dict
    localization: LocalizationFrame
    diagnostics: FrameDiagnostics

    def to_dict(self, *, timings: bool = False, decimals: int = 6) -> dict:
        """JSON-ready record (NaN -> None). Timings only when asked: without them it is deterministic."""
        def arr(a):
            return [None if not np.isfinite(v) else round(float(v), decimals) for v in np.asarray(a, float)]

        d = self.diagnostics
        out = {"index": self.index, "t_s": round(self.t_s, decimals), "variant": self.variant,
               "lookahead_m": arr(self.lookahead_m), "pose": arr(self.pose), "pose_std": arr(self.pose_std),
               "failed": d.failed, "degraded": d.degraded, "faults": list(d.faults),
               "localization_faults": list(d.localization_faults), "detected": d.detected,
               "border_points": list(d.border_points), "tracked_points": list(d.tracked_points),
               "detector_reason": getattr(d.detector, "reason", None)}
        for name in TRACKS:
            c = getattr(self, name)
            out[name] = {"lateral_m": arr(c.lateral_m), "valid": c.valid.astype(int).tolist(),
                         "source": c.source.astype(int).tolist()}
        if timings:
            out["timings_ms"] = {k: round(float(v), 3) for k, v in d.timings_ms.items()}
        return out


def course_estimate(fused: FusedCourse, optical_valid: np.ndarray, digital_valid: np.ndarray) -> CourseEstimate:
    """A fused track with its per-distance source code (:data:`SOURCES`)."""
    o = optical_valid & fused.valid
    d = digital_valid & fused.valid
    source = np.where(o & d, 3, np.where(o, 1, np.where(fused.anchored & d, 4, np.where(d, 2, 0)))).astype(np.uint8)
    return CourseEstimate(fused.y_m, fused.valid, fused.var_m2, fused.weight_optical, source)
