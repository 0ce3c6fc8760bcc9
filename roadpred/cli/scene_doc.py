"""``python -m roadpred.cli.scene_doc > docs/scenes.md``: write the scene-file reference
(:mod:`roadpred.scene_doc`) to standard output."""

import sys

from roadpred.scene_doc import scene_reference_markdown

if __name__ == "__main__":  # pragma: no cover
    sys.stdout.write(scene_reference_markdown())
