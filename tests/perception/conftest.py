"""Tiny generated data sets for the perception tests (made once per session with the roadpred CLI)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from roadpred.cli import main as roadpred_main
from tests.conftest import SMALL_CAMERA_SCENE

SEEDS = (11, 12, 13)
FRAMES = 4


@pytest.fixture(scope="module")
def one_torch_thread():
    """Run a test with one torch thread: on a busy shared CPU, 2 spinning threads are many times slower."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory) -> list[Path]:
    """Three 160x120 data sets of ``FRAMES`` frames, one drive each (seeds ``SEEDS``)."""
    base = tmp_path_factory.mktemp("tiny_data")
    scene = base / "tiny.toml"
    scene.write_text(SMALL_CAMERA_SCENE, encoding="utf-8")
    roots = []
    for seed in SEEDS:
        out = base / f"seed{seed}"
        rc = roadpred_main(["generate", "--scene", str(scene), "--frames", str(FRAMES), "--seed", str(seed),
                            "--out", str(out)])
        assert rc == 0, f"roadpred generate failed for seed {seed}"
        roots.append(out)
    return roots


def copy_with_seed(root: Path, dest: Path, seed: int) -> Path:
    """A copy of a data set whose frames claim another drive seed (e.g. an evaluation seed)."""
    shutil.copytree(root, dest)
    lines = (dest / "frames.jsonl").read_text(encoding="utf-8").splitlines()
    records = [json.loads(line) | {"seed": seed} for line in lines if line.strip()]
    (dest / "frames.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    return dest
