"""The scripts of benchmarks/ and analysis/ (run as ``python -m benchmarks.<name>``, ``python -m analysis.<name>``).

Fast: every script imports, has ``main(argv)``, patches no ``sys.path``, imports nothing of ``tests``
(and the package nothing of the scripts), and has a smoke test here. Slow (``make test-slow``): each
script's ``main`` on the smallest inputs it takes (a 300 m road seen by a 160x120 camera, a few frames),
checking that it finishes with status 0 and writes what it says it writes; no figure is checked.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import math

import cv2
import numpy as np
import pytest

from benchmarks.common import versus_floor
from roadpred.dataset.generate import generate
from tests.conftest import ROOT

FOLDERS = ("benchmarks", "analysis")
SCRIPTS = sorted(f"{folder}.{p.stem}" for folder in FOLDERS for p in (ROOT / folder).glob("*.py")
                 if p.stem not in ("__init__", "common"))
#: the smoke scene: a short road, a small camera (every frame is cheap to simulate and render)
SMOKE_SCENE = """[scene]
name = "smoke"
seed = 7
[road]
length_m = 300.0
[camera]
width_px = 160
height_px = 120
"""


def _smoke_tests() -> set[str]:
    """The scripts this module has a smoke test for (``test_<folder>_<name>``)."""
    names = {n for n in globals() if n.startswith("test_")}
    return {s for s in SCRIPTS if "test_" + s.replace(".", "_") in names}


@pytest.mark.parametrize("name", SCRIPTS)
def test_script_imports_and_has_a_main(name) -> None:
    module = importlib.import_module(name)
    assert callable(getattr(module, "main", None)), f"{name} has no main()"
    assert "argv" in inspect.signature(module.main).parameters, f"{name}.main takes no argv"


def _imported_modules(path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.lineno, "." * node.level + (node.module or "")))
    return out


def test_scripts_patch_no_sys_path_and_import_nothing_of_tests() -> None:
    bad = []
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).glob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            rel = path.relative_to(ROOT)
            bad += [f"{rel}:{n.lineno}: sys.path" for n in ast.walk(tree) if isinstance(n, ast.Attribute)
                    and n.attr == "path" and isinstance(n.value, ast.Name) and n.value.id == "sys"]
            bad += [f"{rel}:{line}: imports {m}" for line, m in _imported_modules(path)
                    if m.startswith(".") or m.split(".")[0] == "tests"]
    assert bad == []


def test_the_package_imports_nothing_of_the_scripts_or_the_tests() -> None:
    bad = [f"{p.relative_to(ROOT)}:{line}: {m}" for p in sorted((ROOT / "roadpred").rglob("*.py"))
           for line, m in _imported_modules(p) if m.split(".")[0] in (*FOLDERS, "tests")]
    assert bad == []


def test_every_script_has_a_smoke_test() -> None:
    assert set(SCRIPTS) - _smoke_tests() == set()


def test_versus_floor_gives_the_ratio_and_refuses_a_bad_time() -> None:
    assert versus_floor(0.003, 0.001, "a copy") == {"measured_ms": 3.0, "floor_ms": 1.0, "ratio": 3.0, "floor": "a copy"}
    for measured, floor in ((0.003, 0.0), (float("nan"), 0.001), (0.003, -1.0), (True, 0.001)):
        with pytest.raises(ValueError, match="finite time > 0"):
            versus_floor(measured, floor, "a copy")
    with pytest.raises(ValueError, match="what"):
        versus_floor(0.003, 0.001, "")


def _check_host_and_floor(result: dict) -> None:
    """The machine block and the measured floor(s) every benchmark writes (benchmarks/common.py): the keys
    are there and each ratio is a finite positive number (no timing is checked, nor ratio > 1)."""
    host = result["host"]
    assert {"date_utc", "platform", "cpus", "load_avg_1min_start", "load_avg_1min_end", "matmul"} <= set(host)
    assert all(host["matmul_gflops_float32"][k] > 0 for k in ("before", "after"))
    floors, todo = [], [result["versus_floor"]]
    while todo:  # one versus_floor dict, or names -> (names ->) such dicts
        d = todo.pop()
        floors += [d] if "ratio" in d else []
        todo += [] if "ratio" in d else list(d.values())
    assert floors
    for vs in floors:
        assert math.isfinite(vs["ratio"]) and vs["ratio"] > 0 and vs["floor"], vs
        assert vs["measured_ms"] > 0 and vs["floor_ms"] > 0, vs


# --- smoke tests (slow) ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def smoke_scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("scripts") / "smoke.toml"
    path.write_text(SMOKE_SCENE, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def smoke_dataset(smoke_scene, tmp_path_factory):
    """A data set of the smoke scene: 8 frames, one sequence."""
    out = tmp_path_factory.mktemp("scripts") / "ds"
    generate(smoke_scene, 8, out, progress=False)
    return out


@pytest.fixture
def smoke_suite(smoke_scene, tmp_path):
    path = tmp_path / "suite.toml"
    path.write_text(f'[suite]\nname = "smoke"\nvariants = ["labels"]\nframes = 3\n'
                    f'[[scene]]\npath = "{smoke_scene.as_posix()}"\nsequence = "S"\n', encoding="utf-8")
    return path


@pytest.fixture
def torch_threads():
    """Scripts that set torch's thread count set it for this whole test process: put it back."""
    import torch

    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def _main(name: str):
    return importlib.import_module(name).main


