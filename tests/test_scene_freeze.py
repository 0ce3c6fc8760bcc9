"""The shipped sequences A-E are frozen (issue 5): their resolved configs -- the scene files with every
default filled in, map-database and GPS noise included -- are pinned by hash.

A change that trips this test changes every figure of the bench. It needs its reason in the commit
message and in the bench report (reports/quick/report.md, "Scene changes"), and the pinned hashes
below are updated in the same commit. Nobody tunes a scene until a later figure passes.
"""

from __future__ import annotations

import hashlib
import json

import pytest

from roadpred.scene import load_scene
from tests.conftest import SCENES

#: sha256 of json.dumps(load_scene(file).model_dump(mode="json"), sort_keys=True)
FROZEN = {
    "A_regular.toml": "55dc1ea2e8459ec1f2400ff23df8509d8a905215eec3e4bbe990eb7c5a37088c",
    "B_wet.toml": "0446eb29deee4eeef581bbff2d3dbb7b6970854a8afb357ee8659c79b989420f",
    "C_rain.toml": "14080976fce07afa500f6f2156196e3e61a7111e9222968818458eb3efec04f8",
    "D_snow.toml": "a657230a1bff464ad35f42ed41bce151ce52805befe0fd1a783e46c18169093e",
    "E_bad_markings.toml": "5fc24617e3b86378c198a06d7900db53aa494b863a26cbcfb7c660ccc2ec358d",
}


def resolved_sha256(name: str) -> str:
    cfg = load_scene(SCENES / name).model_dump(mode="json")
    return hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()


@pytest.mark.parametrize("name", sorted(FROZEN))
def test_shipped_scene_is_frozen(name: str) -> None:
    assert resolved_sha256(name) == FROZEN[name], (
        f"scenes/{name} (or a default it uses) changed: give the reason in the commit and in the bench "
        "report, then update FROZEN")


def test_map_and_gps_noise_are_the_frozen_commercial_grade_values() -> None:
    for name in FROZEN:
        s = load_scene(SCENES / name)
        assert (s.map.noise_m, s.map.offset_sigma_m) == (2.0, 3.0), name
        assert (s.gnss.drift_sigma_m, s.gnss.drift_tau_s, s.gnss.white_sigma_m) == (3.0, 60.0, 0.5), name
