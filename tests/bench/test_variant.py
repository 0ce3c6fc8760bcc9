"""Variants parsed once: every kind, the name kept as written, one-line reasons for bad ones."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from roadpred.bench.variant import Variant, as_variant, model_path


@pytest.mark.parametrize(("text", "kind", "model", "plugin"), [
    ("no_optical_map", "none", None, None),
    ("none", "none", None, None),
    ("labels", "labels", None, None),
    ("lane_based", "lane_based", None, None),
    ("cnn", "cnn", None, None),  # the shipped default model (roadpred run); suites refuse it
    ("cnn:models/default.pt", "cnn", "models/default.pt", None),
    ("cnn:topo-4-3-32", "cnn", "topo-4-3-32", None),
    ("python:examples.yaw_rate_course:YawRateCourse", "python", None, ("examples.yaw_rate_course", "YawRateCourse")),
])
def test_parse(text, kind, model, plugin) -> None:
    v = Variant.parse(text)
    assert (v.name, v.kind, v.model, v.plugin) == (text, kind, model, plugin)
    assert str(v) == text and pickle.loads(pickle.dumps(v)) == v and hash(v) == hash(Variant.parse(text))
    assert v.reads_images == (kind in ("lane_based", "cnn"))


@pytest.mark.parametrize(("text", "reason"), [
    ("nonsense", "unknown variant; allowed: no_optical_map, labels"),
    ("cnn:", "unknown variant"),
    ("labels:x", "unknown variant"),
    ("python:a", "expected python:<package.module>:<Name>"),
    ("python:a.b:C:D", "expected python:<package.module>:<Name>"),
    (3, "expected a string"),
])
def test_a_bad_variant_gives_a_one_line_reason(text, reason) -> None:
    with pytest.raises(ValueError, match=reason) as err:
        Variant.parse(text)
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match=f"variant {text!r}: "):
        as_variant(text)


def test_aliases_are_different_variants_of_one_kind() -> None:
    # the results are keyed by the name as written: a suite may run both spellings side by side
    assert Variant.parse("none") != Variant.parse("no_optical_map")
    assert as_variant(Variant.parse("labels")) == Variant.parse("labels") == as_variant("labels")


def test_model_path() -> None:
    assert Variant.parse("cnn:topo-1-1-16").topology == "topo-1-1-16"
    assert Variant.parse("cnn:models/x.pt").topology is None
    assert model_path(Variant.parse("cnn:topo-1-1-16")) == Path("models") / "topo-1-1-16.pt"
    assert model_path(Variant.parse("cnn:topo-1-1-16"), Path("m.pt")) == Path("m.pt")
    assert model_path(Variant.parse("cnn:/abs/m.pt")) == Path("/abs/m.pt")
