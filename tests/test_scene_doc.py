"""docs/scenes.md is generated from the validated configs and must be current."""

from __future__ import annotations

from roadpred.scene import SceneConfig
from roadpred.scene_doc import SECTIONS, scene_reference_markdown
from tests.conftest import ROOT


def test_scene_reference_is_current() -> None:
    assert (ROOT / "docs" / "scenes.md").read_text() == scene_reference_markdown(), (
        "docs/scenes.md is stale: .venv/bin/python -m roadpred.cli.scene_doc > docs/scenes.md")


def test_every_section_and_key_is_documented() -> None:
    text = scene_reference_markdown()
    assert {s for s, _ in SECTIONS} >= set(SceneConfig.model_fields)
    for section, cls in SECTIONS:
        for name in cls.model_fields:
            assert f"| `{name}` |" in text, (section, name)
    assert "| `noise_m` | float | m | >= 0, <= 10 | 0.5 |" in text  # type, unit, range, default
