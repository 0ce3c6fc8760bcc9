"""The Table I analog of a topology study and the MCC-vs-pyramid-levels figure.

Limmer et al. (ITSC 2016), "Scene Labeling Results": every topology ``topo-{nl}-{nc}-{nf}`` was
trained three times and Table I gives the mean of the three evaluations per topology (MCC, ACC,
IU_global, IU_road, IU_veh); the figure plots the MCC against ``nl`` = 1..5 with one line per
``(nc, kc, nf)`` family. :func:`aggregate` turns one record per trained model (as written by
:mod:`roadpred.perception.study`) into one row per topology with the mean, the spread (max - min) over
repeats and the paper's values beside ours; :func:`table_markdown` and :func:`plot_mcc_vs_levels`
render them. Pure functions of the records: the same records give byte-identical table files.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from roadpred.perception.network import CONV_VARIANTS, FILTER_VARIANTS, LEVEL_RANGE, parse_topology

METRICS: tuple[tuple[str, str], ...] = (
    ("mcc", "MCC"),
    ("acc", "ACC"),
    ("iu_global", "IU_global"),
    ("iu_road", "IU_road"),
    ("iu_vehicle", "IU_veh"),
)
"""``(metrics key, column title)`` of the paper's Table I."""

PAPER_TABLE1: dict[str, tuple[float, float, float, float, float]] = {
    "topo-1-1-16": (0.56, 0.69, 0.40, 0.67, 0.31),
    "topo-1-1-32": (0.60, 0.71, 0.43, 0.70, 0.38),
    "topo-1-3-16": (0.61, 0.72, 0.44, 0.70, 0.38),
    "topo-1-3-32": (0.66, 0.75, 0.48, 0.75, 0.45),
    "topo-2-1-16": (0.66, 0.76, 0.48, 0.78, 0.42),
    "topo-2-1-32": (0.70, 0.78, 0.51, 0.82, 0.48),
    "topo-2-3-16": (0.71, 0.79, 0.52, 0.82, 0.49),
    "topo-2-3-32": (0.72, 0.80, 0.54, 0.83, 0.52),
    "topo-3-1-16": (0.71, 0.79, 0.52, 0.84, 0.48),
    "topo-3-1-32": (0.73, 0.81, 0.54, 0.86, 0.52),
    "topo-3-3-16": (0.75, 0.82, 0.56, 0.86, 0.55),
    "topo-3-3-32": (0.76, 0.83, 0.58, 0.87, 0.57),
    "topo-4-1-16": (0.73, 0.80, 0.53, 0.86, 0.46),
    "topo-4-1-32": (0.73, 0.81, 0.53, 0.86, 0.49),
    "topo-4-3-16": (0.75, 0.82, 0.56, 0.86, 0.56),
    "topo-4-3-32": (0.77, 0.83, 0.59, 0.88, 0.58),
    "topo-5-1-16": (0.71, 0.79, 0.50, 0.85, 0.43),
    "topo-5-1-32": (0.71, 0.79, 0.51, 0.86, 0.46),
    "topo-5-3-16": (0.75, 0.82, 0.56, 0.87, 0.56),
    "topo-5-3-32": (0.77, 0.83, 0.57, 0.88, 0.59),
}
"""The paper's Table I (real NIR data, mean of three trainings): MCC, ACC, IU_global, IU_road, IU_veh."""


def family_name(n_conv: int, n_filters: int) -> str:
    """Legend name of a family, the paper's ``topo-*-{nc}-{nf}``."""
    return f"topo-*-{n_conv}-{n_filters}"