def _json(path):
    return json.loads(path.read_text(encoding="utf-8"))


@pytest.mark.slow
def test_benchmarks_perf_cache(smoke_suite, tmp_path) -> None:
    out = tmp_path / "cache.json"
    assert _main("benchmarks.perf_cache")(["--suite", str(smoke_suite), "--json", str(out)]) == 0
    result = _json(out)
    assert result["results_identical"] and result["runs"]["cold"]["frames"] == 3
    _check_host_and_floor(result)


@pytest.mark.slow
def test_benchmarks_perf_cnn(tmp_path, torch_threads) -> None:
    md, out = tmp_path / "perf_cnn.md", tmp_path / "perf_cnn.json"
    args = ["--topologies", "topo-1-1-16", "--height", "48", "--width", "64", "--repeats", "1",
            "--patch-pixels", "16", "--threads", "1", "--markdown", str(md), "--json", str(out)]
    assert _main("benchmarks.perf_cnn")(args) == 0
    assert "| topo-1-1-16 |" in md.read_text(encoding="utf-8")
    result = _json(out)
    _check_host_and_floor(result)
    assert list(result["versus_floor"]) == ["topo-1-1-16"]
    # --strided-cost: a dense and a strided evaluation of one set, side by side
    metrics = {"mcc": 0.9, "acc": 0.95, "iu_global": 0.8, "iu_road": 0.85, "iu_vehicle": None}
    for name, mode in (("eval_A", "dense"), ("strided_eval_A", "strided")):
        (tmp_path / f"{name}.json").write_text(json.dumps(
            {"inference": mode, "n_frames": 2, "model": {"topology": "topo-1-1-16"}, **metrics}), encoding="utf-8")
    assert _main("benchmarks.perf_cnn")(["--strided-cost", str(tmp_path)]) == 0
    assert list(_json(tmp_path / "strided_cost.json")) == ["A"]


@pytest.mark.slow
def test_benchmarks_perf_fusion(capsys, tmp_path) -> None:
    out = tmp_path / "fusion.json"
    assert _main("benchmarks.perf_fusion")(["--frames", "6", "--width", "160", "--height", "120",
                                            "--json", str(out)]) == 0
    assert "ego-lane centre error 0-30 m" in capsys.readouterr().out
    _check_host_and_floor(_json(out))


@pytest.mark.slow
def test_benchmarks_perf_generate(smoke_scene, tmp_path) -> None:
    out = tmp_path / "generate.json"
    assert _main("benchmarks.perf_generate")(["--scene", str(smoke_scene), "--frames", "2", "--json", str(out)]) == 0
    result = _json(out)
    assert {"workers_1", "workers_2"} <= set(result)
    _check_host_and_floor(result)


@pytest.mark.slow
def test_benchmarks_perf_gpu(tmp_path, capsys, torch_threads) -> None:
    import torch

    md, out = tmp_path / "perf_gpu.md", tmp_path / "perf_gpu.json"
    args = ["--topologies", "topo-1-1-16", "--height", "48", "--width", "64", "--repeats", "1",
            "--patch-pixels", "16", "--batches", "1", "--markdown", str(md), "--json", str(out)]
    if not torch.cuda.is_available():  # the CPU build: one line, status 2
        assert _main("benchmarks.perf_gpu")(args) == 2
        err = capsys.readouterr().err
        assert err.startswith("perf_gpu: ") and err.count("\n") == 1
        return
    assert _main("benchmarks.perf_gpu")(args) == 0
    assert "| topo-1-1-16 |" in md.read_text(encoding="utf-8")
    _check_host_and_floor(_json(out))


