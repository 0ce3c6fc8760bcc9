"""Shared fixtures: paths and small scenes."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import settings

from roadpred.scene import scene_from_dict

# Property tests draw their examples deterministically: the same code gives the same test run (CI).
settings.register_profile("roadpred", derandomize=True, deadline=None)
settings.load_profile("roadpred")

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "roadpred" / "data" / "scenes"  # the shipped scenes (ROOT / "scenes" links there)
#: a 400 m road seen by a 160x120 camera: the smallest scene a generated data set is made from
SMALL_CAMERA_SCENE = """[scene]
name = "tiny"
seed = 7
[road]
length_m = 400.0
[camera]
width_px = 160
height_px = 120
"""


@pytest.fixture(scope="session")
def scenes_dir() -> Path:
    return SCENES


def make_scene(**sections) -> object:
    """A validated scene from keyword sections, e.g. make_scene(road={"length_m": 400})."""
    data = {"scene": {"name": sections.pop("name", "test"), "seed": sections.pop("seed", 7)}}
    data.update(sections)
    return scene_from_dict(data, source="<test>")


@pytest.fixture(autouse=True, scope="session")
def _private_cache_home(tmp_path_factory):
    """Point $XDG_CACHE_HOME (the recording cache's default home, roadpred.bench.cache) at a folder of this
    test session, so that no test reads or fills the user's ~/.cache/roadpred (subprocesses inherit it)."""
    import os

    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("xdg-cache"))
    yield
    if old is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = old
