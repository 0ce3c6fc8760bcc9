"""The wheel works outside the checkout (issue 21).

Builds the wheel from a copy of the package sources, installs it with ``--no-deps`` into a fresh
virtual environment outside the checkout (its dependencies come from this ``.venv`` through a ``.pth``
line, so nothing is downloaded; the editable install's import hook in ``.venv`` is not run by such a
line), and from an empty folder, with the checkout on no path, runs what a new user runs: the
environment without a scene, the default model, the shipped suites by name, the API doctest
(``docs/api.md``), ``roadpred generate`` + ``roadpred run``, and ``roadpred bench --suite tiny`` end to end
with its baseline -- all in ``make test``, as issue 21 asks of CI (the tiny bench reads its frames from the
session's recording cache when an earlier test rendered them).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from tests.conftest import ROOT

TIMEOUT_S = 900


def _in_checkout(path: str) -> bool:
    """Inside the checkout, but not its ``.venv`` (where the dependencies come from)."""
    p = Path(path).resolve()
    return p.is_relative_to(ROOT) and not p.is_relative_to(ROOT / ".venv")


#: appended to a check: every module the process loaded came from outside the checkout
NO_CHECKOUT_MODULES = ("\nimport sys as _s\n"
                       "_bad = sorted(m for m, v in list(_s.modules.items()) if (getattr(v, '__file__', None) or '')"
                       ".startswith(" + repr(str(ROOT) + os.sep) + ") and not v.__file__.startswith("
                       + repr(str(ROOT / ".venv") + os.sep) + "))\n"
                       "assert not _bad, _bad\n")


def _env(venv: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    return env | {"PATH": f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}", "PYTHONNOUSERSITE": "1"}


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path]:
    """``(venv, empty working folder)`` with the freshly built wheel installed."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "roadpred", src / "roadpred", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = base / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(dist),
                    str(src)], check=True, capture_output=True, timeout=TIMEOUT_S, cwd=base)
    wheel = next(dist.glob("roadpred-*.whl"))
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=TIMEOUT_S)
    site = Path(subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    (site / "zz_roadpred_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "-q", "--no-deps",
                    "--no-index", str(wheel)], check=True, capture_output=True, timeout=TIMEOUT_S)
    work = base / "empty"
    work.mkdir()
    return venv, work


def _py(installed, code: str) -> subprocess.CompletedProcess:
    venv, work = installed
    return subprocess.run([str(venv / "bin" / "python"), "-c", code], cwd=work, env=_env(venv), capture_output=True,
                          text=True, timeout=TIMEOUT_S)


def _cli(installed, *args: str) -> subprocess.CompletedProcess:
    venv, work = installed
    return subprocess.run([str(venv / "bin" / "roadpred"), *args], cwd=work, env=_env(venv), capture_output=True,
                          text=True, timeout=TIMEOUT_S)


def test_installed_package_is_the_wheel_and_reads_nothing_of_the_checkout(installed):
    venv, _ = installed
    r = _py(installed, "import json, sys, roadpred, roadpred.resources as res\n"
            "print(json.dumps({'file': roadpred.__file__, 'path': sys.path, 'data': str(res.data_root()),"
            " 'suites': res.shipped_suites(), 'scenes': sorted(p.name for p in res.scenes_dir().glob('*.toml')),"
            " 'typed': (res.data_root().parent / 'py.typed').is_file()}))")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert Path(doc["file"]).is_relative_to(venv) and Path(doc["data"]).is_relative_to(venv)
    assert not [p for p in doc["path"] if p and _in_checkout(p)]
    assert {"quick", "tiny", "full"} <= set(doc["suites"]) and doc["typed"]
    assert {f"{s}.toml" for s in ("A_regular", "B_wet", "C_rain", "D_snow", "E_bad_markings", "train_mix")} \
        <= set(doc["scenes"])


def test_environment_without_a_scene_and_the_default_model(installed):
    r = _py(installed, "import json, gymnasium as gym, roadpred, roadpred.perception.modelfile as mf\n"
            "env = gym.make('roadpred/RuralNight-v0', camera=False)\n"
            "obs, info = env.reset(seed=3)\n"
            "m = roadpred.load_model()\n"
            "print(json.dumps({'scene': env.unwrapped.scene.name, 'obs': sorted(obs), 'size': m.input_size,"
            " 'model': str(mf.DEFAULT_MODEL)}))" + NO_CHECKOUT_MODULES)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["scene"] == "A_regular" and "odometry" in doc["obs"] and doc["size"] == [320, 240]
    assert Path(doc["model"]).is_relative_to(installed[0])


def test_suite_by_name_and_its_errors(installed):
    # a shipped suite by name resolves its scenes inside the package; a wrong name is one line, exit 2
    r = _py(installed, "import roadpred\ns = roadpred.load_suite(roadpred.resolve_suite('quick'))\n"
            "print(len(s.scenes), all(e.path.is_file() for e in s.scenes), s.variants[-1])" + NO_CHECKOUT_MODULES)
    assert r.returncode == 0 and r.stdout.split() == ["5", "True", "cnn:models/default.pt"], r.stderr
    bad = _cli(installed, "bench", "--suite", "nope", "--out", "x")
    assert bad.returncode == 2 and bad.stderr.startswith("roadpred: error: --suite nope: no such file")
    assert "quick" in bad.stderr and bad.stderr.count("\n") == 1


def test_api_doctest_and_run_in_the_installed_package(installed):
    venv, work = installed
    doc = work / "api.md"
    shutil.copy2(ROOT / "docs" / "api.md", doc)
    r = subprocess.run([str(venv / "bin" / "python"), "-m", "doctest", str(doc)], cwd=work, env=_env(venv),
                       capture_output=True, text=True, timeout=TIMEOUT_S)
    assert r.returncode == 0, r.stdout + r.stderr
    # the command line: a data set from a shipped scene by name, then roadpred run on it
    g = _cli(installed, "generate", "--scene", "A_regular", "--frames", "2", "--out", "ds")
    assert g.returncode == 0, g.stderr
    run = _cli(installed, "run", "--data", "ds", "--variant", "no_optical_map", "--out", "out")
    assert run.returncode == 0, run.stderr
    assert len((work / "out" / "courses.jsonl").read_text().splitlines()) == 2


def test_bench_tiny_from_the_wheel(installed):
    """Issue 21's CI check: the tiny suite from the installed wheel, gated against its shipped baseline. Its
    frames come from the session's recording cache when an earlier test rendered them (same code bytes, same
    GL driver), so this costs the estimators, not the renderer."""
    baseline = _py(installed, "import roadpred; print(roadpred.data_path('bench/baseline_tiny.json'))").stdout.strip()
    assert Path(baseline).is_relative_to(installed[0]) and Path(baseline).is_file()
    r = _cli(installed, "bench", "--suite", "tiny", "--out", "tiny", "--check", baseline)
    assert r.returncode == 0, r.stderr
    results = json.loads((installed[1] / "tiny" / "results.json").read_text())
    assert results["suite"] == "tiny" and set(results["sequences"]) == {"A", "D"}
