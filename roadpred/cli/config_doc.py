"""``python -m roadpred.cli.config_doc NAME > docs/NAME.md``: write one generated config-file reference
(:data:`roadpred.config_doc.REFERENCES`: ``scenes``, ``suites``, ...) to standard output."""

from __future__ import annotations

import argparse
import sys

from roadpred.config_doc import REFERENCES, reference_markdown


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m roadpred.cli.config_doc",
                                description="Write a generated config-file reference (Markdown) to standard output.")
    p.add_argument("name", choices=sorted(REFERENCES), help="which reference (its file: docs/NAME.md)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Write the reference ``NAME``; 0."""
    args = build_parser().parse_args(argv)
    sys.stdout.write(reference_markdown(REFERENCES[args.name]))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
