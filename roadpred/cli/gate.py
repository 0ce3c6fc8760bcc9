"""``roadpred gate``: the command line of :mod:`roadpred.bench.gate`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from roadpred.bench.gate import check, load_baseline, load_json, make_baseline
from roadpred.errors import RoadpredError
from roadpred.logs import add_verbosity_arguments, cli_logging


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="roadpred gate", description="Compare results.json with a baseline; "
                                "exit 1 naming every regression.")
    p.add_argument("results", type=Path, help="DIR/results.json of a bench run")
    p.add_argument("baseline", type=Path, help="baseline JSON (figures and tolerances)")
    p.add_argument("--write-baseline", action="store_true",
                   help="instead of checking, write BASELINE from RESULTS with the default tolerances")
    add_verbosity_arguments(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    with cli_logging(args.log_level):
        try:
            results = load_json(args.results, "results")
            if args.write_baseline:
                from roadpred.io import write_json_atomic

                # resolved: a checkout's bench/baseline_tiny.json links to the shipped file, which is updated
                write_json_atomic(Path(args.baseline).resolve(), make_baseline(results))
                return 0
            regressions = check(results, load_baseline(args.baseline))
        except RoadpredError as exc:
            sys.stderr.write(f"roadpred: error: {exc}" + "\n")
            return 2
        for line in regressions:
            sys.stderr.write(f"REGRESSION: {line}" + "\n")
        return 1 if regressions else 0


