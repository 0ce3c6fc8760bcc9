"""Scene files: the shipped ones load; every kind of bad value gives one clear line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roadpred.errors import ConfigError
from roadpred.scene import load_mix, load_scene, scene_from_dict
from tests.conftest import SCENES

SEQUENCES = ("A_regular", "B_wet", "C_rain", "D_snow", "E_bad_markings")


def test_shipped_sequences_load_and_differ():
    scenes = [load_scene(SCENES / f"{n}.toml") for n in SEQUENCES]
    assert [s.name for s in scenes] == list(SEQUENCES)
    assert len({s.seed for s in scenes}) == 5
    for s in scenes:
        assert 900.0 <= s.road.length_m <= 1200.0
        assert s.camera.frame_rate_hz == 10.0
        assert 70.0 <= s.ego.speed_kmh <= 100.0
    a, b, c, d, e = scenes
    assert b.weather.wetness > a.weather.wetness
    assert c.weather.rain > 0.5 and d.weather.snow > 0.5 and e.markings.quality == "worn"


def _write(tmp_path, text: str):
    p = tmp_path / "bad.toml"
    p.write_text('[scene]\nname = "x"\nseed = 1\n' + text)
    return p


@pytest.mark.parametrize(
    "text, must_contain",
    [
        ("[road]\nlane_widht_m = 3.0\n", ["bad.toml", "unknown key 'road.lane_widht_m'", "lane_width_m"]),
        ("[weather]\nsnwo = 1.0\n", ["unknown key 'weather.snwo'", "snow"]),
        ("[road]\nlane_width_m = -3.0\n", ["road.lane_width_m", "-3.0", "greater than or equal to 2.75"]),
        ("[road]\nlane_width_m = \"wide\"\n", ["road.lane_width_m", "'wide'", "valid number"]),
        ("[road]\nmin_radius_m = 30.0\n", ["road.min_radius_m", "30.0", "greater than or equal to 80"]),
        ("[[road.pieces]]\nkind = \"arc\"\nlength_m = 100.0\nradius_m = 40.0\n",
         ["road.pieces.0", "beyond what a rural road allows", ">= 80"]),
        ("[camera]\nframe_rate_hz = 0.0\n", ["camera.frame_rate_hz", "0.0", "greater than 0"]),
        ("[camera]\nhfov_deg = 0.0\n", ["camera.hfov_deg", "0.0"]),
        ("[camera]\nmount_height_m = -0.5\n", ["camera.mount_height_m", "-0.5"]),
        ("[camera]\nwidth_px = 0\n", ["camera.width_px", "0"]),
        ("[traffic]\npreceding = 1.5\n", ["traffic.preceding", "1.5", "valid integer"]),
        ("[ego]\nmax_lateral_accel_mps2 = 4.0\n", ["ego.max_lateral_accel_mps2", "less than or equal to 3"]),
        ("[markings]\nquality = \"shiny\"\n", ["markings.quality", "'shiny'", "'good', 'worn' or 'none'"]),
    ],
)
def test_bad_values_name_file_key_value_and_allowed(tmp_path, text, must_contain):
    with pytest.raises(ConfigError) as info:
        load_scene(_write(tmp_path, text))
    msg = str(info.value)
    assert "\n" not in msg
    for part in must_contain:
        assert part in msg, (part, msg)


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_scene(tmp_path / "nope.toml")
    p = tmp_path / "broken.toml"
    p.write_text("[scene\nname=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scene(p)


def test_config_is_frozen_and_derived_values_are_properties():
    s = load_scene(SCENES / "A_regular.toml")
    with pytest.raises(Exception):  # noqa: B017 - pydantic raises its own frozen error
        s.road.lane_width_m = 3.0  # type: ignore[misc]
    assert s.road.road_width_m == pytest.approx(2 * (s.road.lane_width_m + s.road.shoulder_m))
    assert s.with_seed(5).seed == 5 and s.seed == 1001


def test_inf_end_radius_and_piece_rules():
    ok = scene_from_dict({"scene": {"name": "a", "seed": 0}, "road": {"pieces": [
        {"kind": "straight", "length_m": 50.0},
        {"kind": "clothoid", "length_m": 50.0, "end_radius_m": 300.0},
        {"kind": "arc", "length_m": 50.0, "radius_m": 300.0},
        {"kind": "clothoid", "length_m": 50.0, "end_radius_m": math.inf}]}})
    assert ok.road.pieces[-1].end_curvature_1pm == 0.0
    with pytest.raises(ConfigError, match="a straight piece takes no radius"):
        scene_from_dict({"scene": {"name": "a", "seed": 0},
                         "road": {"pieces": [{"kind": "straight", "length_m": 5.0, "radius_m": 100.0}]}})


def test_training_mix_seeds_are_disjoint_from_evaluation():
    mix = load_mix(SCENES / "train_mix.toml")
    eval_seeds = {load_scene(SCENES / f"{n}.toml").seed for n in SEQUENCES}
    assert not any(mix.seed_min <= s <= mix.seed_max for s in eval_seeds)
    assert len(mix.variants) >= 5
    assert np.isclose(mix.probabilities.sum(), 1.0)
    draws = mix.draw(200, np.random.default_rng(3))
    seeds = [s.seed for _, s in draws]
    assert len(set(seeds)) == 200 and all(mix.seed_min <= v <= mix.seed_max for v in seeds)
    assert len({name for name, _ in draws}) == len(mix.variants)
    again = mix.draw(200, np.random.default_rng(3))
    assert [(n, s.seed) for n, s in again] == [(n, s.seed) for n, s in draws]
    unmarked = dict((n, s) for n, _, s in mix.variants)["unmarked"]
    assert unmarked.markings.quality == "none"


def test_mix_overlapping_seed_range_is_refused(tmp_path):
    (tmp_path / "base.toml").write_text('[scene]\nname = "b"\nseed = 50\n')
    (tmp_path / "mix.toml").write_text(
        '[mix]\nname = "m"\nseed_min = 0\nseed_max = 100\n'
        '[[variant]]\nname = "v"\nbase = "base.toml"\nweight = 1.0\n'
    )
    with pytest.raises(ConfigError, match="disjoint from evaluation seeds"):
        load_mix(tmp_path / "mix.toml")


def test_mix_variant_override_is_validated(tmp_path):
    (tmp_path / "base.toml").write_text('[scene]\nname = "b"\nseed = 500\n')
    (tmp_path / "mix.toml").write_text(
        '[mix]\nname = "m"\nseed_min = 0\nseed_max = 100\n'
        '[[variant]]\nname = "v"\nbase = "base.toml"\nweight = 1.0\n'
        '[variant.override.road]\nlane_width_m = 9.0\n'
    )
    with pytest.raises(ConfigError, match=r"variant 'v'.*road.lane_width_m = 9.0"):
        load_mix(tmp_path / "mix.toml")


def _one_line_error(data: dict, match: str) -> str:
    with pytest.raises(ConfigError, match=match) as info:
        scene_from_dict(data, source="s.toml")
    msg = str(info.value)
    assert msg.startswith("s.toml: ") and "\n" not in msg
    return msg


def test_a_tick_that_never_finishes_is_refused():
    msg = _one_line_error({"scene": {"name": "t", "seed": 1}, "ego": {"tick_s": 1e-9}}, r"ego\.tick_s = 1e-09")
    assert "0.005" in msg


def test_a_drive_of_too_many_ticks_is_refused():
    msg = _one_line_error({"scene": {"name": "t", "seed": 1}, "road": {"length_m": 20000.0},
                           "ego": {"speed_kmh": 10.0, "tick_s": 0.005}}, "ticks; allowed: at most 250,000")
    assert "road.length_m = 20000" in msg and "{" not in msg
    scene_from_dict({"scene": {"name": "t", "seed": 1}, "road": {"length_m": 20000.0}})  # the default drive is fine


def test_a_self_overlapping_layout_is_refused():
    # 2000 m of radius 80 m is four full circles on top of each other
    msg = _one_line_error({"scene": {"name": "t", "seed": 1},
                           "road": {"pieces": [{"kind": "arc", "length_m": 2000.0, "radius_m": 80.0}]}},
                          "road pieces overlap themselves near s = ")
    s_near = float(msg.split("near s = ")[1].split(" m")[0])
    assert abs(s_near - 2 * math.pi * 80.0) < 20.0  # where the first circle closes
    # a hairpin-free S-bend and a long straight stay fine
    scene_from_dict({"scene": {"name": "t", "seed": 1}, "road": {"pieces": [
        {"kind": "arc", "length_m": 400.0, "radius_m": 80.0},
        {"kind": "clothoid", "length_m": 60.0, "end_radius_m": math.inf},
        {"kind": "straight", "length_m": 19000.0}]}})


def test_a_layout_that_comes_back_beside_itself_is_refused():
    # out, a U-turn of radius 80 m (road 7 m wide: the returning leg is 160 m away), then a second
    # U-turn that brings the road back across its first leg
    pieces = [{"kind": "straight", "length_m": 300.0}, {"kind": "clothoid", "length_m": 40.0, "end_radius_m": 80.0},
              {"kind": "arc", "length_m": 220.0, "radius_m": 80.0},
              {"kind": "arc", "length_m": 260.0, "radius_m": 80.0},
              {"kind": "clothoid", "length_m": 40.0, "end_radius_m": math.inf},
              {"kind": "straight", "length_m": 600.0}]
    _one_line_error({"scene": {"name": "t", "seed": 1}, "road": {"pieces": pieces}}, "overlap themselves")


@pytest.mark.parametrize("name", ["..", ".hidden", "-rf", "a/b", ""])
def test_scene_names_follow_the_path_name_rule(name):
    _one_line_error({"scene": {"name": name, "seed": 1}}, r"scene\.name")


@pytest.mark.parametrize(("where", "value", "match"), [
    ("weight", "inf", r"variant\.0\.weight = inf"), ("weight", "nan", r"variant\.0\.weight = nan"),
    ("name", '".."', r"variant\.0\.name = '\.\.': not usable as a file name"),
    ("mix_name", '"..x"', r"mix\.name = '\.\.x'"),
])
def test_mix_weights_and_names_are_refused(tmp_path, where, value, match):
    (tmp_path / "base.toml").write_text('[scene]\nname = "b"\nseed = 500\n')
    mix_name = value if where == "mix_name" else '"m"'
    weight = value if where == "weight" else "1.0"
    name = value if where == "name" else '"v"'
    (tmp_path / "mix.toml").write_text(
        f'[mix]\nname = {mix_name}\nseed_min = 0\nseed_max = 100\n'
        f'[[variant]]\nname = {name}\nbase = "base.toml"\nweight = {weight}\n'
    )
    with pytest.raises(ConfigError, match=match) as info:
        load_mix(tmp_path / "mix.toml")
    assert "\n" not in str(info.value)
