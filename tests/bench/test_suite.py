"""Suite files: the pydantic models refuse every bad key and value in one line naming the file and the
key; the validated suite's ``to_dict`` (embedded in config.json and the resume fingerprints) is what the
hand-written validation gave (golden: tests/data/suite_dicts.json, made at commit 784e8c9)."""

from __future__ import annotations

import json
import pickle
from dataclasses import replace
from pathlib import Path

import pytest

from roadpred.bench.suite import SceneEntry, Suite, load_suite
from roadpred.bench.variant import Variant
from roadpred.errors import ConfigError
from tests.conftest import ROOT

TINY_A = (ROOT / "bench" / "scenes" / "tiny_A.toml").as_posix()
HEAD = '[suite]\nname = "t"\nvariants = ["labels"]\n'
ENTRY = f'[[scene]]\npath = "{TINY_A}"\n'
#: the keys of to_dict, in the order results' config.json writes them
DICT_KEYS = ["name", "source", "seed", "variants", "frames", "distance_bins_m", "detect_every", "resolution",
             "cnn_inference", "scenes"]


@pytest.mark.parametrize("path", ["bench/quick.toml", "bench/tiny.toml", "bench/error_budget.toml"])
def test_to_dict_is_unchanged(path, monkeypatch) -> None:
    golden = json.loads((ROOT / "tests" / "data" / "suite_dicts.json").read_text(encoding="utf-8"))[path]
    monkeypatch.chdir(ROOT)
    got = load_suite(path).to_dict()
    assert got == golden
    assert list(got) == DICT_KEYS
    assert json.dumps(got, sort_keys=True) == json.dumps(golden, sort_keys=True)  # 30 and 30.0 alike


def test_variants_are_parsed_once_into_values(monkeypatch) -> None:
    monkeypatch.chdir(ROOT)
    suite = load_suite("bench/quick.toml")
    assert all(isinstance(v, Variant) for v in suite.variants)
    assert [v.kind for v in suite.variants] == ["none", "labels", "lane_based", "cnn"]
    assert suite.variants[-1] == Variant("cnn:models/default.pt", "cnn", model="models/default.pt")
    assert suite.needs_images and suite.needs_labels
    plugin = load_suite("examples/tiny_plugin.toml")
    assert plugin.variants[1].plugin == ("examples.yaw_rate_course", "YawRateCourse")
    assert not plugin.needs_images and not plugin.needs_labels
    assert pickle.loads(pickle.dumps(suite)) == suite  # what a worker process receives


def test_a_suite_built_by_hand_parses_its_strings() -> None:
    suite = Suite(name="s", source=Path("s.toml"), scenes=(), variants=("no_optical_map", "cnn:topo-1-1-16"))
    assert [v.kind for v in suite.variants] == ["none", "cnn"] and suite.variants[1].topology == "topo-1-1-16"
    assert replace(suite, variants=("labels",)).variants == (Variant("labels", "labels"),)
    with pytest.raises(ValueError, match="variant 'bogus': unknown variant"):
        Suite(name="s", source=Path("s.toml"), scenes=(), variants=("bogus",))


