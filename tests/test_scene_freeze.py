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
    "A_regular.toml": "5f6d26154a93668981836b1a90cc744c1b6c43030222a59a8724511facbf71eb",
    "B_wet.toml": "4281be6d18fad93e88abdad1df320430d65e2efbc01f9e501f017e213b252b36",
    "C_rain.toml": "079ea04855596ef37754e050a1161821072acf2403704ae431c78470106c7cea",
    "D_snow.toml": "916596032c3d0f6d7b4c6fd14b95b04b08f74df9aa641a66e34b75c60c01cb98",
    "E_bad_markings.toml": "e3b061db76177821b80c2d6fbb79a9abbaf10b8c3810ab744c488be5bac2b507",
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
    # issue 18: the map's error is a smooth process along the road (4 m per axis, correlated over 200 m)
    # plus 0.5 m per stored point (docs/realism.md), no longer 2 m independent per point + a 3 m offset
    for name in FROZEN:
        s = load_scene(SCENES / name)
        assert (s.map.noise_m, s.map.offset_sigma_m, s.map.offset_correlation_m) == (0.5, 4.0, 200.0), name
        assert s.driver.enabled and s.body.enabled and s.calibration.enabled and s.timing.enabled, name
        assert s.junctions.enabled, name
        assert (s.gnss.drift_sigma_m, s.gnss.drift_tau_s, s.gnss.white_sigma_m) == (3.0, 60.0, 0.5), name
