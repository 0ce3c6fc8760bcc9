"""Logging at the command-line edge: ``-v/--verbose`` and ``-q/--quiet``, one stderr handler.

The library only logs (``logging.getLogger(__name__)`` in each module) and never configures a
handler; a command's ``main`` wraps its work in :func:`cli_logging`, which puts one handler on the
``roadpred`` logger for the duration of the command:

* default: INFO (progress lines, notes such as ``--no-verify``), ``HH:MM:SS message``;
* ``-v``: DEBUG, ``HH:MM:SS LEVEL module: message``;
* ``-q``: WARNING (no progress, no bars).

User errors are not log records: they stay the one line ``roadpred: error: ...`` a command writes
itself (:mod:`roadpred.errors`).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator

#: the flags, accepted before the command (``roadpred -v bench``) and after it (``roadpred bench -v``)
VERBOSITY_FLAGS = ("-v", "--verbose", "-q", "--quiet")
ROOT = "roadpred"


def add_verbosity_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``-v/--verbose`` and ``-q/--quiet`` (exclusive) to ``parser``; ``args.log_level`` holds the level."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-v", "--verbose", dest="log_level", action="store_const", const=logging.DEBUG,
                       default=logging.INFO, help="log debugging detail too")
    group.add_argument("-q", "--quiet", dest="log_level", action="store_const", const=logging.WARNING,
                       help="no progress bars or progress lines, warnings and errors only")
    return parser


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is at the time of each record (tests swap it)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:
        pass


@contextlib.contextmanager
def cli_logging(level: int = logging.INFO) -> Iterator[logging.Logger]:
    """While a command runs: the ``roadpred`` logger at ``level`` with one stderr handler (module
    docstring); restored afterwards, so commands run one after another in one process (tests) do not
    stack handlers."""
    logger = logging.getLogger(ROOT)
    handler = _StderrHandler()
    if level <= logging.DEBUG:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S"))
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%H:%M:%S"))
    saved = (logger.level, logger.propagate)
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False
    try:
        yield logger
    finally:
        logger.removeHandler(handler)
        logger.setLevel(saved[0])
        logger.propagate = saved[1]


def split_verbosity(argv: list[str]) -> tuple[list[str], list[str]]:
    """``(flags, rest)``: the verbosity flags given before the command, and the rest of ``argv``."""
    flags = []
    rest = list(argv)
    while rest and rest[0] in VERBOSITY_FLAGS:
        flags.append(rest.pop(0))
    return flags, rest


__all__ = ["VERBOSITY_FLAGS", "add_verbosity_arguments", "cli_logging", "split_verbosity"]
