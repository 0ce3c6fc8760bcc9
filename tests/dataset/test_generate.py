"""roadpred generate: layout, checksums, resume after SIGKILL, workers, bad input."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from roadpred.dataset.generate import verify
from tests.conftest import ROOT

SHORT = """[scene]
name = "short"
seed = 77
[road]
length_m = 300.0
[traffic]
oncoming_per_km = 8.0
[camera]
width_px = 160
height_px = 120
"""
FRAMES = "14"


def _gen(scene: Path, out: Path, *extra: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "roadpred.cli", "generate", "--scene", str(scene), "--frames", FRAMES,
                        "--out", str(out), *extra], cwd=ROOT, capture_output=True, text=True, timeout=600)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("scene") / "short.toml"
    p.write_text(SHORT)
    return p


@pytest.fixture(scope="module")
def reference(scene, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ds"
    _gen(scene, out)
    return out


def test_layout_manifest_and_records(reference):
    d = reference
    manifest = json.loads((d / "manifest.json").read_text())
    files = set(manifest["files"])
    on_disk = {k for k in _tree(d) if k != "manifest.json"}
    assert files == on_disk
    assert verify(d) == []
    n = int(FRAMES)
    for sub, suffix in (("images", "_nir.png"), ("labels", "_label.png"), ("depth", "_depth.png"), ("lanes", ".json")):
        assert len(list((d / sub).glob(f"*{suffix}"))) == n
    lines = (d / "frames.jsonl").read_text().splitlines()
    assert len(lines) == n
    rec = json.loads(lines[5])
    assert rec["frame"] == 5 and rec["scene"] == "short"
    assert len(rec["odometry"]["t_s"]) == 5  # 50 Hz odometry between 10 Hz frames
    assert len(rec["radar"]) == 2 and len(rec["radar"][0]["range_m"]) > 10
    assert rec["gps"]["valid"] in (True, False)
    assert len(rec["truth"]["road_course"]["left_border"]) == 101
    calib = json.loads((d / "calib.json").read_text())
    assert calib["image_size"]["width_px"] == 160
    m = json.loads((d / "map.json").read_text())
    assert len(m["sequences"][0]["shape_points"]) >= 4
    lanes = json.loads((d / "lanes/000005.json").read_text())
    assert {ln["category"] for ln in lanes["lane_lines"]} >= {1, 2, 20, 21}
    import cv2

    label = cv2.imread(str(d / "labels/000005_label.png"), cv2.IMREAD_UNCHANGED)
    depth = cv2.imread(str(d / "depth/000005_depth.png"), cv2.IMREAD_UNCHANGED)
    assert label.dtype == np.uint8 and depth.dtype == np.uint16 and label.shape == (120, 160)
    assert set(np.unique(label)) <= {0, 1, 2, 3, 4, 5}
    assert (depth[label == 3] == 0).all() and (depth[label == 1] > 0).all()


def test_two_workers_give_identical_output(scene, reference, tmp_path):
    _gen(scene, tmp_path / "w2", "--workers", "2")
    assert _tree(tmp_path / "w2") == _tree(reference)


def test_sigkill_at_random_moments_then_resume_is_byte_identical(scene, reference, tmp_path):
    out = tmp_path / "killed"
    rng = np.random.default_rng(2024)
    kills = 0
    cmd = [sys.executable, "-m", "roadpred.cli", "generate", "--scene", str(scene), "--frames", FRAMES,
           "--out", str(out), "--resume"]
    while kills < 20:
        p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        time.sleep(float(rng.uniform(0.2, 2.5)))
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
            kills += 1
        p.wait()
        if (out / "manifest.json").exists() and not (out / ".progress").exists():
            # it finished before the kill: corrupt a file so the next run has work to do again
            victim = out / "images" / f"{int(rng.integers(0, int(FRAMES))):06d}_nir.png"
            victim.write_bytes(victim.read_bytes()[: int(rng.integers(0, 100))])
    _gen(scene, out, "--resume")
    assert not list(out.rglob("*.tmp"))
    assert verify(out) == []
    assert _tree(out) == _tree(reference)


def test_corrupted_file_is_detected_and_regenerated(scene, reference, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(reference, out)
    victim = out / "labels" / "000003_label.png"
    victim.write_bytes(victim.read_bytes()[:-20])
    assert verify(out) == ["labels/000003_label.png"]
    _gen(scene, out, "--resume")
    assert _tree(out) == _tree(reference)


def test_bad_input_is_one_line_nonzero_and_loses_nothing(scene, reference, tmp_path):
    before = _tree(reference)
    cases = [
        (["--scene", str(tmp_path / "missing.toml")], "no such file"),
        (["--scene", str(ROOT / "scenes/A_regular.toml"), "--resume"], "holds a different data set"),
        (["--scene", str(scene)], "already holds this data set"),
    ]
    for args, needle in cases:
        r = subprocess.run([sys.executable, "-m", "roadpred.cli", "generate", *args, "--frames", FRAMES, "--out",
                            str(reference)], cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert r.stderr.strip().count("\n") == 0
    assert _tree(reference) == before
    r = subprocess.run([sys.executable, "-m", "roadpred.cli", "generate", "--scene", str(scene), "--frames", "0",
                        "--out", str(tmp_path / "z")], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "--frames 0: must be at least 1" in r.stderr
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = subprocess.run([sys.executable, "-m", "roadpred.cli", "generate", "--scene", str(scene), "--frames", FRAMES,
                        "--out", str(blocker / "sub")], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "cannot write there" in r.stderr and "Traceback" not in r.stderr
