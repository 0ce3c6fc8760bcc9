"""Road-course variants: a variant as written (``"cnn:models/default.pt"``) parsed once into a :class:`Variant`.

A suite's ``variants``, a sweep's ``pipelines``, ``roadpred bench --method`` and ``roadpred run
--variant`` are parsed when they are read (:meth:`Variant.parse`); the runner, the sequence loop, the
sweep tasks and ``roadpred run`` take the value. Its :attr:`~Variant.name` (the string as written) is
the variant's key in ``results.json``, ``curves.json``, the overlays and a sweep's rows.

The kinds (:data:`KINDS`): the built-in pipelines of :func:`roadpred.pipeline.parse_variant` --
``none`` (written ``no_optical_map`` or ``none``), ``labels``, ``lane_based``, ``cnn`` (``cnn:<model
file>``, ``cnn:<topology>`` = ``models/<topology>.pt``, or bare ``cnn``: the shipped default model,
which ``roadpred run`` allows and suites do not) -- and ``python``: your own method,
``python:package.module:Name`` (:mod:`roadpred.bench.plugins`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from roadpred.pipeline import parse_variant
from roadpred.resources import shipped_fallback

KINDS = ("none", "labels", "lane_based", "cnn", "python")
#: the variants a suite or sweep may name, for messages
BUILTIN_VARIANTS = ("no_optical_map", "labels", "lane_based", "cnn:<model file or topology>",
                    "python:<package.module>:<Name>")
#: a ``python:`` variant: the module (dotted) and the class or factory in it
PLUGIN_SPEC = re.compile(r"^python:([A-Za-z_][\w]*(?:\.[A-Za-z_][\w]*)*):([A-Za-z_]\w*)$")
#: a ``cnn:`` argument that names a topology (the file ``models/<topology>.pt``) rather than a file
TOPOLOGY = re.compile(r"^topo-\d+-\d+-\d+$")


@dataclass(frozen=True)
class Variant:
    """One variant, parsed (module docstring).

    Attributes
    ----------
    name : str
        As written: the key of its results.
    kind : str
        One of :data:`KINDS`.
    model : str or None
        A ``cnn`` variant's argument: a model file or a topology (None: the shipped default model).
    plugin : (module, name) or None
        A ``python`` variant's module (dotted) and the class or factory in it.
    """

    name: str
    kind: str
    model: str | None = None
    plugin: tuple[str, str] | None = None

    @classmethod
    def parse(cls, text: object) -> Variant:
        """The variant ``text`` names; ``ValueError`` with a one-line reason (without the text) otherwise."""
        if not isinstance(text, str):
            raise ValueError(f"expected a string, one of {', '.join(BUILTIN_VARIANTS)}")
        if text.startswith("python:"):
            m = PLUGIN_SPEC.match(text)
            if m is None:
                raise ValueError("expected python:<package.module>:<Name>")
            return cls(text, "python", plugin=(m.group(1), m.group(2)))
        try:
            kind, arg = parse_variant(text)
        except ValueError:
            raise ValueError(f"unknown variant; allowed: {', '.join(BUILTIN_VARIANTS)}") from None
        return cls(text, kind, model=arg)

    @property
    def topology(self) -> str | None:
        """The topology a ``cnn:<topology>`` variant names (its model is ``models/<topology>.pt``), else None."""
        return self.model if self.model is not None and TOPOLOGY.match(self.model) else None

    @property
    def reads_images(self) -> bool:
        """A built-in variant that reads the NIR image (``lane_based``, ``cnn``); a plugin says so itself."""
        return self.kind in ("lane_based", "cnn")

    def __str__(self) -> str:
        return self.name


def as_variant(value: Variant | str) -> Variant:
    """``value`` parsed, if it is a string (the public edge: a :class:`~roadpred.bench.suite.Suite` or
    :class:`~roadpred.bench.sweepfile.Sweep` built by hand); a bad one raises ``ValueError`` naming it."""
    if isinstance(value, Variant):
        return value
    try:
        return Variant.parse(value)
    except ValueError as exc:
        raise ValueError(f"variant {value!r}: {exc}") from None


def model_path(variant: Variant, model_override: Path | None = None, models_dir: Path = Path("models")) -> Path:
    """The model file of a ``cnn`` variant: the override, ``models/<topology>.pt``, or the named file
    (relative to the working folder, else the shipped file of that path: ``models/default.pt``)."""
    if model_override is not None:
        return Path(model_override)
    return models_dir / f"{variant.topology}.pt" if variant.topology else shipped_fallback(variant.model)
