"""Contact sheet of NIR renders before and after a renderer change: one row per sequence, old | new.

Both inputs are ``roadpred preview --all-sequences --frame-ids ... --out DIR`` folders, one made with
the old code (e.g. ``git archive <commit> | tar -x -C OLD`` and ``PYTHONPATH=OLD``), one with the new:

    PYTHONPATH=/tmp/old .venv/bin/python -m roadpred preview --all-sequences --frame-ids 60,200 --out /tmp/prev_old
    .venv/bin/python -m roadpred preview --all-sequences --frame-ids 60,200 --out /tmp/prev_new
    .venv/bin/python -m analysis.nir_old_new /tmp/prev_old /tmp/prev_new --out reports/nir/old_new.png

Every frame both folders hold goes in, labelled with the sequence and frame; nothing is rescaled in grey.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np


def _label(image: np.ndarray, text: str) -> np.ndarray:
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (80, 255, 255), 1, cv2.LINE_AA)
    return out


def sheet(old: Path, new: Path, scale: float = 0.5) -> np.ndarray:
    """(H, W, 3) uint8: one row per (sequence, frame) present in both folders, old left, new right."""
    rows = []
    for seq in sorted(p.name for p in new.iterdir() if p.is_dir() and (old / p.name).is_dir()):
        for frame in sorted((new / seq).glob("frame_*_nir.png")):
            before = old / seq / frame.name
            if not before.is_file():
                continue
            pair = []
            for tag, path in (("old", before), ("new", frame)):
                image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
                image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
                pair.append(_label(image, f"{seq} {frame.name[6:12]} {tag}"))
            rows.append(np.hstack(pair))
    if not rows:
        raise SystemExit(f"no frame_*_nir.png common to {old} and {new}")
    return np.vstack(rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", type=Path, help="preview folder rendered with the old code")
    p.add_argument("new", type=Path, help="preview folder rendered with the new code")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--scale", type=float, default=0.5, help="image scale (default 0.5)")
    args = p.parse_args(argv)
    for d in (args.old, args.new):
        if not d.is_dir():
            print(f"error: {d}: not a folder (a `roadpred preview --out` folder)", file=sys.stderr)
            return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet(args.old, args.new, args.scale))
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