@pytest.mark.slow
def test_benchmarks_perf_lanes(smoke_dataset, capsys, tmp_path) -> None:
    out = tmp_path / "lanes.json"
    assert _main("benchmarks.perf_lanes")([str(smoke_dataset), "--json", str(out)]) == 0
    assert str(smoke_dataset) in capsys.readouterr().out
    result = _json(out)
    _check_host_and_floor(result)
    assert list(result["versus_floor"]) == [str(smoke_dataset)]


@pytest.mark.slow
def test_benchmarks_perf_matching(capsys, tmp_path) -> None:
    out = tmp_path / "matching.json"
    assert _main("benchmarks.perf_matching")(["--particles", "50", "--repeat", "2", "--json", str(out)]) == 0
    assert "50 particles" in capsys.readouterr().out
    _check_host_and_floor(_json(out))


@pytest.mark.slow
def test_benchmarks_perf_nir(smoke_scene, tmp_path) -> None:
    out = tmp_path / "nir.json"
    args = ["--scene", str(smoke_scene), "--frames", "1", "--warmup", "0", "--json", str(out)]
    assert _main("benchmarks.perf_nir")(args) == 0
    result = _json(out)
    assert result["size_px"] == [160, 120] and result["equivalence_gl_vs_numpy"]["frames"] == 1
    _check_host_and_floor(result)


@pytest.mark.slow
def test_benchmarks_perf_optics(tmp_path) -> None:
    out = tmp_path / "optics.json"
    assert _main("benchmarks.perf_optics")(["--width", "64", "--height", "48", "--repeats", "1",
                                            "--json", str(out)]) == 0
    result = _json(out)
    assert result["image_px"] == [64, 48]
    _check_host_and_floor(result)


@pytest.mark.slow
def test_benchmarks_perf_pipeline(smoke_dataset, tmp_path) -> None:
    out = tmp_path / "pipeline.json"
    assert _main("benchmarks.perf_pipeline")(["--dataset", str(smoke_dataset), "--json", str(out)]) == 0
    result = _json(out)
    assert {"none", "labels", "lane_based"} <= set(result) and result["none"]["frames"] == 8
    _check_host_and_floor(result)


@pytest.mark.slow
def test_benchmarks_perf_render_smoke(tmp_path) -> None:
    out = tmp_path / "render.json"
    assert _main("benchmarks.perf_render_smoke")(["--width", "64", "--height", "48", "--repeats", "1",
                                                  "--warmup", "0", "--json", str(out)]) == 0
    result = _json(out)
    assert set(result["passes"]) == {"flat", "lit", "lit_spot_shadows", "segmentation", "depth_only"}
    _check_host_and_floor(result)
    assert set(result["versus_floor"]) == set(result["passes"])


@pytest.mark.slow
def test_benchmarks_perf_resampling(capsys, tmp_path) -> None:
    out = tmp_path / "resampling.json"
    assert _main("benchmarks.perf_resampling")(["--particles", "100", "--repeats", "20", "--json", str(out)]) == 0
    assert "N=100" in capsys.readouterr().out
    _check_host_and_floor(_json(out))


@pytest.mark.slow
def test_benchmarks_perf_sweep(smoke_scene, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)  # the script works from the repository root; put the test's folder back after
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f'[sweep]\nname = "smoke"\nbase = "{smoke_scene.as_posix()}"\npipelines = ["no_optical_map"]\n'
                     'seeds = [1]\nframes = 2\n[vary."map.noise_m"]\nvalues = [0.5, 1.0]\n', encoding="utf-8")
    out = tmp_path / "sweep.json"
    args = ["--sweep", str(sweep), "--frames", "2", "--pipelines", "no_optical_map", "--backends", "processes",
            "--json", str(out)]
    assert _main("benchmarks.perf_sweep")(args) == 0
    result = _json(out)
    assert result["tasks"] == 2 and result["rows_identical"]
    _check_host_and_floor(result)
    assert list(result["versus_floor"]) == ["processes"]


@pytest.mark.slow
def test_benchmarks_perf_upscale(tmp_path, torch_threads) -> None:
    md, out = tmp_path / "upscale.md", tmp_path / "upscale.json"
    assert _main("benchmarks.perf_upscale")(["--topologies", "topo-1-1-16", "--height", "48", "--width", "64",
                                             "--pairs", "1", "--markdown", str(md), "--json", str(out)]) == 0
    assert "| topo-1-1-16 |" in md.read_text(encoding="utf-8")
    result = _json(out)
    _check_host_and_floor(result)
    assert set(result["versus_floor"]["topo-1-1-16"]) == {"nearest", "linear"}


