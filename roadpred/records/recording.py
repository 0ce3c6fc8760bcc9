"""The recorded sequence: what the road-course pipeline reads, frame by frame, and a reader of data sets.

This is the seam between simulation and estimation (docs/dataset.md): a sequence is a
:class:`SequenceInfo` (once: camera, map database, radar mount, vehicle geometry, UTM origin) and a
stream of :class:`FrameInput` records (per camera frame: the sensor readings since the previous
frame, and the image). A real car's recording in the data-set layout reads exactly the same way.

:func:`sequence_info_from_dataset` and :func:`frames_from_dataset` read a folder written by
``roadpred generate`` and ignore every ``truth`` entry. The vehicle calibration that a data set does
not carry in ``calib.json`` (radar mount, track width, wheelbase) is read from the resolved
configuration in ``manifest.json`` (its ``radar`` and ``odometry`` sections), as plain JSON.

This module imports nothing from ``roadpred.world`` or ``roadpred.scene``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from roadpred.errors import RoadpredError
from roadpred.records.calib import camera_from_json
from roadpred.records.camera import CameraModel
from roadpred.records.checks import DatasetFileError, decode_image, frame_record, path_inside
from roadpred.records.streams import MapDatabase, OdometryTrace, RadarMount, RadarScan


class RecordingError(RoadpredError, ValueError):
    """A data set folder that cannot be read as a recorded sequence."""


@dataclass(frozen=True)
class GpsFix:
    """One GPS receiver output.

    Attributes
    ----------
    t_s : float [s]
    easting_m, northing_m : float [m]
        UTM position; NaN when ``valid`` is False (outage).
    valid : bool
    sigma_m : float [m]
        The receiver's stated 1-sigma horizontal accuracy.
    """

    t_s: float
    easting_m: float
    northing_m: float
    valid: bool
    sigma_m: float


@dataclass(frozen=True)
class SequenceInfo:
    """What is known once per sequence.

    Attributes
    ----------
    camera : CameraModel
        Intrinsics, extrinsics and image size of the NIR camera.
    map_db : MapDatabase
        The map database (UTM shape points and meta-information).
    radar_mount : RadarMount
    utm_origin_easting_m, utm_origin_northing_m : float [m]
        UTM position of the local frame's origin (poses are reported in that local frame).
    track_width_m, wheelbase_m : float [m]
        Vehicle geometry for the wheel-speed odometry.
    name : str
        A label for reports (e.g. the scene name); never used by the estimators.
    """

    camera: CameraModel
    map_db: MapDatabase
    radar_mount: RadarMount
    utm_origin_easting_m: float
    utm_origin_northing_m: float
    track_width_m: float
    wheelbase_m: float
    name: str = ""


@dataclass(frozen=True, eq=False)
class FrameInput:
    """The sensor data of one camera frame.

    Attributes
    ----------
    index : int
        Frame number within the sequence (0, 1, ...).
    t_s : float [s]
        Camera frame time on the sequence clock (non-decreasing).
    odometry : OdometryTrace
        Wheel speeds and yaw rate with ``t_prev < t <= t_s`` (frame 0: everything up to ``t_s``).
    gps : tuple of GpsFix
        Receiver outputs since the previous frame (a recording that stores only the latest fix per
        frame may repeat one: fixes not newer than the last one seen are ignored).
    radar : tuple of RadarScan
        Radar scans with ``t_prev < t <= t_s``.
    image : (H, W) uint8 or None
        The NIR image (None: no image this frame).
    class_map : (H, W) uint8 or None
        Exact class ids (label image) for upper-bound runs (variant ``labels``); None otherwise.
    reference_pose : (3,) float or None
        ``(x_m, y_m, heading_rad)`` in the local frame from an external reference system (in the
        simulation: the truth, supplied only by the bench adapters in :mod:`roadpred.bench.sources`);
        used only when the pipeline is configured with ``pose_source="reference"``.
    """

    index: int
    t_s: float
    odometry: OdometryTrace
    gps: tuple[GpsFix, ...] = ()
    radar: tuple[RadarScan, ...] = ()
    image: np.ndarray | None = None
    class_map: np.ndarray | None = None
    reference_pose: np.ndarray | None = None


# ------------------------------------------------------------------------------------------ data sets
def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordingError(f"{path}: missing (not a roadpred data set folder?)") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise RecordingError(f"{path}: unreadable ({exc})") from None


def dataset_sequences(root: Path | str) -> list[int]:
    """Sequence numbers held by a data set folder, in order."""
    path = Path(root) / "map.json"
    doc = _read_json(path)
    try:
        return [int(m["sequence"]) for m in doc.get("sequences", [])]
    except (AttributeError, TypeError, KeyError, ValueError):
        raise RecordingError(f"{path}: expected {{\"sequences\": [{{\"sequence\": N, ...}}, ...]}}") from None


def _pick(items: list[dict], sequence: int | None, root: Path, what: str) -> dict:
    if sequence is None:
        if len(items) != 1:
            raise RecordingError(f"{root}: holds {len(items)} sequences; name one (sequence=0..{len(items) - 1})")
        return items[0]
    for item in items:
        if int(item["sequence"]) == sequence:
            return item
    raise RecordingError(f"{root}: no sequence {sequence} in {what} (has {[int(i['sequence']) for i in items]})")


def sequence_info_from_dataset(root: Path | str, sequence: int | None = None) -> SequenceInfo:
    """The :class:`SequenceInfo` of one sequence of a data set (``None``: the only one)."""
    root = Path(root)
    try:
        calib_text = (root / "calib.json").read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordingError(f"{root / 'calib.json'}: missing (not a roadpred data set folder?)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{root / 'calib.json'}: unreadable ({exc})") from None
    camera = camera_from_json(calib_text, source=str(root / "calib.json"))
    m = _pick(_read_json(root / "map.json").get("sequences", []), sequence, root, "map.json")
    s = _pick(_read_json(root / "manifest.json").get("sequences", []), int(m["sequence"]), root, "manifest.json")
    try:
        radar, odo = s["scene"]["radar"], s["scene"]["odometry"]
        mount = RadarMount(x_m=float(radar["mount_x_m"]), y_m=0.0, z_m=float(radar["mount_height_m"]),
                           max_range_m=float(radar["max_range_m"]), half_fov_rad=math.radians(radar["half_fov_deg"]))
        track, wheelbase = float(odo["track_width_m"]), float(odo["wheelbase_m"])
    except (KeyError, TypeError) as exc:
        raise RecordingError(f"{root}/manifest.json: no vehicle calibration (radar / odometry): missing {exc}") from None
    return SequenceInfo(camera=camera, map_db=MapDatabase.from_dict(m), radar_mount=mount,
                        utm_origin_easting_m=float(m["utm_origin_easting_m"]),
                        utm_origin_northing_m=float(m["utm_origin_northing_m"]),
                        track_width_m=track, wheelbase_m=wheelbase, name=str(m.get("scene", "")))


def _gps(rec: dict | None) -> tuple[GpsFix, ...]:
    if rec is None:
        return ()
    valid = bool(rec["valid"]) and rec["easting_m"] is not None and rec["northing_m"] is not None
    nan = float("nan")
    return (GpsFix(t_s=float(rec["t_s"]), easting_m=float(rec["easting_m"]) if valid else nan,
                   northing_m=float(rec["northing_m"]) if valid else nan, valid=valid,
                   sigma_m=float(rec.get("sigma_m", nan))),)


def _odometry(rec: dict, info: SequenceInfo) -> OdometryTrace:
    wheels = np.asarray(rec["wheel_speeds_mps"], dtype=float).reshape(-1, 4)
    return OdometryTrace(np.asarray(rec["t_s"], dtype=float).reshape(-1), wheels,
                         np.asarray(rec["yaw_rate_rps"], dtype=float).reshape(-1), info.track_width_m,
                         info.wheelbase_m)


def _radar(scans: list[dict]) -> tuple[RadarScan, ...]:
    return tuple(RadarScan(t_s=float(s["t_s"]), range_m=np.asarray(s["range_m"], dtype=float),
                           azimuth_rad=np.asarray(s["azimuth_rad"], dtype=float),
                           radial_velocity_mps=np.asarray(s["radial_velocity_mps"], dtype=float),
                           amplitude_db=np.asarray(s["amplitude_db"], dtype=float)) for s in scans)


def _png(root: Path, rel: object, kind: str, size: tuple[int, int], where: str) -> np.ndarray | None:
    """A frame's NIR or label image (inside ``root``, of the camera's size; labels: class ids only).

    A missing file gives None; one that is not an image of the layout is a one-line error."""
    try:
        path = path_inside(root, rel, where=f"{where} '{kind}'")
        if not path.is_file():
            return None
        data = path.read_bytes()
        return decode_image(data, root / str(rel), kind=kind, size=size)
    except OSError as exc:
        raise RecordingError(f"{root / str(rel)}: unreadable ({exc.strerror or exc})") from None
    except DatasetFileError as exc:
        raise RecordingError(str(exc)) from None


def _record(line: str, n: int, source: Path) -> dict:
    """One ``frames.jsonl`` line as a record with the keys a recording needs, or a one-line error."""
    where = f"{source}: line {n}"
    try:
        rec = frame_record(line, where, required=("frame", "sequence"))
    except DatasetFileError as exc:
        raise RecordingError(str(exc)) from None
    if not isinstance(rec.get("files", {}), dict):
        raise RecordingError(f"{where}: 'files' must be a JSON object of paths, got {rec.get('files')!r}")
    return rec


def _frame_input(rec: dict, index: int, info: SequenceInfo, images: dict[str, np.ndarray | None],
                 where: str) -> FrameInput:
    try:
        return FrameInput(index=index, t_s=float(rec["t_s"]), odometry=_odometry(rec["odometry"], info),
                          gps=_gps(rec.get("gps")), radar=_radar(rec.get("radar", [])), image=images.get("nir"),
                          class_map=images.get("label"))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        detail = f"missing {exc}" if isinstance(exc, KeyError) else " ".join(str(exc).split())
        raise RecordingError(f"{where}: bad sensor record ({detail})") from None


def frames_from_dataset(root: Path | str, sequence: int | None = None, *, images: bool = True,
                        labels: bool = False, limit: int | None = None) -> Iterator[FrameInput]:
    """Yield the :class:`FrameInput` records of one sequence of a data set, in order.

    Parameters
    ----------
    root : path
        A folder written by ``roadpred generate``.
    sequence : int, optional
        Which sequence (``None``: the only one).
    images, labels : bool
        Load the NIR image / the label image (as ``class_map``) of each frame (a missing file gives
        None). Images are read lazily, one frame at a time. A path that leaves the folder, an image of
        another size than ``calib.json``'s or bit depth, a label value that is no class id, or a record
        that is not a JSON object with integer ``frame`` and ``sequence`` is a one-line
        :class:`RecordingError` naming the file.
    limit : int, optional
        Stop after this many frames.

    The ``truth`` entries of the records are never read; ``reference_pose`` is None.
    """
    root = Path(root)
    info = sequence_info_from_dataset(root, sequence)
    seq = dataset_sequences(root)[0] if sequence is None else sequence
    source = root / "frames.jsonl"
    try:
        lines = source.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{source}: unreadable ({exc})") from None
    size = (info.camera.width_px, info.camera.height_px)
    wanted = [k for k, on in (("nir", images), ("label", labels)) if on]
    index = 0
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        rec = _record(line, n, source)
        if rec["sequence"] != seq:
            continue
        if limit is not None and index >= limit:
            return
        where = f"{source}: frame {rec['frame']}"
        files = rec.get("files", {})
        loaded = {k: _png(root, files[k], k, size, where) for k in wanted if k in files}
        yield _frame_input(rec, index, info, loaded, where)
        index += 1
