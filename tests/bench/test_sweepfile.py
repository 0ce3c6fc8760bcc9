"""Sweep files: the pydantic models refuse every bad key and value in one line naming the file and the
key; a valid file gives the plan it gave before the models (values, seeds, the draws of the samples)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from roadpred.bench.sweep import plan_tasks, task_key
from roadpred.bench.sweepfile import load_sweep
from roadpred.bench.variant import Variant
from roadpred.errors import ConfigError
from tests.conftest import ROOT

TINY_A = (ROOT / "bench" / "scenes" / "tiny_A.toml").as_posix()
SWEEP = f"""[sweep]
name = "t"
base = "{TINY_A}"
pipelines = ["no_optical_map", "labels"]
seeds = [1, 2]
frames = 4
[set]
"camera.width_px" = 160
[vary."weather.rain"]
values = [0.0, 1.0]
"""
VALUES = "values = [0.0, 1.0]"


def _load(tmp_path, text: str):
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return load_sweep(path)


def test_a_valid_sweep_and_its_plan(tmp_path) -> None:
    text = SWEEP + '[vary."traffic.preceding"]\nrange = [0, 4]\nsamples = 3\n[vary."map.noise_m"]\nrange = [0, 2]\nsteps = 3\n'
    sw = _load(tmp_path, text)
    assert [v.kind for v in sw.pipelines] == ["none", "labels"] and sw.seeds == (1, 2) and sw.frames == 4
    assert sw.fixed == (("camera.width_px", 160),)
    rain, preceding, noise = sw.parameters
    assert rain.values == (0.0, 1.0) and noise.values == (0.0, 1.0, 2.0)
    assert all(isinstance(v, int) for v in preceding.values)
    assert sw.to_dict()["pipelines"] == ["no_optical_map", "labels"]
    tasks = plan_tasks(sw)
    assert tasks[0].key == task_key(tasks[0].overrides, 1, (Variant.parse("no_optical_map"), Variant.parse("labels")))
    # the pipelines of a hand-made sweep are parsed too (bench/perf_sweep.py replaces them by strings)
    assert replace(sw, pipelines=("lane_based",)).pipelines == (Variant("lane_based", "lane_based"),)


def test_seeds_default_to_the_base_scene_seed(tmp_path) -> None:
    assert _load(tmp_path, SWEEP.replace("seeds = [1, 2]\n", "")).seeds == (2001,)  # tiny_A's


#: (the edit of SWEEP, the key the one-line error must name, more of the message)
BAD = [
    (("[sweep]", "bogus = 1\n[sweep]"), "'bogus'", "allowed here: sweep, set, vary"),
    (('name = "t"', 'name = "t"\ncolour = 1'), "'sweep.colour'", "unknown key"),
    (('name = "t"', 'name = "a/b"'), "sweep.name = 'a/b'", "not usable as a file name"),
    ((f'base = "{TINY_A}"', 'base = "nope.toml"'), "sweep.base = 'nope.toml'", "no such file"),
    ((f'base = "{TINY_A}"', f'base = "{(ROOT / "scenes" / "train_mix.toml").as_posix()}"'), "sweep.base",
     "a training mix"),
    (('pipelines = ["no_optical_map", "labels"]', 'pipelines = ["cnn"]'), "sweep.pipelines.0 = 'cnn'", "needs a model"),
    (('pipelines = ["no_optical_map", "labels"]', 'pipelines = ["labels", "labels"]'), "sweep.pipelines",
     "'labels' is listed twice"),
    (('pipelines = ["no_optical_map", "labels"]', 'pipelines = ["sonar"]'), "sweep.pipelines.0 = 'sonar'",
     "unknown variant"),
    (("seeds = [1, 2]", "seeds = [1, 1]"), "sweep.seeds = [1, 1]", "1 is listed twice"),
    (("seeds = [1, 2]", "seeds = [-1]"), "sweep.seeds.0 = -1", "greater than or equal to 0"),
    (("seeds = [1, 2]", "seeds = []"), "sweep.seeds = []", "at least 1 item"),
    (("frames = 4", "frames = 0"), "sweep.frames = 0", 'an integer >= 1, or "all"'),
    (("frames = 4", "distance_bins_m = [[0, 0]]"), "sweep.distance_bins_m", "0 <= lo < hi <= 100"),
    (("frames = 4", 'combine = "all"'), "sweep.combine = 'all'", "'each' or 'product'"),
    (("frames = 4", "share_simulation = 1"), "sweep.share_simulation = 1", "valid boolean"),
    (("frames = 4", "sample_seed = -1"), "sweep.sample_seed = -1", "greater than or equal to 0"),
    (("frames = 4", "description = 3"), "sweep.description = 3", "valid string"),
    (('"camera.width_px" = 160', '"camera.width" = 160'), "set", "'camera.width' is not a scene key"),
    (('"camera.width_px" = 160', '"camera.width_px" = nan'), 'set."camera.width_px" = nan', "a finite number"),
    (('"camera.width_px" = 160', '"weather.rain" = 0.5'), "'weather.rain'", "both in [set] and in [vary]"),
    (('"weather.rain"', '"weather.rains"'), "vary", "'weather.rains' is not a scene key (allowed in [weather]:"),
    (('"weather.rain"', '"climate.rain"'), "vary", "no section [climate] (allowed sections: road,"),
    (('[vary."weather.rain"]\n' + VALUES, ""), "'vary'", "missing key"),
    ((VALUES, "valuez = [1]"), "'vary.\"weather.rain\".valuez'", "allowed here: values, range, samples, steps"),
    ((VALUES, "values = []"), 'vary."weather.rain".values = []', "empty; give at least one value"),
    ((VALUES, "values = [1.0, 1.0]"), 'vary."weather.rain".values', "a value is listed twice"),
    ((VALUES, "values = [inf]"), 'vary."weather.rain".values.0 = inf', "a finite number"),
    ((VALUES, "values = [[1]]"), 'vary."weather.rain".values.0 = [1]', "a finite number, string or boolean"),
    ((VALUES, "values = [0.5]\nsteps = 3"), 'vary."weather.rain"', "either values or range"),
    ((VALUES, "range = [0.5, 0.5]\nsamples = 3"), 'vary."weather.rain".range', "empty range; expected lo < hi"),
    ((VALUES, "range = [0.5]\nsteps = 3"), 'vary."weather.rain".range', "expected [lo, hi]"),
    ((VALUES, "range = [0.0, nan]\nsteps = 3"), 'vary."weather.rain".range', "finite numbers"),
    ((VALUES, "range = [0.0, 1.0]"), 'vary."weather.rain"', "exactly one of samples"),
    ((VALUES, "range = [0.0, 1.0]\nsteps = 3\nsamples = 3"), 'vary."weather.rain"', "exactly one of samples"),
    ((VALUES, "range = [0.0, 1.0]\nsteps = 1"), 'vary."weather.rain".steps = 1', "greater than or equal to 2"),
    ((VALUES, "range = [0.0, 1.0]\nsamples = 0"), 'vary."weather.rain".samples = 0', "greater than or equal to 1"),
    ((VALUES, "range = [0.0, 1.0]\nsteps = 20000"), "the sweep plans 40,000 tasks", "at most 10,000"),
    (('"weather.rain"]\n' + VALUES, '"traffic.preceding"]\nrange = [0.2, 0.8]\nsamples = 2'),
     'vary."traffic.preceding".range', "holds no integer"),
]


@pytest.mark.parametrize(("edit", "key", "message"), BAD)
def test_a_bad_key_or_value_is_one_line_naming_file_and_key(tmp_path, edit, key, message) -> None:
    assert edit[0] in SWEEP
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, SWEEP.replace(*edit))
    line = str(err.value)
    assert "\n" not in line and line.startswith(f"{tmp_path / 'sweep.toml'}: "), line
    assert key in line and message in line, line