def test_set_overrides_are_sorted_and_applied(tmp_path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(HEAD + ENTRY + 'sequence = "A"\nseed = 4\nset = { "weather.rain" = 0.5, "driver.enabled" = false }\n')
    entry = load_suite(path).scenes[0]
    assert entry == SceneEntry(path=Path(TINY_A).resolve(), key="A", seed=4,
                               overrides=(("driver.enabled", False), ("weather.rain", 0.5)))
    assert entry.load().weather.rain == 0.5


#: (what the file holds, the key the one-line error must name, more of the message)
BAD = [
    ('bogus = 1\n' + HEAD + ENTRY, "'bogus'", "allowed here: suite, scene"),
    (ENTRY, "'suite'", "missing key"),
    (HEAD, "'scene'", "missing key"),
    ("scene = []\n" + HEAD, "scene = []", "at least 1 item"),
    (HEAD + "colour = 1\n" + ENTRY, "'suite.colour'", "unknown key"),
    (HEAD.replace('"t"', '".."') + ENTRY, "suite.name = '..'", "not usable as a file name"),
    (HEAD.replace('name = "t"\n', '') + ENTRY, "'suite.name'", "missing key"),
    (HEAD + "seed = -1\n" + ENTRY, "suite.seed = -1", "greater than or equal to 0"),
    (HEAD + "seed = 1.5\n" + ENTRY, "suite.seed = 1.5", "valid integer"),
    (HEAD.replace('["labels"]', '"labels"') + ENTRY, "suite.variants = 'labels'", "valid list"),
    (HEAD.replace('["labels"]', '[]') + ENTRY, "suite.variants = []", "at least 1 item"),
    (HEAD.replace('["labels"]', '["labels", "labels"]') + ENTRY, "suite.variants", "'labels' is listed twice"),
    (HEAD.replace('["labels"]', '["labels", "bogus"]') + ENTRY, "suite.variants.1 = 'bogus'", "unknown variant; allowed:"),
    (HEAD.replace('["labels"]', '["labels", 3]') + ENTRY, "suite.variants.1 = 3", "expected a string"),
    (HEAD.replace('["labels"]', '["cnn"]') + ENTRY, "suite.variants.0 = 'cnn'", "needs a model"),
    (HEAD.replace('["labels"]', '["cnn:"]') + ENTRY, "suite.variants.0 = 'cnn:'", "unknown variant"),
    (HEAD.replace('["labels"]', '["python:a"]') + ENTRY, "suite.variants.0 = 'python:a'", "python:<package.module>:<Name>"),
    (HEAD + "frames = 0\n" + ENTRY, "suite.frames = 0", 'an integer >= 1, or "all"'),
    (HEAD + 'frames = "most"\n' + ENTRY, "suite.frames = 'most'", 'an integer >= 1, or "all"'),
    (HEAD + "frames = true\n" + ENTRY, "suite.frames = True", 'an integer >= 1, or "all"'),
    (HEAD + "distance_bins_m = [[30, 0]]\n" + ENTRY, "suite.distance_bins_m", "0 <= lo < hi <= 100"),
    (HEAD + "distance_bins_m = [[0, 300]]\n" + ENTRY, "suite.distance_bins_m", "0 <= lo < hi <= 100"),
    (HEAD + 'distance_bins_m = [[0, "30"]]\n' + ENTRY, "suite.distance_bins_m", "[lo, hi] pairs"),
    (HEAD + "distance_bins_m = []\n" + ENTRY, "suite.distance_bins_m = []", "[lo, hi] pairs"),
    (HEAD + "detect_every = 0\n" + ENTRY, "suite.detect_every = 0", "greater than or equal to 1"),
    (HEAD + "resolution = 3\n" + ENTRY, "suite.resolution = 3", "valid string"),
    (HEAD + 'cnn_inference = "sparse"\n' + ENTRY, "suite.cnn_inference = 'sparse'", "'dense', 'dense-nearest' or"),
    (HEAD + '[[scene]]\npath = "nope.toml"\n', "scene.0.path = 'nope.toml'", "no such file"),
    (HEAD + '[[scene]]\nsequence = "A"\n', "'scene.0.path'", "missing key"),
    (HEAD + ENTRY + "colour = 1\n", "'scene.0.colour'", "allowed here: path, sequence, seed, set"),
    (HEAD + ENTRY + 'sequence = "../up"\n', "scene.0.sequence = '../up'", "not usable as a file name"),
    (HEAD + ENTRY + "seed = -3\n", "scene.0.seed = -3", "greater than or equal to 0"),
    (HEAD + ENTRY + ENTRY, "scene.1.sequence", "'tiny_A' is used twice"),
    (HEAD + ENTRY + "set = 3\n", "scene.0.set = 3", "valid dictionary"),
    (HEAD + ENTRY + 'set = { "driver.nope" = 1 }\n', "scene.0.set", "'driver.nope' is not a scene key (allowed in [driver]"),
    (HEAD + ENTRY + 'set = { "scene.seed" = 1 }\n', "scene.0.set", "no section [scene]"),
    (HEAD + ENTRY + 'set = { "road.pieces" = [] }\n', "scene.0.set", "'road.pieces' is not a scene key"),
    (HEAD + ENTRY + 'set = { "driver.enabled" = 3 }\n', "scene.0", "driver.enabled = 3: Input should be a valid boolean"),
]


@pytest.mark.parametrize(("text", "key", "message"), BAD)
def test_a_bad_key_or_value_is_one_line_naming_file_and_key(tmp_path, text, key, message) -> None:
    path = tmp_path / "suite.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_suite(path)
    line = str(err.value)
    assert "\n" not in line and line.startswith(f"{path}: "), line
    assert key in line and message in line, line
