"""roadpred generate: a data set cannot mix code versions, hide paths outside it, or be lost with its manifest.

Runs in-process (one code fingerprint per process, so edits of the checkout during the test do not matter)."""

from __future__ import annotations

import json
import resource
import shutil
from pathlib import Path

import pytest

from roadpred.dataset import generate as gen
from roadpred.errors import RoadpredError

SCENE = """[scene]
name = "short"
seed = 77
[road]
length_m = 300.0
[camera]
width_px = 160
height_px = 120
"""
FRAMES = 3


def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def _stamps(d: Path) -> dict[str, tuple[int, int]]:
    """inode and mtime of every rendered file: a re-rendered frame gets a new file (written and renamed)."""
    return {str(p.relative_to(d)): (p.stat().st_ino, p.stat().st_mtime_ns)
            for sub in ("images", "labels", "depth") for p in sorted((d / sub).iterdir())}


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("scene") / "short.toml"
    p.write_text(SCENE)
    return p


@pytest.fixture(scope="module")
def reference(scene, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ds"
    gen.generate(scene, FRAMES, out, progress=False)
    return out


def test_manifest_records_the_code_fingerprint(reference):
    from roadpred.provenance import code_fingerprint

    manifest = json.loads((reference / "manifest.json").read_text())
    assert manifest["code_fingerprint"] == code_fingerprint()
    line = json.loads((reference / "frames.jsonl").read_text().splitlines()[1])
    assert line["code_fingerprint"] == code_fingerprint()
    assert line["sha256"]["labels/000001_label.png"] == manifest["files"]["labels/000001_label.png"]


def test_resume_by_other_code_is_refused_not_mixed(scene, reference, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    (out / "images/000001_nir.png").unlink()  # work left to do, which the other code must not do here
    before = _tree(out)
    monkeypatch.setattr(gen, "code_fingerprint", lambda: "e" * 64)
    for damage in (None, "manifest"):
        if damage:
            (out / "manifest.json").unlink()
            before = _tree(out)
        with pytest.raises(RoadpredError) as info:
            gen.generate(scene, FRAMES, out, progress=False, resume=True)
        msg = str(info.value)
        assert "made by other roadpred code" in msg and "generate into a new folder" in msg and "\n" not in msg
        assert _tree(out) == before


@pytest.mark.parametrize("damage", ["deleted", "truncated", "garbage"])
def test_resume_rebuilds_a_lost_manifest_without_rendering(scene, reference, tmp_path, damage):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    stamps = _stamps(out)
    manifest = out / "manifest.json"
    {"deleted": lambda: manifest.unlink(), "truncated": lambda: manifest.write_bytes(manifest.read_bytes()[:200]),
     "garbage": lambda: manifest.write_text("[1, 2]")}[damage]()
    gen.generate(scene, FRAMES, out, progress=False, resume=True)
    assert _tree(out) == _tree(reference)
    assert _stamps(out) == stamps  # no frame rendered again


def test_rebuild_regenerates_only_what_it_cannot_verify(scene, reference, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    stamps = _stamps(out)
    (out / "manifest.json").unlink()
    lines = (out / "frames.jsonl").read_bytes().splitlines(keepends=True)
    (out / "frames.jsonl").write_bytes(b"".join(lines[:2]) + lines[2][:100])  # frame 2's record torn
    label = out / "labels/000000_label.png"
    label.write_bytes(label.read_bytes()[:-10])  # frame 0's label truncated
    gen.generate(scene, FRAMES, out, progress=False, resume=True)
    assert _tree(out) == _tree(reference)
    changed = {k for k, v in _stamps(out).items() if stamps[k] != v}
    assert changed == {f"{sub}/{f:06d}_{kind}.png" for f in (0, 2)
                       for sub, kind in (("images", "nir"), ("labels", "label"), ("depth", "depth"))}


def test_lost_manifest_of_another_data_set_is_not_overwritten(scene, reference, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    (out / "manifest.json").unlink()
    before = _tree(out)
    with pytest.raises(RoadpredError, match="holds a different data set"):
        gen.generate(scene, FRAMES, out, seed=5, progress=False, resume=True)
    with pytest.raises(RoadpredError, match="add --resume to rebuild"):
        gen.generate(scene, FRAMES, out, progress=False)
    assert _tree(out) == before


def test_verify_refuses_manifest_paths_outside_the_folder(reference, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    (tmp_path / "secret.txt").write_text("x")
    for bad in ("../secret.txt", str(tmp_path / "secret.txt")):
        manifest = json.loads((reference / "manifest.json").read_text())
        manifest["files"][bad] = "0" * 64
        (out / "manifest.json").write_text(json.dumps(manifest))
        with pytest.raises(RoadpredError) as info:
            gen.verify(out)
        assert "leaves the data set folder" in str(info.value) and "manifest.json" in str(info.value)


def test_file_size_limit_leaves_nothing_torn(scene, reference, tmp_path):
    """A write that hits ``ulimit -f`` (EFBIG) raises OSError and leaves old or complete files only."""
    out = tmp_path / "ds"
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    limit = 40_000  # the PNGs fit; frames.jsonl (radar scans) does not
    assert max(len(v) for k, v in _tree(reference).items() if k.endswith(".png")) < limit
    assert len((reference / "frames.jsonl").read_bytes()) > limit
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    try:
        with pytest.raises(OSError):
            gen.generate(scene, FRAMES, out, progress=False)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert not list(out.rglob("*.tmp")) and not (out / "frames.jsonl").exists() and not (out / "manifest.json").exists()
    stamps = _stamps(out)
    gen.generate(scene, FRAMES, out, progress=False, resume=True)
    assert _tree(out) == _tree(reference) and _stamps(out) == stamps
