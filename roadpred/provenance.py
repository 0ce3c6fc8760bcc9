"""What code made a result: a fingerprint that changes whenever the code does.

Every ``--resume`` (bench, generate, sweep) reuses earlier work only if it was made by the same code.
The package version (``0.1.0``) does not say that: it stays the same across every commit. So
:func:`code_fingerprint` hashes what actually decides the outputs:

* every source file of the installed ``roadpred`` package (``*.py``, by path relative to the package
  and by content), so any edit of any module - an estimator, the renderer, an encoder - changes it;
* the dependency lock ``requirements.lock`` next to the package when run from a checkout, and in any
  case the installed versions of the libraries whose numerics the outputs depend on (numpy, scipy,
  torch, OpenCV, pyrender, PyOpenGL, highway-env, pyclothoids, trimesh, scikit-learn).

Model files are not part of it: each run that uses a model hashes that file itself.

:func:`content_checksum` is the checksum a results file carries over its own content (everything but
the ``checksum`` key), so that an edited or forged file is recognised and recomputed.
"""

from __future__ import annotations

import functools
import hashlib
import json
from importlib import metadata
from pathlib import Path

#: distributions whose versions decide numerical outputs (a missing one is recorded as absent)
NUMERIC_DISTRIBUTIONS = ("numpy", "scipy", "torch", "opencv-python-headless", "pyrender-maintained", "PyOpenGL",
                         "highway-env", "pyclothoids", "trimesh", "scikit-learn", "gymnasium")
#: the key of a results file's own checksum (:func:`content_checksum`)
CHECKSUM_KEY = "checksum"


def _package_root() -> Path:
    return Path(__file__).resolve().parent


def source_files(root: Path | None = None) -> list[Path]:
    """The package's source files (sorted, relative to ``root``): what :func:`code_fingerprint` hashes."""
    root = _package_root() if root is None else root
    return sorted(p.relative_to(root) for p in root.rglob("*.py") if "__pycache__" not in p.parts)


def distribution_versions(names=NUMERIC_DISTRIBUTIONS) -> dict[str, str]:
    """``{name: installed version}`` of the distributions ``names`` ("absent" where not installed)."""
    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def fingerprint_of(root: Path) -> str:
    """sha256 (hex) of the package tree at ``root`` (its ``*.py`` files), ``root/../requirements.lock`` if
    present, and the numeric libraries' versions: what :func:`code_fingerprint` computes for this package."""
    root = Path(root)
    h = hashlib.sha256()
    for rel in source_files(root):
        data = (root / rel).read_bytes()
        h.update(rel.as_posix().encode() + b"\0" + hashlib.sha256(data).digest())
    lock = root.parent / "requirements.lock"
    h.update(b"lock\0" + (hashlib.sha256(lock.read_bytes()).digest() if lock.is_file() else b"none"))
    h.update(json.dumps(distribution_versions(), sort_keys=True).encode())
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """:func:`fingerprint_of` the installed ``roadpred`` package, computed once per process (the sources
    do not change under a running process)."""
    return fingerprint_of(_package_root())


def content_checksum(doc: dict) -> str:
    """sha256 of ``doc`` without its :data:`CHECKSUM_KEY`, as canonical JSON (sorted keys, no NaN)."""
    body = {k: v for k, v in doc.items() if k != CHECKSUM_KEY}
    return hashlib.sha256(json.dumps(body, sort_keys=True, allow_nan=False).encode()).hexdigest()


def with_checksum(doc: dict) -> dict:
    """``doc`` with its :func:`content_checksum` under :data:`CHECKSUM_KEY`."""
    return {k: v for k, v in doc.items() if k != CHECKSUM_KEY} | {CHECKSUM_KEY: content_checksum(doc)}


def checksum_ok(doc: object) -> bool:
    """True if ``doc`` is a dict whose :data:`CHECKSUM_KEY` matches its content."""
    if not isinstance(doc, dict) or not isinstance(doc.get(CHECKSUM_KEY), str):
        return False
    try:
        return doc[CHECKSUM_KEY] == content_checksum(doc)
    except (TypeError, ValueError):
        return False


__all__ = ["CHECKSUM_KEY", "NUMERIC_DISTRIBUTIONS", "checksum_ok", "code_fingerprint", "content_checksum",
           "fingerprint_of", "source_files", "with_checksum"]
