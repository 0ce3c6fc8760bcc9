"""``roadpred export-lanes``: the command line of :mod:`roadpred.dataset.openlane`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from roadpred.dataset.openlane import export_lanes
from roadpred.logs import add_verbosity_arguments, cli_logging


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="roadpred export-lanes",
        description="Write a data set's lane labels in OpenLane's format (Waymo camera axes, camera-to-vehicle "
        "extrinsic, attribute, track_id) and the lane baseline's detections as OpenLane predictions, for "
        "OpenLane's official eval_3D_lane.py: --dataset_dir=DIR/annotations/ --pred_dir=DIR/results/ "
        "--test_list=DIR/test_list.txt.")
    p.add_argument("data", type=Path, metavar="DATA", help="a data set folder written by roadpred generate")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--no-predictions", action="store_true", help="ground truth only (skip the lane baseline)")
    add_verbosity_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with cli_logging(args.log_level):
        counts = export_lanes(args.data, args.out, predictions=not args.no_predictions)
        sys.stdout.write(f"{args.out}: {counts['annotations']} annotated frames of {counts['frames']}, "
                         f"{counts['predictions']} predictions ({counts['detected']} with a detection); score with "
                         f"eval_3D_lane.py --dataset_dir={args.out}/annotations/ --pred_dir={args.out}/results/ "
                         f"--test_list={args.out}/test_list.txt\n")
        return 0


