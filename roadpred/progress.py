"""Progress of a long job: a tqdm bar on a terminal, a periodic log line elsewhere, nothing when quiet.

One helper behind ``bench``, ``evaluate``, ``train``, ``sweep`` and ``generate``::

    with Progress("bench", unit="frame", logger=log) as p:
        p.add_total(n)        # totals may arrive late (a worker reports its sequence's length)
        p.update(1)           # one frame done
        p.detail("3 of 5 sequences")

Where it goes (``show=None``, the default):

* the logger is not enabled for INFO (``roadpred -q``, or a library user who configured no logging):
  nothing at all;
* stderr is a terminal: a tqdm bar;
* otherwise (a log file, a pipe, CI): one INFO line on ``logger`` every :data:`LOG_EVERY_S` seconds
  while the job runs, from a daemon thread (so a slow step still gives a line), and one when it ends
  (only if it gave one before: a job shorter than the interval stays silent, so a quick command's
  stderr holds only what it has to say, e.g. its one-line error)::

      bench: 412/2061 frames, 3 of 5 sequences, 2 min 10 s, ~6 min left

``show=True`` forces a bar, ``show=False`` silences it. Progress never touches what the job computes:
results are byte-identical whether it shows, logs or is silent.
"""

from __future__ import annotations

import logging
import sys
import threading
import time

#: seconds between two progress lines in a log (no terminal); at least one a minute while work goes on
LOG_EVERY_S = 30.0


def format_duration(seconds: float) -> str:
    """``"45 s"``, ``"2 min 10 s"``, ``"1 h 5 min"`` for a duration [s] >= 0."""
    s = int(round(max(0.0, seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60} s"
    return f"{s // 3600} h {s % 3600 // 60} min"


def progress_line(label: str, done: int, total: int | None, unit: str, elapsed_s: float, detail: str = "",
                  finished: bool = False, estimated: bool = False) -> str:
    """One log line: ``"bench: 412/2061 frames, 3 of 5 sequences, 2 min 10 s, ~6 min left"``.

    ``total`` None (not known yet): the count alone; ``estimated``: the total is an estimate (shown
    ``~2060``). The time left is extrapolated from the rate so far (left out before the first unit is
    done, and once ``finished``).
    """
    count = f"{done}/{'~' if estimated else ''}{total}" if total else f"{done}"
    parts = [f"{label}: {count} {unit}s"] + ([detail] if detail else [])
    parts.append(("done in " if finished else "") + format_duration(elapsed_s))
    if not finished and total and 0 < done < total:
        parts.append(f"~{format_duration(elapsed_s * (total - done) / done)} left")
    return ", ".join(parts)


class Progress:
    """Counts units of work done (module docstring); a context manager, thread-safe.

    Parameters
    ----------
    label : str
        What runs (``"bench"``, ``"train"``), the bar's description and the log line's start.
    total : int or None
        Units expected (more can be added with :meth:`add_total`); None: unknown.
    unit : str
        Singular name of one unit (``"frame"``, ``"step"``, ``"task"``).
    logger : logging.Logger
        Where the log lines go (INFO); its level decides whether anything shows (``-q``: nothing).
    show : bool or None
        None: bar on a terminal, lines elsewhere, nothing when the logger is not enabled for INFO;
        True: a bar; False: nothing.
    every_s : float or None
        Seconds between log lines (default :data:`LOG_EVERY_S`, read when the job starts).
    parts : int or None
        How many :meth:`add_total` calls will come (e.g. one per sequence); until all have, the total
        shown is extrapolated from those so far (``~N``).
    """

    def __init__(self, label: str, total: int | None = None, unit: str = "frame", *, logger: logging.Logger,
                 show: bool | None = None, every_s: float | None = None, parts: int | None = None):
        self.label, self.unit, self.logger = label, unit, logger
        self._known, self._parts, self._seen = total, parts, 0
        self.done, self._detail = 0, ""
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self._bar = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._beats = 0  # log lines given so far
        if show is None:
            mode = "off" if not logger.isEnabledFor(logging.INFO) else "bar" if _stderr_is_tty() else "log"
        else:
            mode = "bar" if show else "off"
        self.mode = mode
        if mode == "bar":
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit=unit, file=sys.stderr)
        elif mode == "log":
            every = LOG_EVERY_S if every_s is None else float(every_s)
            self._thread = threading.Thread(target=self._beat, args=(every,), name=f"roadpred-progress-{label}",
                                            daemon=True)
            self._thread.start()

    @property
    def estimated(self) -> bool:
        """True while the total is extrapolated (fewer :meth:`add_total` calls than ``parts``)."""
        return self._parts is not None and 0 < self._seen < self._parts

    @property
    def total(self) -> int | None:
        """Units expected: the sum of those announced, extrapolated while ``parts`` are missing."""
        if self.estimated:
            return int(round((self._known or 0) * self._parts / self._seen))
        return self._known

    def add_total(self, n: int) -> None:
        """``n`` more units expected (e.g. a sequence whose length is known only once it starts)."""
        with self._lock:
            self._known = (self._known or 0) + int(n)
            self._seen += 1
            if self._bar is not None:
                self._bar.total = self.total
                self._bar.refresh()

    def update(self, n: int = 1) -> None:
        """``n`` more units done."""
        with self._lock:
            self.done += int(n)
            if self._bar is not None:
                self._bar.update(n)

    def detail(self, text: str) -> None:
        """A short note shown beside the count (``"3 of 5 sequences"``, ``"lr search 2/5"``)."""
        with self._lock:
            self._detail = text
            if self._bar is not None:
                self._bar.set_postfix_str(text)

    def line(self, finished: bool = False) -> str:
        """The current log line (:func:`progress_line`)."""
        with self._lock:
            return progress_line(self.label, self.done, self.total, self.unit, time.monotonic() - self._t0,
                                 self._detail, finished, self.estimated)

    def _beat(self, every_s: float) -> None:
        while not self._stop.wait(every_s):
            self.logger.info(self.line())
            self._beats += 1

    def close(self, finished: bool = True) -> None:
        """Stop the bar or the log lines; ``finished``: log the final line (not after an error; only
        after an earlier line)."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
            if finished and self._beats:
                self.logger.info(self.line(finished=True))
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(finished=exc_type is None)


def _stderr_is_tty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed stream
        return False


__all__ = ["LOG_EVERY_S", "Progress", "format_duration", "progress_line"]
