"""``python -m roadpred.cli.suite_doc > docs/suites.md``: write the suite- and sweep-file reference
(:data:`roadpred.config_doc.SUITES`) to standard output."""

import sys

from roadpred.config_doc import SUITES, reference_markdown

if __name__ == "__main__":  # pragma: no cover
    sys.stdout.write(reference_markdown(SUITES))
