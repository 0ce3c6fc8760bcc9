"""``roadpred run``: the pipeline on a recorded data set, courses as JSON Lines, the bench's figures."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from roadpred.cli import main
from roadpred.dataset.generate import generate
from tests.conftest import ROOT

N_FRAMES = 4


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "ds"
    generate(ROOT / "bench" / "scenes" / "tiny_A.toml", N_FRAMES, out, progress=False)
    return out


def _lines(path):
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def test_courses_and_metrics_are_deterministic_and_scored_as_documented(dataset, tmp_path, capsys):
    for name in ("a", "b"):
        assert main(["run", "--data", str(dataset), "--variant", "no_optical_map", "--out", str(tmp_path / name)]) == 0
    for f in ("courses.jsonl", "metrics.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    assert "metrics.json" in capsys.readouterr().out
    courses = _lines(tmp_path / "a" / "courses.jsonl")
    assert [c["frame"] for c in courses] == list(range(N_FRAMES)) and {c["sequence"] for c in courses} == {0}
    # the 0-30 m figure recomputed by hand from the written courses and the records' truth
    truths = [r["truth"]["road_course"] for r in _lines(dataset / "frames.jsonl")]
    errs = []
    for c, t in zip(courses, truths, strict=True):
        x = np.array(c["lookahead_m"], float)
        assert np.allclose(x, t["x_m"])
        for xi, est, ok, true in zip(x, c["centre"]["lateral_m"], c["centre"]["valid"], t["trajectory"], strict=True):
            if xi < 30 and true is not None:
                # no course yet (no pose before the first GPS fix): "straight ahead", as the bench scores
                errs.append(abs((est if ok else 0.0) - true))
    metrics = json.loads((tmp_path / "a" / "metrics.json").read_text())
    summary = metrics["sequences"]["0"]
    assert summary["frames"] == N_FRAMES and summary["failure_rate"] == 0.0
    assert summary["error_m"]["0-30"] == pytest.approx(np.mean(errs), abs=2e-6)
    assert set(summary) >= {"error_with_fallback_m", "error_lane_centre_m", "stats"}


def test_without_truth_the_courses_are_the_same_and_no_metrics(dataset, tmp_path):
    bare = tmp_path / "bare"
    shutil.copytree(dataset, bare)
    records = _lines(dataset / "frames.jsonl")
    (bare / "frames.jsonl").write_text("".join(json.dumps({k: v for k, v in r.items() if k != "truth"}) + "\n"
                                               for r in records))
    assert main(["run", "--data", str(dataset), "--variant", "lane_based", "--out", str(tmp_path / "t")]) == 0
    assert main(["run", "--data", str(bare), "--variant", "lane_based", "--out", str(tmp_path / "n")]) == 0
    assert (tmp_path / "t" / "courses.jsonl").read_bytes() == (tmp_path / "n" / "courses.jsonl").read_bytes()
    assert (tmp_path / "t" / "metrics.json").is_file() and not (tmp_path / "n" / "metrics.json").exists()


def test_a_users_method_is_scored_with_the_fallback(dataset, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # examples/ importable as in the bench's plugin rule
    out = tmp_path / "p"
    assert main(["run", "--data", str(dataset), "--variant", "python:examples.yaw_rate_course:YawRateCourse",
                 "--out", str(out)]) == 0
    first = _lines(out / "courses.jsonl")[0]
    assert first["variant"].startswith("python:") and "fallback_centre" in first and len(first["centre"]["valid"]) == 101
    assert json.loads((out / "metrics.json").read_text())["sequences"]["0"]["frames"] == N_FRAMES


@pytest.mark.parametrize("args, needle", [
    (["--data", "NOPE", "--variant", "labels"], "no frames.jsonl"),
    (["--data", "DS", "--variant", "bogus"], "--variant bogus: unknown variant; allowed: cnn"),
    (["--data", "DS", "--variant", "labels", "--sequence", "7"], "--sequence 7:"),
    (["--data", "DS", "--variant", "python:no_such_mod:X"], "cannot import no_such_mod"),
])
def test_user_errors_are_one_line(dataset, tmp_path, capsys, args, needle):
    args = [str(dataset) if a == "DS" else str(tmp_path / "missing") if a == "NOPE" else a for a in args]
    assert main(["run", *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("roadpred: error: ") and needle in err and err.count("\n") == 1


def test_a_broken_record_is_one_line(dataset, tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(dataset, bad)
    with (bad / "frames.jsonl").open("a") as f:
        f.write("{not json\n")
    assert main(["run", "--data", str(bad), "--variant", "no_optical_map", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("roadpred: error: ") and f"line {N_FRAMES + 1}: not a frame record" in err
    assert err.count("\n") == 1
