"""Every subcommand against a table of bad inputs: one line on stderr, exit 2, never a traceback.

The cases are those a new user hit on main before the hardening (binary and non-UTF-8 files, an
output path that is a file or cannot be made, names that would escape the output folder, a baseline
that cannot guard, a file-size limit, Ctrl-C and SIGTERM). Data-set and model inputs are in
tests/perception/test_tamper_read.py and tests/dataset/test_tamper.py; the seeded fuzz over
generated files is tests/test_fuzz_cli.py.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from roadpred.cli import main
from tests.conftest import SMALL_CAMERA_SCENE

ROOT = Path(__file__).resolve().parents[1]
TINY_A = ROOT / "bench" / "scenes" / "tiny_A.toml"
BINARY = bytes(range(256)) * 4
LATIN1 = '[scene]\nname = "caf\xe9"\nseed = 1\n'.encode("latin-1")


def _files(tmp: Path) -> dict[str, Path]:
    f = {}
    for name, data in (("binary.toml", BINARY), ("latin1.toml", LATIN1), ("empty.toml", b""),
                       ("a_file", b"x")):
        f[name] = tmp / name
        f[name].write_bytes(data)
    f["dotdot_suite.toml"] = tmp / "dotdot_suite.toml"
    f["dotdot_suite.toml"].write_text(f'[suite]\nname = ".."\nvariants = ["no_optical_map"]\nframes = 2\n'
                                      f'[[scene]]\npath = "{TINY_A.as_posix()}"\n')
    f["dotdot_seq.toml"] = tmp / "dotdot_seq.toml"
    f["dotdot_seq.toml"].write_text(f'[suite]\nname = "s"\nvariants = ["no_optical_map"]\nframes = 2\n'
                                    f'[[scene]]\npath = "{TINY_A.as_posix()}"\nsequence = "../up"\n')
    f["dotdot_scene.toml"] = tmp / "dotdot_scene.toml"
    f["dotdot_scene.toml"].write_text(TINY_A.read_text().replace('name = "tiny_A"', 'name = ".."'))
    base = json.loads((ROOT / "bench" / "baseline_tiny.json").read_text())
    for name, tol in (("nan_tol.json", {"error_m": {"abs": float("nan")}}), ("empty_tol.json", {})):
        f[name] = tmp / name
        f[name].write_text(json.dumps(base | {"tolerances": tol}))
    f["string_figure.json"] = tmp / "string_figure.json"
    bad = json.loads(json.dumps(base))
    bad["road_course"]["A"]["labels"]["error_m"]["0-30"] = "0.1"
    f["string_figure.json"].write_text(json.dumps(bad))
    return f


CASES = [
    # (argv with {placeholders}, words the one line must hold)
    (["preview", "--scene", "{binary.toml}", "--out", "{out}"], ["binary.toml", "not a text file"]),
    (["preview", "--scene", "{latin1.toml}", "--out", "{out}"], ["latin1.toml", "UTF-8"]),
    (["preview", "--scene", "{empty.toml}", "--out", "{out}"], ["empty.toml"]),
    (["preview", "--scene", str(TINY_A), "--no-camera", "--out", "{a_file}"], ["exists and is not a folder"]),
    (["preview", "--scene", str(TINY_A), "--no-camera", "--out", "{a_file}/sub"], ["a_file/sub"]),
    (["preview", "--scene", str(TINY_A), "--no-camera", "--out", "/proc/roadpred-cannot-exist"], ["not writable"]),
    (["preview", "--scene", "{dotdot_scene.toml}", "--scene", str(TINY_A), "--no-camera", "--out", "{out}"],
     ["'..'"]),
    (["bench", "--suite", "{binary.toml}", "--out", "{out}"], ["binary.toml", "not a text"]),
    (["bench", "--suite", "{latin1.toml}", "--out", "{out}"], ["latin1.toml", "UTF-8"]),
    (["bench", "--suite", "{dotdot_suite.toml}"], ["suite.name = '..'", "not usable as a file name"]),
    (["bench", "--suite", "{dotdot_seq.toml}", "--out", "{out}"], ["sequence = '../up'"]),
    (["bench", "--suite", "{dotdot_seq.toml}", "--out", "{a_file}"], ["sequence = '../up'"]),
    (["bench", "--suite", str(ROOT / "bench" / "tiny.toml"), "--out", "{out}", "--check", "{nan_tol.json}"],
     ["tolerances.error_m.abs = nan"]),
    (["bench", "--suite", str(ROOT / "bench" / "tiny.toml"), "--out", "{out}", "--check", "{empty_tol.json}"],
     ["tolerances: expected a non-empty object"]),
    (["bench", "--suite", str(ROOT / "bench" / "tiny.toml"), "--out", "{out}", "--check", "{string_figure.json}"],
     ["road_course.A.labels.error_m[0-30] = '0.1'"]),
    (["bench", "--suite", str(ROOT / "bench" / "tiny.toml"), "--out", "{a_file}"], ["exists and is not a folder"]),
    (["generate", "--scene", "{binary.toml}", "--frames", "2", "--out", "{out}"], ["binary.toml"]),
    (["generate", "--scene", "{latin1.toml}", "--frames", "2", "--out", "{out}"], ["latin1.toml"]),
    (["generate", "--scene", str(TINY_A), "--frames", "2", "--out", "{a_file}"], ["a_file"]),
    (["sweep", "{binary.toml}", "--backend", "sequential", "--out", "{out}"], ["binary.toml"]),
    (["sweep", "{latin1.toml}", "--backend", "sequential", "--out", "{out}"], ["latin1.toml"]),
    (["gate", "{binary.toml}", "{nan_tol.json}"], ["binary.toml"]),
    (["gate", str(ROOT / "bench" / "baseline_tiny.json"), "{nan_tol.json}"], ["nan"]),
    (["gate", str(ROOT / "bench" / "baseline_tiny.json"), "{latin1.toml}"], ["latin1.toml"]),
]


def _fill(arg: str, names: dict[str, str]) -> str:
    for k, v in names.items():
        arg = arg.replace("{" + k + "}", v)
    return arg


@pytest.mark.parametrize(("argv", "words"), CASES, ids=[" ".join(c[0][:3]) for c in CASES])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, argv, words) -> None:
    files = _files(tmp_path)
    names = {k: str(v) for k, v in files.items()} | {"out": str(tmp_path / "out")}
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    code = main([_fill(a, names) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("roadpred: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before  # nothing overwritten
    assert not (tmp_path.parent / "world.json").exists()


def test_preview_with_a_bad_frame_id_in_a_later_scene_writes_nothing(tmp_path, capsys) -> None:
    """Every frame id of every scene is checked before the first file is replaced."""
    short = tmp_path / "short.toml"
    short.write_text(TINY_A.read_text().replace('name = "tiny_A"', 'name = "short"')
                     .replace("length_m = 320.0", "length_m = 200.0"))
    out = tmp_path / "out"
    assert main(["preview", "--scene", str(TINY_A), "--scene", str(short), "--no-camera", "--frame-ids", "0",
                 "--out", str(out)]) == 0
    kept = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    code = main(["preview", "--scene", str(TINY_A), "--scene", str(short), "--no-camera", "--frame-ids", "0,75",
                 "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "out of range for short" in err and err.count("\n") == 1
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == kept


def _limit_file_size(limit: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def test_file_size_limit_is_one_line_and_keeps_earlier_output(tmp_path) -> None:
    """A file-size limit (``ulimit -f``) used to kill the process with SIGXFSZ mid-file: now the write
    fails, the command says which file in one line, exit 2, and the previous complete output stays."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "roadpred.cli", "preview", "--scene", str(TINY_A), "--no-camera",
           "--frame-ids", "0", "--out", str(out)]
    assert subprocess.run(cmd, cwd=ROOT, capture_output=True).returncode == 0
    old = (out / "world.png").read_bytes()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, preexec_fn=_limit_file_size(4096))
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("roadpred: error: ") and r.stderr.count("\n") == 1, r.stderr
    assert "File too large" in r.stderr and "world" in r.stderr
    assert (out / "world.png").read_bytes() == old
    assert not list(out.glob(".*.tmp"))


