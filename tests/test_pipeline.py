"""The road-course pipeline on a short generated data set of scene A: geometry chain, the no-optical-map
variant against the Localizer, faults, determinism, the lane-based fallback, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from roadpred.bench.sources import truth_from_dataset, with_reference_poses
from roadpred.fusion.shaping import shape_borders
from roadpred.localization.localizer import run_localization
from roadpred.pipeline import PipelineConfig, RoadCoursePipeline, component_rngs, parse_variant
from roadpred.records.recording import frames_from_dataset, sequence_info_from_dataset
from roadpred.records.streams import GnssTrace, OdometryTrace
from roadpred.road_course import SOURCES
from tests.conftest import ROOT

FRAMES = 80  # 8 s of scene A at 640x480: ~15 s to generate here
NEAR_M = 30.0


#: scene A with the camera's geometry exact (no calibration error, no body motion) and a perfect clock:
#: these tests check the chain's geometry and its bookkeeping, which issue 18's error sources would
#: blur by design (the bench measures those: reports/error_budget/)
EXACT_GEOMETRY = "\n[calibration]\nenabled = false\n\n[body]\nenabled = false\n\n[timing]\nenabled = false\n"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    base = tmp_path_factory.mktemp("pipeline")
    scene = base / "A_exact_geometry.toml"
    scene.write_text((ROOT / "scenes/A_regular.toml").read_text() + EXACT_GEOMETRY)
    out = base / "A"
    r = subprocess.run([sys.executable, "-m", "roadpred.cli", "generate", "--scene", str(scene),
                        "--frames", str(FRAMES), "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def info(dataset):
    return sequence_info_from_dataset(dataset)


@pytest.fixture(scope="module")
def truth(dataset):
    return truth_from_dataset(dataset)


def _run(info, frames, **config):
    return list(RoadCoursePipeline(PipelineConfig(**config)).run(info, frames))


def _near_error(values: np.ndarray, truth_values: np.ndarray, x_m: np.ndarray) -> np.ndarray:
    """Per-frame mean |estimate - truth| at 0-30 m (F,) [m]."""
    near = x_m <= NEAR_M
    return np.nanmean(np.abs(values - truth_values)[:, near], axis=1)


# ------------------------------------------------------------------------ (1) the geometry chain
def test_labels_with_reference_pose_meet_the_geometry_bound(dataset, info, truth):
    frames = with_reference_poses(frames_from_dataset(dataset, images=False, labels=True), truth.pose)
    est = _run(info, frames, variant="labels", pose_source="reference")
    assert len(est) == FRAMES
    assert all(e.optical is not None and not e.diagnostics.failed for e in est)
    x = est[0].lookahead_m
    for track, key in (("centre", "ego_lane_centre"), ("left", "left_border"), ("right", "right_border")):
        optical = np.array([getattr(e.optical, track).y_m for e in est])
        # from the second frame on, tracked points of the frame before reach below the image's nearest row
        assert np.all([getattr(e.optical, track).valid[x <= NEAR_M].all() for e in est[1:]]), track
        err = _near_error(optical, truth.lateral_m[key], x)
        assert np.mean(err) <= 0.10, f"{track}: optical-map error at 0-30 m {np.mean(err):.3f} m"
    # near the ego the fused course is the optical map's (inverse-variance weights close to 1)
    assert np.all([e.centre.source[0] == SOURCES.index("fused") for e in est])
    assert np.all([e.centre.weight_optical[0] > 0.9 for e in est[5:]])  # once a few frames are tracked


def test_labels_with_matched_pose_are_close_and_beat_the_digital_map(dataset, info, truth):
    est = _run(info, frames_from_dataset(dataset, images=False, labels=True), variant="labels")
    none = _run(info, frames_from_dataset(dataset, images=False), variant="none")
    x = est[0].lookahead_m
    fused = _near_error(np.array([e.centre.lateral_m for e in est]), truth.lateral_m["ego_lane_centre"], x)
    digital = _near_error(np.array([e.centre.lateral_m for e in none]), truth.lateral_m["ego_lane_centre"], x)
    assert np.mean(fused) <= 0.10
    assert np.mean(fused) < np.mean(digital)


# ---------------------------------------------------------- (2) none = the Localizer's course
def _whole_traces(frames, info):
    """Odometry and GNSS traces of the whole sequence, and a radar-scan lookup, from the frame records."""
    odo = OdometryTrace(np.concatenate([f.odometry.t_s for f in frames]),
                        np.concatenate([f.odometry.wheel_speeds_mps for f in frames]),
                        np.concatenate([f.odometry.yaw_rate_rps for f in frames]), info.track_width_m, info.wheelbase_m)
    fixes = {g.t_s: g for f in frames for g in f.gps}
    t = np.array(sorted(fixes))
    gnss = GnssTrace(t, np.array([fixes[k].easting_m for k in t]), np.array([fixes[k].northing_m for k in t]),
                     np.array([fixes[k].valid for k in t]), float(fixes[t[0]].sigma_m))
    scans = [s for f in frames for s in f.radar]

    def radar(t0, t1):
        return [s for s in scans if t0 + 1e-9 < s.t_s <= t1 + 1e-9]

    return odo, gnss, radar


def test_none_variant_equals_the_localizer(dataset, info):
    frames = list(frames_from_dataset(dataset, images=False))
    est = _run(info, frames, variant="no_optical_map", seed=3)
    odo, gnss, radar = _whole_traces(frames, info)
    ref = list(run_localization(odo, gnss, info.map_db, radar, info.radar_mount, [f.t_s for f in frames],
                                info.utm_origin_easting_m, info.utm_origin_northing_m, component_rngs(3)["matching"]))
    for e, r in zip(est, ref, strict=True):
        assert e.optical is None and not e.diagnostics.failed
        np.testing.assert_array_equal(e.centre.lateral_m, r.lane_centre_m)
        np.testing.assert_array_equal(e.left.lateral_m, r.left_border_m)
        np.testing.assert_array_equal(e.right.lateral_m, r.right_border_m)
        np.testing.assert_array_equal(e.centre.valid, r.valid)
        assert set(np.unique(e.centre.source[e.centre.valid])) == {SOURCES.index("digital")}
        np.testing.assert_array_equal(e.pose, r.pose)


# --------------------------------------------------------------------------------- (3) faults
def test_faults_flag_the_frame_and_the_run_goes_on(dataset, info):
    frames = list(frames_from_dataset(dataset, images=False, labels=True, limit=60))
    h, w = frames[0].class_map.shape
    frames = [replace(f, gps=()) if f.index < 5 else f for f in frames]  # no fix yet: no pose
    frames = [replace(f, gps=()) if 30 <= f.index < 60 else f for f in frames]  # a 3 s outage
    frames[10] = replace(frames[10], class_map=np.zeros((h, w), np.uint8))  # all background
    frames[12] = replace(frames[12], class_map=None)
    frames[14] = replace(frames[14], class_map=np.ones((h // 2, w), np.uint8))  # wrong size
    with pytest.warns(RuntimeWarning, match="class map"):
        est = _run(info, frames, variant="labels")
    assert len(est) == len(frames)
    for e in est[:5]:
        assert "no_pose" in e.diagnostics.faults and e.diagnostics.flagged
        assert "not_initialized" in e.diagnostics.localization_faults
        assert not np.isfinite(e.pose).any()
        assert (e.centre.source != SOURCES.index("digital")).all()  # no digital map without a pose
    assert np.isfinite(est[5].pose).all() and "no_pose" not in est[5].diagnostics.faults
    assert "no_road" in est[10].diagnostics.faults and est[10].diagnostics.border_points == (0, 0)
    assert "no_class_map" in est[12].diagnostics.faults
    assert "bad_class_map" in est[14].diagnostics.faults
    for k in (10, 12, 14):  # the tracker carries the borders of the frames before
        assert est[k].optical is not None and est[k].centre.valid[:30].all()
    assert any("no_gps" in e.diagnostics.localization_faults and e.diagnostics.degraded for e in est[50:])
    assert all(e.centre.valid[:30].all() for e in est[15:])
    assert not any(est[k].diagnostics.flagged for k in (6, 11, 20, 29))


def test_black_image_through_a_cnn_is_flagged(dataset, info):
    import torch

    from roadpred.perception.modelfile import RoadModel
    from roadpred.perception.network import build_network

    torch.manual_seed(0)
    net = build_network("topo-1-1-16", generator=0).eval()
    model = RoadModel(net=net, input_size=(80, 60), card={})  # an untrained net at 1/8 size: only the plumbing
    frames = list(frames_from_dataset(dataset, images=True, limit=6))
    frames[2] = replace(frames[2], image=np.zeros_like(frames[2].image))
    frames[3] = replace(frames[3], image=None)
    frames[4] = replace(frames[4], image=np.zeros((5, 5), np.float32))
    with pytest.warns(RuntimeWarning, match="image"):
        est = list(RoadCoursePipeline(PipelineConfig(variant="cnn", cnn_inference="strided"), model=model)
                   .run(info, frames))
    assert len(est) == 6
    assert "no_image" in est[3].diagnostics.faults and "bad_image" in est[4].diagnostics.faults
    for e in est:  # whatever the net says, every frame has a course (the digital map at least)
        assert e.centre.valid[:50].all()


def test_cnn_inference_modes_select_the_upscaling():
    import torch

    from roadpred.perception.dense import dense_logits
    from roadpred.perception.inference import cnn_class_map
    from roadpred.perception.modelfile import RoadModel
    from roadpred.perception.network import build_network

    net = build_network("topo-3-1-16", generator=0).eval()
    model = RoadModel(net=net, input_size=(80, 60), card={})
    image = np.random.default_rng(1).integers(0, 256, size=(120, 160), dtype=np.uint8)
    x = model.prepare(image, resize=True)
    with torch.inference_mode():
        for mode, upscale in (("dense", "linear"), ("dense-nearest", "nearest")):
            expected = dense_logits(net, x, upscale=upscale)[0].argmax(0).to(torch.uint8).numpy()
            assert np.array_equal(cnn_class_map(model, image, mode), expected), mode
    with pytest.raises(ValueError, match="inference must be one of dense, dense-nearest, strided"):
        cnn_class_map(model, image, "sparse")
    with pytest.raises(ValueError, match="cnn_inference"):
        PipelineConfig(variant="cnn", cnn_inference="sparse")


# ------------------------------------------------------------------------------ (4) determinism
def test_same_inputs_give_identical_outputs(dataset, info):
    def once():
        est = _run(info, frames_from_dataset(dataset, images=False, labels=True, limit=30), variant="labels", seed=5)
        return json.dumps([e.to_dict() for e in est])

    assert once() == once()


def test_a_shared_localization_gives_the_same_course(dataset, info):
    """The bench computes one localization for its variants: a pipeline fed another's localization gives
    exactly what it computes on its own."""
    own = _run(info, frames_from_dataset(dataset, images=False, labels=True, limit=30), variant="labels", seed=5)
    leader = RoadCoursePipeline(PipelineConfig(variant="none", seed=5))
    follower = RoadCoursePipeline(PipelineConfig(variant="labels", seed=5))
    leader.reset(info)
    follower.reset(info)
    shared = []
    for frame in frames_from_dataset(dataset, images=False, labels=True, limit=30):
        loc = leader.step(frame).localization
        shared.append(follower.step(frame, localization=loc))
    assert json.dumps([e.to_dict() for e in shared]) == json.dumps([e.to_dict() for e in own])


def test_detection_at_a_lower_rate_keeps_the_tracked_course(dataset, info):
    est = _run(info, frames_from_dataset(dataset, images=False, labels=True, limit=20), variant="labels",
               detect_every=3)
    assert [e.diagnostics.detected for e in est] == [i % 3 == 0 for i in range(20)]
    assert all(e.optical is not None and e.centre.valid[:30].all() for e in est[1:])
    assert all(e.diagnostics.border_points == (0, 0) for e in est if not e.diagnostics.detected)


# ---------------------------------------------------------------------------- lane-based fallback
class _FakeLanes:
    """A detector that fails on dark images and otherwise reports a straight 6.5 m road."""

    def __init__(self, camera, meta, config):
        self.meta = meta

    def step(self, image):
        class Result:
            pass

        r = Result()
        r.failed = float(image.mean()) < 1.0
        x = np.arange(0.0, 40.0, 0.25)
        left = np.column_stack([x, np.full(len(x), 4.875)])
        right = np.column_stack([x, np.full(len(x), -1.625)])
        r.optical_map = None if r.failed else shape_borders(left, right, self.meta)
        r.diagnostics = {"inliers": 0 if r.failed else len(x)}  # any object: the pipeline passes it on
        return r


def test_lane_based_failure_falls_back_to_the_digital_map(dataset, info):
    frames = list(frames_from_dataset(dataset, images=True, limit=8))
    frames[4] = replace(frames[4], image=np.zeros_like(frames[4].image))
    est = list(RoadCoursePipeline(PipelineConfig(variant="lane_based"), lane_detector=_FakeLanes).run(info, frames))
    none = _run(info, frames, variant="none")
    assert est[4].diagnostics.failed and "detector_failed" in est[4].diagnostics.faults
    np.testing.assert_array_equal(est[4].centre.lateral_m, none[4].centre.lateral_m)
    assert est[4].diagnostics.detector == {"inliers": 0}
    ok = est[5]
    assert not ok.diagnostics.failed and ok.optical is not None
    assert ok.centre.source[0] == SOURCES.index("fused") and abs(ok.centre.lateral_m[0] - 0.0) < 0.3


def test_lane_based_with_the_real_detector(dataset, info):
    pytest.importorskip("roadpred.perception.lanes")
    frames = list(frames_from_dataset(dataset, images=True, limit=20))
    frames[10] = replace(frames[10], image=np.zeros_like(frames[10].image))
    est = _run(info, frames, variant="lane_based")
    assert len(est) == 20
    assert est[10].diagnostics.failed  # a black image shows no markings
    for e in est:
        assert e.centre.valid[:50].all()


# ------------------------------------------------------------------------------------ bad input
def test_variant_names_and_bad_config():
    assert parse_variant("no_optical_map") == ("none", None)
    assert parse_variant("cnn:topo-4-3-32") == ("cnn", "topo-4-3-32")
    assert parse_variant("lane_based") == ("lane_based", None)
    for bad in ("cnn-x", "labels:foo", "nope"):
        with pytest.raises(ValueError, match="allowed"):
            parse_variant(bad)
    with pytest.raises(ValueError, match="variant"):
        PipelineConfig(variant="optical")
    with pytest.raises(ValueError, match="tracking_frame"):
        PipelineConfig(tracking_frame="world")
    with pytest.raises(ValueError, match="seed"):
        PipelineConfig(seed=-1)
    with pytest.raises(ValueError, match="fusion_anchor"):
        PipelineConfig(fusion_anchor="yes")
    with pytest.raises(ValueError, match="model"):
        RoadCoursePipeline(PipelineConfig(variant="cnn"))
    with pytest.raises(RuntimeError, match="reset"):
        RoadCoursePipeline().step(None)


def test_pipeline_imports_no_truth():
    code = ("import sys, roadpred.pipeline, roadpred.records.recording; "
            "print([m for m in sys.modules if m.startswith(('roadpred.world', 'roadpred.scene'))])")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


# ------------------------------------------------------------------------- the bench's suite adapter
def test_frames_from_suite_match_the_localizer_on_the_whole_traces():
    from roadpred.bench.sources import frames_from_suite, sequence_info_from_suite
    from roadpred.localization.localizer import Localizer
    from roadpred.scene import load_scene
    from roadpred.sensors.suite import simulate_sensors
    from roadpred.world.world import build_world

    world = build_world(load_scene(ROOT / "scenes/A_regular.toml"))
    suite = simulate_sensors(world)
    info = sequence_info_from_suite(suite, world)
    frames = list(frames_from_suite(suite, world, reference_pose=True, limit=40))
    est = _run(info, frames, variant="none", seed=1)
    m = world.scene.map
    loc = Localizer(suite.odometry, suite.gnss, suite.map_db, suite.radar_scans, suite.radar.mount,
                    m.utm_origin_easting_m, m.utm_origin_northing_m, component_rngs(1)["matching"])
    for f, e in enumerate(est):
        r = loc.step(float(suite.frame_stamps_s[f]))  # the frame's bus stamp, as the pipeline gets it
        np.testing.assert_array_equal(e.centre.lateral_m, r.lane_centre_m)
        np.testing.assert_array_equal(frames[f].reference_pose, np.asarray(world.ego_pose(f)))
