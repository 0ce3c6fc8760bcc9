"""User-facing errors.

Every mistake a user can make (a bad scene file, a bad command-line value, a missing system package)
raises :class:`RoadpredError` with a one-line message that names what was wrong and what is allowed.
The command line prints that line and exits non-zero; it never shows a traceback for these.
"""

from __future__ import annotations


class RoadpredError(Exception):
    """A user mistake or missing prerequisite, explained in one line."""


class ConfigError(RoadpredError, ValueError):
    """A scene, mix or suite file that cannot be used as written."""
