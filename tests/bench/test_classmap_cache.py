"""The class-map cache (roadpred.bench.classmap_cache): entries, keys, damage, and its use by the bench.

The bench tests run 5 frames of the tiny A scene with the shipped model, cold, warm and without any
cache, and compare results.json byte for byte.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from roadpred.bench import classmap_cache as cc  # noqa: E402
from roadpred.bench.cache import CLASSMAP_FORMAT, RecordingCache, code_files  # noqa: E402
from roadpred.bench.classmap_cache import ClassMapMemo, classmap_key  # noqa: E402
from roadpred.bench.runner import run_suite  # noqa: E402
from roadpred.bench.suite import load_suite  # noqa: E402
from roadpred.perception.modelfile import RoadModel  # noqa: E402
from roadpred.perception.network import build_network  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _model(seed: int = 0) -> RoadModel:
    return RoadModel(build_network("topo-1-1-16", generator=seed), (64, 48), {})


def _maps(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 6, (48, 64), dtype=np.uint8) for _ in range(n)]


def test_key_follows_recording_weights_mode_and_threads_only() -> None:
    a, b = _model(0), _model(1)
    key, doc = classmap_key("r" * 64, a, "strided")
    assert key == classmap_key("r" * 64, _model(0), "strided")[0]  # same weights drawn again
    assert key != classmap_key("s" * 64, a, "strided")[0]
    assert key != classmap_key("r" * 64, b, "strided")[0]
    assert key != classmap_key("r" * 64, a, "dense")[0]
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(threads + 1)
        assert key != classmap_key("r" * 64, a, "strided")[0]
    finally:
        torch.set_num_threads(threads)
    assert doc["topology"] == "topo-1-1-16" and doc["input_size"] == [64, 48] and doc["device"] == "cpu"


def test_code_is_the_networks_path_not_the_estimators() -> None:
    files = {p.as_posix() for p in code_files(cc.CODE_ROOTS)}
    for f in ("perception/inference.py", "perception/strided.py", "perception/dense.py", "perception/network.py",
              "perception/modelfile.py", "bench/classmap_cache.py"):
        assert f in files, f
    for f in ("pipeline.py", "perception/segmentation.py", "perception/optical_map.py", "perception/lanes.py",
              "localization/ekf.py", "bench/sequence.py"):
        assert f not in files, f


def test_memo_round_trip_union_status_and_shared_eviction(tmp_path) -> None:
    cache = RecordingCache(tmp_path / "cache")
    model, maps = _model(), _maps(4)
    memo = ClassMapMemo.open(cache, "r" * 64, model, "strided")
    assert memo.get(0) is None and memo.status == "empty"
    for f in (0, 2):
        memo.used(f, maps[f], stored=False)
    assert memo.status == "miss"
    memo.commit()
    path = tmp_path / "cache" / CLASSMAP_FORMAT / f"{memo.key}.npz"
    assert path.is_file() and [e[2] for e in cache.entries()] == [path]
    again = ClassMapMemo.open(cache, "r" * 64, model, "strided")
    assert np.array_equal(again.get(0), maps[0]) and np.array_equal(again.get(2), maps[2]) and again.get(1) is None
    again.used(0, again.get(0), stored=True)
    again.used(1, maps[1], stored=False)  # a frame the entry lacked
    assert again.status == "partial"
    again.commit()
    third = ClassMapMemo.open(cache, "r" * 64, model, "strided")
    assert sorted(third.maps) == [0, 1, 2] and np.array_equal(third.get(1), maps[1])
    assert ClassMapMemo.open(None, "r" * 64, model, "strided") is None
    assert ClassMapMemo.open(cache, None, model, "strided") is None
    # one size limit for frames and class maps: a cache that may hold nothing evicts the entry
    tiny = RecordingCache(tmp_path / "cache", max_bytes=0)
    tiny.evict()
    assert not path.exists()


@pytest.mark.parametrize("damage", ["flip", "truncate", "other_key"])
def test_damaged_entry_is_removed_with_a_warning(tmp_path, damage) -> None:
    cache = RecordingCache(tmp_path / "cache")
    memo = ClassMapMemo.open(cache, "r" * 64, _model(), "strided")
    memo.used(3, _maps(1)[0], stored=False)
    memo.commit()
    data = bytearray(memo.path.read_bytes())
    if damage == "flip":
        data[len(data) // 2] ^= 0xFF
    elif damage == "truncate":
        data = data[: len(data) // 2]
    memo.path.write_bytes(bytes(data))
    if damage == "other_key":
        memo.path.rename(memo.path.with_name("f" * 64 + ".npz"))
        other = ClassMapMemo.__new__(ClassMapMemo)
        other.cache, other.key, other.doc = cache, "f" * 64, {}
        other.path = memo.path.with_name("f" * 64 + ".npz")
        loader = other
    else:
        loader = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        maps = loader._load() if loader is not None else ClassMapMemo.open(cache, "r" * 64, _model(), "strided").maps
    assert maps == {}
    assert any("damaged entry" in str(w.message) for w in caught)
    assert not list((tmp_path / "cache" / CLASSMAP_FORMAT).glob("*.npz"))


def test_unwritable_folder_warns_and_the_run_goes_on(tmp_path) -> None:
    blocker = tmp_path / "cache"
    blocker.mkdir()
    (blocker / CLASSMAP_FORMAT).write_text("a file where the folder should be")
    memo = ClassMapMemo.open(RecordingCache(blocker), "r" * 64, _model(), "strided")
    memo.used(0, _maps(1)[0], stored=False)
    with pytest.warns(RuntimeWarning, match="class maps are not cached"):
        memo.commit()


# ------------------------------------------------------------------------------------------ the bench
def _suite(tmp_path: Path, head: str) -> Path:
    scene = ROOT / "bench" / "scenes" / "tiny_A.toml"
    path = tmp_path / f"suite-{len(list(tmp_path.glob('suite-*')))}.toml"
    path.write_text(f'[suite]\nname = "c"\nframes = 5\ncnn_inference = "strided"\n{head}\n'
                    f'[[scene]]\npath = "{scene.as_posix()}"\n')
    return path


def _run(suite: Path, out: Path, cache: RecordingCache | None) -> tuple[bytes, dict, dict]:
    run_suite(load_suite(suite), out, show_progress=False, cache=cache)
    seq = json.loads((out / "timings.json").read_text())["sequences"]["tiny_A"]
    return (out / "results.json").read_bytes(), seq["classmaps_cache"], seq["stage_ms_per_frame"]


def test_bench_reads_the_class_maps_back_and_scores_byte_identically(tmp_path, monkeypatch) -> None:
    cache = RecordingCache(tmp_path / "cache")
    every_2nd = _suite(tmp_path, 'variants = ["no_optical_map", "cnn:models/default.pt"]\ndetect_every = 2')
    cold, status, _ = _run(every_2nd, tmp_path / "cold", cache)
    assert status == {"cnn:models/default.pt": "miss"}
    warm, status, stages = _run(every_2nd, tmp_path / "warm", cache)
    assert status == {"cnn:models/default.pt": "hit"} and warm == cold
    uncached, status, _ = _run(every_2nd, tmp_path / "off", None)
    assert status == {} and uncached == cold
    # an estimator-only change that needs more maps: the stored ones are used, the rest computed and added
    every = _suite(tmp_path, 'variants = ["no_optical_map", "lane_based", "cnn:models/default.pt"]\ndetect_every = 1')
    partial, status, _ = _run(every, tmp_path / "partial", cache)
    assert status == {"cnn:models/default.pt": "partial"}
    assert partial == _run(every, tmp_path / "every_off", None)[0]
    assert _run(every, tmp_path / "every_warm", cache)[1] == {"cnn:models/default.pt": "hit"}
    assert len(list((tmp_path / "cache" / CLASSMAP_FORMAT).glob("*.npz"))) == 1
    # the network code is part of the key: a change there is a miss
    monkeypatch.setattr(cc, "classmap_code_fingerprint", lambda: "0" * 64)
    assert _run(every_2nd, tmp_path / "code", cache)[1] == {"cnn:models/default.pt": "miss"}
