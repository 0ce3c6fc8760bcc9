"""The regression gate: tolerances, missing figures, exit codes (the end-to-end check is in test_runner.py)."""

from __future__ import annotations

import json

import pytest

from roadpred.bench import gate
from roadpred.cli import gate as gate_cli
from roadpred.errors import RoadpredError


def _results(err: float, fail: float = 0.0) -> dict:
    return {"road_course": {"A": {"labels": {"error_m": {"0-30": err}, "failure_rate": fail}}}}


def test_gate_tolerances_and_missing_figures() -> None:
    base = gate.make_baseline(_results(0.10, 0.10), {"error_m": {"abs": 0.02, "rel": 0.1},
                                                       "failure_rate": {"abs": 0.05}})
    assert gate.check(_results(0.119, 0.149), base) == []
    assert gate.check(_results(0.01, 0.0), base) == []  # improvements pass
    (line,) = gate.check(_results(0.13, 0.1), base)
    assert "A/labels error_m[0-30]" in line and "0.13" in line
    assert gate.check(_results(None, 0.1), base) == ["A/labels error_m[0-30]: missing (baseline 0.1)"]
    assert gate.check({"road_course": {}}, base) == ["A: sequence missing from the run"]


def test_gate_cli_exit_codes(tmp_path) -> None:
    results, base = tmp_path / "results.json", tmp_path / "base.json"
    results.write_text(json.dumps(_results(0.1)))
    assert gate_cli.main([str(results), str(base), "--write-baseline"]) == 0
    assert gate_cli.main([str(results), str(base)]) == 0
    results.write_text(json.dumps(_results(0.5)))
    assert gate_cli.main([str(results), str(base)]) == 1
    assert gate_cli.main([str(results), str(tmp_path / "nope.json")]) == 2


def _baseline(**changes) -> dict:
    base = gate.make_baseline(_results(0.10, 0.10), {"error_m": {"abs": 0.02, "rel": 0.1},
                                                       "failure_rate": {"abs": 0.05}})
    base.update(changes)
    return base


@pytest.mark.parametrize(("doc", "needle"), [
    ({"tolerances": {}}, "tolerances: expected a non-empty object"),
    ({"tolerances": None}, "tolerances: expected a non-empty object"),
    ({"tolerances": {"error_m": {"abs": float("nan")}}}, "tolerances.error_m.abs = nan"),
    ({"tolerances": {"error_m": {"abs": float("inf")}}}, "tolerances.error_m.abs = inf"),
    ({"tolerances": {"error_m": {"abs": "0.1"}}}, "tolerances.error_m.abs = '0.1'"),
    ({"tolerances": {"error_m": {"abs": -1}}}, "tolerances.error_m.abs = -1"),
    ({"tolerances": {"error_m": {}}}, "tolerances.error_m: expected one of"),
    ({"tolerances": {"error_m": {"abs": True}}}, "expected a finite number >= 0"),
    ({"road_course": {}}, "road_course: expected a non-empty object"),
    ({"road_course": {"A": {"labels": {"error_m": {"0-30": float("nan")}, "failure_rate": 0.1}}}},
     "road_course.A.labels.error_m[0-30] = nan"),
    ({"road_course": {"A": {"labels": {"error_m": {"0-30": "0.1"}}}}}, "road_course.A.labels.error_m[0-30] = '0.1'"),
    ({"road_course": {"A": {"labels": {"failure_rate": [0.1]}}}}, "failure_rate = [0.1]"),
    ({"road_course": {"A": {"labels": {"error_m": {"0-30": None}}}}}, "guards no figure"),
    ({"road_course": {"A": {"labels": {"error_with_fallback_m": {"0-30": 0.1}}}}}, "no tolerance for this metric"),
])
def test_baseline_that_cannot_guard_is_refused_on_load(tmp_path, doc, needle) -> None:
    """A NaN tolerance or figure, empty tolerances, or a string figure would let every run pass (or crash
    after the whole run): each is one line when the baseline is loaded, before anything runs."""
    path = tmp_path / "base.json"
    path.write_text(json.dumps(_baseline(**doc)))  # json writes NaN/Infinity, as a hand-edited file may hold
    with pytest.raises(RoadpredError) as err:
        gate.load_baseline(path)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_baseline_missing_tolerances_is_refused(tmp_path) -> None:
    base = _baseline()
    del base["tolerances"]
    path = tmp_path / "base.json"
    path.write_text(json.dumps(base))
    with pytest.raises(RoadpredError, match="tolerances"):
        gate.load_baseline(path)


def test_nan_or_non_number_in_results_is_a_regression() -> None:
    base = _baseline()
    (line,) = gate.check(_results(float("nan"), 0.1), base)
    assert "not a finite number" in line
    (line,) = gate.check(_results("0.1", 0.1), base)
    assert "not a finite number" in line
    assert gate.check({"road_course": {"A": {"labels": {"error_m": 3, "failure_rate": 0.1}}}}, base)


def test_gate_cli_refuses_nan_baseline_with_one_line(tmp_path, capsys) -> None:
    results, base = tmp_path / "results.json", tmp_path / "base.json"
    results.write_text(json.dumps(_results(0.5)))
    base.write_text(json.dumps(_baseline(tolerances={"error_m": {"abs": float("nan")}})))
    assert gate_cli.main([str(results), str(base)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nan" in err
