"""The code fingerprint behind every --resume, and the checksum results files carry."""

from __future__ import annotations

import shutil
from pathlib import Path

from roadpred import provenance

PACKAGE = Path(provenance.__file__).resolve().parent


def test_fingerprint_changes_with_any_source_edit(tmp_path) -> None:
    """The package version never changes between commits; the fingerprint must change with the code."""
    copy = tmp_path / "roadpred"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = provenance.fingerprint_of(copy)
    assert provenance.fingerprint_of(copy) == before  # deterministic
    target = copy / "bench" / "metrics.py"
    target.write_text(target.read_text() + "\n# a change that adds 1.0 m to every error\n")
    assert provenance.fingerprint_of(copy) != before
    target.write_text(target.read_text().replace("\n# a change that adds 1.0 m to every error\n", ""))
    assert provenance.fingerprint_of(copy) == before
    (copy / "dataset" / "new_encoder.py").write_text("X = 1\n")
    assert provenance.fingerprint_of(copy) != before


def test_fingerprint_covers_the_lock(tmp_path) -> None:
    copy = tmp_path / "roadpred"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    without = provenance.fingerprint_of(copy)
    (tmp_path / "requirements.lock").write_text("numpy==2.0.0\n")
    with_lock = provenance.fingerprint_of(copy)
    (tmp_path / "requirements.lock").write_text("numpy==2.0.1\n")
    assert len({without, with_lock, provenance.fingerprint_of(copy)}) == 3


def test_installed_package_fingerprint_is_its_tree() -> None:
    assert provenance.code_fingerprint() == provenance.fingerprint_of(PACKAGE)


def test_checksum_detects_any_edit() -> None:
    doc = provenance.with_checksum({"a": 1, "figures": {"0-30": 0.324}})
    assert provenance.checksum_ok(doc)
    forged = dict(doc, figures={"0-30": 0.224})
    assert not provenance.checksum_ok(forged)
    assert not provenance.checksum_ok({k: v for k, v in doc.items() if k != "checksum"})
    assert not provenance.checksum_ok([doc])
    assert not provenance.checksum_ok(dict(doc, checksum=5))
    assert provenance.with_checksum(doc) == doc  # re-stamping is idempotent