@pytest.mark.parametrize(("sig", "code", "word"), [(signal.SIGINT, 130, "interrupted"),
                                                   (signal.SIGTERM, 143, "terminated by signal 15")])
def test_interrupt_is_one_line_and_keeps_finished_records(tmp_path, sig, code, word) -> None:
    """Ctrl-C (SIGINT) or SIGTERM during a bench run: one line, exit 130 / 143, no temporary files left,
    and what finished is kept for --resume."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "roadpred.cli", "bench", "--suite", str(ROOT / "bench" / "tiny.toml"),
           "--out", str(out), "--no-report", "--workers", "1"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None and not (out / "sequences" / "A.json").exists():
        time.sleep(0.1)
    time.sleep(0.5)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in err, err
    assert (out / "sequences" / "A.json").is_file()
    assert not list(out.rglob(".*.tmp"))


def _default_sigint() -> None:
    """In the child before exec: SIGINT back to its default, so Python installs its Ctrl-C handler even
    when this test run was started as a background job (which inherits SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="module")
def small_data(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("ctrlc")
    (base / "s.toml").write_text(SMALL_CAMERA_SCENE)
    assert main(["generate", "--scene", str(base / "s.toml"), "--frames", "4", "--out", str(base / "ds")]) == 0
    return base / "ds"


def _interrupt_after(cmd: list[str], started, seconds: float) -> tuple[int, str]:
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not started():
        time.sleep(0.1)
    time.sleep(seconds)
    assert proc.poll() is None, f"{cmd[3]} ended before it could be interrupted: " + " ".join(proc.communicate())
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err


@pytest.mark.slow
def test_ctrl_c_in_train_and_evaluate_is_one_line_exit_130(small_data, tmp_path) -> None:
    """Ctrl-C during training (many steps) and during a slow evaluation (the exact patch-wise network):
    one line, exit 130, and no model or metrics file half written."""
    from roadpred.perception.modelfile import save_model
    from roadpred.perception.network import build_network

    model = tmp_path / "m.pt"
    save_model(model, build_network("topo-5-3-32", generator=0), input_size=(160, 120), card={})
    roadpred = [sys.executable, "-m", "roadpred.cli"]
    out = tmp_path / "trained.pt"
    code, err = _interrupt_after(roadpred + ["train", "--data", str(small_data), "--val-data", str(small_data),
                                             "--out", str(out), "--topology",
                                             "topo-1-1-16", "--steps", "100000", "--lr", "0.01", "--threads", "1"],
                                 lambda: False, 12.0)
    lines = [ln for ln in err.splitlines() if ln.strip() and "--no-verify" not in ln]
    assert code == 130 and lines and "interrupted" in lines[-1] and "Traceback" not in err, err
    assert not out.exists()
    metrics = tmp_path / "m.json"
    code, err = _interrupt_after(roadpred + ["evaluate", "--data", *[str(small_data)] * 400, "--model", str(model),
                                             "--upscale", "nearest", "--out", str(metrics), "--threads", "1"],
                                 lambda: False, 8.0)
    assert code == 130 and "interrupted" in err and "Traceback" not in err, err
    assert not metrics.exists() and not list(tmp_path.glob(".*.tmp"))
