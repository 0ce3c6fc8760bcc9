"""The generated config references (docs/scenes.md, docs/suites.md) are current and complete."""

from __future__ import annotations

import subprocess
import sys

import pytest

from roadpred.bench.suite import SUITE_SECTIONS, SuiteFile
from roadpred.bench.sweepfile import SWEEP_SECTIONS, SweepFile
from roadpred.cli.config_doc import main as config_doc_main
from roadpred.config_doc import REFERENCES, SCENES, SUITES, fields_of, reference_markdown
from roadpred.scene import SCENE_SECTIONS, SceneConfig
from tests.conftest import ROOT


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_reference_is_current(name) -> None:
    ref = REFERENCES[name]
    assert (ROOT / ref.path).read_text() == reference_markdown(ref), (
        f"{ref.path} is stale: .venv/bin/python -m roadpred.cli.config_doc {name} > {ref.path} "
        f"(or {ref.command} > {ref.path})")


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_every_section_and_key_is_documented(name) -> None:
    ref = REFERENCES[name]
    text = reference_markdown(ref)
    for _, cls in ref.sections:
        for key in fields_of(cls):
            assert f"| `{key}` |" in text, (ref.path, cls.__name__, key)


def test_scene_reference_types_units_ranges_defaults() -> None:
    text = reference_markdown(SCENES)
    assert {s for s, _ in SCENE_SECTIONS} >= set(SceneConfig.model_fields)
    assert "| `noise_m` | float | m | >= 0, <= 10 | 0.5 |" in text  # type, unit, range, default


def test_suite_reference_covers_every_table_of_both_files() -> None:
    text = reference_markdown(SUITES)
    sections = dict(SUITE_SECTIONS + SWEEP_SECTIONS)
    assert set(SuiteFile.model_fields) <= set(sections) and set(SweepFile.model_fields) - {"set"} <= set(sections)
    assert "| `detect_every` | int |  | >= 1 | 1 |" in text
    assert "| `frames` | int or str |  | >= 1, or `all` | `all` |" in text
    assert "| `distance_bins_m` | list of [float, float] | m | >= 0, <= 100 | `[[0, 30], [30, 60], [60, 100]]` |" in text
    assert "| `cnn_inference` | str |  | `dense` \\| `dense-nearest` \\| `strided` | `dense` |" in text
    assert "| `seeds` | list of int, optional |  | >= 0 | none |" in text
    assert "| `steps` | int, optional |  | >= 2 | none |" in text


def test_the_commands_write_the_references(capsys) -> None:
    assert config_doc_main(["suites"]) == 0
    assert capsys.readouterr().out == reference_markdown(SUITES)
    for ref in REFERENCES.values():
        module = ref.command.split()[-1]
        done = subprocess.run([sys.executable, "-m", module], capture_output=True, text=True, cwd=ROOT, check=False)
        assert done.returncode == 0 and done.stdout == reference_markdown(ref), (module, done.stderr)
