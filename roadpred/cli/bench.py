"""``roadpred bench``: the command line of :mod:`roadpred.bench.runner`."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from roadpred.bench.cache import add_cache_arguments, cache_from_args
from roadpred.bench.runner import check_workers, run_suite, summary_table
from roadpred.bench.suite import Suite, load_suite
from roadpred.bench.variant import Variant
from roadpred.cli.arguments import add_device_argument, add_gl_argument
from roadpred.errors import RoadpredError
from roadpred.logs import add_verbosity_arguments, cli_logging
from roadpred.parallel import default_workers
from roadpred.resources import resolve_suite


# --------------------------------------------------------------------------------------------- CLI
def with_methods(suite: Suite, methods: list[str]) -> Suite:
    """The suite with the ``--method`` plugin variants added (each validated; no duplicates)."""
    added: list[Variant] = []
    for m in methods:
        try:
            variant = Variant.parse(m)
        except ValueError:
            variant = None
        if variant is None or variant.kind != "python":
            raise RoadpredError(f"--method {m!r}: expected python:<package.module>:<Name> "
                                "(a class implementing the plugin protocol, docs/bench.md)")
        if variant in suite.variants or variant in added:
            raise RoadpredError(f"--method {m!r}: the suite already runs this variant")
        added.append(variant)
    return replace(suite, variants=suite.variants + tuple(added)) if added else suite


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="roadpred bench",
        description="Run a benchmark suite (scenes x road-course variants) against the simulation's exact truth; "
        "write DIR/results.json, DIR/timings.json, DIR/report.md with figures; --check compares with a baseline.")
    p.add_argument("--suite", default="quick", metavar="NAME|TOML",
                   help="a shipped suite by name (quick, tiny, full, ...) or a suite file (default: quick)")
    p.add_argument("--model", type=Path, default=None, metavar="PATH", help="model file for every cnn: variant")
    p.add_argument("--models-dir", type=Path, default=Path("models"), metavar="DIR",
                   help="where cnn:<topology> variants find <topology>.pt (default: models; "
                   "roadpred train --all --out DIR writes them)")
    p.add_argument("--method", action="append", default=[], metavar="python:PKG.MOD:NAME",
                   help="add your own road-course method (docs/bench.md, plugin protocol) to the suite's "
                   "variants; repeatable")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default: reports/<suite>)")
    p.add_argument("--check", type=Path, default=None, metavar="BASELINE",
                   help="compare with a baseline JSON (figures + tolerances); exit 1 naming what regressed")
    p.add_argument("--resume", action="store_true",
                   help="reuse the sequences DIR already holds from an identical run (same suite, scenes, code)")
    p.add_argument("--no-report", action="store_true", help="skip report.md and its figures")
    add_gl_argument(p, dest="backend", aliases=("--backend",))
    p.add_argument("--workers", type=int, default=None, metavar="K",
                   help="sequences run in parallel in K processes, each with max(1, CPUs / K) threads (default: "
                   f"one per CPU, here {default_workers()}, or a few more when that leaves no core idle in the last "
                   "round: 3 for 5 sequences on 2 CPUs); 1 runs them one after another in this process")
    add_device_argument(p, "the cnn variants run")
    add_cache_arguments(p)
    add_verbosity_arguments(p)
    return p


def main(argv=None) -> int:
    """``roadpred bench``: 0 ok, 1 regression (with --check), 2 user error (one line)."""
    args = build_parser().parse_args(argv)
    with cli_logging(args.log_level):
        try:
            from roadpred.bench import gate

            suite = with_methods(load_suite(resolve_suite(args.suite)), args.method)
            out = args.out if args.out is not None else Path("reports") / suite.name
            baseline = gate.load_baseline(args.check) if args.check is not None else None
            workers = check_workers(args.workers) if args.workers is not None else default_workers(len(suite.scenes))
            cache = cache_from_args(args)
            results = run_suite(suite, out, model_override=args.model, models_dir=args.models_dir, backend=args.backend, resume=args.resume,
                                workers=workers, cache=cache, device=args.device)
            if not args.no_report:
                from roadpred.bench.report import write_report

                write_report(out)
        except RoadpredError as exc:
            sys.stderr.write(f"roadpred: error: {exc}" + "\n")
            return 2
        sys.stdout.write(summary_table(results) + "\n")
        sys.stdout.write(f"{out}: results.json, timings.json" + ("" if args.no_report else ", report.md") + "\n")
        if baseline is not None:
            regressions = gate.check(results, baseline)
            for line in regressions:
                sys.stderr.write(f"REGRESSION: {line}" + "\n")
            if regressions:
                return 1
            sys.stdout.write(f"check against {args.check}: no regressions" + "\n")
        return 0


