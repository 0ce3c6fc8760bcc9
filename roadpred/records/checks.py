"""What every reader of a data set checks: paths stay inside it, images fit it, checksums match.

A data set is an input: its ``frames.jsonl`` and ``manifest.json`` name files by paths relative to the
folder. :func:`path_inside` refuses a path that would leave the folder (absolute, ``../``, or a link
pointing out), :func:`decode_image` refuses an image of another size or bit depth than the data set's
camera and a label image holding a value that is no class id, and :class:`Checksums` hashes each file
once, when it is first read, against the manifest's ``files`` table. Every refusal is one line naming
the file, what was wrong and what is allowed.

This module imports nothing from ``roadpred.world`` or ``roadpred.scene`` (readers of recordings and
the CNN use it).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np

from roadpred.errors import RoadpredError

#: label values a data set may hold: the DESIGN class ids 0..5 and 255 (ignore)
N_LABEL_CLASSES = 6
IGNORE_VALUE = 255
_LABEL_OK = np.zeros(256, bool)
_LABEL_OK[:N_LABEL_CLASSES] = True
_LABEL_OK[IGNORE_VALUE] = True


class DatasetFileError(RoadpredError, ValueError):
    """A file of a data set that is outside it, damaged, or not what the layout says."""


def path_inside(root: Path | str, rel: object, *, where: str) -> Path:
    """``root / rel`` resolved, if it is a relative path that stays inside ``root``; else a one-line error.

    ``where`` names the file and record that gave the path (``"DIR/frames.jsonl: frame 3 'nir'"``).
    """
    root = Path(root)
    if not isinstance(rel, str) or not rel:
        raise DatasetFileError(f"{where}: path {rel!r} is not a file name; expected a path relative to {root}")
    base = root.resolve()
    target = (base / rel).resolve()
    if Path(rel).is_absolute() or not target.is_relative_to(base) or target == base:
        raise DatasetFileError(f"{where}: path {rel!r} leaves the data set folder {root}; only paths inside it "
                               "are read")
    return target


def frame_record(line: str, where: str, *, required: tuple[str, ...] = ("frame",),
                 optional: tuple[str, ...] = ()) -> dict:
    """One ``frames.jsonl`` line as a JSON object whose ``required`` keys (and ``optional`` ones where
    present) are integers, else a one-line :class:`DatasetFileError`; ``where`` names file and line."""
    try:
        rec = json.loads(line)
    except json.JSONDecodeError as exc:
        raise DatasetFileError(f"{where}: not valid JSON ({exc.msg})") from None
    if not isinstance(rec, dict):
        raise DatasetFileError(f"{where}: a record must be a JSON object, got {type(rec).__name__}")
    for key in required + optional:
        value = rec.get(key)
        if key in optional and value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int):
            raise DatasetFileError(f"{where}: '{key}' must be an integer, got {value!r}")
    return rec


def image_size(calib: object, source: str) -> tuple[int, int]:
    """``(width_px, height_px)`` of a ``calib.json`` document, or a one-line error naming ``source``."""
    size = calib.get("image_size") if isinstance(calib, dict) else None
    try:
        width, height = size["width_px"], size["height_px"]
    except (TypeError, KeyError):
        raise DatasetFileError(f"{source}: no image_size {{width_px, height_px}} (got {size!r})") from None
    for v in (width, height):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise DatasetFileError(f"{source}: image_size {size!r}: width_px and height_px must be integers >= 1")
    return width, height


def decode_image(data: bytes, path: Path, *, kind: str, size: tuple[int, int] | None) -> np.ndarray:
    """Decode a data-set PNG and check it.

    ``kind``: ``"nir"`` or ``"label"`` (8-bit, one channel; labels hold class ids 0..5 or 255) or
    ``"depth"`` (16-bit, one channel). ``size``: the expected ``(width_px, height_px)`` (None: any).
    """
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if image is None:
        raise DatasetFileError(f"{path}: missing or unreadable image")
    dtype = np.uint16 if kind == "depth" else np.uint8
    if image.dtype != dtype or image.ndim != 2:
        bits = 16 if kind == "depth" else 8
        raise DatasetFileError(f"{path}: expected an {bits}-bit single-channel PNG, got {image.dtype} {image.shape}")
    if size is not None and image.shape[::-1] != tuple(size):
        raise DatasetFileError(f"{path}: image is {image.shape[1]}x{image.shape[0]}, the data set's camera "
                               f"(calib.json image_size) is {size[0]}x{size[1]}")
    if kind == "label":
        bad = ~_LABEL_OK[image]
        if bad.any():
            value = int(image[bad][0])
            raise DatasetFileError(f"{path}: label value {value} is no class id; allowed: 0..{N_LABEL_CLASSES - 1} "
                                   f"and {IGNORE_VALUE} (ignore)")
    return image


class Checksums:
    """The manifest's ``files`` table of one data set, checked once per file when it is first read.

    ``files=None`` (``--no-verify``) checks nothing. ``manifest_path`` names the table in errors.
    """

    def __init__(self, root: Path, files: object, manifest_path: Path, *, verify: bool = True) -> None:
        self.root, self.manifest_path, self.verify = Path(root), Path(manifest_path), verify
        self.files: dict[str, str] = {}
        self._ok: set[str] = set()
        if not verify:
            return
        if not isinstance(files, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in files.items()):
            raise DatasetFileError(f"{manifest_path}: no 'files' table {{path: sha256}}; cannot verify the data set "
                                   "(pass --no-verify to read it unchecked)")
        self.files = files

    def read(self, rel: str, *, where: str) -> bytes:
        """The bytes of ``rel`` (inside the folder; checked against the manifest on first read)."""
        path = path_inside(self.root, rel, where=where)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise DatasetFileError(f"{self.root / rel}: missing ({where})") from None
        except OSError as exc:
            raise DatasetFileError(f"{self.root / rel}: unreadable ({exc.strerror or exc})") from None
        self.check(rel, data)
        return data

    def check(self, rel: str, data: bytes) -> None:
        """Refuse ``data`` of ``rel`` if it does not match its manifest checksum (no-op once passed)."""
        if not self.verify or rel in self._ok:
            return
        expected = self.files.get(rel)
        if expected is None:
            raise DatasetFileError(f"{self.root / rel}: has no checksum in {self.manifest_path}; only files the "
                                   "manifest lists are read (pass --no-verify to read it unchecked)")
        if hashlib.sha256(data).hexdigest() != expected:
            raise DatasetFileError(f"{self.root / rel}: content does not match its sha256 in {self.manifest_path} "
                                   "(damaged or changed file; regenerate it with `roadpred generate --resume`)")
        self._ok.add(rel)
