"""The public API: ``roadpred.__all__`` names resolve lazily, ``py.typed`` ships, docs/api.md runs."""

from __future__ import annotations

import doctest
import re
import subprocess
import sys

import roadpred
from tests.conftest import ROOT


def test_every_public_name_resolves_and_is_documented():
    text = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    for name in roadpred.__all__:
        assert getattr(roadpred, name) is not None
        if name != "__version__":
            assert re.search(rf"\b{name}\(", text) or f"`{name}`" in text, f"{name} missing from docs/api.md"
    assert (ROOT / "roadpred" / "py.typed").is_file()


def test_import_is_lazy():
    code = ("import sys, roadpred\n"
            "heavy = [m for m in ('torch', 'pyrender', 'cv2', 'scipy', 'roadpred.pipeline') if m in sys.modules]\n"
            "assert not heavy, heavy\n"
            "roadpred.PipelineConfig\n"
            "assert 'roadpred.pipeline' in sys.modules\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_unknown_attribute_is_an_attribute_error():
    try:
        roadpred.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("expected AttributeError")


def test_docs_api_example_runs_as_a_doctest(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = doctest.testfile(str(ROOT / "docs" / "api.md"), module_relative=False, verbose=False)
    assert result.attempted >= 10 and result.failed == 0


def test_all_lists_exactly_the_lazy_names():
    assert set(roadpred.__all__) == set(roadpred._LAZY) | {"__version__"}
