"""Your own method in the bench: the worked example end to end, the hidden fallback, bad plugins."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from roadpred.bench.plugins import MethodCourse, as_course, check_spec, load_method
from roadpred.bench.runner import run_suite
from roadpred.bench.suite import load_suite
from roadpred.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
SPEC = "python:examples.yaw_rate_course:YawRateCourse"


def _suite(tmp_path: Path, variants: list[str]) -> Path:
    path = tmp_path / "suite.toml"
    path.write_text(f'[suite]\nname = "p"\nvariants = {json.dumps(variants)}\nframes = 30\n'
                    f'[[scene]]\npath = "{(ROOT / "bench/scenes/tiny_A.toml").as_posix()}"\nsequence = "A"\n')
    return path


def test_worked_example_is_scored_like_a_builtin(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)
    results = run_suite(load_suite(ROOT / "bench" / "tiny_plugin.toml"), tmp_path, show_progress=False)
    got = results["road_course"]["A"]
    baseline = json.loads((ROOT / "bench" / "baseline_tiny.json").read_text())["road_course"]["A"]
    assert got["no_optical_map"]["error_m"] == baseline["no_optical_map"]["error_m"]
    s = got[SPEC]
    assert s["failure_rate"] == 0.0 and s["frames"] == got["no_optical_map"]["frames"]
    assert 0.0 < s["error_m"]["0-30"] < 0.2  # the circle of the odometry is good near the car


def test_fallback_without_no_optical_map_is_the_digital_course(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)
    alone = run_suite(load_suite(_suite(tmp_path, [SPEC])), tmp_path / "a", show_progress=False)
    both = run_suite(load_suite(_suite(tmp_path, ["no_optical_map", SPEC])), tmp_path / "b", show_progress=False)
    assert list(alone["road_course"]["A"]) == [SPEC]
    assert alone["road_course"]["A"][SPEC] == both["road_course"]["A"][SPEC]
    assert not (tmp_path / "a" / "overlays" / "A.png").exists()  # needs_images = False: nothing rendered


@pytest.mark.parametrize(("spec", "expected"), [
    ("python:no_such_module_xyz:M", "cannot import no_such_module_xyz"),
    ("python:json:NoSuchName", "has no class or factory 'NoSuchName'"),
    ("python:collections:OrderedDict", "has no reset(info, lookahead_m) and step(frame)"),
])
def test_bad_plugin_gives_one_line(spec, expected) -> None:
    with pytest.raises(ConfigError, match=re.escape(expected)) as err:
        load_method(spec, "suite.toml")
    assert "\n" not in str(err.value) and "suite.toml" in str(err.value)


def test_plugin_spec_format() -> None:
    assert check_spec("python:a.b:C") == ("a.b", "C")
    for bad in ("python:a.b", "python::C", "python:a b:C"):
        with pytest.raises(ConfigError, match="python:<package.module>:<Name>"):
            check_spec(bad)


def test_as_course_validates_shapes_and_marks_empty_as_failed() -> None:
    c = as_course((np.array([0.0, np.nan, 1.0]), np.array([True, True, False])), 3)
    assert c.valid.tolist() == [True, False, False] and not c.failed
    assert as_course(MethodCourse(np.zeros(3), np.zeros(3, bool)), 3).failed
    with pytest.raises(ValueError, match="shape"):
        as_course((np.zeros(2), np.ones(2, bool)), 3)
    with pytest.raises(ValueError, match="MethodCourse"):
        as_course(np.zeros(3), 3)


def test_method_option_adds_the_plugin_on_the_command_line(tmp_path, monkeypatch, capsys) -> None:
    """`roadpred bench --method python:...` scores the method like one named in the suite."""
    from roadpred.cli import main

    monkeypatch.chdir(ROOT)
    suite = _suite(tmp_path, ["no_optical_map"])
    assert main(["bench", "--suite", str(suite), "--out", str(tmp_path / "cli"), "--no-report", "--method", SPEC]) == 0
    cli = json.loads((tmp_path / "cli" / "results.json").read_text())["road_course"]["A"]
    named = run_suite(load_suite(_suite(tmp_path, ["no_optical_map", SPEC])), tmp_path / "named", show_progress=False)
    assert cli == named["road_course"]["A"]


@pytest.mark.parametrize(("method", "expected"), [
    ("lane_based", "expected python:<package.module>:<Name>"),
    ("python:no_such_module_xyz:M", "cannot import no_such_module_xyz"),
    ("python:examples.yaw_rate_course:YawRateCourse", "already runs this variant"),
])
def test_method_option_refuses_bad_methods_in_one_line(tmp_path, monkeypatch, capsys, method, expected) -> None:
    from roadpred.cli import main

    monkeypatch.chdir(ROOT)
    suite = _suite(tmp_path, ["no_optical_map", SPEC])
    args = ["bench", "--suite", str(suite), "--out", str(tmp_path / "o"), "--method", method]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1
