"""``python -m roadpred.cli.scene_doc > docs/scenes.md``: write the scene-file reference
(:data:`roadpred.config_doc.SCENES`) to standard output."""

import sys

from roadpred.config_doc import SCENES, reference_markdown

if __name__ == "__main__":  # pragma: no cover
    sys.stdout.write(reference_markdown(SCENES))
