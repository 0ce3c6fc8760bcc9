"""``roadpred train --all`` on a tiny budget, its resume, its bad inputs, and the Table I writer."""

from __future__ import annotations

import json

import pytest

from roadpred.cli import train as train_cli
from roadpred.perception.table1 import PAPER_TABLE1, aggregate, levels_series, levels_summary, table_markdown

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TOPOLOGIES = ("topo-1-1-16", "topo-2-1-16")


def _args(tiny_data, out, *extra):
    return ["--all", "--data", str(tiny_data[0]), "--val-data", str(tiny_data[1]), "--eval-data", str(tiny_data[2]),
            "--resolution", "80x60", "--topologies", *TOPOLOGIES, "--steps", "2", "--lr", "0.01", "--crop", "16",
            "--crops-per-step", "2", "--samples-per-class", "8", "--val-frames", "2", "--eval-frames", "2",
            "--out", str(out), *extra]


@pytest.fixture(scope="module")
def tiny_study(tiny_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    assert train_cli.main(_args(tiny_data, out)) == 0
    return out


def test_train_all_writes_models_table_and_figure(tiny_study):
    for name in TOPOLOGIES:
        assert (tiny_study / f"{name}.pt").is_file() and not (tiny_study / f"{name}.ckpt").exists()
        record = json.loads((tiny_study / f"{name}.json").read_text())
        assert record["steps"] == 2 and record["eval_frames"] == 2 and record["eval_seeds"] == [13]
    table = json.loads((tiny_study / "table1.json").read_text())
    assert [r["topology"] for r in table["rows"]] == list(TOPOLOGIES)
    assert table["study"]["steps"] == 2 and table["study"]["crop"].startswith("16x16 px, 2 crops")
    md = (tiny_study / "table1.md").read_text()
    assert "| topo-1-1-16 |" in md and "/ 0.56 |" in md  # the paper's MCC beside ours
    assert (tiny_study / "mcc_vs_levels.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_train_all_resumes_by_skipping_finished_models(tiny_study, tiny_data, monkeypatch):
    pt = tiny_study / "topo-2-1-16.pt"
    stamp, table = pt.stat().st_mtime_ns, (tiny_study / "table1.json").read_bytes()
    (tiny_study / "topo-2-1-16.json").unlink()  # trained, not evaluated: evaluated again, not retrained

    def no_training(*args, **kwargs):
        raise AssertionError("a finished model was trained again")

    monkeypatch.setattr(train_cli, "train", no_training)
    assert train_cli.main(_args(tiny_data, tiny_study)) == 0
    assert pt.stat().st_mtime_ns == stamp
    before, after = json.loads(table)["rows"], json.loads((tiny_study / "table1.json").read_bytes())["rows"]
    for a, b in zip(before, after, strict=True):  # the same metrics again (wall times differ)
        assert all(a[key] == b[key] for key in ("topology", "mcc", "acc", "iu_global", "iu_road", "iu_vehicle"))


def test_extra_repeats_for_a_subset_join_the_table(tiny_study, tiny_data):
    args = _args(tiny_data, tiny_study)
    i = args.index("--topologies")
    args[i + 1 : i + 1 + len(TOPOLOGIES)] = ["topo-1-1-16"]
    assert train_cli.main([*args, "--repeats", "2"]) == 0
    record = json.loads((tiny_study / "topo-1-1-16-r1.json").read_text())
    assert record["repeat"] == 1 and record["seed"] == 1  # seed + repeat (--seed default 0)
    rows = {r["topology"]: r for r in json.loads((tiny_study / "table1.json").read_text())["rows"]}
    assert set(rows) == set(TOPOLOGIES) and rows["topo-1-1-16"]["repeats"] == [0, 1]
    assert rows["topo-2-1-16"]["n_models"] == 1 and "±" in (tiny_study / "table1.md").read_text()


@pytest.mark.parametrize("extra, needle", [
    (["--topologies", "topo-9-1-16"], "unknown network topology 'topo-9-1-16'"),
    (["--address", "localhost:1"], "only the ray backend"),
    (["--repeats", "0"], "--repeats must be >= 1"),
])
def test_train_all_bad_inputs_are_one_line_errors(tiny_data, tmp_path, capsys, extra, needle):
    assert train_cli.main(_args(tiny_data, tmp_path / "s", *extra)) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_train_all_needs_held_out_evaluation_data(tiny_data, tmp_path, capsys):
    args = _args(tiny_data, tmp_path / "s")
    i = args.index("--eval-data")
    assert train_cli.main(args[:i] + args[i + 2:]) == 2
    assert "--eval-data" in capsys.readouterr().err
    args[i + 1] = str(tiny_data[0])  # the training drive itself
    assert train_cli.main(args) == 2
    assert "shares drive seeds [11]" in capsys.readouterr().err


# --- the table writer ----------------------------------------------------------------------------------


def _record(topology, repeat, mcc, wall=10.0):
    metrics = {"mcc": mcc, "acc": mcc + 0.1, "iu_global": mcc - 0.2, "iu_road": mcc + 0.15, "iu_vehicle": None}
    return {"topology": topology, "repeat": repeat, "metrics": metrics, "train_wall_s": wall, "eval_wall_s": 1.0,
            "steps": 250, "lr": 0.03}


def test_aggregate_means_spreads_and_paper_values():
    records = [_record("topo-2-3-32", 1, 0.70), _record("topo-1-1-16", 0, 0.50), _record("topo-2-3-32", 0, 0.60)]
    rows = aggregate(records)
    assert [r["topology"] for r in rows] == ["topo-1-1-16", "topo-2-3-32"]  # paper order
    row = rows[1]
    assert row["repeats"] == [0, 1] and row["n_models"] == 2
    assert row["mcc"]["mean"] == pytest.approx(0.65) and row["mcc"]["spread"] == pytest.approx(0.10)
    assert row["mcc"]["values"] == [0.60, 0.70] and row["iu_vehicle"]["mean"] is None
    assert row["paper"]["mcc"] == PAPER_TABLE1["topo-2-3-32"][0] == 0.72
    md = table_markdown(rows)
    assert "| topo-2-3-32 | **0.65 ± 0.05** / 0.72 |" in md and "| - / 0.52 |" in md
    assert md == table_markdown(aggregate(list(reversed(records))))  # order of the records does not matter
    series = levels_series(rows)
    assert series["topo-*-3-32"] == {"levels": [2], "ours": [pytest.approx(0.65)], "spread": [pytest.approx(0.1)],
                                     "paper": [0.72]}
    assert list(series) == ["topo-*-1-16", "topo-*-3-32"]


def test_paper_table_has_all_twenty_topologies():
    from roadpred.perception.network import all_topology_names

    assert tuple(PAPER_TABLE1) == all_topology_names()
    assert PAPER_TABLE1["topo-4-3-32"] == (0.77, 0.83, 0.59, 0.88, 0.58)


def test_levels_summary_gives_the_change_per_added_level():
    rows = aggregate([_record("topo-1-1-16", 0, 0.50), _record("topo-1-3-16", 0, 0.60), _record("topo-2-1-16", 0, 0.70)])
    text = levels_summary(rows)
    assert "| 1 | 2 | 0.550 | - | 0.585 | - |" in text  # paper: (0.56 + 0.61) / 2
    assert "| 2 | 1 | 0.700 | +0.150 | 0.660 | +0.075 |" in text
