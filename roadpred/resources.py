"""The files shipped inside the package (``roadpred/data/``), found with :mod:`importlib.resources`.

``roadpred/data/`` mirrors the repository's top-level layout, so the relative paths inside the files
resolve the same way in a checkout and in an installed wheel:

* ``scenes/``: the evaluation sequences A-E (``A_regular.toml`` ...) and the training mix;
* ``bench/``: the suites (``quick.toml``, ``tiny.toml``, ``full.toml``, ...; their scenes are
  ``../scenes/*.toml`` or ``scenes/*.toml`` relative to the suite), ``sweeps/``, the tiny suite's
  baseline and the write-ups the bench report quotes (``pattern_misses.md``, ``scene_changes.md``);
* ``models/default.pt`` (+ ``default.json``, its card): the default road-detection model;
* ``reports/error_budget/budget.json``: the committed error budget the report explains gaps with.

In a checkout the top-level ``scenes``, ``bench/*.toml``, ``models/default.pt`` ... are relative
symlinks into ``roadpred/data`` (one copy of each file, the paths the docs use keep working).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from roadpred.errors import RoadpredError


def data_root() -> Path:
    """The folder ``roadpred/data`` of the imported package (a real folder: wheels install unzipped)."""
    root = files("roadpred") / "data"
    if not isinstance(root, Path):  # a zipped install: not supported (pip never installs one)
        raise RoadpredError(f"roadpred's package data is not on the file system ({root}); install the wheel "
                            "with pip (not as a zip)")
    return root


def data_path(relative: str | Path) -> Path:
    """The shipped file ``roadpred/data/<relative>`` (``"scenes/A_regular.toml"``); it may not exist."""
    return data_root() / Path(relative)


def scenes_dir() -> Path:
    """The shipped scene files: ``<name>.toml`` for A-E (``A_regular`` ...) and ``train_mix``."""
    return data_path("scenes")


def default_model_path() -> Path:
    """The shipped default model ``models/default.pt`` (the road detector used when none is named)."""
    return data_path("models/default.pt")


def shipped_suites() -> list[str]:
    """Names of the shipped bench suites (``quick``, ``tiny``, ``full``, ...), sorted."""
    return sorted(p.stem for p in data_path("bench").glob("*.toml"))


def shipped_sweeps() -> list[str]:
    """Names of the shipped sweeps (``weather``, ``markings``), sorted."""
    return sorted(p.stem for p in data_path("bench/sweeps").glob("*.toml"))


def resolve_named(value: str | Path, kind: str, folder: str, flag: str) -> Path:
    """A file path as given when it exists, else the shipped ``<folder>/<value>.toml`` of that name.

    ``kind`` (``"suite"``) and ``flag`` (``"--suite"``) name it in the one-line error raised when it
    is neither, which lists the shipped names.
    """
    path = Path(value)
    if path.is_file():
        return path
    text = str(value)
    if "/" not in text and "\\" not in text:
        shipped = data_path(folder) / (text if text.endswith(".toml") else f"{text}.toml")
        if shipped.is_file():
            return shipped
    names = sorted(p.stem for p in data_path(folder).glob("*.toml"))
    raise RoadpredError(f"{flag} {text}: no such file, nor a shipped {kind} of that name "
                        f"(shipped: {', '.join(names) or 'none'})")


def resolve_suite(value: str | Path) -> Path:
    """``--suite``: a suite file, or a shipped suite by name (``quick``, ``tiny``, ``full``, ...)."""
    return resolve_named(value, "suite", "bench", "--suite")


def resolve_sweep(value: str | Path) -> Path:
    """A sweep file, or a shipped sweep by name (``weather``, ``markings``)."""
    return resolve_named(value, "sweep", "bench/sweeps", "sweep")


def shipped_fallback(path: str | Path) -> Path:
    """``path`` when it exists (relative to the working folder), else the shipped file at the same
    relative path (``models/default.pt`` -> ``roadpred/data/models/default.pt``) when there is one;
    otherwise ``path`` unchanged (the caller reports it missing)."""
    path = Path(path)
    if path.exists() or path.is_absolute():
        return path
    shipped = data_path(path)
    return shipped if ".." not in path.parts and shipped.is_file() else path
