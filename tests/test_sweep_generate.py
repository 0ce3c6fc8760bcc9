"""roadpred generate on the shared backends (roadpred.parallel): byte-identical output whatever the backend."""

from __future__ import annotations

from pathlib import Path

import pytest

from roadpred.dataset.generate import generate
from roadpred.errors import RoadpredError

SCENE = """[scene]
name = "short"
seed = 78
[road]
length_m = 300.0
[camera]
width_px = 96
height_px = 72
"""


def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("scene") / "short.toml"
    p.write_text(SCENE)
    return p


def test_generate_is_byte_identical_on_every_backend(scene, tmp_path):
    pytest.importorskip("ray")
    trees = {}
    # processes: tests/dataset/test_generate.py (--workers 2)
    for parallel, workers in (("sequential", 1), ("ray", 2)):
        out = tmp_path / parallel
        generate(scene, 6, out, workers=workers, parallel=parallel, progress=False)
        trees[parallel] = _tree(out)
    assert trees["ray"] == trees["sequential"]


def test_generate_bad_backend_or_address_is_one_line(scene, tmp_path):
    with pytest.raises(RoadpredError, match="allowed: sequential, processes, ray"):
        generate(scene, 2, tmp_path / "a", parallel="threads")
    with pytest.raises(RoadpredError, match="only --backend ray"):
        generate(scene, 2, tmp_path / "b", parallel="processes", address="127.0.0.1:1")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
