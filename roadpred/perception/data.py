"""Read ``roadpred generate`` data sets for training and evaluation, and class-balanced sampling.

:class:`RoadpredDataset` is a public PyTorch ``Dataset`` over one or more data-set folders in the
layout of docs/dataset.md (``manifest.json``, ``calib.json``, ``frames.jsonl``, ``images/``, ``labels/``).
Each item is one camera frame::

    from torch.utils.data import DataLoader
    from roadpred.perception.data import RoadpredDataset

    train = RoadpredDataset(["data/mix_a", "data/mix_b"], split="train", resolution=(320, 240))
    item = train[0]
    item["image"]        # (1, 240, 320) float32 in [0, 1]  (NIR, uint8 / 255)
    item["label"]        # (240, 320) int64 class ids 0..5, 255 = ignore
    item["calib"]        # camera intrinsics/extrinsics, intrinsics scaled to the resolution
    item["road_course"]  # truth road course: x_m, left_border, ... as (101,) float64 (NaN = invalid)
    loader = DataLoader(train, batch_size=4, shuffle=True,
                        generator=torch.Generator().manual_seed(0), collate_fn=collate_frames)

**Splits** are by drive, never by frame: all frames of one ``(scene, seed)`` pair (a simulated
sequence; the same pair in two folders is the same drive) go to the same split. The pairs are ordered
by the SHA-256 of ``"scene|seed"``; the first ``round(f_eval * n)`` go to ``"eval"``, the next
``round(f_val * n)`` to ``"val"``, the rest to ``"train"`` (with three or more pairs each split gets
at least one). ``"all"`` takes every frame. Folders holding any frame of the evaluation
sequences A-E (seeds :data:`EVALUATION_SEEDS`) are refused for ``"train"`` and ``"val"``.

**Resizing** (``resolution=(width_px, height_px)``): images by area averaging (``cv2.INTER_AREA``),
labels by nearest neighbour; intrinsics are scaled with pixel centres kept aligned.

**Class balance** (the paper: "sampled patch-wise and class-balanced for an equal but random
distribution of examples per class"): :class:`ClassBalancedSampler` draws pixels by first drawing a
class uniformly among the classes present, then a pixel uniformly among that class's pixels, so every
class has the same expected number of examples. For dense training on crops,
:func:`sample_balanced_pixels` + :func:`pixel_weights` turn such a draw inside a batch of crops into
a per-pixel count map, and :func:`weighted_cross_entropy` with that map equals the mean patch-wise
loss over the drawn pixels exactly.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from roadpred.errors import RoadpredError
from roadpred.perception.metrics import IGNORE_LABEL, N_CLASSES
from roadpred.records.checks import (
    Checksums,
    DatasetFileError,
    decode_image,
    frame_record,
    image_size,
    path_inside,
)

EVALUATION_SEEDS: frozenset[int] = frozenset(range(1001, 1006))
"""Seeds of the evaluation sequences A-E (``scenes/A_regular.toml`` .. ``E_bad_markings.toml``)."""
SPLITS = ("train", "val", "eval", "all")
DEFAULT_FRACTIONS = (0.1, 0.1)
"""Default ``(f_val, f_eval)``: shares of drives for validation and evaluation."""


class DataError(RoadpredError, ValueError):
    """A data set that cannot be used as asked (missing files, no labels, evaluation seeds...)."""


@dataclass(frozen=True)
class FrameRef:
    """One frame of a data set folder: where its files are and which drive it belongs to."""

    root: Path
    frame: int
    sequence: int
    scene: str
    seed: int
    nir: str
    label: str | None
    road_course: dict | None

    @property
    def drive(self) -> tuple[str, int]:
        """The split unit ``(scene, seed)``."""
        return (self.scene, self.seed)


def read_frames(root: Path | str, *, verify: bool = False) -> tuple[list[FrameRef], dict, dict]:
    """Parse a data-set folder (every path it names must stay inside it).

    ``verify``: also check ``calib.json`` and ``frames.jsonl`` against the manifest's checksums.

    Returns
    -------
    frames : list of FrameRef
    calib : dict
        ``calib.json``.
    manifest : dict
        ``manifest.json`` without its ``files`` table (``fingerprint``, ``sequences``, ...).
    """
    frames, calib, manifest, _ = _read_dataset(Path(root), verify=verify)
    return frames, calib, manifest


def _read_dataset(root: Path, *, verify: bool) -> tuple[list[FrameRef], dict, dict, Checksums]:
    for name in ("manifest.json", "calib.json", "frames.jsonl"):
        if not (root / name).is_file():
            raise DataError(f"{root}: no {name}; expected a data set written by `roadpred generate`")
    manifest = _parse_json(_read_bytes(root / "manifest.json"), root / "manifest.json")
    if not isinstance(manifest, dict):
        raise DataError(f"{root / 'manifest.json'}: must hold a JSON object (a roadpred generate manifest)")
    checksums = Checksums(root, manifest.pop("files", None), root / "manifest.json", verify=verify)
    calib_bytes, lines_bytes = _read_bytes(root / "calib.json"), _read_bytes(root / "frames.jsonl")
    checksums.check("calib.json", calib_bytes)
    checksums.check("frames.jsonl", lines_bytes)
    calib = _parse_json(calib_bytes, root / "calib.json")
    image_size(calib, str(root / "calib.json"))
    try:
        lines = lines_bytes.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise DataError(f"{root / 'frames.jsonl'}: not UTF-8 text ({exc.reason})") from None
    frames = [_frame_ref(root, line, n) for n, line in enumerate(lines, 1) if line.strip()]
    return frames, calib, manifest, checksums


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: unreadable ({exc.strerror or exc})") from None


def _parse_json(data: bytes, path: Path):
    try:
        return json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{path}: not valid JSON ({exc})") from None


def _frame_ref(root: Path, line: str, n: int) -> FrameRef:
    """One ``frames.jsonl`` line (number ``n``) as a :class:`FrameRef`, or a one-line error."""
    try:
        rec = frame_record(line, f"{root / 'frames.jsonl'}: line {n}", optional=("sequence", "seed"))
    except DatasetFileError as exc:
        raise DataError(str(exc)) from None
    where = f"{root / 'frames.jsonl'}: frame {rec['frame']}"
    files = rec.get("files", {})
    if not isinstance(files, dict) or "nir" not in files:
        raise DataError(f"{where} names no NIR image ('files': {{'nir': ...}})")
    for key in ("nir", "label"):
        if key in files:
            path_inside(root, files[key], where=f"{where} '{key}'")
    truth = rec.get("truth") or {}
    road_course = truth.get("road_course") if isinstance(truth, dict) else None
    return FrameRef(root=root, frame=rec["frame"], sequence=int(rec.get("sequence", 0)), scene=str(rec.get("scene", "")),
                    seed=int(rec.get("seed", -1)), nir=files["nir"], label=files.get("label"),
                    road_course=road_course if isinstance(road_course, dict) else None)


def assign_splits(
    drives: Sequence[tuple[str, int]], fractions: tuple[float, float] = DEFAULT_FRACTIONS
) -> dict[tuple[str, int], str]:
    """Deterministic split of drives ``(scene, seed)`` into ``"train"``, ``"val"``, ``"eval"``.

    Parameters
    ----------
    drives : sequence of (str, int)
        Duplicates are allowed and count once.
    fractions : (f_val, f_eval)
        Shares of drives for validation and evaluation, each in [0, 1), sum < 1.
    """
    f_val, f_eval = fractions
    if not (0 <= f_val < 1 and 0 <= f_eval < 1 and f_val + f_eval < 1):
        raise ValueError(f"fractions (f_val, f_eval) must be in [0, 1) with sum < 1, got {fractions}")
    unique = sorted(set(drives), key=lambda d: hashlib.sha256(f"{d[0]}|{d[1]}".encode()).hexdigest())
    n = len(unique)
    n_eval, n_val = round(f_eval * n), round(f_val * n)
    if n >= 3:
        n_eval, n_val = max(n_eval, 1 if f_eval > 0 else 0), max(n_val, 1 if f_val > 0 else 0)
    split = {d: "eval" for d in unique[:n_eval]}
    split.update({d: "val" for d in unique[n_eval : n_eval + n_val]})
    split.update({d: "train" for d in unique[n_eval + n_val :]})
    return split


def check_not_evaluation(seeds: Sequence[int], *, purpose: str) -> None:
    """Raise :class:`DataError` if any seed is one of the evaluation sequences A-E."""
    bad = sorted(set(int(s) for s in seeds) & EVALUATION_SEEDS)
    if bad:
        raise DataError(
            f"data with the seeds {bad} of the evaluation sequences A-E (seeds 1001-1005) cannot be used for "
            f"{purpose}; generate training data from scenes/train_mix.toml (seeds 100000-199999)"
        )


def resize_calibration(calib: dict, width_px: int, height_px: int) -> dict:
    """``calib.json`` content with intrinsics scaled to another image size (pixel centres aligned)."""
    size = calib.get("image_size", {})
    w0, h0 = size.get("width_px"), size.get("height_px")
    if not w0 or not h0 or (w0, h0) == (width_px, height_px):
        return calib
    sx, sy = width_px / w0, height_px / h0
    out = json.loads(json.dumps(calib))
    k = out["intrinsics"]
    k["fx"], k["fy"] = k["fx"] * sx, k["fy"] * sy
    k["cx"], k["cy"] = (k["cx"] + 0.5) * sx - 0.5, (k["cy"] + 0.5) * sy - 0.5
    k["K"] = [[k["fx"], 0.0, k["cx"]], [0.0, k["fy"], k["cy"]], [0.0, 0.0, 1.0]]
    out["image_size"] = {"width_px": width_px, "height_px": height_px}
    return out


class RoadpredDataset(Dataset):
    """Frames of one or more ``roadpred generate`` folders, one split of them (see module docstring).

    Parameters
    ----------
    roots : path or sequence of paths
        Data-set folders; all must have one image size unless ``resolution`` is given.
    split : {"train", "val", "eval", "all"}
    resolution : (width_px, height_px), optional
        Resize every frame to this size; default the native size.
    fractions : (f_val, f_eval)
        Shares of drives for validation and evaluation (:func:`assign_splits`).
    require_labels : bool
        Refuse frames without a label image (default; training and evaluation need them).
    verify : bool
        Check every file against the manifest's sha256 when it is first read (default); False reads
        the files unchecked (``--no-verify``). Paths, image sizes and label values are always checked.

    Attributes
    ----------
    frames : list of FrameRef
        The frames of this split, in folder order then frame order.
    resolution : (int, int)
        ``(width_px, height_px)`` of the returned images.
    """

    def __init__(
        self,
        roots: Path | str | Sequence[Path | str],
        split: str = "all",
        resolution: tuple[int, int] | None = None,
        *,
        fractions: tuple[float, float] = DEFAULT_FRACTIONS,
        require_labels: bool = True,
        verify: bool = True,
    ) -> None:
        if split not in SPLITS:
            raise DataError(f"split {split!r}: expected one of {', '.join(SPLITS)}")
        roots = [roots] if isinstance(roots, str | Path) else list(roots)
        if not roots:
            raise DataError("no data set folder given")
        all_frames: list[FrameRef] = []
        self.calibrations: dict[Path, dict] = {}
        self.manifests: dict[Path, dict] = {}
        self.verify = verify
        self._checksums: dict[Path, Checksums] = {}
        sizes = set()
        for root in roots:
            try:
                frames, calib, manifest, checksums = _read_dataset(Path(root), verify=verify)
            except DatasetFileError as exc:
                raise DataError(str(exc)) from None
            self.calibrations[Path(root)] = calib
            self.manifests[Path(root)] = manifest
            self._checksums[Path(root)] = checksums
            sizes.add(image_size(calib, str(Path(root) / "calib.json")))
            all_frames.extend(frames)
        if resolution is None:
            if len(sizes) != 1:
                raise DataError(f"data sets have different image sizes {sorted(sizes)}; pass a resolution")
            resolution = sizes.pop()
        width, height = (int(v) for v in resolution)
        if width < 1 or height < 1:
            raise DataError(f"resolution must be positive (width_px, height_px), got {resolution}")
        self.resolution = (width, height)
        self.split = split
        if split == "all":
            self.frames = all_frames
        else:
            if split in ("train", "val"):  # the whole input, not just this split: A-E never train
                check_not_evaluation([f.seed for f in all_frames], purpose=f"the {split} split")
            assignment = assign_splits([f.drive for f in all_frames], fractions)
            self.frames = [f for f in all_frames if assignment[f.drive] == split]
        if require_labels:
            for f in self.frames:
                if f.label is None or not (f.root / f.label).is_file():
                    raise DataError(
                        f"{f.root}: frame {f.frame} has no label image ({f.label}); this data set has no "
                        "labels and cannot be used for training or evaluation"
                    )

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def seeds(self) -> list[int]:
        """Distinct drive seeds of this split, sorted."""
        return sorted({f.seed for f in self.frames})

    @property
    def drives(self) -> list[tuple[str, int]]:
        """Distinct ``(scene, seed)`` of this split, sorted."""
        return sorted({f.drive for f in self.frames})

    def load_image(self, index: int) -> np.ndarray:
        """``(H, W) uint8`` NIR image of item ``index`` at :attr:`resolution`."""
        f = self.frames[index]
        image = self._read(f, f.nir, "nir")
        if image.shape[::-1] != self.resolution:
            image = cv2.resize(image, self.resolution, interpolation=cv2.INTER_AREA)
        return image

    def load_label(self, index: int) -> np.ndarray:
        """``(H, W) uint8`` class ids (255 = ignore) of item ``index`` at :attr:`resolution`."""
        f = self.frames[index]
        if f.label is None:
            raise DataError(f"{f.root}: frame {f.frame} has no label image")
        label = self._read(f, f.label, "label")
        if label.shape[::-1] != self.resolution:
            label = cv2.resize(label, self.resolution, interpolation=cv2.INTER_NEAREST)
        return label

    def verify_files(self) -> int:
        """Check every NIR and label file of this split against the manifest now (each is hashed once;
        later reads skip it); returns the number of files checked (0 with ``verify=False``)."""
        if not self.verify:
            return 0
        n = 0
        for f in self.frames:
            for kind, rel in (("nir", f.nir), ("label", f.label)):
                if rel is not None:
                    try:
                        self._checksums[f.root].read(rel, where=f"{f.root / 'frames.jsonl'}: frame {f.frame} '{kind}'")
                    except DatasetFileError as exc:
                        raise DataError(str(exc)) from None
                    n += 1
        return n

    def _read(self, f: FrameRef, rel: str, kind: str) -> np.ndarray:
        """Decode one file of a frame: inside the folder, checksum (once), camera size, label values."""
        native = image_size(self.calibrations[f.root], str(f.root / "calib.json"))
        try:
            data = self._checksums[f.root].read(rel, where=f"{f.root / 'frames.jsonl'}: frame {f.frame} '{kind}'")
            return decode_image(data, f.root / rel, kind=kind, size=native)
        except DatasetFileError as exc:
            raise DataError(str(exc)) from None

    def load_labels(self) -> np.ndarray:
        """``(N, H, W) uint8`` labels of all items."""
        if not self.frames:
            return np.zeros((0, self.resolution[1], self.resolution[0]), np.uint8)
        return np.stack([self.load_label(i) for i in range(len(self))])

    def __getitem__(self, index: int) -> dict:
        f = self.frames[index]
        item = {
            "image": torch.from_numpy(self.load_image(index)).float().div_(255.0).unsqueeze(0),
            "frame": f.frame,
            "sequence": f.sequence,
            "scene": f.scene,
            "seed": f.seed,
            "root": str(f.root),
            "calib": resize_calibration(self.calibrations[f.root], *self.resolution),
            "road_course": None if f.road_course is None else {
                k: np.array([np.nan if v is None else v for v in vals], dtype=np.float64)
                for k, vals in f.road_course.items()
            },
        }
        if f.label is not None:
            item["label"] = torch.from_numpy(self.load_label(index).astype(np.int64))
        return item


def collate_frames(items: list[dict]) -> dict:
    """Batch items: ``image`` (B, 1, H, W) and ``label`` (B, H, W) stacked, the rest as lists."""
    out = {key: [item[key] for item in items] for key in items[0]}
    out["image"] = torch.stack(out["image"])
    if "label" in out:
        out["label"] = torch.stack(out["label"])
    return out


# --- class-balanced sampling -----------------------------------------------------------------------


@dataclass(frozen=True)
class PixelSamples:
    """Drawn training examples: ``(N,)`` int64 arrays of frame index, row, column and class."""

    frame: np.ndarray
    row: np.ndarray
    col: np.ndarray
    cls: np.ndarray


class ClassBalancedSampler:
    """Pixels drawn with equal expected count per class (the paper's patch sampling).

    Parameters
    ----------
    labels : (N, H, W) uint8
        Label maps of the training frames (255 = ignore, never drawn).

    Attributes
    ----------
    counts : (N, 6) int64
        Pixels of each class per frame.
    classes : (K,) int64
        The classes present (drawn uniformly).
    """

    def __init__(self, labels: np.ndarray) -> None:
        labels = np.asarray(labels)
        if labels.ndim != 3 or labels.dtype != np.uint8:
            raise ValueError(f"labels must be (N, H, W) uint8, got {labels.dtype} {labels.shape}")
        self.labels = labels
        self.counts = np.stack([np.bincount(lab.ravel(), minlength=256)[:N_CLASSES] for lab in labels]) \
            if len(labels) else np.zeros((0, N_CLASSES), np.int64)
        self.classes = np.flatnonzero(self.counts.sum(axis=0) > 0)
        if self.classes.size == 0:
            raise DataError("no labelled pixels to sample from (all frames empty or ignored)")

    def draw(self, n: int, rng: np.random.Generator) -> PixelSamples:
        """Draw ``n`` examples: class uniform among :attr:`classes`, then a uniform pixel of it."""
        cls = rng.choice(self.classes, size=n)
        frame = np.empty(n, np.int64)
        flat = np.empty(n, np.int64)
        for c in self.classes:
            sel = np.flatnonzero(cls == c)
            if sel.size == 0:
                continue
            per_frame = self.counts[:, c]
            frame[sel] = rng.choice(len(per_frame), size=sel.size, p=per_frame / per_frame.sum())
            for f in np.unique(frame[sel]):
                here = sel[frame[sel] == f]
                pixels = np.flatnonzero(self.labels[f].ravel() == c)
                flat[here] = pixels[rng.integers(0, pixels.size, size=here.size)]
        width = self.labels.shape[2]
        return PixelSamples(frame=frame, row=flat // width, col=flat % width, cls=cls.astype(np.int64))


def sample_balanced_pixels(labels: np.ndarray, n_per_class: int, rng: np.random.Generator) -> np.ndarray:
    """Draw ``n_per_class`` pixels (with replacement) of every class present in a batch of crops.

    Parameters
    ----------
    labels : (B, h, w) int
        Class ids, 255 = ignore (never drawn).
    n_per_class : int
    rng : numpy.random.Generator

    Returns
    -------
    (K * n_per_class,) int64
        Flat indices into ``labels`` (``K`` classes present), class by class.
    """
    flat_labels = np.asarray(labels).ravel()
    picks = []
    for c in range(N_CLASSES):
        pixels = np.flatnonzero(flat_labels == c)
        if pixels.size:
            picks.append(pixels[rng.integers(0, pixels.size, size=n_per_class)])
    return np.concatenate(picks) if picks else np.zeros(0, np.int64)


def pixel_weights(flat_indices: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Per-pixel loss weights: how often each pixel was drawn. ``(B, h, w)`` float32 counts."""
    size = int(np.prod(shape))
    return np.bincount(np.asarray(flat_indices, np.int64), minlength=size).astype(np.float32).reshape(shape)


def inverse_frequency_weights(labels: np.ndarray) -> np.ndarray:
    """Expected value of the normalized :func:`pixel_weights`: ``1 / (K * n_c)`` per pixel of class ``c``.

    ``labels : (B, h, w) int`` -> ``(B, h, w) float32``, summing to 1; 0 at ignored pixels.
    """
    labels = np.asarray(labels)
    counts = np.bincount(labels[labels != IGNORE_LABEL].ravel(), minlength=N_CLASSES)[:N_CLASSES]
    present = int(np.count_nonzero(counts))
    table = np.zeros(256, np.float64)
    table[:N_CLASSES] = np.where(counts > 0, 1.0 / (max(present, 1) * np.maximum(counts, 1)), 0.0)
    return table[labels].astype(np.float32)


def weighted_cross_entropy(logits: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Weighted mean multinomial logistic loss ``sum(w * CE) / sum(w)`` over pixels.

    Parameters
    ----------
    logits : (B, 6, h, w) float
    labels : (B, h, w) int64
        Class ids; pixels with weight 0 may hold 255.
    weights : (B, h, w) float
        Non-negative, positive somewhere.

    Returns
    -------
    () float
        With ``weights = pixel_weights(draw)`` this equals the mean cross-entropy of the drawn pixels.
    """
    if float(weights.sum()) <= 0:
        raise ValueError("weights must be positive somewhere")
    safe = torch.where(weights > 0, labels, torch.zeros_like(labels))
    loss = F.cross_entropy(logits, safe, reduction="none")
    return (loss * weights).sum() / weights.sum()
