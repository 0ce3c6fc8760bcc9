"""Config files validated by pydantic, and their one-line errors.

Every file a user writes (scenes, mixes, suites, sweeps) is read into pydantic models that refuse
unknown keys (``extra="forbid"``), take no implicit conversions (``strict=True``; a list where a tuple
is declared is the one allowance, ``Field(strict=False)`` on that field) and carry their constraints on
the fields. :func:`validate` runs a model over plain data and turns a
:class:`pydantic.ValidationError` into one :class:`~roadpred.errors.ConfigError` line with
:func:`format_errors`: the file, then per error the key (dotted, list items by index), the value and
what is allowed.

The lowest of the config modules: it imports nothing of roadpred but :mod:`roadpred.errors`.
"""

from __future__ import annotations

from typing import Any, TypeVar, get_origin

from pydantic import BaseModel, ConfigDict, ValidationError

from roadpred.errors import PATH_NAME_RULE, ConfigError

M = TypeVar("M", bound=BaseModel)


class Section(BaseModel):
    """A table of a config file: unknown keys refused, no implicit conversions, frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


def validate(model: type[M], data: Any, source: str) -> M:
    """``model`` validated from plain ``data``; errors as one :class:`ConfigError` line naming ``source``."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_errors(err, source, model)) from None


def _loc(parts: tuple) -> str:
    """A location as the user wrote it: dotted, a dotted key of a table quoted (``vary."weather.rain"``);
    pydantic's ``[key]`` marker (the error is about a table's key, not its value) is left out."""
    return ".".join(f'"{p}"' if isinstance(p, str) and "." in p else str(p) for p in parts if p != "[key]")


def format_errors(err: ValidationError, source: str, model: type[BaseModel]) -> str:
    """One line for every error of ``err`` (from validating ``model``), prefixed by ``source``."""
    parts = []
    for e in err.errors():
        loc = _loc(e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            parent = _sub_model(model, e["loc"][:-1])
            allowed = ", ".join(parent.model_fields) if parent is not None else "?"
            parts.append(f"unknown key '{loc}' (allowed here: {allowed})")
        elif e["type"] == "missing":
            parts.append(f"missing key '{loc}'")
        elif e["type"] == "string_pattern_mismatch":
            parts.append(f"{loc} = {e.get('input')!r}: not usable as a file name; allowed: {PATH_NAME_RULE}")
        elif "[key]" in e["loc"]:  # a table's key: the message names it
            parts.append(f"{_loc(e['loc'][:-2]) or 'value'}: {msg}")
        elif isinstance(e.get("input"), dict):  # a check across keys: the message names them
            parts.append(f"{loc}: {msg}" if loc else msg)
        else:
            parts.append(f"{loc or 'value'} = {e.get('input')!r}: {msg}")
    return f"{source}: " + "; ".join(parts)


def _sub_model(model: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    """The model of the table at ``loc`` (list indices and the keys of a table of tables skipped)."""
    cur: Any = model
    skip = False
    for part in loc:
        if isinstance(part, int) or skip:
            skip = False
            continue
        field = getattr(cur, "model_fields", {}).get(part)
        if field is None:
            return None
        skip = get_origin(field.annotation) is dict  # the next part is a key of the table
        cur = _first_model(field.annotation)
        if cur is None:
            return None
    return cur if isinstance(cur, type) and issubclass(cur, BaseModel) else None


def _first_model(ann: Any) -> type[BaseModel] | None:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        found = _first_model(arg)
        if found is not None:
            return found
    return None
