"""The checked configs (roadpred/checked.py): one-line errors naming the field, values kept as given,
dataclass behaviour (replace, equality, hashing, pickling), a ``#:`` comment on every field."""

from __future__ import annotations

import dataclasses
import inspect
import pickle
import re

import numpy as np
import pytest

from roadpred.checked import checked_config
from roadpred.errors import ConfigError
from roadpred.localization.ekf import EgoMotionNoise
from roadpred.localization.gridmap import GridConfig
from roadpred.localization.localizer import LocalizerConfig
from roadpred.localization.matching_config import MatchingConfig
from roadpred.perception.lane_config import CONFIG_SECTIONS as LANE_SECTIONS
from roadpred.perception.lane_config import LaneConfig
from roadpred.perception.optical_map import ShapingConfig
from roadpred.perception.train import CONFIG_SECTIONS as TRAIN_SECTIONS
from roadpred.perception.train import TrainConfig
from roadpred.pipeline import CONFIG_SECTIONS as PIPELINE_SECTIONS
from roadpred.pipeline import PipelineConfig

SECTIONS = (*PIPELINE_SECTIONS, *LANE_SECTIONS, *TRAIN_SECTIONS)


@pytest.mark.parametrize("cls, kwargs, message", [
    (PipelineConfig, {"seed": -1}, "PipelineConfig.seed = -1: Input should be greater than or equal to 0"),
    (PipelineConfig, {"variant": "optical"},
     "PipelineConfig.variant = 'optical': Input should be 'none', 'labels', 'cnn' or 'lane_based'"),
    (PipelineConfig, {"tracker_max_age_s": float("nan")},
     "PipelineConfig.tracker_max_age_s = nan: Input should be a finite number"),
    (PipelineConfig, {"detect_every": 1.5}, "PipelineConfig.detect_every = 1.5: Input should be an integer"),
    (PipelineConfig, {"fusion_anchor": "yes"},
     "PipelineConfig.fusion_anchor = 'yes': Input should be true or false"),
    (PipelineConfig, {"shaping": {"min_count": 0}},
     "PipelineConfig.shaping.min_count = 0: Input should be greater than or equal to 1"),
    (LaneConfig, {"cell_m": 0.0}, "LaneConfig.cell_m = 0.0: Input should be greater than 0"),
    (LaneConfig, {"min_ratio": 0.5}, "LaneConfig.min_ratio = 0.5: Input should be greater than or equal to 1"),
    (LaneConfig, {"max_lines": 1}, "LaneConfig.max_lines = 1: Input should be greater than or equal to 2"),
    (LaneConfig, {"centre_cells": True}, "LaneConfig.centre_cells = True: Input should be an integer"),
    (LaneConfig, {"x_min_m": 50.0, "x_max_m": 40.0}, "LaneConfig: needs x_min_m < x_max_m, got 50.0, 40.0"),
    (LaneConfig, {"consistency_x_m": (10.0,)},
     "LaneConfig: consistency_x_m and max_jump_m must have the same length, got 1 and 2"),
    (ShapingConfig, {"max_iqr_m": -1.0},
     "ShapingConfig.max_iqr_m = -1.0: Input should be greater than or equal to 0"),
    (ShapingConfig, {"track_model": "linear"},
     "ShapingConfig.track_model = 'linear': Input should be 'shoulder' or 'proportional'"),
    (ShapingConfig, {"bin_edges_m": [0.0, 2.0, 1.0]},
     "ShapingConfig.bin_edges_m = [0.0, 2.0, 1.0]: Input should be a finite, strictly increasing 1-D array of "
     ">= 2 edges [m]"),
    (LocalizerConfig, {"map_radius_m": "400"}, "LocalizerConfig.map_radius_m = '400': Input should be a number"),
    (LocalizerConfig, {"matching": {"n_particles": 3}},
     "LocalizerConfig.matching.n_particles = 3: Input should be greater than or equal to 10"),
    (MatchingConfig, {"ess_fraction": 1.5},
     "MatchingConfig.ess_fraction = 1.5: Input should be less than or equal to 1"),
    (MatchingConfig, {"band_offsets_m": ()},
     "MatchingConfig.band_offsets_m = (): Tuple should have at least 1 item after validation, not 0"),
    (MatchingConfig, {"junction_apply_min_m": 30.0},
     "MatchingConfig: needs junction_apply_max_m > junction_apply_min_m, got 25.0, 30.0"),
    (GridConfig, {"cell_m": 0.05}, "GridConfig.cell_m = 0.05: Input should be greater than or equal to 0.1"),
    (GridConfig, {"recentre_m": 500.0},
     "GridConfig: recentre_m = 500.0: must be below half the window's side, size_cells x cell_m / 2 = 80.0 m"),
    (EgoMotionNoise, {"speed_std_mps": 0.0}, "EgoMotionNoise.speed_std_mps = 0.0: Input should be greater than 0"),
    (TrainConfig, {"lr_grid": (0.01, -1.0)}, "TrainConfig.lr_grid.1 = -1.0: Input should be greater than 0"),
    (TrainConfig, {"momentum": 1.0}, "TrainConfig.momentum = 1.0: Input should be less than 1"),
    (TrainConfig, {"balance": "equal"}, "TrainConfig.balance = 'equal': Input should be 'sample' or 'inverse'"),
    (TrainConfig, {"topology": "topo-3-1-16", "crop_px": 6},
     "TrainConfig: crop_px must be a positive multiple of 2**(nl-1) = 4, got 6"),
])
def test_a_bad_value_is_one_line_naming_the_field(cls, kwargs, message):
    with pytest.raises(ConfigError) as info:
        cls(**kwargs)
    assert str(info.value) == message
    assert isinstance(info.value, ValueError)  # callers that catch ValueError keep working


