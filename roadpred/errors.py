"""User-facing errors.

Every mistake a user can make (a bad scene file, a bad command-line value, a missing system package)
raises :class:`RoadpredError` with a one-line message that names what was wrong and what is allowed.
The command line prints that line and exits non-zero; it never shows a traceback for these.
"""

from __future__ import annotations


class RoadpredError(Exception):
    """A user mistake or missing prerequisite, explained in one line."""


class ConfigError(RoadpredError, ValueError):
    """A scene, mix or suite file, or a configuration (:mod:`roadpred.checked`), not usable as written."""


def positive_int(label: str, value: object, why: str = "") -> int:
    """``value`` if it is an integer >= 1 (not a bool), else a one-line RoadpredError.

    ``label`` names the setting as the user wrote it (``"--workers"``, ``"workers ="``); ``why``, if
    given, is added in brackets: ``--workers 0: expected an integer >= 1 (sequences run in parallel)``.
    """
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise RoadpredError(f"{label} {value!r}: expected an integer >= 1" + (f" ({why})" if why else ""))
    return value


#: what a name that becomes a file or folder name may look like (scene, suite, sweep, method keys)
PATH_NAME_PATTERN = r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}"
PATH_NAME_RULE = "letters, digits, '_', '-' and '.', not starting with '.' or '-', at most 100 characters"


def check_path_name(label: str, name: object) -> str:
    """``name`` if it is safe as one file or folder name, else a one-line RoadpredError.

    One rule for every name that becomes a path (:data:`PATH_NAME_RULE`): no ``.`` or ``..``, no path
    separators, no leading dot (hidden files) or dash (read as an option), nothing but ``[A-Za-z0-9_.-]``.
    ``label`` names the setting as the user wrote it (``"[scene] name"``, ``"suite name"``).
    """
    import re

    if not isinstance(name, str) or not re.fullmatch(PATH_NAME_PATTERN, name):
        raise RoadpredError(f"{label} {name!r}: not usable as a file name; allowed: {PATH_NAME_RULE}")
    return name


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP) reached the command line: raised so that every ``finally`` runs (workers are
    stopped, temporary files removed) before the process exits with ``128 + signum``."""

    def __init__(self, signum: int):
        super().__init__(f"signal {signum}")
        self.signum = signum


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (its class name when it has none)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def describe_os_error(exc: OSError) -> str:
    """``PATH: reason`` for an OSError (``PATH -> PATH2: reason`` for a rename), one line."""
    reason = exc.strerror or one_line(exc)
    if exc.filename is None:
        return reason
    where = str(exc.filename) + (f" -> {exc.filename2}" if exc.filename2 is not None else "")
    return f"{where}: {reason}"
