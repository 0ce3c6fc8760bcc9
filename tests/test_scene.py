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
