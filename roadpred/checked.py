"""Frozen configuration dataclasses checked by pydantic when they are built.

:func:`checked_config` turns a class of annotated fields into a frozen pydantic dataclass: keyword
construction, ``dataclasses.replace``, ``dataclasses.fields``, equality and hashing work as for a
standard frozen dataclass, every value is checked against the constraints written on its field
(``Annotated[Real, Field(gt=0.0)]``), unknown keys are refused, and a bad value raises one
:class:`~roadpred.errors.ConfigError` (a ``ValueError``) whose single line names the class, the field,
the value and what is allowed::

    LaneConfig.cell_m = 0.0: Input should be greater than 0

The number types here check a value without converting it (an ``int`` stays an ``int``, a numpy
scalar stays a numpy scalar), so a checked config computes exactly what the unchecked one did:

* :data:`Real`: a finite real number (``int``, ``float``, a numpy integer or floating scalar; not a
  bool, not a string);
* :data:`Integer`: an ``int`` or numpy integer (not a bool);
* :data:`Flag`: ``True`` or ``False`` (a numpy bool too);
* :data:`Reals`: a sequence of finite real numbers, stored as a tuple (of the values as given);
* :data:`Positive`, :data:`NonNegative`, :data:`PositiveInt`, :data:`NonNegativeInt`: the usual bounds.

A class lists its fields in ``cls.__pydantic_fields__`` (name -> ``FieldInfo``: ``annotation``,
``metadata`` with the ``Ge``/``Gt``/``Le``/``Lt`` bounds, ``default``), which is what a reference
table is rendered from; a ``#:`` comment above each field says what it is.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from typing import Annotated, Any, TypeVar, dataclass_transform

import numpy as np
from pydantic import ConfigDict, Field, PlainValidator, ValidationError
from pydantic.dataclasses import dataclass as pydantic_dataclass

from roadpred.errors import ConfigError

T = TypeVar("T")

#: the pydantic settings of every checked config: unknown keys are errors; numpy arrays are allowed as
#: field values (with a validator of their own)
CHECKED = ConfigDict(extra="forbid", arbitrary_types_allowed=True)


def _real(value: object) -> object:
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise ValueError("Input should be a number")
    if not isinstance(value, numbers.Integral) and not math.isfinite(value):
        raise ValueError("Input should be a finite number")
    return value


def _integer(value: object) -> object:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise ValueError("Input should be an integer")
    return value


def _flag(value: object) -> object:
    if not isinstance(value, bool | np.bool_):
        raise ValueError("Input should be true or false")
    return value


#: a finite real number, kept as given (bounds: ``Annotated[Real, Field(gt=0.0)]``)
Real = Annotated[float, PlainValidator(_real)]
#: an integer (Python or numpy, not a bool), kept as given
Integer = Annotated[int, PlainValidator(_integer)]
#: True or False (a numpy bool too), kept as given
Flag = Annotated[bool, PlainValidator(_flag)]
#: a sequence (tuple, list, array) of finite real numbers, stored as a tuple of the values as given
#: (length bounds: ``Annotated[Reals, Field(min_length=1)]``; element bounds: ``tuple[Positive, ...]``)
Reals = tuple[Real, ...]
#: an integer >= 0
NonNegativeInt = Annotated[Integer, Field(ge=0)]
#: an integer >= 1
PositiveInt = Annotated[Integer, Field(ge=1)]
#: a finite real number >= 0
NonNegative = Annotated[Real, Field(ge=0.0)]
#: a finite real number > 0
Positive = Annotated[Real, Field(gt=0.0)]


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, Field))
def checked_config(cls: type[T]) -> type[T]:
    """``cls`` as a frozen pydantic dataclass whose bad values raise a one-line ConfigError.

    Cross-field rules are ``@model_validator(mode="after")`` methods that raise ``ValueError`` with a
    message naming the fields (``"needs x_min_m < x_max_m, got 50.0, 40.0"``).
    """
    built = pydantic_dataclass(frozen=True, config=CHECKED)(cls)
    validate = built.__init__

    @functools.wraps(validate)
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        try:
            validate(self, *args, **kwargs)
        except ValidationError as err:
            raise ConfigError(describe_errors(err, built)) from None

    built.__init__ = __init__
    return built


def describe_errors(err: ValidationError, cls: type) -> str:
    """One line for every problem of ``err`` (raised building ``cls``), joined by ``"; "``.

    ``Class.field = value: what is allowed`` for a bad value (``Class.outer.inner`` for a nested
    config), ``Class: unknown key 'name' (allowed: ...)`` for a misspelt key, ``Class: message`` for a
    rule across fields.
    """
    name = cls.__name__
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] in ("unexpected_keyword_argument", "extra_forbidden"):
            parent = _nested_class(cls, e["loc"][:-1])
            allowed = ", ".join(f.name for f in dataclasses.fields(parent) if f.init) if parent else "?"
            parts.append(f"{name}: unknown key '{loc}' (allowed: {allowed})")
        elif e["type"] == "unexpected_positional_argument":
            parts.append(f"{name}: unexpected positional value {e.get('input')!r} (position {loc}); give the "
                         f"settings as keywords")
        elif not e["loc"]:
            parts.append(f"{name}: {msg}")
        else:
            parts.append(f"{name}.{loc} = {e.get('input')!r}: {msg}")
    return " ".join("; ".join(parts).split())


def _nested_class(cls: type, loc: tuple) -> type | None:
    """The dataclass that field path ``loc`` of ``cls`` leads to (``cls`` itself for ``()``), else None."""
    for part in loc:
        field = getattr(cls, "__pydantic_fields__", {}).get(part)
        if field is None or not dataclasses.is_dataclass(field.annotation):
            return None
        cls = field.annotation
    return cls if dataclasses.is_dataclass(cls) else None
