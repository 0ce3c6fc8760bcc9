"""Command line: preview output, byte-identical across processes, clear one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from roadpred.cli import build_parser, main
from tests.conftest import ROOT, SCENES

SHORT = """[scene]
name = "short"
seed = 77
[road]
length_m = 400.0
[traffic]
oncoming_per_km = 6.0
"""


def _run(*args: str, cwd=ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "roadpred.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def short_scene(tmp_path_factory):
    p = tmp_path_factory.mktemp("scene") / "short.toml"
    p.write_text(SHORT)
    return p


def test_preview_is_byte_identical_in_two_processes_and_seed_changes_it(short_scene, tmp_path):
    outs = []
    for name, seed in (("a", None), ("b", None), ("c", "78")):
        args = ["preview", "--scene", str(short_scene), "--frame-ids", "0,50", "--out", str(tmp_path / name)]
        if seed:
            args += ["--seed", seed]
        r = _run(*args)
        assert r.returncode == 0, r.stderr
        outs.append(((tmp_path / name / "world.json").read_bytes(), (tmp_path / name / "world.png").read_bytes(),
                     (tmp_path / name / "frame_000050_nir.png").read_bytes(),
                     (tmp_path / name / "frame_000050_overlay.png").read_bytes()))
    assert outs[0] == outs[1]
    assert outs[0][0] != outs[2][0] and outs[0][1] != outs[2][1] and outs[0][2] != outs[2][2]
    data = json.loads(outs[0][0])
    for key in ("length_m", "min_radius_m", "n_frames", "counts_per_class", "seed", "sha256"):
        assert key in data
    assert data["seed"] == 77 and json.loads(outs[2][0])["seed"] == 78
    assert outs[0][1][:8] == b"\x89PNG\r\n\x1a\n"
    course = data["frames"]["50"]["road_course"]
    assert len(course["x_m"]) == 101 and len(course["left_border"]) == 101


@pytest.mark.parametrize(
    "args, needle",
    [
        (["preview", "--scene", "nope.toml", "--out", "X"], "nope.toml: no such file"),
        (["preview", "--scene", str(SCENES / "A_regular.toml"), "--frame-ids", "0,99999", "--out", "X"],
         "out of range for A_regular"),
        (["preview", "--out", "X"], "give --scene"),
    ],
)
def test_user_errors_are_one_line_exit_2_no_traceback(args, needle, tmp_path, capsys):
    args = [a if a != "X" else str(tmp_path / "out") for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert err.strip().count("\n") == 0


def test_bad_scene_value_exits_2_and_keeps_existing_output(tmp_path, short_scene):
    out = tmp_path / "out"
    assert main(["preview", "--scene", str(short_scene), "--frame-ids", "0", "--out", str(out)]) == 0
    before = (out / "world.json").read_bytes()
    bad = tmp_path / "bad.toml"
    bad.write_text(SHORT.replace("length_m = 400.0", "length_m = 400.0\nlane_width_m = 9.0"))
    r = _run("preview", "--scene", str(bad), "--out", str(out))
    assert r.returncode == 2
    assert "road.lane_width_m = 9.0" in r.stderr and "Traceback" not in r.stderr
    assert (out / "world.json").read_bytes() == before


def test_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["preview", "--frame-ids", "a,b", "--out", "x"])
    assert info.value.code == 2
    assert "comma-separated non-negative integers" in capsys.readouterr().err


def test_every_command_explains_itself():
    parser = build_parser()
    assert "road-course prediction" in parser.format_help()
    r = _run("--help")
    assert r.returncode == 0 and "preview" in r.stdout
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in sub.choices:
        r = _run(name, "--help")
        assert r.returncode == 0 and len(r.stdout) > 200, name


def test_python_dash_m_roadpred_is_the_cli(tmp_path):
    r = subprocess.run([sys.executable, "-m", "roadpred", "gate", str(tmp_path / "r.json"), str(tmp_path / "b.json")],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("roadpred: error: ") and r.stderr.count("\n") == 1
    r = subprocess.run([sys.executable, "-m", "roadpred", "--help"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and all(c in r.stdout for c in ("run", "gate", "bench", "export-lanes"))


def test_gl_flag_means_the_gl_backend_everywhere_and_backend_is_its_old_alias_in_bench():
    from roadpred.cli.bench import build_parser as bench_parser
    from roadpred.cli.sweep import build_parser as sweep_parser

    assert bench_parser().parse_args(["--gl", "osmesa"]).backend == "osmesa"
    assert bench_parser().parse_args(["--backend", "osmesa"]).backend == "osmesa"  # deprecated spelling
    assert sweep_parser().parse_args(["weather", "--gl", "osmesa"]).gl == "osmesa"
    gen = build_parser().parse_args(["generate", "--scene", "A_regular", "--frames", "1", "--out", "x", "--gl", "osmesa"])
    assert gen.gl == "osmesa" and gen.backend is None  # --backend there: the task backend


@pytest.mark.parametrize("args, needle", [
    (["bench", "--suite", "no_such_suite"], "--suite no_such_suite: no such file, nor a shipped suite"),
    (["sweep", "no_such_sweep"], "sweep no_such_sweep: no such file, nor a shipped sweep"),
    (["generate", "--scene", "B_dry", "--frames", "1", "--out", "X"], "--scene B_dry: no such file, nor a shipped scene"),
])
def test_shipped_names_and_one_error_prefix(args, needle, tmp_path, capsys):
    args = [a if a != "X" else str(tmp_path / "out") for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"roadpred: error: {needle}") and err.count("\n") == 1
    assert "A_regular" in err or "quick" in err or "weather" in err  # the shipped names are listed
