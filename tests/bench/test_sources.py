"""Reading a data set's truth columns: damaged records are one line naming the file and line."""

from __future__ import annotations

import json

import pytest

from roadpred.bench.sources import truth_from_dataset
from roadpred.records.recording import RecordingError, dataset_sequences

GOOD = {"sequence": 0, "frame": 0,
        "truth": {"pose": {"x_m": 1.0, "y_m": 2.0, "heading_rad": 0.1},
                  "road_course": {"x_m": [0.0, 10.0], "ego_lane_centre": [0.0, None]}}}


def _folder(tmp_path, records, maps=None):
    (tmp_path / "map.json").write_text(json.dumps({"sequences": [{"sequence": 0}]} if maps is None else maps))
    (tmp_path / "frames.jsonl").write_text("".join((r if isinstance(r, str) else json.dumps(r)) + "\n"
                                                   for r in records))
    return tmp_path


def test_good_truth_reads(tmp_path) -> None:
    t = truth_from_dataset(_folder(tmp_path, [GOOD, GOOD | {"frame": 1}]))
    assert t.pose.shape == (2, 3) and t.lateral_m["ego_lane_centre"].shape == (2, 2)


@pytest.mark.parametrize("bad", [
    "[1, 2]", "{not json", json.dumps(GOOD | {"truth": None}), json.dumps(GOOD | {"sequence": "x"}),
    json.dumps({k: v for k, v in GOOD.items() if k != "truth"}),
    json.dumps(GOOD | {"truth": {"pose": {"x_m": "a", "y_m": 0, "heading_rad": 0}, "road_course": {"x_m": []}}}),
])
def test_damaged_record_is_one_line_with_its_line_number(tmp_path, bad) -> None:
    with pytest.raises(RecordingError, match=r"frames.jsonl: line 2: no usable truth") as err:
        truth_from_dataset(_folder(tmp_path, [GOOD, bad]))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("maps", [[1, 2], {"sequences": [1]}, {"sequences": [{"seq": 0}]}])
def test_damaged_map_file_is_one_line(tmp_path, maps) -> None:
    with pytest.raises(RecordingError, match="map.json: expected"):
        dataset_sequences(_folder(tmp_path, [GOOD], maps))
