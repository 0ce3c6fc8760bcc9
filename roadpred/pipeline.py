"""The road-course pipeline: one recorded sequence, frame by frame, from sensor records to the road course.

Per camera frame (:meth:`RoadCoursePipeline.step`, a :class:`~roadpred.records.recording.FrameInput` in):

1. **localization** (:class:`~roadpred.localization.streaming.StreamingLocalizer`): ego-motion EKF,
   radar grid map, digital map, particle-filter map matching; gives the matched pose, its spread and
   the digital map's road course seen from it (the "without optical map" course);
2. **detection**, per variant (:data:`VARIANTS`, the paper's Table II plus an upper bound):

   - ``none`` (alias ``no_optical_map``): no camera; the road course is the digital map's;
   - ``labels``: the frame's exact label image is the class map (an upper bound);
   - ``cnn``: the argmax of a :class:`~roadpred.perception.modelfile.RoadModel`'s logits (dense
     inference with the lower pyramid levels upscaled linearly, the exact nearest variant, or the
     strided mode: ``cnn_inference``) at the model's input size; the camera model is scaled to that size;
   - ``lane_based``: a lane-marking detector (``roadpred.perception.lanes.LaneMarkingDetector``,
     imported when first used) gives an optical map directly, or fails (no optical map this frame);

3. **segmentation** and **ground** (class-map variants): largest road component, contour, left and
   right border pixels, back-projected onto the ground in the ego frame
   (:func:`~roadpred.perception.segmentation.segment_road`, :func:`~roadpred.perception.segmentation.borders_to_ground`);
4. **tracking** (:class:`~roadpred.fusion.tracking.BorderTracker`): the ground points are stored with
   the frame's pose and read back in the current ego frame, so the ego motion moves the old ones.
   ``tracking_frame="odometry"`` (default) stores them in the EKF's odometry frame: only the EKF's
   relative motion over the 1 s of retention enters, which is smooth. ``"map"`` stores them in the
   digital map's frame with the matched pose (the paper's wording); the particle filter's
   frame-to-frame jitter then smears the tracked points. Measured on scene A (300 frames, 640x480,
   exact labels): optical-map ego-lane-centre error at 0-30 m 0.025 m (odometry) vs 0.106 m (map);
   0.024 m with the truth pose. A run with ``pose_source="reference"`` tracks with that pose. The
   optical map lives in the ego frame, so it needs no matched pose: before the first GPS fix a
   frame has an optical map but no digital map;
5. **shaping** (:class:`~roadpred.fusion.shaping.OpticalMapper`): the optical map. The camera does not
   see the first metres (the lowest image row meets the ground ~5 m ahead of the rear axle): there
   the tracked points the ego motion carried in, and a near-range border model fitted to the
   nearest ones with the ego's own path curvature as its prior
   (:meth:`~roadpred.fusion.tracking.BorderTracker.path_curvature`), carry the course to ``x = 0``
   (:mod:`roadpred.fusion.shaping`, "Near range");
6. **fusion** (:func:`~roadpred.fusion.lane_fusion.fuse_optical_map`) with the digital map, whose
   lateral variance is :func:`~roadpred.fusion.lane_fusion.digital_lateral_variance` of the matched
   pose's spread plus the map's own error ``map_sigma_m``; where the optical map does not reach, the
   digital map anchored to it (``fusion_anchor``).

The result (:class:`FrameEstimate`) is the ego-lane centre and the left/right border at the
look-ahead distances with validity, which source each distance came from (:data:`SOURCES`), the
optical map and the digital course, and diagnostics: ms per stage (:data:`STAGES`), ``failed`` (the
variant's optical source gave no usable optical map: the course is the digital map's), ``degraded``
(localization), and ``faults`` (:data:`FAULTS` plus the localizer's ``localization.FAULTS``).

Faults never stop the run: a missing or malformed image or class map, an all-background class map,
a failed detector, a frame without a pose (before the first GPS fix) each flag the frame and the
next frame runs normally. Only a caller error raises (frame times that go back, a variant without
its model). ``pose_source="reference"`` replaces the matched pose by ``FrameInput.reference_pose``
(perfect-localization runs of the bench; the pipeline itself never sees truth).

Randomness: the particle filter and the lane detector draw from generators spawned from
``SeedSequence(config.seed)`` (:func:`component_rngs`), made afresh for each sequence
(:meth:`RoadCoursePipeline.reset`), so a sequence's result does not depend on what ran before it. Imports nothing from ``roadpred.world`` or ``roadpred.scene``.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import field, replace
from typing import Annotated, Literal, Protocol

import numpy as np
from pydantic import BeforeValidator, Field, PlainValidator

from roadpred.checked import Flag, NonNegative, NonNegativeInt, Positive, PositiveInt, Real, checked_config
from roadpred.fusion.lane_fusion import (
    SCHEMES,
    digital_lateral_variance,
    digital_road_courses,
    fuse_optical_map,
)
from roadpred.fusion.shaping import OpticalMapper
from roadpred.fusion.tracking import BorderTracker
from roadpred.localization.localizer import CONFIG_SECTIONS as LOCALIZATION_SECTIONS
from roadpred.localization.localizer import LocalizationFrame, LocalizerConfig
from roadpred.localization.streaming import StreamingLocalizer
from roadpred.perception.device import DEVICE_RULE, DeviceError, check_device_spec
from roadpred.perception.optical_map import OpticalMap, ShapingConfig
from roadpred.perception.segmentation import borders_to_ground, segment_road
from roadpred.records.camera import CameraModel
from roadpred.records.recording import FrameInput, SequenceInfo
from roadpred.records.streams import RoadMeta
from roadpred.road_course import (
    TRACKS,
    FrameDiagnostics,
    FrameEstimate,
    course_estimate,
)

VARIANTS = ("none", "labels", "cnn", "lane_based")
ALIASES = {"no_optical_map": "none"}
#: CNN inference modes (:class:`PipelineConfig`, ``cnn_inference``)
CNN_INFERENCE = ("dense", "dense-nearest", "strided")
STAGES = ("localization", "detection", "segmentation", "ground", "tracking", "shaping", "fusion")
FAULTS = ("no_pose", "no_reference_pose", "no_image", "bad_image", "no_class_map", "bad_class_map", "no_road",
          "no_optical_map", "detector_failed", "stage_error")


def parse_variant(name: str) -> tuple[str, str | None]:
    """``"cnn:topo-4-3-32"`` -> ``("cnn", "topo-4-3-32")``; ``"no_optical_map"`` -> ``("none", None)``.

    Raises ``ValueError`` naming the allowed variants for anything else.
    """
    base, _, arg = str(name).partition(":")
    base = ALIASES.get(base, base)
    if base not in VARIANTS or (arg and base != "cnn") or (base == "cnn" and not arg and ":" in str(name)):
        allowed = ", ".join(["no_optical_map", "labels", "cnn:<model>", "lane_based", "none"])
        raise ValueError(f"unknown pipeline variant {name!r}; allowed: {allowed}")
    return base, (arg or None)


def _variant_alias(value: object) -> object:
    """An alias of :data:`ALIASES` as the variant it names (anything else unchanged)."""
    return ALIASES.get(value, value) if isinstance(value, str) else value


def _device_spelling(value: object) -> str:
    """``value`` if it is spelt like a device (:func:`~roadpred.perception.device.check_device_spec`)."""
    try:
        return check_device_spec(value)
    except DeviceError:
        raise ValueError(f"Input should be {DEVICE_RULE}") from None


@checked_config
class PipelineConfig:
    """Parameters of the pipeline (module docstring).

    Checked when built (:mod:`roadpred.checked`): a bad value raises a one-line
    :class:`~roadpred.errors.ConfigError` (a ``ValueError``) naming the field.

    Notes
    -----
    ``map_sigma_m``: 2.0 m is the stated accuracy class of a commercial navigation map (~5 m relative
    at 95 %) -- what the fusion believes about any map of that class, not a scene's setting.

    ``side_margin_px`` None (default): half the CNN's finest-level patch for ``cnn`` (its class map
    there comes from padded patches: measured on A and on a reseeded E, its left-border points within
    3 % of the image side lay 1.8-1.9 m inside the road, where the road runs out of the image; exact
    labels have no such edge), 0 for the other class maps.

    ``device``: checked for spelling here, for presence when the pipeline is built, which places its
    own copy of the model there (the caller's model is not moved). A GPU gives the same class maps up
    to float rounding (logits ~1e-4 apart), so results on ``cuda`` are not byte-identical to ``cpu``
    ones; the other stages always run on the CPU.
    """

    #: one of VARIANTS ("none", "labels", "cnn", "lane_based"); an alias of ALIASES ("no_optical_map")
    #: is stored as the variant it names
    variant: Annotated[Literal[VARIANTS], BeforeValidator(_variant_alias)] = "none"
    #: seed of the particle filter's generator
    seed: NonNegativeInt = 0
    #: the localization chain; its lookahead_m are the distances of every course [m]
    localization: LocalizerConfig = field(default_factory=LocalizerConfig)
    #: whose pose tracks the borders and reads the digital map: "matched" or "reference"
    pose_source: Literal["matched", "reference"] = "matched"
    #: frame the border points are stored in with pose_source "matched" (module docstring, step 4):
    #: "odometry" or "map"; a "reference" run always tracks with the reference pose
    tracking_frame: Literal["map", "odometry"] = "odometry"
    #: tracked border points older than this are dropped [s]
    tracker_max_age_s: Positive = 1.0
    #: tracked border points are kept for at most this many frames
    tracker_max_frames: PositiveInt = 10
    #: the road border shaping (:class:`~roadpred.perception.optical_map.ShapingConfig`)
    shaping: ShapingConfig = field(default_factory=ShapingConfig)
    #: frames of measured road width the shaping remembers
    width_history: PositiveInt = 20
    #: fusion of optical and digital map: one of roadpred.fusion.lane_fusion.SCHEMES
    fusion_scheme: Literal[SCHEMES] = "inverse_variance"
    #: end of the optical map's ramp for fusion_scheme "ramp" [m]
    ramp_end_m: Positive = 50.0
    #: where the optical map does not reach, carry the road course on with the digital map anchored to
    #: the optical map (roadpred.fusion.lane_fusion.anchor_digital); false: the digital map as it is
    fusion_anchor: Flag = True
    #: standard deviation of the digital map's own lateral error (shape points after matching) [m]
    #: (class notes)
    map_sigma_m: NonNegative = 2.0
    #: receiver accuracy assumed until a fix states one [m]
    default_gps_sigma_m: Positive = 3.0
    #: border points farther ahead are not used [m]
    max_range_m: Positive = 150.0
    #: segmentation: a column within central_fraction x W / 2 of the image centre is central; in (0, 1]
    #: (roadpred.perception.segmentation.segment_road)
    central_fraction: Annotated[Real, Field(gt=0.0, le=1.0)] = 0.5
    #: segmentation: a contour pixel with a vehicle or VRU pixel within this many pixels is dropped [px]
    obstacle_margin_px: PositiveInt = 1
    #: border pixels this near the class map's left or right side are dropped [px]; None: half the CNN's
    #: finest patch for cnn, else 0 (class notes)
    side_margin_px: NonNegativeInt | None = None
    #: run road detection on every n-th frame only (class-map variants; the tracker carries the borders
    #: in between); lane_based runs on every frame
    detect_every: PositiveInt = 1
    #: CNN inference: "dense" (full-resolution dense, lower pyramid levels upscaled linearly),
    #: "dense-nearest" (nearest upscaling: exactly the patch-wise network, as trained) or "strided" (the
    #: fast approximate mode; roadpred.perception.dense, roadpred.perception.strided)
    cnn_inference: Literal[CNN_INFERENCE] = "dense"
    #: where the CNN of the cnn variant runs: "cpu", "auto" (a CUDA GPU when torch sees one, else the
    #: CPU), "cuda" or "cuda:N" (roadpred.perception.device.resolve_device; class notes)
    device: Annotated[str, PlainValidator(_device_spelling)] = "cpu"
    #: passed to the lane-marking detector as its config (None: its default LaneConfig)
    lane_config: object | None = None

    @property
    def lookahead_m(self) -> np.ndarray:
        """Look-ahead distances (M,) [m] of every course."""
        return np.asarray(self.localization.lookahead_m, dtype=float)


#: the checked configs of the pipeline and the parts it holds, (section name, class), for a reference table
CONFIG_SECTIONS = (("pipeline", PipelineConfig),
                   *((f"pipeline.{name}", cls) for name, cls in LOCALIZATION_SECTIONS),
                   ("pipeline.shaping", ShapingConfig))


# ------------------------------------------------------------------------------------ the protocols
class ClassMapModel(Protocol):
    """What the ``cnn`` variant needs of a model (e.g. :class:`~roadpred.perception.modelfile.RoadModel`)."""

    input_size: tuple[int, int]
    net: object

    def prepare(self, image: np.ndarray, *, resize: bool = False): ...

    def to(self, device: str) -> ClassMapModel: ...


class LaneResultLike(Protocol):
    """One frame's result of a lane-marking detector: an optical map (same look-ahead grid) or a failure."""

    optical_map: OpticalMap | None
    failed: bool
    diagnostics: dict


class LaneDetectorLike(Protocol):
    """A per-sequence lane-marking detector: ``step(image (H, W) uint8) -> LaneResultLike``."""

    def step(self, image: np.ndarray) -> LaneResultLike: ...


LaneDetectorFactory = Callable[[CameraModel, RoadMeta, object], LaneDetectorLike]


def default_lane_detector(camera: CameraModel, meta: RoadMeta, config: object,
                          rng: np.random.Generator | int = 0) -> LaneDetectorLike:
    """``roadpred.perception.lanes.LaneMarkingDetector(camera, meta, config, rng=rng)``, imported when first used."""
    from roadpred.perception.lanes import LaneMarkingDetector

    return LaneMarkingDetector(camera, meta, config, rng=rng)


def component_rngs(seed: int) -> dict[str, np.random.Generator]:
    """The pipeline's generators for one sequence: ``"matching"`` (particle filter) and ``"lanes"``
    (the lane detector's RANSAC), spawned from ``SeedSequence(seed)``."""
    streams = np.random.SeedSequence(int(seed)).spawn(2)
    return {"matching": np.random.default_rng(streams[0]), "lanes": np.random.default_rng(streams[1])}


# ------------------------------------------------------------------------------ the stages (pure)
def scaled_camera(camera: CameraModel, width_px: int, height_px: int) -> CameraModel:
    """The camera with intrinsics scaled to another image size (pixel centres aligned)."""
    if (camera.width_px, camera.height_px) == (width_px, height_px):
        return camera
    sx, sy = width_px / camera.width_px, height_px / camera.height_px
    return replace(camera, width_px=int(width_px), height_px=int(height_px), fx=camera.fx * sx, fy=camera.fy * sy,
                   cx=(camera.cx + 0.5) * sx - 0.5, cy=(camera.cy + 0.5) * sy - 0.5)


def digital_variance(lookahead_m: np.ndarray, pose: np.ndarray, std: np.ndarray, map_sigma_m: float) -> np.ndarray:
    """Lateral variance (M,) [m^2] of the digital course from the matching spread ``std`` (s, d, psi).

    The (s, d) spread is turned into a map-frame covariance along the pose heading (the road's
    direction, to first order), the heading variance added, and
    :func:`~roadpred.fusion.lane_fusion.digital_lateral_variance` applied: ``d^2 + (x psi)^2 +
    map_sigma^2`` for these inputs.
    """
    s = np.where(np.isfinite(std), std, 0.0)
    c, si = np.cos(pose[2]), np.sin(pose[2])
    rot = np.array([[c, -si], [si, c]])
    cov = np.zeros((3, 3))
    cov[:2, :2] = rot @ np.diag([s[0] ** 2, s[1] ** 2]) @ rot.T
    cov[2, 2] = s[2] ** 2
    return digital_lateral_variance(lookahead_m, cov, float(pose[2]), map_sigma_m)


def localization_courses(frame: LocalizationFrame) -> dict:
    """The localizer's without-optical-map course as ``{track: (y (M,), valid (M,))}``."""
    return {"centre": (frame.lane_centre_m, frame.valid & np.isfinite(frame.lane_centre_m)),
            "left": (frame.left_border_m, np.isfinite(frame.left_border_m)),
            "right": (frame.right_border_m, np.isfinite(frame.right_border_m))}


def _check_image(image: object, shape: tuple[int, int] | None) -> bool:
    return (isinstance(image, np.ndarray) and image.ndim == 2 and image.dtype == np.uint8
            and min(image.shape) >= 3 and (shape is None or image.shape == shape))


def _model_on_device(model: ClassMapModel, device: str) -> ClassMapModel:
    """``model`` placed on ``device`` (:attr:`PipelineConfig.device`): ``model.to(device)`` (a copy when
    it lives elsewhere); a model without ``to`` is used as it is on ``"cpu"`` and refused elsewhere."""
    if hasattr(model, "to"):
        return model.to(device)
    if device != "cpu":
        raise ValueError(f"PipelineConfig.device {device!r}: the model ({type(model).__name__}) cannot be moved "
                         "to another device (it has no .to(device)); use device 'cpu'")
    return model


# ------------------------------------------------------------------------------------ the pipeline
class RoadCoursePipeline:
    """Runs sequences frame by frame (module docstring): :meth:`run`, or :meth:`reset` + :meth:`step`.

    Parameters
    ----------
    config : PipelineConfig
    model : ClassMapModel, optional
        Required for the ``cnn`` variant.
    lane_detector : callable ``(camera, meta, config) -> detector``, optional
        Builds the per-sequence lane-marking detector (default :func:`default_lane_detector` with the
        ``"lanes"`` generator of :func:`component_rngs`).
    """

    def __init__(self, config: PipelineConfig | None = None, *, model: ClassMapModel | None = None,
                 lane_detector: LaneDetectorFactory | None = None) -> None:
        self.config = config if config is not None else PipelineConfig()
        if self.config.variant == "cnn" and model is None:
            raise ValueError("the 'cnn' variant needs a model (RoadCoursePipeline(config, model=load_model(...)))")
        self.model = model
        if self.config.variant == "cnn":
            self.model = _model_on_device(model, self.config.device)
        self.lane_factory = lane_detector
        self.info: SequenceInfo | None = None
        self._warned: set[str] = set()
        #: ``(frame index, class map)`` of the last frame the CNN ran on (the bench scores it; None before)
        self.last_class_map: tuple[int, np.ndarray] | None = None

    # ------------------------------------------------------------------------------- a sequence
    def reset(self, info: SequenceInfo) -> None:
        """Start a sequence: fresh localizer (generator from the seed), tracker, shaping memory, detector."""
        cfg = self.config
        self.info = info
        self.last_class_map = None
        rngs = component_rngs(cfg.seed)
        self.localizer = StreamingLocalizer(info.map_db, info.radar_mount, info.utm_origin_easting_m,
                                            info.utm_origin_northing_m, info.track_width_m, info.wheelbase_m,
                                            rngs["matching"], cfg.localization, cfg.default_gps_sigma_m)
        self.meta = RoadMeta(lane_count=int(info.map_db.lane_count), lane_width_m=float(info.map_db.lane_width_m))
        self.tracker = BorderTracker(cfg.tracker_max_age_s, cfg.tracker_max_frames)
        self.mapper = OpticalMapper(cfg.shaping, cfg.width_history)
        self.detection_camera = info.camera
        if cfg.variant == "cnn":
            width, height = self.model.input_size
            self.detection_camera = scaled_camera(info.camera, width, height)
        self.detector = None
        if cfg.variant == "lane_based":
            self.detector = (default_lane_detector(info.camera, self.meta, cfg.lane_config, rngs["lanes"])
                             if self.lane_factory is None else self.lane_factory(info.camera, self.meta, cfg.lane_config))

    def run(self, info: SequenceInfo, frames: Iterable[FrameInput]) -> Iterator[FrameEstimate]:
        """Yield one :class:`FrameEstimate` per frame of a sequence."""
        self.reset(info)
        for frame in frames:
            yield self.step(frame)

    def _warn_once(self, fault: str, message: str) -> None:
        if fault not in self._warned:
            self._warned.add(fault)
            warnings.warn(f"{message} (later frames with this fault are only flagged)", RuntimeWarning, stacklevel=3)

    # ------------------------------------------------------------------------------------ a frame
    def step(self, frame: FrameInput, localization: LocalizationFrame | None = None,
             class_map: np.ndarray | None = None) -> FrameEstimate:
        """Process one frame (module docstring); call :meth:`reset` first.

        ``localization``: this frame's result of another pipeline's localizer on the same sequence with
        the same ``seed`` and ``localization`` config (the bench runs several variants side by side;
        their localizations are identical, so it computes one). Then this pipeline's own localizer does
        not run -- pass it on every frame or on none.

        ``class_map``: the ``cnn`` variant only -- this frame's class map of this pipeline's model, mode and
        image, when the caller already has it (the bench's class-map cache,
        :mod:`roadpred.bench.classmap_cache`); used where the network would run on this frame, instead of
        running it. Ignored on frames without detection.
        """
        if class_map is not None and self.config.variant != "cnn":
            raise ValueError(f"class_map is for the 'cnn' variant, not {self.config.variant!r}")
        if self.info is None:
            raise RuntimeError("call RoadCoursePipeline.reset(info) (or run) before step")
        cfg = self.config
        x = cfg.lookahead_m
        times = dict.fromkeys(STAGES, 0.0)
        faults: list[str] = []
        clock = time.perf_counter

        t0 = clock()
        if localization is None:
            loc = self.localizer.step(frame.t_s, frame.odometry, frame.gps, frame.radar)
        else:
            loc = localization
        pose, std, digital = loc.pose, loc.std, localization_courses(loc)
        if cfg.pose_source == "reference":
            ref = None if frame.reference_pose is None else np.asarray(frame.reference_pose, dtype=float)
            if ref is None or ref.shape != (3,) or not np.isfinite(ref).all():
                faults.append("no_reference_pose")
            else:
                pose, std = ref, np.zeros(3)
                dmap = self.localizer.localizer.map
                digital = digital_road_courses(dmap, pose, x) if dmap is not None else localization_courses(loc)
        times["localization"] = clock() - t0
        has_pose = bool(np.isfinite(pose).all())
        if not has_pose:
            faults.append("no_pose")

        optical, detected, detector_diag, n_new, n_tracked = None, False, None, (0, 0), (0, 0)
        if cfg.variant == "lane_based":
            optical, detected, detector_diag = self._lanes(frame, faults, times)
        elif cfg.variant in ("labels", "cnn"):
            optical, detected, n_new, n_tracked = self._class_map_chain(frame, loc, pose, faults, times,
                                                                          class_map)
        failed = cfg.variant != "none" and optical is None
        if failed and cfg.variant != "lane_based":
            faults.append("no_optical_map")

        t0 = clock()
        if has_pose:
            dvar = digital_variance(x, pose, std, cfg.map_sigma_m)
        else:
            dvar = np.full(len(x), np.inf)
            digital = {k: (np.full(len(x), np.nan), np.zeros(len(x), bool)) for k in TRACKS}
        fused = fuse_optical_map(optical, digital, np.where(np.isfinite(dvar), dvar, 0.0), x_m=x,
                                 scheme=cfg.fusion_scheme, ramp_end_m=cfg.ramp_end_m, anchor=cfg.fusion_anchor)
        tracks = {name: course_estimate(getattr(fused, name),
                                        np.zeros(len(x), bool) if optical is None else getattr(optical, name).valid,
                                        digital[name][1]) for name in TRACKS}
        times["fusion"] = clock() - t0

        diag = FrameDiagnostics(timings_ms={k: 1e3 * v for k, v in times.items()}, failed=failed,
                                degraded=bool(loc.degraded), faults=tuple(dict.fromkeys(faults)),
                                localization_faults=tuple(loc.faults), detected=detected, border_points=n_new,
                                tracked_points=n_tracked, detector=detector_diag)
        return FrameEstimate(index=int(frame.index), t_s=float(frame.t_s), variant=cfg.variant, lookahead_m=x,
                             centre=tracks["centre"], left=tracks["left"], right=tracks["right"],
                             pose=np.asarray(pose, dtype=float), pose_std=np.asarray(std, dtype=float),
                             optical=optical, digital=digital, localization=loc, diagnostics=diag)

    # --------------------------------------------------------------------------- optical sources
    def _class_map(self, frame: FrameInput, faults: list[str], times: dict,
                   given: np.ndarray | None = None) -> np.ndarray | None:
        cfg, cam = self.config, self.detection_camera
        t0 = time.perf_counter()
        try:
            if cfg.variant == "labels":
                if frame.class_map is None:
                    faults.append("no_class_map")
                    return None
                if not _check_image(frame.class_map, (cam.height_px, cam.width_px)):
                    faults.append("bad_class_map")
                    self._warn_once("bad_class_map", f"frame {frame.index}: class map is not a "
                                    f"({cam.height_px}, {cam.width_px}) uint8 image")
                    return None
                return frame.class_map
            if frame.image is None:
                faults.append("no_image")
                return None
            if not _check_image(frame.image, (self.info.camera.height_px, self.info.camera.width_px)):
                faults.append("bad_image")
                self._warn_once("bad_image", f"frame {frame.index}: image is not a ({self.info.camera.height_px}, "
                                f"{self.info.camera.width_px}) uint8 image")
                return None
            if given is None:
                from roadpred.perception.inference import cnn_class_map

                class_map = cnn_class_map(self.model, frame.image, cfg.cnn_inference)
            else:
                class_map = given
            self.last_class_map = (int(frame.index), class_map)
            return class_map
        finally:
            times["detection"] = time.perf_counter() - t0

    def _side_margin_px(self) -> int:
        """:attr:`PipelineConfig.side_margin_px`, None resolved: half the CNN's finest patch, else 0."""
        if self.config.side_margin_px is not None:
            return int(self.config.side_margin_px)
        topology = getattr(getattr(self.model, "net", None), "topology", None)
        if self.config.variant != "cnn" or topology is None:
            return 0
        return int(topology.patch_size) // 2

    def _class_map_chain(self, frame, loc, pose, faults, times, given=None):
        """Detection -> segmentation/ground -> tracking -> shaping; returns (optical, detected, new, tracked)."""
        cfg, clock = self.config, time.perf_counter
        detected = frame.index % cfg.detect_every == 0
        by_odometry = cfg.tracking_frame == "odometry" and cfg.pose_source == "matched"
        track_pose = np.asarray(loc.odometry_pose if by_odometry else pose, dtype=float)
        can_track = bool(np.isfinite(track_pose).all())
        n_new = (0, 0)
        if detected:
            class_map = self._class_map(frame, faults, times, given)
            if class_map is not None:
                t0 = clock()
                try:
                    borders = segment_road(class_map, central_fraction=cfg.central_fraction,
                                           obstacle_margin_px=cfg.obstacle_margin_px,
                                           side_margin_px=self._side_margin_px())
                    t1 = clock()
                    left = borders_to_ground(self.detection_camera, borders.left_px, cfg.max_range_m)
                    right = borders_to_ground(self.detection_camera, borders.right_px, cfg.max_range_m)
                    times["ground"] = clock() - t1
                except ValueError as exc:
                    faults.append("stage_error")
                    self._warn_once("segmentation", f"frame {frame.index}: segmentation failed: {exc}")
                    left = right = None
                    t1 = clock()
                times["segmentation"] = t1 - t0
                if left is not None:
                    n_new = (len(left), len(right))
                    if borders.empty or n_new == (0, 0):
                        faults.append("no_road")
                    t0 = clock()
                    if can_track:
                        self.tracker.add(frame.t_s, track_pose, left, right)
                    times["tracking"] = clock() - t0
        if not can_track:
            return None, detected, n_new, (0, 0)
        t0 = clock()
        tracked = self.tracker.points_in_ego(track_pose, frame.t_s)
        times["tracking"] += clock() - t0
        n_tracked = (len(tracked.left_m), len(tracked.right_m))
        t0 = clock()
        try:
            optical = self.mapper.update(tracked.left_m, tracked.right_m, self.meta, cfg.lookahead_m,
                                         ego_curvature_1pm=self.tracker.path_curvature(track_pose),
                                         digital_borders_m=(loc.left_border_m, loc.right_border_m),
                                         pose=track_pose, time_s=frame.t_s)
        except (ValueError, np.linalg.LinAlgError) as exc:
            faults.append("stage_error")
            self._warn_once("shaping", f"frame {frame.index}: shaping failed: {exc}")
            optical = None
        times["shaping"] = clock() - t0
        if optical is not None and not (optical.centre.valid.any() or optical.left.valid.any()
                                        or optical.right.valid.any()):
            optical = None
        return optical, detected, n_new, n_tracked

    def _lanes(self, frame: FrameInput, faults: list[str], times: dict):
        """Lane-marking detector on the image; returns (optical or None, detected, diagnostics)."""
        cam = self.info.camera
        if frame.image is None:
            faults.append("no_image")
            return None, False, None
        if not _check_image(frame.image, (cam.height_px, cam.width_px)):
            faults.append("bad_image")
            self._warn_once("bad_image", f"frame {frame.index}: image is not a ({cam.height_px}, {cam.width_px}) "
                            "uint8 image")
            return None, False, None
        t0 = time.perf_counter()
        try:
            result = self.detector.step(frame.image)
        except ValueError as exc:
            faults.append("stage_error")
            self._warn_once("lanes", f"frame {frame.index}: the lane detector failed: {exc}")
            return None, True, None
        finally:
            times["detection"] = time.perf_counter() - t0
        optical = None if result.failed else result.optical_map
        if optical is None:
            faults.append("detector_failed")
        elif not np.array_equal(np.asarray(optical.x_m, dtype=float), self.config.lookahead_m):
            faults.append("stage_error")
            self._warn_once("lanes", "the lane detector's optical map is not on the pipeline's look-ahead grid")
            optical = None
        return optical, True, getattr(result, "diagnostics", None)
