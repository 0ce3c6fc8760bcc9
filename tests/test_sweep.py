"""roadpred sweep: identical rows on every backend, kill + --resume, error rows, bad input, the report."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from roadpred.bench.sweep import ROWS, TIMING_COLUMNS, read_rows, run_sweep, scene_toml
from roadpred.bench.sweep_report import write_report
from roadpred.bench.sweepfile import load_sweep
from roadpred.cli.sweep import main
from roadpred.scene import load_scene, scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
TINY_A = ROOT / "bench" / "scenes" / "tiny_A.toml"

#: small and fast: 160x120 camera, a few frames, three cheap pipelines; rain 2.0 is refused by the scene
SWEEP = f"""
[sweep]
name = "t"
base = "{TINY_A}"
pipelines = ["no_optical_map", "lane_based", "labels"]
seeds = [1, 2]
frames = {{frames}}
[set]
"camera.width_px" = 160
"camera.height_px" = 120
[vary."weather.rain"]
values = [0.0, 1.0, 2.0]
"""


def _sweep_file(tmp: Path, frames: int = 4, text: str = SWEEP) -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    path = tmp / "sweep.toml"
    path.write_text(text.format(frames=frames))
    return path


def _table(out: Path, drop=TIMING_COLUMNS) -> list[dict]:
    header, rows = read_rows(out / ROWS)
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("ref")
    out = tmp / "seq"
    run_sweep(load_sweep(_sweep_file(tmp)), out, backend="sequential")
    return out


def test_rows_ok_and_an_invalid_value_is_an_error_row(reference):
    rows = _table(reference)
    assert len(rows) == 3 * 2 * 3  # points x seeds x pipelines
    ok = [r for r in rows if r["status"] == "ok"]
    bad = [r for r in rows if r["status"] == "error"]
    assert len(ok) == 12 and {r["weather.rain"] for r in ok} == {"0.0", "1.0"}
    assert len(bad) == 6 and {r["weather.rain"] for r in bad} == {"2.0"}
    assert all(r["error_kind"] == "ConfigError" and "less than or equal to 1" in r["error_message"] for r in bad)
    assert all(r["frames"] == "4" and r["error_with_fallback_m_0-30"] != "" for r in ok)
    assert [r["pipeline"] for r in rows[:3]] == ["no_optical_map", "lane_based", "labels"]


@pytest.mark.parametrize("backend", ["processes", "ray"])
def test_every_backend_gives_identical_rows(reference, tmp_path, backend):
    if backend == "ray":
        pytest.importorskip("ray")
    out = tmp_path / backend
    timings = run_sweep(load_sweep(_sweep_file(tmp_path)), out, backend=backend, workers=2, max_tasks_per_worker=3)
    assert timings["tasks_run"] == 6 and timings["tasks_failed"] == 2
    assert _table(out) == _table(reference)
    if backend == "ray":
        import ray

        assert not ray.is_initialized()


def test_one_task_per_pipeline_gives_the_same_rows(reference, tmp_path):
    text = SWEEP.replace('seeds = [1, 2]', 'seeds = [1, 2]\nshare_simulation = false')
    out = tmp_path / "split"
    run_sweep(load_sweep(_sweep_file(tmp_path, text=text)), out, backend="sequential")
    drop = (*TIMING_COLUMNS, "task")
    assert _table(out, drop) == _table(reference, drop)


def test_kill_mid_way_then_resume_loses_nothing_and_reruns_nothing(reference, tmp_path):
    path = _sweep_file(tmp_path)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "roadpred.cli", "sweep", str(path), "--backend", "sequential", "--out", str(out),
           "--no-report"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / ROWS).is_file() and len(read_rows(out / ROWS)[1]) >= 3:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    _, before = read_rows(out / ROWS)
    done = {r["task"] for r in before}
    assert 1 <= len(done) < 6, "the kill should land mid-way"
    r = subprocess.run(cmd + ["--resume"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert f"{6 - len(done)} task(s) run, {len(done)} skipped" in r.stdout
    _, after = read_rows(out / ROWS)
    assert [row for row in after if row["task"] in done] == before  # timings too: not re-run
    assert _table(out) == _table(reference)
    assert not list(out.glob(".*.tmp"))


def test_resume_and_out_dir_guards(reference, tmp_path):
    path = _sweep_file(tmp_path)
    out = tmp_path / "guard"
    run_sweep(load_sweep(path), out, backend="sequential")
    timings = run_sweep(load_sweep(path), out, backend="sequential", resume=True)
    assert timings["tasks_run"] == 0 and timings["tasks_skipped"] == 6
    timings = run_sweep(load_sweep(path), out, backend="sequential", resume=True, retry_errors=True)
    assert timings["tasks_run"] == 2  # the two failed tasks
    assert _table(out) == _table(reference)
    assert main([str(path), "--backend", "sequential", "--out", str(out)]) == 2  # no --resume
    other = _sweep_file(tmp_path / "other", frames=5)
    assert main([str(other), "--backend", "sequential", "--out", str(out), "--resume"]) == 2


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(("edit", "extra", "message"), [
    (('"weather.rain"', '"weather.rains"'), (), "'weather.rains' is not a scene key (allowed in [weather]: wetness, rain"),
    (('"weather.rain"', '"climate.rain"'), (), "no section [climate] (allowed sections: road, markings"),
    (("values = [0.0, 1.0, 2.0]", "values = []"), (), "empty; give at least one value"),
    (("values = [0.0, 1.0, 2.0]", "range = [0.5, 0.5]\nsamples = 3"), (), "empty range; expected lo < hi"),
    (("values = [0.0, 1.0, 2.0]", "range = [0.5, 0.2]\nsteps = 3"), (), "empty range"),
    ((), ("--backend", "dask"), "allowed: sequential, processes, ray"),
    ((), ("--backend", "ray", "--address", "127.0.0.1:{port}"), "no Ray cluster answers"),
    ((), ("--address", "127.0.0.1:{port}"), "only --backend ray"),
    ((), ("--workers", "0"), "--workers 0: expected an integer >= 1"),
    ((), ("--max-tasks-per-worker", "-2"), "--max-tasks-per-worker -2: expected an integer >= 1"),
])
def test_bad_input_is_one_line_before_any_task(tmp_path, capsys, edit, extra, message):
    text = SWEEP.replace(*edit) if edit else SWEEP
    path = _sweep_file(tmp_path, text=text)
    out = tmp_path / "out"
    port = _free_port()
    rc = main([str(path), "--out", str(out), "--backend", "sequential",
               *[a.format(port=port) for a in extra]])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("roadpred: error: ") and err.count("\n") == 1 and message in err, err
    assert not (out / ROWS).exists()


def test_samples_steps_and_product(tmp_path):
    text = SWEEP.replace("values = [0.0, 1.0, 2.0]", "range = [0.1, 0.9]\nsamples = 4") + \
        '[vary."traffic.preceding"]\nrange = [0, 4]\nsamples = 3\n[vary."gnss.drift_sigma_m"]\nrange = [0, 8]\nsteps = 3\n'
    sw = load_sweep(_sweep_file(tmp_path, text=text))
    rain, preceding, drift = sw.parameters
    assert rain.values == tuple(sorted(rain.values)) and all(0.1 <= v <= 0.9 for v in rain.values)
    assert len(rain.values) == 4 and load_sweep(tmp_path / "sweep.toml").parameters == sw.parameters  # seeded
    assert all(isinstance(v, int) and 0 <= v <= 4 for v in preceding.values)
    assert drift.values == (0.0, 4.0, 8.0)
    assert len(sw.points()) == len(rain.values) + len(preceding.values) + 3
    product = load_sweep(_sweep_file(tmp_path, text=text.replace('seeds = [1, 2]', 'seeds = [1]\ncombine = "product"')))
    assert len(product.points()) == 4 * len(preceding.values) * 3
    assert {p.varied for p in product.points()} == {"*"}


def test_scene_toml_round_trip(tmp_path):
    data = load_scene(TINY_A).to_dict()
    data["road"]["pieces"] = [{"kind": "straight", "length_m": 100.0},
                              {"kind": "clothoid", "length_m": 50.0, "end_radius_m": float("inf")},
                              {"kind": "arc", "length_m": 80.0, "radius_m": -300.0}]
    data["road"]["length_m"] = 230.0
    scene = scene_from_dict(data)
    path = tmp_path / "s.toml"
    path.write_text(scene_toml(scene.to_dict()))
    assert load_scene(path) == scene


def test_report_has_a_figure_per_parameter(reference):
    path = write_report(reference)
    text = path.read_text()
    assert "![weather.rain](figures/weather.rain.png)" in text and "## Failed tasks" in text
    png = reference / "figures" / "weather.rain.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(("spec", "message"), [
    ("range = [0.0, 1.0]\nsteps = 100000000", "the sweep plans 200,000,000 tasks"),
    ("range = [0.0, 1.0]\nsamples = 100000000", "allowed: at most 10,000"),
])
def test_a_huge_sweep_is_refused_before_allocation(tmp_path, spec, message):
    import tracemalloc

    from roadpred.errors import ConfigError

    path = _sweep_file(tmp_path, text=SWEEP.replace("values = [0.0, 1.0, 2.0]", spec))
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError, match=message) as info:
            load_sweep(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "\n" not in str(info.value)
    assert peak < 5_000_000, f"refusing took {peak} bytes: the values were drawn first"


def test_a_huge_product_is_refused(tmp_path):
    from roadpred.errors import ConfigError

    text = SWEEP.replace("values = [0.0, 1.0, 2.0]", "range = [0.0, 1.0]\nsteps = 200") + \
        '[vary."map.noise_m"]\nrange = [0, 8]\nsteps = 200\n'
    text = text.replace("seeds = [1, 2]", 'seeds = [1, 2]\ncombine = "product"')
    with pytest.raises(ConfigError, match=r"80,000 tasks \(\(200 x 200\) points x 2 seeds\)"):
        load_sweep(_sweep_file(tmp_path, text=text))


@pytest.mark.parametrize("spec", ["values = [0.0, nan]", "values = [inf]", "range = [0.0, inf]\nsteps = 3",
                                  "range = [nan, 1.0]\nsamples = 3", "range = [-inf, 0.0]\nsamples = 3"])
def test_nan_and_inf_are_refused(tmp_path, spec):
    from roadpred.errors import ConfigError

    path = _sweep_file(tmp_path, text=SWEEP.replace("values = [0.0, 1.0, 2.0]", spec))
    with pytest.raises(ConfigError, match="nan|inf|finite") as info:
        load_sweep(path)
    assert "\n" not in str(info.value)


def test_nan_in_set_is_refused(tmp_path):
    from roadpred.errors import ConfigError

    path = _sweep_file(tmp_path, text=SWEEP.replace('"camera.height_px" = 120', '"camera.height_px" = 120\n"map.noise_m" = nan'))
    with pytest.raises(ConfigError, match="expected a finite number"):
        load_sweep(path)
