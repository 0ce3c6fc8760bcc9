"""Camera calibration error (roadpred/sensors/calibration.py): drawn sizes against the cited sigmas,
the estimators' nominal camera against the renderer's actual one, and the data set's two sides.

The sigmas are the defaults of ``CalibrationConfig`` (docs/realism.md: pitch and yaw 0.2 deg, roll
0.3 deg, height 1.5 cm, mount position 5 mm, each 1 sigma of what a production end-of-line / online
calibration leaves).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from dataclasses import fields
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from roadpred.bench.sources import sequence_info_from_suite
from roadpred.records.calib import camera_to_dict
from roadpred.records.recording import sequence_info_from_dataset
from roadpred.scene import scene_from_dict
from roadpred.scene.sensing import CalibrationConfig
from roadpred.sensors.calibration import CalibrationErrors, apply_calibration_errors, extrinsics_dict
from roadpred.sensors.suite import actual_camera_of, calibration_errors_of, camera_of, simulate_sensors
from roadpred.world.world import build_world
from tests.conftest import ROOT, make_scene

N_SEEDS = 2000


def _fake_world(scene, seed: int):
    """What calibration_errors_of / actual_camera_of read of a world: its scene and seed."""
    return SimpleNamespace(scene=scene, seed=seed)


def test_drawn_errors_match_the_cited_sigmas_and_are_independent():
    scene = make_scene()
    cfg = scene.calibration
    draws = np.array([[getattr(calibration_errors_of(_fake_world(scene, s)), f.name) for f in fields(CalibrationErrors)]
                      for s in range(N_SEEDS)])
    sigmas = np.array([cfg.pitch_sigma_deg, cfg.yaw_sigma_deg, cfg.roll_sigma_deg, cfg.height_sigma_m,
                       cfg.position_sigma_m, cfg.position_sigma_m])
    assert np.allclose(sigmas, [0.2, 0.2, 0.3, 0.015, 0.005, 0.005])  # the cited figures are the defaults
    std = draws.std(axis=0, ddof=1)
    # the standard error of a normal sample's std is sigma / sqrt(2 (N - 1)) ~ 1.6 % here: 6 % is ~ 4 SE
    assert np.all(np.abs(std / sigmas - 1.0) < 0.06), std / sigmas
    assert np.all(np.abs(draws.mean(axis=0)) < 4.0 * sigmas / np.sqrt(N_SEEDS))
    corr = np.corrcoef(draws.T) - np.eye(len(sigmas))
    assert np.abs(corr).max() < 4.0 / np.sqrt(N_SEEDS)
    # a normal distribution: 68.3 % within 1 sigma, 95.4 % within 2 (bounds ~ 4 standard errors)
    assert np.all(np.abs((np.abs(draws) < sigmas).mean(axis=0) - 0.683) < 0.04)
    assert np.all(np.abs((np.abs(draws) < 2 * sigmas).mean(axis=0) - 0.954) < 0.02)


def test_errors_are_a_pure_function_of_the_seed_and_of_the_calibration_stream():
    scene = make_scene()
    a = calibration_errors_of(_fake_world(scene, 11))
    assert a == calibration_errors_of(_fake_world(scene, 11))
    assert a != calibration_errors_of(_fake_world(scene, 12))
    # other sections do not move the draw (one stream per component)
    other = make_scene(gnss={"drift_sigma_m": 1.0}, timing={"enabled": False})
    assert calibration_errors_of(_fake_world(other, 11)) == a


def test_disabled_means_actual_equals_nominal():
    scene = make_scene(calibration={"enabled": False})
    for seed in range(5):
        w = _fake_world(scene, seed)
        assert calibration_errors_of(w) == CalibrationErrors()
        assert actual_camera_of(w) == camera_of(w)


def test_actual_is_nominal_plus_error_with_intrinsics_kept():
    scene = make_scene()
    w = _fake_world(scene, 3)
    nominal, err, actual = camera_of(w), calibration_errors_of(w), actual_camera_of(w)
    assert actual == apply_calibration_errors(nominal, err)
    assert (actual.fx, actual.fy, actual.cx, actual.cy, actual.image_size) == (
        nominal.fx, nominal.fy, nominal.cx, nominal.cy, nominal.image_size)
    diff = {k: extrinsics_dict(actual)[k] - extrinsics_dict(nominal)[k] for k in extrinsics_dict(actual)}
    expected = {"pitch_deg": err.pitch_deg, "yaw_deg": err.yaw_deg, "roll_deg": err.roll_deg,
                "mount_height_m": err.height_m, "mount_y_m": err.lateral_m, "mount_x_m": err.longitudinal_m}
    assert diff == pytest.approx(expected, abs=1e-12)


def test_bad_sigma_is_refused():
    with pytest.raises(ValueError):
        CalibrationConfig(pitch_sigma_deg=-0.1)
    with pytest.raises(ValueError):
        make_scene(calibration={"roll_sigma_deg": 5.0})


def test_suite_and_sequence_info_hold_the_nominal_camera():
    world = build_world(make_scene(road={"length_m": 300.0}, seed=9))
    suite = simulate_sensors(world)
    assert suite.camera == camera_of(world)
    assert suite.camera_actual == actual_camera_of(world) != suite.camera
    assert suite.calibration_errors == calibration_errors_of(world)
    assert sequence_info_from_suite(suite, world).camera == suite.camera


# ------------------------------------------------------------------------------- data set and images
#: a small camera with a narrow field of view (fy ~ 914 px), so that a pitch error of ~1 deg moves the
#: image by ~15 rows; only the pitch error is drawn (seed 9 draws +1.55 sigma: +0.93 deg)
NARROW = """[scene]
name = "calib"
seed = 9
[road]
length_m = 300.0
[camera]
width_px = 160
height_px = 120
hfov_deg = 10.0
[calibration]
enabled = {enabled}
pitch_sigma_deg = 0.6
yaw_sigma_deg = 0.0
roll_sigma_deg = 0.0
height_sigma_m = 0.0
position_sigma_m = 0.0
"""


@pytest.fixture(scope="module")
def datasets(tmp_path_factory) -> dict[bool, Path]:
    """Two 2-frame data sets of the same drive, with and without the calibration error (made at once)."""
    tmp = tmp_path_factory.mktemp("calib")
    runs = {}
    for on in (True, False):
        scene = tmp / f"calib_{on}.toml"
        scene.write_text(NARROW.format(enabled=str(on).lower()))
        runs[on] = (tmp / f"ds_{on}", subprocess.Popen(
            [sys.executable, "-m", "roadpred.cli", "generate", "--scene", str(scene), "--frames", "2", "--out",
             str(tmp / f"ds_{on}")], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    for _out, proc in runs.values():
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
    return {on: out for on, (out, _) in runs.items()}


def _sky_rows(label: np.ndarray) -> np.ndarray:
    """Per column (W,), the first row from the top that is not sky (class 3); -1 where the column does not
    start with sky or holds nothing else."""
    rows = np.argmax(label != 3, axis=0)
    return np.where((label[0] == 3) & (label != 3).any(axis=0), rows, -1)


def test_dataset_calib_is_nominal_truth_is_actual_and_images_use_actual(datasets):
    scene = scene_from_dict(tomllib.loads(NARROW.format(enabled="true")), source="<test>")
    world = _fake_world(scene, scene.seed)
    nominal, actual, err = camera_of(world), actual_camera_of(world), calibration_errors_of(world)
    assert err.pitch_deg == pytest.approx(0.93, abs=0.01) and err.yaw_deg == err.roll_deg == 0.0
    on, off = datasets[True], datasets[False]
    # calib.json: the nominal camera, with or without the error; the reader hands it to the estimators
    assert json.loads((on / "calib.json").read_text()) == json.loads(json.dumps(camera_to_dict(nominal)))
    assert (on / "calib.json").read_bytes() == (off / "calib.json").read_bytes()
    assert sequence_info_from_dataset(on).camera == nominal
    # the truth: the actual extrinsics and the error
    rec = json.loads((on / "frames.jsonl").read_text().splitlines()[1])
    assert rec["truth"]["camera"] == pytest.approx(extrinsics_dict(actual), abs=1e-6)
    assert rec["truth"]["calibration_error"]["pitch_deg"] == pytest.approx(err.pitch_deg, abs=1e-6)
    rec_off = json.loads((off / "frames.jsonl").read_text().splitlines()[1])
    assert rec_off["truth"]["camera"] == pytest.approx(extrinsics_dict(nominal), abs=1e-6)
    # the images: rendered through the actual camera. A pitch error of d looks d further down, so the
    # scene moves up by fy tan(d) rows (near the principal point; 5 deg of field: < 0.1 px off-centre)
    expected = -nominal.fy * np.tan(np.radians(err.pitch_deg))
    assert expected == pytest.approx(-14.9, abs=0.2)
    for frame in (0, 1):
        a = cv2.imread(str(on / f"labels/{frame:06d}_label.png"), cv2.IMREAD_UNCHANGED)
        b = cv2.imread(str(off / f"labels/{frame:06d}_label.png"), cv2.IMREAD_UNCHANGED)
        ra, rb = _sky_rows(a), _sky_rows(b)
        both = (ra >= 0) & (rb >= 0)
        assert both.mean() > 0.5  # most columns see the sky above the horizon in both images
        shift = (ra - rb)[both].astype(float)
        assert abs(np.median(shift) - expected) <= 1.0, (frame, np.median(shift), expected)
        assert np.mean(np.abs(shift - expected) <= 1.5) > 0.9, shift
