"""The road-course pipeline on a recorded data set through the Python API.

A data set in the layout of ``roadpred generate`` (``docs/dataset.md``: simulated, or converted from a
real drive) is opened as a recording: the once-per-sequence :class:`~roadpred.records.recording.SequenceInfo`
and the stream of :class:`~roadpred.records.recording.FrameInput` records (sensor readings and the NIR image;
never the truth). The pipeline yields one :class:`~roadpred.road_course.FrameEstimate` per frame: the
ego-lane centre and the road borders at 0..100 m ahead, lateral offsets [m] in the ego frame (x
forward, y left). Where the records carry the truth, this example prints the 0-30 m error beside it.

    roadpred generate --scene A_regular --frames 20 --out /tmp/A
    python examples/run_pipeline_on_dataset.py /tmp/A [--variant lane_based|cnn|no_optical_map]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import roadpred


def run(data: Path, variant: str = "lane_based") -> list[dict]:
    """One row per frame: frame index, centre offset at 20 m [m], its true value (None without truth)."""
    info = roadpred.sequence_info_from_dataset(data)
    model = roadpred.load_model() if variant == "cnn" else None  # the shipped default model
    pipeline = roadpred.RoadCoursePipeline(roadpred.PipelineConfig(variant=variant), model=model)
    records = [json.loads(line) for line in (data / "frames.jsonl").read_text().splitlines() if line.strip()]
    rows = []
    for est, rec in zip(pipeline.run(info, roadpred.frames_from_dataset(data)), records, strict=False):
        i20 = int(np.argmin(np.abs(est.lookahead_m - 20.0)))
        truth = (rec.get("truth") or {}).get("road_course")
        rows.append({"frame": est.index, "centre_20m": float(est.centre.lateral_m[i20]) if est.centre.valid[i20] else None,
                     "truth_20m": None if truth is None else truth["trajectory"][i20],
                     "failed": bool(est.diagnostics.failed)})
    return rows


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("data", type=Path, help="data set folder (one sequence)")
    p.add_argument("--variant", default="lane_based", help="no_optical_map, labels, lane_based or cnn")
    args = p.parse_args(argv)
    rows = run(args.data, args.variant)
    for r in rows:
        sys.stdout.write(f"frame {r['frame']:4d}: centre at 20 m {r['centre_20m']}, truth {r['truth_20m']}"
                         f"{'  (failed)' if r['failed'] else ''}\n")
    return rows


if __name__ == "__main__":
    main()