@pytest.mark.slow
def test_benchmarks_perf_workers(smoke_suite, tmp_path, torch_threads) -> None:
    md, out = tmp_path / "workers.md", tmp_path / "workers.json"
    args = ["--suite", str(smoke_suite), "--sequences", "S", "--frames", "2", "--workers", "1", "--markdown", str(md),
            "--json", str(out)]
    assert _main("benchmarks.perf_workers")(args) == 0
    assert "byte-identical in all runs: yes" in md.read_text(encoding="utf-8")
    result = _json(out)
    _check_host_and_floor(result)
    assert list(result["versus_floor"]) == ["workers_1"]


@pytest.mark.slow
def test_benchmarks_perf_world(smoke_scene, tmp_path) -> None:
    out = tmp_path / "world.json"
    assert _main("benchmarks.perf_world")(["--scene", str(smoke_scene), "--lengths-km", "0.3", "--json", str(out)]) == 0
    result = _json(out)
    assert [w["length_km"] for w in result["worlds"]] == [0.3]
    _check_host_and_floor(result)


@pytest.mark.slow
def test_analysis_diag_course(smoke_scene, capsys) -> None:
    assert _main("analysis.diag_course")(["--scene", str(smoke_scene), "--source", "labels", "--frames", "2"]) == 0
    assert "ego-lane centre 0-30 m" in capsys.readouterr().out


@pytest.mark.slow
def test_analysis_diag_longitudinal(smoke_scene, capsys) -> None:
    assert _main("analysis.diag_longitudinal")(["--scenes", str(smoke_scene), "--sweep-every", "20"]) == 0
    assert "frames" in capsys.readouterr().out


@pytest.mark.slow
def test_analysis_localization_report(smoke_scene, tmp_path) -> None:
    out, fig = tmp_path / "loc.json", tmp_path / "fig.png"
    args = ["--scenes", str(smoke_scene), "--json", str(out), "--figure", str(fig), "--figure-frames", "20"]
    assert _main("analysis.localization_report")(args) == 0
    assert set(_json(out)) == {str(smoke_scene)} and fig.stat().st_size > 0


@pytest.mark.slow
def test_analysis_longitudinal_bound(smoke_scene, capsys) -> None:
    assert _main("analysis.longitudinal_bound")(["--scenes", str(smoke_scene), "--noise-m", "1.0"]) == 0
    assert "fused/ratio" in capsys.readouterr().out


@pytest.mark.slow
def test_analysis_map_shape_conflict(smoke_scene, tmp_path) -> None:
    out = tmp_path / "conflict.json"
    assert _main("analysis.map_shape_conflict")(["--scenes", str(smoke_scene), "--noise-m", "1.0",
                                                 "--json", str(out)]) == 0
    assert [r["noise_m"] for r in _json(out)] == [1.0]


@pytest.mark.slow
def test_analysis_near_range(smoke_scene, capsys) -> None:
    args = ["--scenes", str(smoke_scene), "--frames", "2", "--variants", "labels", "--mode", "after"]
    assert _main("analysis.near_range")(args) == 0
    out = capsys.readouterr().out
    assert "after labels" in out and "after labels: jumps at 0 m in " in out and " of 2 frames" in out


@pytest.mark.slow
def test_analysis_nir_old_new(tmp_path) -> None:
    for tag, value in (("old", 60), ("new", 200)):
        (tmp_path / tag / "A").mkdir(parents=True)
        cv2.imwrite(str(tmp_path / tag / "A" / "frame_000060_nir.png"), np.full((48, 64), value, np.uint8))
    out = tmp_path / "sheet.png"
    assert _main("analysis.nir_old_new")([str(tmp_path / "old"), str(tmp_path / "new"), "--out", str(out)]) == 0
    assert cv2.imread(str(out)).shape == (24, 64, 3)  # one row, old | new, at half scale


@pytest.mark.slow
def test_analysis_nir_saturation(smoke_scene, tmp_path) -> None:
    args = ["--scenes", str(smoke_scene), "--every", "100000", "--out", str(tmp_path)]  # frame 0 only
    assert _main("analysis.nir_saturation")(args) == 0
    assert _json(tmp_path / "saturation.json")["sequences"][0]["frames_measured"] == 1
    assert (tmp_path / "saturation.md").is_file()


@pytest.mark.slow
def test_analysis_optical_map_labels(smoke_dataset, capsys) -> None:
    assert _main("analysis.optical_map_labels")([str(smoke_dataset)]) == 0
    assert "8 frames" in capsys.readouterr().out
