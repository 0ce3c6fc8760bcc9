"""The error budget: how much of each method's error each error source of a real drive causes.

A bench run of ``bench/error_budget.toml`` holds, per sequence ``X`` (A-E), the sequence with every
error source on (key ``X``) and once with each source turned off alone (key ``X-no_<source>``, the
suite entry's ``set`` table switches it off). From its ``results.json`` this module computes, per
method, sequence, distance bin and source::

    share = (error with every source on - error with that source off) / error with every source on

the part of the error that goes away when the source is removed (negative: removing it makes the
method worse, e.g. where two errors cancelled). Shares of different sources need not add up to 1
(sources interact); the table says so.

``roadpred budget DIR`` (DIR: the bench run's output) writes ``DIR/budget.json``, ``DIR/budget.md``
and ``DIR/figures/budget.png``. The bench report's paper comparison (:mod:`roadpred.bench.report`)
reads ``budget.json`` to name, for each cell outside 0.67-1.5x of the paper, the source with the
largest share.
"""

from __future__ import annotations

import json
from pathlib import Path

from roadpred.errors import RoadpredError
from roadpred.io import write_bytes_atomic, write_json_atomic

#: separator of a sequence key and the source turned off: ``A-no_driver``
OFF = "-no_"


def split_key(key: str) -> tuple[str, str | None]:
    """``"A-no_driver"`` -> ``("A", "driver")``; ``"A"`` -> ``("A", None)``."""
    base, sep, source = key.partition(OFF)
    return (base, source) if sep and source else (key, None)


def budget(results: dict) -> dict:
    """The budget of a ``results.json`` document (module docstring).

    Returns ``{"sources": [...], "bins": [...], "sequences": [...], "error_m": {variant: {seq: {bin:
    e}}}, "without_m": {variant: {source: {seq: {bin: e}}}}, "share": {variant: {source: {seq: {bin:
    s}}}}, "mean_share": {variant: {source: {bin: s}}}}`` (``None`` where a figure is missing).
    Raises :class:`~roadpred.errors.RoadpredError` when the run holds no sequence with a source off.
    """
    rc = results.get("road_course", {})
    bins = ["-".join(f"{v:g}" for v in b) for b in results.get("distance_bins_m", [])]
    seqs = [k for k in rc if split_key(k)[1] is None]
    sources = sorted({s for k in rc if (s := split_key(k)[1]) is not None})
    if not sources or not seqs:
        raise RoadpredError("this bench run holds no error-budget pairs: expected sequences 'X' and "
                            f"'X{OFF}<source>' (run bench/error_budget.toml)")
    variants = sorted({v for k in seqs for v in rc[k]})
    out = {"sources": sources, "bins": bins, "sequences": seqs, "error_m": {}, "without_m": {}, "share": {},
           "mean_share": {}}
    for v in variants:
        out["error_m"][v] = {q: {b: _err(rc, q, v, b) for b in bins} for q in seqs}
        out["without_m"][v], out["share"][v], out["mean_share"][v] = {}, {}, {}
        for s in sources:
            wo = {q: {b: _err(rc, f"{q}{OFF}{s}", v, b) for b in bins} for q in seqs}
            share = {q: {b: _share(out["error_m"][v][q][b], wo[q][b]) for b in bins} for q in seqs}
            out["without_m"][v][s], out["share"][v][s] = wo, share
            out["mean_share"][v][s] = {b: _mean([share[q][b] for q in seqs]) for b in bins}
    return out


def _err(rc: dict, key: str, variant: str, b: str) -> float | None:
    e = rc.get(key, {}).get(variant, {}).get("error_with_fallback_m", {}).get(b)
    return None if e is None else float(e)


def _share(full: float | None, without: float | None) -> float | None:
    if full is None or without is None or full <= 0:
        return None
    return round((full - without) / full, 4)


def _mean(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    return round(sum(vals) / len(vals), 4) if vals else None


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:+.0f} %"


def budget_markdown(doc: dict) -> str:
    """``budget.md``: per method, the mean share of each source per bin over the sequences, then the
    first bin per sequence with the errors."""
    bins, seqs = doc["bins"], doc["sequences"]
    lines = ["# Error budget", "",
             "Share of each method's mean lateral error (against the true trajectory, failed frames on the "
             "digital-map fallback) that goes away when one error source is turned off alone: "
             "(error with all sources on - error without the source) / error with all on. Negative: the "
             "method is worse without the source. Shares need not add up to 100 % (the sources interact).",
             "", f"Sequences: {', '.join(seqs)}. Bins [m]: {', '.join(bins)}.", ""]
    for v in doc["share"]:
        lines += [f"## {v}", "", "| source | " + " | ".join(f"{b} m (mean over {len(seqs)})" for b in bins) + " |",
                  "| --- |" + " --- |" * len(bins)]
        for s in doc["sources"]:
            lines.append(f"| {s} | " + " | ".join(_pct(doc["mean_share"][v][s][b]) for b in bins) + " |")
        first = bins[0]
        lines += ["", f"{first} m per sequence: error with all on [m], then per source the error without it "
                  "[m] (share)", "", "| seq | all on | " + " | ".join(doc["sources"]) + " |",
                  "| --- | --- |" + " --- |" * len(doc["sources"])]
        for q in seqs:
            full = doc["error_m"][v][q][first]
            cells = []
            for s in doc["sources"]:
                w = doc["without_m"][v][s][q][first]
                cells.append("-" if w is None else f"{w:.2f} ({_pct(doc['share'][v][s][q][first])})")
            lines.append(f"| {q} | {'-' if full is None else f'{full:.2f}'} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def budget_figure(doc: dict) -> bytes:
    """PNG: one panel per method, bars of each source's mean share per bin."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    variants, sources, bins = list(doc["share"]), doc["sources"], doc["bins"]
    fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants), 3.6), squeeze=False, sharey=True)
    width = 0.8 / max(1, len(bins))
    for ax, v in zip(axes[0], variants, strict=True):
        x = np.arange(len(sources))
        for j, b in enumerate(bins):
            vals = [doc["mean_share"][v][s][b] for s in sources]
            ax.bar(x + j * width, [100 * (0.0 if e is None else e) for e in vals], width, label=f"{b} m")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xticks(x + 0.4 - width / 2, sources, rotation=35, ha="right")
        ax.set_title(v, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("share of the error [%]")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def write_budget(run_dir: Path) -> dict:
    """Read ``run_dir/results.json``, write ``budget.json``, ``budget.md`` and ``figures/budget.png``."""
    path = Path(run_dir) / "results.json"
    try:
        results = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RoadpredError(f"{path}: missing (run `roadpred bench bench/error_budget.toml --out {run_dir}` first)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RoadpredError(f"{path}: unreadable ({exc})") from None
    if not isinstance(results, dict):
        raise RoadpredError(f"{path}: not a bench results document")
    doc = budget(results)
    # resolved: the checkout's reports/error_budget/budget.json links to the shipped copy the report reads
    write_json_atomic((Path(run_dir) / "budget.json").resolve(), doc)
    write_bytes_atomic(Path(run_dir) / "budget.md", budget_markdown(doc).encode("utf-8"))
    write_bytes_atomic(Path(run_dir) / "figures" / "budget.png", budget_figure(doc))
    return doc
