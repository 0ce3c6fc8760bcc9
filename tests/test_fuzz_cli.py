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
import re
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from roadpred.cli import main
from roadpred.scene import load_scene
from tests.conftest import SMALL_CAMERA_SCENE
from tests.fuzz_inputs import bad_file

ROOT = Path(__file__).resolve().parents[1]
TINY_A = ROOT / "bench" / "scenes" / "tiny_A.toml"

#: the one error line of any subcommand (``roadpred: error:`` or ``roadpred evaluate: error:``)
ONE_LINE = re.compile(r"^roadpred( [a-z-]+)?: error: \S")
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
    if code != 2 or len(lines) != 1 or not ONE_LINE.match(lines[0]) or "Traceback" in err:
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


N_DATA = int(os.environ.get("ROADPRED_FUZZ_DATA_N", "160"))


def _mutate_json_file(rng: np.random.Generator, path: Path) -> None:
    from tests.fuzz_inputs import BAD_VALUES, mutate_bytes, mutate_doc

    data = path.read_bytes()
    if rng.random() < 0.3:
        path.write_bytes(mutate_bytes(rng, data))
        return
    doc = json.loads(data)
    if not isinstance(doc, dict):
        doc = {"x": doc}
    bad = mutate_doc(rng, doc, ("labels/../../etc/passwd", "/etc/passwd", "images/000000_nir.png", [160, 120]))
    path.write_text(json.dumps(bad if rng.random() < 0.9 else BAD_VALUES[int(rng.integers(len(BAD_VALUES)))]))


def _mutate_jsonl(rng: np.random.Generator, path: Path) -> None:
    from tests.fuzz_inputs import mutate_bytes, mutate_doc

    lines = path.read_text(encoding="utf-8").splitlines()
    op = int(rng.integers(4))
    i = int(rng.integers(len(lines)))
    if op == 0:
        path.write_bytes(mutate_bytes(rng, path.read_bytes()))
        return
    if op == 1:
        del lines[i]
    elif op == 2:
        lines.insert(i, lines[i])
    else:
        lines[i] = json.dumps(mutate_doc(rng, json.loads(lines[i]),
                                         ("../x.png", "/etc/passwd", "images/000001_nir.png", -5)))
    path.write_text("".join(line + "\n" for line in lines), encoding="utf-8")


def _mutate_png(rng: np.random.Generator, path: Path) -> None:
    import cv2

    from tests.fuzz_inputs import mutate_bytes

    op = int(rng.integers(3))
    if op == 0:
        path.write_bytes(mutate_bytes(rng, path.read_bytes()))
        return
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if op == 1:
        image = cv2.resize(image, (int(rng.integers(1, 300)), int(rng.integers(1, 300))))
    else:
        image = np.full_like(image, int(rng.integers(0, 256)))
    ok, buf = cv2.imencode(".png", image)
    path.write_bytes(buf.tobytes())


@pytest.mark.slow
def test_fuzz_data_sets_through_evaluate(tmp_path, capsys) -> None:
    """Damaged copies of a generated data set (records, calibration, manifest, map, images) through
    ``roadpred evaluate``, half of them with ``--no-verify`` so the damage reaches the readers."""
    import shutil

    from roadpred.perception.modelfile import save_model
    from roadpred.perception.network import build_network

    scene = tmp_path / "fz.toml"
    scene.write_text(SMALL_CAMERA_SCENE)
    clean = tmp_path / "clean"
    assert main(["generate", "--scene", str(scene), "--frames", "3", "--out", str(clean)]) == 0
    model = tmp_path / "m.pt"
    save_model(model, build_network("topo-1-1-16", generator=0), input_size=(160, 120), card={})
    capsys.readouterr()
    rng = np.random.default_rng(20261220)
    targets = ["frames.jsonl", "calib.json", "manifest.json", "map.json", "labels/000001_label.png",
               "images/000000_nir.png", "depth/000002_depth.png"]
    failures: list[str] = []
    for i in range(N_DATA):
        root = tmp_path / f"ds_{i:03d}"
        shutil.copytree(clean, root)
        target = targets[int(rng.integers(len(targets)))]
        path = root / target
        if target.endswith(".png"):
            _mutate_png(rng, path)
        elif target.endswith(".jsonl"):
            _mutate_jsonl(rng, path)
        else:
            _mutate_json_file(rng, path)
        argv = ["evaluate", "--data", str(root), "--model", str(model), "--out", str(root / "m.json")]
        if rng.random() < 0.5:
            argv.append("--no-verify")
        try:
            code, err = _answer(capsys, argv)
        except Exception as exc:  # noqa: BLE001
            failures.append(f"data case {i} ({target}, {argv[-1]}): {type(exc).__name__}: {exc}")
            continue
        err = "\n".join(ln for ln in err.splitlines() if "--no-verify" not in ln or "error" in ln)
        _check(f"data case {i} ({target}, {argv[-1]})", code, err, failures)
        shutil.rmtree(root)
    assert not failures, f"{len(failures)} of {N_DATA} cases:\n" + "\n".join(failures[:30])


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
