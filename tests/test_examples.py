"""Every example in examples/ runs, on tiny inputs (a 4-frame data set of the tiny A road)."""

from __future__ import annotations

import csv
import importlib.util
import json
import math

import pytest

from roadpred.cli import main
from roadpred.dataset.generate import generate
from tests.conftest import ROOT

EXAMPLES = ROOT / "examples"


def _example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("examples") / "ds"
    generate(ROOT / "bench" / "scenes" / "tiny_A.toml", 4, out, progress=False)
    return out


def test_plugin_example_in_the_bench(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)  # the suite names examples.yaw_rate_course, importable from the root
    out = tmp_path / "bench"
    assert main(["bench", "--suite", "examples/tiny_plugin.toml", "--out", str(out), "--no-report", "--workers", "1"]) == 0
    results = json.loads((out / "results.json").read_text())
    course = results["road_course"]["A"]["python:examples.yaw_rate_course:YawRateCourse"]
    assert course["frames"] > 50 and math.isfinite(course["error_m"]["0-30"])


def test_custom_sweep_example(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    out = tmp_path / "sweep"
    assert main(["sweep", "examples/my_sweep.toml", "--backend", "sequential", "--out", str(out)]) == 0
    with (out / "rows.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"} and (out / "report.md").is_file()


def test_gym_loop_example():
    summary = _example("gym_loop").run(steps=8, seed=1)
    assert summary["steps"] == 8 and summary["episodes"] >= 1 and summary["return"] <= 0.0


def test_train_own_segmenter_example_learns(dataset):
    net, stats = _example("train_own_segmenter").train([dataset], steps=12, resolution=(80, 60))
    assert stats["frames"] == 4 and stats["accuracy_after"] > stats["accuracy_before"] + 0.1


def test_run_pipeline_on_dataset_example(dataset):
    rows = _example("run_pipeline_on_dataset").run(dataset, "lane_based")
    assert [r["frame"] for r in rows] == [0, 1, 2, 3]
    assert all(r["truth_20m"] is not None for r in rows)
    assert any(r["centre_20m"] is not None and abs(r["centre_20m"] - r["truth_20m"]) < 1.0 for r in rows)
