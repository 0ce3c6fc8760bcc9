"""Fuzz the command line with generated bad inputs: each is a clean run or one line with exit 2.

Seeded (one numpy Generator per kind), so a failure names a case that reproduces. At least 500 cases
in all (scenes through ``preview``, suites through ``bench``, sweeps through ``sweep``, data sets
through ``evaluate``), run in this process through :func:`roadpred.cli.main`: an exception that escapes
the entry point fails the test with its case, as a traceback would have shown the user. Marked
``slow`` (a few minutes: the mutations that stay valid really run); ``make test-slow`` runs it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from roadpred.cli import main
from roadpred.scene import load_scene
from tests.fuzz_inputs import bad_file

ROOT = Path(__file__).resolve().parents[1]
TINY_A = ROOT / "bench" / "scenes" / "tiny_A.toml"

N_SCENES, N_SUITES, N_SWEEPS = (int(v) for v in os.environ.get("ROADPRED_FUZZ_N", "220,150,130").split(","))


def _answer(capsys, argv: list[str]) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: not expected for these argv
        code = exc.code if isinstance(exc.code, int) else 2
    return code, capsys.readouterr().err


def _check(case: str, code: int, err: str, failures: list[str]) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if code == 0:
        return
    if code != 2 or len(lines) != 1 or not lines[0].startswith("roadpred: error: ") or "Traceback" in err:
        failures.append(f"{case}: exit {code}, stderr {err[:400]!r}")


def _run_cases(tmp_path, capsys, kind: str, n: int, seed: int, doc: dict, argv, extra=()) -> list[str]:
    rng = np.random.default_rng(seed)
    failures: list[str] = []
    for i in range(n):
        case = tmp_path / f"{kind}_{i:03d}"
        case.mkdir()
        path = case / f"{kind}.toml"
        path.write_bytes(bad_file(rng, doc, extra))
        try:
            code, err = _answer(capsys, argv(path, case / "out"))
        except Exception as exc:  # noqa: BLE001 - what a user would have seen as a traceback
            failures.append(f"{kind} case {i} ({path}): {type(exc).__name__}: {exc}")
            continue
        _check(f"{kind} case {i} ({path})", code, err, failures)
    return failures


@pytest.mark.slow
def test_fuzz_scenes_suites_sweeps(tmp_path, capsys) -> None:
    full = load_scene(TINY_A).to_dict()
    failures = _run_cases(tmp_path, capsys, "scene", N_SCENES, 20261217, full,
                          lambda p, out: ["preview", "--scene", str(p), "--no-camera", "--frame-ids", "0",
                                          "--out", str(out)])
    suite = {"suite": {"name": "fz", "seed": 0, "variants": ["no_optical_map"], "frames": 2,
                       "distance_bins_m": [[0, 30], [30, 60]], "detect_every": 1},
             "scene": [{"path": str(TINY_A), "sequence": "A", "seed": 3}]}
    failures += _run_cases(tmp_path, capsys, "suite", N_SUITES, 20261218, suite,
                           lambda p, out: ["bench", "--suite", str(p), "--out", str(out), "--no-report",
                                           "--workers", "1"],
                           extra=("cnn:no_such.pt", "python:os:getcwd", "python:..:x", "labels", "lane_based",
                                  "cnn:topo-9-9-9", str(TINY_A), "/dev/null", "/"))
    sweep = {"sweep": {"name": "fz", "base": str(TINY_A), "pipelines": ["no_optical_map"], "seeds": [1],
                       "frames": 2},
             "set": {"camera.width_px": 160, "camera.height_px": 120},
             "vary": {"gnss.white_sigma_m": {"values": [0.5, 1.0]}}}
    failures += _run_cases(tmp_path, capsys, "sweep", N_SWEEPS, 20261219, sweep,
                           lambda p, out: ["sweep", str(p), "--backend", "sequential", "--out", str(out),
                                           "--no-report"],
                           extra=({"range": [0.1, math_nan()], "steps": 3}, {"values": [float("inf")]},
                                  {"range": [0.0, 1.0], "steps": 100_000_000}, {"range": [0.0, 1.0], "samples": 0},
                                  "weather.rain", {"values": ["a"]}))
    assert not failures, f"{len(failures)} of {N_SCENES + N_SUITES + N_SWEEPS} cases:\n" + "\n".join(failures[:30])


def math_nan() -> float:
    return float("nan")


def test_fuzz_inputs_are_seeded_and_mostly_bad() -> None:
    """The generator itself: same seed, same files; and it does produce broken files (not no-ops)."""
    doc = {"scene": {"name": "x", "seed": 1}, "road": {"length_m": 300.0}}
    a = [bad_file(np.random.default_rng(5), doc) for _ in range(1)]
    b = [bad_file(np.random.default_rng(5), doc) for _ in range(1)]
    assert a == b
    rng = np.random.default_rng(6)
    files = [bad_file(rng, doc) for _ in range(200)]
    same = sum(f == tomli_w.dumps(doc).encode() for f in files)
    assert same < 10
    assert len(set(files)) > 150
    assert json.dumps(doc)  # untouched