def test_an_unknown_key_names_the_allowed_ones():
    with pytest.raises(ConfigError, match=r"^GridConfig: unknown key 'cell' \(allowed: cell_m, size_cells, "):
        GridConfig(cell=0.5)
    with pytest.raises(ConfigError, match=r"^LocalizerConfig: unknown key 'grid.cell' \(allowed: cell_m, "):
        LocalizerConfig(grid={"cell": 0.5})
    with pytest.raises(ConfigError, match=r"^TrainConfig: unknown key 'mode' \(allowed: topology, .*pixels\)$"):
        TrainConfig(mode="patches")  # not settable


def test_several_problems_are_one_line():
    with pytest.raises(ConfigError) as info:
        GridConfig(cell_m=5.0, size_cells=8)
    assert str(info.value) == ("GridConfig.cell_m = 5.0: Input should be less than or equal to 1; "
                               "GridConfig.size_cells = 8: Input should be greater than or equal to 16")


def test_values_are_kept_as_given():
    # no conversion: the checked config computes exactly what the unchecked one did
    cfg = PipelineConfig(seed=np.int64(3), variant="no_optical_map", side_margin_px=2)
    assert type(cfg.seed) is np.int64 and cfg.variant == "none" and cfg.side_margin_px == 2
    assert type(LaneConfig(cell_m=1).cell_m) is int
    assert type(EgoMotionNoise(speed_std_mps=np.float32(0.1)).speed_std_mps) is np.float32
    assert MatchingConfig(band_offsets_m=[0.5, 1]).band_offsets_m == (0.5, 1)
    edges = ShapingConfig(bin_edges_m=[0, 1, 3]).bin_edges_m
    assert edges.dtype == float and edges.tolist() == [0.0, 1.0, 3.0]


def test_dataclass_behaviour_is_kept():
    cfg = MatchingConfig(n_particles=200)
    assert dataclasses.replace(cfg, temperature=0.2).temperature == 0.2
    with pytest.raises(ConfigError, match="MatchingConfig.temperature = 0.0"):
        dataclasses.replace(cfg, temperature=0.0)  # replace checks too
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_particles = 10
    assert cfg == MatchingConfig(n_particles=200) and hash(cfg) == hash(MatchingConfig(n_particles=200))
    assert LocalizerConfig() == LocalizerConfig() and hash(LaneConfig()) == hash(LaneConfig())
    assert pickle.loads(pickle.dumps(cfg)) == cfg
    pipe = pickle.loads(pickle.dumps(PipelineConfig(variant="labels")))
    assert pipe.variant == "labels" and np.array_equal(pipe.shaping.bin_edges_m, ShapingConfig().bin_edges_m)
    inner = GridConfig(size_cells=64, recentre_m=5.0)
    assert LocalizerConfig(grid=inner).grid is inner  # a config given is used as it is
    assert TrainConfig().mode == "dense-crops" and TrainConfig(seed=2).to_dict()["lr_grid"] == [0.003, 0.01, 0.03]


def test_checked_config_on_a_new_class():
    @checked_config
    class Small:
        #: a length [m]
        length_m: float = 1.0

    assert Small(length_m=2.0).length_m == 2.0
    with pytest.raises(ConfigError, match=r"^Small.length_m = 'x': Input should be a valid number"):
        Small(length_m="x")


def _commented_fields(cls) -> set[str]:
    out, pending = set(), False
    for line in inspect.getsource(cls).splitlines():
        s = line.strip()
        m = re.match(r"^([a-z_][a-z0-9_]*)\s*:", s)
        if m and pending:
            out.add(m.group(1))
        pending = s.startswith("#:") or (pending and s.startswith("#") and not m)
    return out


@pytest.mark.parametrize("section, cls", SECTIONS, ids=[name for name, _ in SECTIONS])
def test_every_field_of_every_section_has_a_comment(section, cls):
    names = [f.name for f in dataclasses.fields(cls)]
    assert names and set(cls.__pydantic_fields__) == set(names)
    missing = sorted(set(names) - _commented_fields(cls))
    assert missing == [], f"{section}: fields without a '#:' comment"


def test_the_sections_name_every_checked_config():
    assert [name for name, _ in SECTIONS] == [
        "pipeline", "pipeline.localization", "pipeline.localization.grid", "pipeline.localization.matching",
        "pipeline.localization.ekf_noise", "pipeline.shaping", "lanes", "training"]
    assert {cls for _, cls in SECTIONS} == {PipelineConfig, LocalizerConfig, GridConfig, MatchingConfig,
                                            EgoMotionNoise, ShapingConfig, LaneConfig, TrainConfig}
