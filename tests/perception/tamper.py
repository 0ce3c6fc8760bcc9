"""Helpers for tampering with copies of generated data sets (tests of what the readers refuse)."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import cv2
import numpy as np


def resign(root: Path, *rels: str) -> Path:
    """Update the manifest checksums of ``rels`` so that only the check under test can catch the change."""
    manifest = json.loads((root / "manifest.json").read_text(encoding="utf-8"))
    for rel in rels:
        manifest["files"][rel] = hashlib.sha256((root / rel).read_bytes()).hexdigest()
    (root / "manifest.json").write_text(json.dumps(manifest), encoding="utf-8")
    return root


def copy(src: Path, dest: Path) -> Path:
    shutil.copytree(src, dest)
    return dest


def records(root: Path) -> list[dict]:
    return [json.loads(line) for line in (root / "frames.jsonl").read_text(encoding="utf-8").splitlines() if line]


def write_records(root: Path, recs: list, *, sign: bool = True) -> Path:
    (root / "frames.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs), encoding="utf-8")
    return resign(root, "frames.jsonl") if sign else root


def write_png(root: Path, rel: str, image: np.ndarray, *, sign: bool = True) -> Path:
    ok, buf = cv2.imencode(".png", image)
    assert ok
    (root / rel).write_bytes(buf.tobytes())
    return resign(root, rel) if sign else root