def aggregate(records: Sequence[Mapping]) -> list[dict]:
    """One Table I row per topology from one record per trained model.

    Parameters
    ----------
    records : sequence of mappings
        Each with ``topology`` (str), ``repeat`` (int), ``metrics`` (a
        :func:`~roadpred.perception.metrics.segmentation_metrics` dict of the evaluation data),
        ``train_wall_s`` and ``eval_wall_s`` [s], ``steps`` and ``lr``.

    Returns
    -------
    list of dict
        Ordered by ``nl``, ``nc``, ``nf``; each row holds ``topology``, ``n_levels``, ``n_conv``,
        ``n_filters``, ``repeats`` (sorted), ``n_models``, per metric ``{key: {"mean", "spread",
        "values"}}`` (spread = max - min over repeats, 0 for one model; None where no value),
        ``paper`` {key: value} (or None), ``train_wall_s`` / ``eval_wall_s`` (mean over repeats),
        ``steps`` and ``lr`` (lists over repeats).
    """
    by_topology: dict[str, list[Mapping]] = {}
    for rec in records:
        by_topology.setdefault(str(rec["topology"]), []).append(rec)
    rows = []
    for name in sorted(by_topology, key=lambda n: _order_key(parse_topology(n))):
        recs = sorted(by_topology[name], key=lambda r: int(r["repeat"]))
        topo = parse_topology(name)
        row: dict = {"topology": name, "n_levels": topo.n_levels, "n_conv": topo.n_conv,
                     "n_filters": topo.n_filters, "repeats": [int(r["repeat"]) for r in recs],
                     "n_models": len(recs)}
        for key, _ in METRICS:
            values = [r["metrics"].get(key) for r in recs]
            finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
            row[key] = {"mean": float(np.mean(finite)) if finite else None,
                        "spread": float(max(finite) - min(finite)) if finite else None,
                        "values": [None if v is None else float(v) for v in values]}
        paper = PAPER_TABLE1.get(name)
        row["paper"] = None if paper is None else dict(zip((k for k, _ in METRICS), paper, strict=True))
        for key in ("train_wall_s", "eval_wall_s"):
            row[key] = float(np.mean([float(r[key]) for r in recs]))
        row["steps"] = [int(r["steps"]) for r in recs]
        row["lr"] = [float(r["lr"]) for r in recs]
        rows.append(row)
    return rows


def _order_key(topo) -> tuple[int, int, int]:
    return (topo.n_levels, [nc for nc, _ in CONV_VARIANTS].index(topo.n_conv), topo.n_filters)


def _cell(stat: Mapping | None, digits: int = 2) -> str:
    if stat is None or stat.get("mean") is None:
        return "-"
    text = f"{stat['mean']:.{digits}f}"
    if len(stat.get("values", ())) > 1:
        text += f" ± {stat['spread'] / 2:.{digits}f}"
    return text


