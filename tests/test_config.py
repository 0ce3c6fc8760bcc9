"""The shared one-line formatter of config files (roadpred.config)."""

from __future__ import annotations

from typing import Annotated

import pytest
from pydantic import AfterValidator, Field, model_validator

from roadpred.config import Section, validate
from roadpred.errors import ConfigError


def _dotted(key: str) -> str:
    if "." not in key:
        raise ValueError(f"{key!r} is not dotted")
    return key


class Inner(Section):
    n: Annotated[int, Field(ge=1)] = 1


class Outer(Section):
    inner: Inner = Inner()
    items: list[Inner] = []
    table: dict[Annotated[str, AfterValidator(_dotted)], Inner] = {}

    @model_validator(mode="after")
    def _check(self) -> Outer:
        if len(self.items) > 2:
            raise ValueError("at most two items")
        return self


@pytest.mark.parametrize(("data", "expected"), [
    ({"bogus": 1}, "f.toml: unknown key 'bogus' (allowed here: inner, items, table)"),
    ({"inner": {"m": 1}}, "f.toml: unknown key 'inner.m' (allowed here: n)"),
    ({"items": [{}, {"n": 0}]}, "f.toml: items.1.n = 0: Input should be greater than or equal to 1"),
    ({"table": {"a.b": {"x": 1}}}, "f.toml: unknown key 'table.\"a.b\".x' (allowed here: n)"),
    ({"table": {"a.b": {"n": True}}}, "f.toml: table.\"a.b\".n = True: Input should be a valid integer"),
    ({"table": {"ab": {}}}, "f.toml: table: 'ab' is not dotted"),
    ({"items": [{}, {}, {}]}, "f.toml: at most two items"),
    ({"inner": {"n": 0}, "bogus": 1}, "f.toml: inner.n = 0: Input should be greater than or equal to 1; "
                                      "unknown key 'bogus' (allowed here: inner, items, table)"),
])
def test_errors_are_one_line_naming_file_key_and_value(data, expected) -> None:
    with pytest.raises(ConfigError) as err:
        validate(Outer, data, "f.toml")
    assert str(err.value) == expected


def test_a_valid_table_is_frozen() -> None:
    out = validate(Outer, {"items": [{"n": 2}]}, "f.toml")
    assert out.items[0].n == 2
    with pytest.raises(ValueError, match="frozen"):
        out.inner = Inner()
