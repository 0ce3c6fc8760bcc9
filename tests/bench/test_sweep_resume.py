"""roadpred sweep --resume never reuses stale or edited rows: the code fingerprint and per-row checksums."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from roadpred.bench import sweep as sweep_mod
from roadpred.bench.sweep import ROW_SUMS, ROWS, TIMING_COLUMNS, read_rows, run_sweep
from roadpred.bench.sweepfile import load_sweep
from roadpred.errors import RoadpredError

ROOT = Path(__file__).resolve().parents[2]
TINY_A = ROOT / "bench" / "scenes" / "tiny_A.toml"
SWEEP = f"""
[sweep]
name = "r"
base = "{TINY_A}"
pipelines = ["no_optical_map"]
seeds = [1]
frames = 3
[set]
"camera.width_px" = 160
"camera.height_px" = 120
[vary."gnss.white_sigma_m"]
values = [0.5, 1.0]
"""


def _table(out: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in read_rows(out / ROWS)[1]]


@pytest.fixture()
def done(tmp_path) -> tuple[Path, Path]:
    path = tmp_path / "s.toml"
    path.write_text(SWEEP)
    out = tmp_path / "out"
    run_sweep(load_sweep(path), out, backend="sequential")
    return path, out


def test_forged_row_is_recomputed_on_resume(done) -> None:
    path, out = done
    reference = _table(out)
    header, rows = read_rows(out / ROWS)
    rows[0]["error_m_0-30"] = "0.001"  # a figure edited by hand
    with open(out / ROWS, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=header, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    timings = run_sweep(load_sweep(path), out, backend="sequential", resume=True)
    assert timings["tasks_run"] == 1 and timings["tasks_skipped"] == 1
    assert _table(out) == reference
    assert len(json.loads((out / ROW_SUMS).read_text())) == 2


def test_resume_refuses_results_of_other_code(done, monkeypatch) -> None:
    path, out = done
    monkeypatch.setattr(sweep_mod, "code_fingerprint", lambda: "f" * 64)
    with pytest.raises(RoadpredError, match="made by other roadpred code") as err:
        run_sweep(load_sweep(path), out, backend="sequential", resume=True)
    assert "\n" not in str(err.value)
