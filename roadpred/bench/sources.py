"""Bench-side sources of recorded sequences for :mod:`roadpred.pipeline` (the bench may hold truth).

* :func:`frames_from_suite` / :func:`sequence_info_from_suite`: a simulated :class:`SensorSuite`
  read as a recording (the same records ``roadpred generate`` writes), optionally with rendered
  images and labels, without going through files;
* :func:`truth_from_dataset`: the truth columns of a data set (pose, road course per frame), which
  the estimators never read;
* :func:`with_reference_poses`: attach poses as ``FrameInput.reference_pose`` - the only way a
  "perfect localization" run gets the truth pose (``PipelineConfig(pose_source="reference")``).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from roadpred.errors import one_line
from roadpred.records.recording import FrameInput, GpsFix, RecordingError, SequenceInfo, dataset_sequences
from roadpred.sensors.suite import SensorSuite
from roadpred.world.world import World


def sequence_info_from_suite(suite: SensorSuite, world: World) -> SequenceInfo:
    """The once-per-sequence part of a simulated recording."""
    m = world.scene.map
    return SequenceInfo(camera=suite.camera, map_db=suite.map_db, radar_mount=suite.radar.mount,
                        utm_origin_easting_m=m.utm_origin_easting_m, utm_origin_northing_m=m.utm_origin_northing_m,
                        track_width_m=suite.odometry.track_width_m, wheelbase_m=suite.odometry.wheelbase_m,
                        name=world.scene.name)


def frames_from_suite(suite: SensorSuite, world: World, *,
                      render: Callable[[int], tuple[np.ndarray, np.ndarray]] | None = None,
                      labels: bool = False, images: bool = True, reference_pose: bool = False,
                      limit: int | None = None) -> Iterator[FrameInput]:
    """Yield the camera frames of a simulated sequence as :class:`FrameInput` records.

    Parameters
    ----------
    suite, world : SensorSuite, World
    render : callable ``frame -> (nir (H, W) uint8, label (H, W) uint8)``, optional
        E.g. ``lambda f: NirRenderer(...).render(f)[:2]``; without it frames have no image.
    labels, images : bool
        Attach the rendered label image as ``class_map`` / the NIR image as ``image``.
    reference_pose : bool
        Attach the *true* pose as ``reference_pose`` (perfect-localization runs only).
    limit : int, optional
        Stop after this many frames.

    Times are bus stamps, as a car records them: ``FrameInput.t_s`` is the frame's stamp
    (``suite.frame_stamps_s``, later than its exposure mid-point by the camera latency), and each
    frame carries the odometry, radar scans and GPS fixes whose stamps lie in ``(t_prev, t]``
    (frame 0: from ``t = -1 s``, as the data-set records). The frame index links the frame to its
    truth (``world.road_course(index)``, ``reference_pose``: at the exposure mid-point).
    """
    g = suite.gnss
    times = np.asarray(suite.frame_stamps_s, dtype=float)
    n = len(times) if limit is None else min(limit, len(times))
    for f in range(n):
        t = float(times[f])
        t_prev = float(times[f - 1]) if f > 0 else -1.0
        sel = np.flatnonzero((g.t_s > t_prev + 1e-9) & (g.t_s <= t + 1e-9))
        fixes = tuple(GpsFix(float(g.t_s[i]), float(g.easting_m[i]), float(g.northing_m[i]), bool(g.valid[i]),
                             float(g.sigma_m)) for i in sel)
        nir = label = None
        if render is not None and (images or labels):
            nir, label = render(f)
        yield FrameInput(index=f, t_s=t, odometry=suite.odometry.window(t_prev, t), gps=fixes,
                         radar=tuple(suite.radar_scans(t_prev, t)), image=nir if images else None,
                         class_map=label if labels else None,
                         reference_pose=np.asarray(world.ego_pose(f), dtype=float) if reference_pose else None)


@dataclass(frozen=True, eq=False)
class DatasetTruth:
    """Truth columns of one data-set sequence (F frames, M look-ahead distances).

    Attributes
    ----------
    pose : (F, 3) float
        True ``(x_m, y_m, heading_rad)`` in the local frame.
    x_m : (M,) float [m]
    lateral_m : dict of str -> (F, M) float [m]
        ``left_border``, ``right_border``, ``ego_lane_centre``, ``trajectory`` (NaN where the truth
        has no value).
    """

    pose: np.ndarray
    x_m: np.ndarray
    lateral_m: dict


def truth_from_dataset(root: Path | str, sequence: int | None = None) -> DatasetTruth:
    """Read the truth columns of one sequence of a data set (``None``: the only one)."""
    root = Path(root)
    seqs = dataset_sequences(root)
    if sequence is None:
        if len(seqs) != 1:
            raise RecordingError(f"{root}: holds {len(seqs)} sequences; name one")
        sequence = seqs[0]
    poses, courses, x = [], {}, None
    path = root / "frames.jsonl"
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{path}: cannot read ({one_line(exc)})") from None
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            if int(rec["sequence"]) != sequence:
                continue
            p = rec["truth"]["pose"]
            poses.append((float(p["x_m"]), float(p["y_m"]), float(p["heading_rad"])))
            rc = rec["truth"]["road_course"]
            x = np.asarray(rc["x_m"], dtype=float)
            for name, values in rc.items():
                if name != "x_m":
                    courses.setdefault(name, []).append([np.nan if v is None else float(v) for v in values])
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise RecordingError(f"{path}: line {n}: no usable truth (pose x_m, y_m, heading_rad and road_course "
                                 f"per record; {type(exc).__name__}: {one_line(exc)})") from None
    try:
        lateral = {k: np.asarray(v, dtype=float) for k, v in courses.items()}
    except ValueError:
        raise RecordingError(f"{path}: the truth road courses differ in length between records") from None
    return DatasetTruth(np.asarray(poses, dtype=float).reshape(-1, 3), np.zeros(0) if x is None else x,
                        lateral)


def with_reference_poses(frames: Iterable[FrameInput], poses: np.ndarray) -> Iterator[FrameInput]:
    """The frames with ``reference_pose = poses[frame.index]`` (poses (F, 3), e.g. the truth)."""
    p = np.asarray(poses, dtype=float)
    for frame in frames:
        yield replace(frame, reference_pose=p[frame.index].copy())