def table_markdown(rows: Sequence[Mapping]) -> str:
    """The Table I analog as Markdown: ours (mean ± half-spread over repeats) / the paper's per column.

    Columns: topology, for each metric "ours / paper", repeats, steps, learn rate, train and evaluation
    wall time per model [s]. Bold marks the best of our means per metric (the paper marks its best).
    """
    best = {}
    for key, _ in METRICS:
        means = [row[key]["mean"] for row in rows if row[key]["mean"] is not None]
        best[key] = max(means) if means else None
    titles = ["topology"] + [f"{title} ours / paper" for _, title in METRICS] + [
        "models", "steps", "lr", "train s/model", "eval s/model"]
    lines = ["| " + " | ".join(titles) + " |", "|" + "|".join(" --- " for _ in titles) + "|"]
    for row in rows:
        cells = [row["topology"]]
        for key, _ in METRICS:
            ours = _cell(row[key])
            if best[key] is not None and row[key]["mean"] is not None and round(row[key]["mean"], 2) == round(best[key], 2):
                ours = f"**{ours}**"
            paper = "-" if row["paper"] is None else f"{row['paper'][key]:.2f}"
            cells.append(f"{ours} / {paper}")
        cells.append(str(row["n_models"]))
        cells.append("/".join(str(s) for s in sorted(set(row["steps"]))))
        cells.append("/".join(f"{v:g}" for v in row["lr"]))
        cells.append(f"{row['train_wall_s']:.0f}")
        cells.append(f"{row['eval_wall_s']:.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def levels_series(rows: Sequence[Mapping], key: str = "mcc") -> dict[str, dict[str, list]]:
    """Per family ``topo-*-{nc}-{nf}``: ``{"levels": [nl...], "ours": [mean...], "spread": [...],
    "paper": [...]}`` over the levels present (None where a value is missing)."""
    series: dict[str, dict[str, list]] = {}
    for nc, _ in CONV_VARIANTS:
        for nf in FILTER_VARIANTS:
            fam = [r for r in rows if r["n_conv"] == nc and r["n_filters"] == nf]
            if not fam:
                continue
            fam = sorted(fam, key=lambda r: r["n_levels"])
            series[family_name(nc, nf)] = {
                "levels": [r["n_levels"] for r in fam],
                "ours": [r[key]["mean"] for r in fam],
                "spread": [r[key]["spread"] for r in fam],
                "paper": [None if r["paper"] is None else r["paper"][key] for r in fam],
            }
    return series


def levels_summary(rows: Sequence[Mapping], key: str = "mcc") -> str:
    """Markdown: per ``nl`` the mean over the families present of our mean and of the paper's value,
    and the change from ``nl - 1`` -- the paper's finding is gains up to 3 levels, then flat."""
    lines = [f"| nl | families | {key.upper()} ours (mean of families) | change | paper | change |",
             "| --- | --- | --- | --- | --- | --- |"]
    previous: tuple[float | None, float | None] = (None, None)
    for nl in range(LEVEL_RANGE[0], LEVEL_RANGE[1] + 1):
        at = [r for r in rows if r["n_levels"] == nl and r[key]["mean"] is not None]
        if not at:
            continue
        ours = float(np.mean([r[key]["mean"] for r in at]))
        papers = [r["paper"][key] for r in at if r["paper"] is not None]
        paper = float(np.mean(papers)) if papers else None
        cells = [str(nl), str(len(at)), f"{ours:.3f}",
                 "-" if previous[0] is None else f"{ours - previous[0]:+.3f}",
                 "-" if paper is None else f"{paper:.3f}",
                 "-" if paper is None or previous[1] is None else f"{paper - previous[1]:+.3f}"]
        lines.append("| " + " | ".join(cells) + " |")
        previous = (ours, paper)
    return "\n".join(lines) + "\n"


def plot_mcc_vs_levels(rows: Sequence[Mapping], path: Path | str, *, title: str = "") -> None:
    """The paper's figure: MCC against pyramid levels, one line per family (ours solid with the
    spread over repeats as error bars, the paper's Table I thin and dashed in the same colour)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    colours = {"topo-*-3-32": "#ffc305", "topo-*-3-16": "#418f61", "topo-*-1-32": "#9e5dcf",
               "topo-*-1-16": "#294a77"}
    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=110)
    for fam, s in levels_series(rows).items():
        colour = colours.get(fam)
        ours = [np.nan if v is None else v for v in s["ours"]]
        err = [0.0 if v is None else v / 2 for v in s["spread"]]
        ax.errorbar(s["levels"], ours, yerr=err, color=colour, lw=2.2, marker="o", capsize=3, label=f"{fam} (ours)")
        paper = [np.nan if v is None else v for v in s["paper"]]
        ax.plot(s["levels"], paper, color=colour, lw=1.0, ls="--", marker=".", alpha=0.8, label=f"{fam} (paper)")
    ax.set_xlim(LEVEL_RANGE[0] - 0.1, LEVEL_RANGE[1] + 0.1)
    ax.set_xticks(range(LEVEL_RANGE[0], LEVEL_RANGE[1] + 1))
    ax.set_xlabel("pyramid levels nl")
    ax.set_ylabel("MCC (evaluation data)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, format="png", metadata={"Software": None})
    plt.close(fig)
