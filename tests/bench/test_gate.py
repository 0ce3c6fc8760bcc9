"""The regression gate: tolerances, missing figures, exit codes (the end-to-end check is in test_runner.py)."""

from __future__ import annotations

import json

from roadpred.bench import gate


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
    assert gate.main([str(results), str(base), "--write-baseline"]) == 0
    assert gate.main([str(results), str(base)]) == 0
    results.write_text(json.dumps(_results(0.5)))
    assert gate.main([str(results), str(base)]) == 1
    assert gate.main([str(results), str(tmp_path / "nope.json")]) == 2
