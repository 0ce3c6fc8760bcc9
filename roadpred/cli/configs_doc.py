"""``python -m roadpred.cli.configs_doc > docs/configs.md``: write the reference of the pipeline, lane and
training configs (:data:`roadpred.config_doc.CONFIGS`) to standard output."""

import sys

from roadpred.config_doc import CONFIGS, reference_markdown

if __name__ == "__main__":  # pragma: no cover
    sys.stdout.write(reference_markdown(CONFIGS))
