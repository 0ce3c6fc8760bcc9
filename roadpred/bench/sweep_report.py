"""``DIR/report.md`` of a sweep, with one figure per varied parameter, from ``rows.csv`` and ``sweep.json``.

For each varied parameter ``p`` the rows that move it are taken (``varied`` is ``p``, or ``*`` in a
product sweep) and grouped by its value; each group's mean over its seeds (and, in a product sweep,
over the other parameters) is plotted. ``figures/<p>.png`` has one panel per distance bin - mean
lateral error [m] over the frames where the pipeline did not fail (``error_m``) - and a last panel with
the failure rate, one line per pipeline. A point where a pipeline failed on every frame has no error
(a gap in its line) but a failure rate of 100 %. Failed tasks are listed, not plotted.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from roadpred.bench.ar import colour_of
from roadpred.bench.metrics import bin_key
from roadpred.bench.report import ordered
from roadpred.errors import RoadpredError
from roadpred.io import write_bytes_atomic

ROWS = "rows.csv"


def _float(text: str) -> float:
    return float(text) if text not in ("", None) else float("nan")


def _value(text: str):
    """A parameter cell back as a number where it is one (else the string: a category)."""
    try:
        return float(text)
    except ValueError:
        return text


def curves(rows: list[dict], key: str, bins: list[str]) -> dict:
    """``{pipeline: {"x": [...], "error_m": {bin: [...]}, "failure_rate": [...], "n": [...]}}`` over the
    values of ``key`` (in first-seen order for categories, ascending for numbers), ok rows only."""
    moving = [r for r in rows if r["status"] == "ok" and r["varied"] in (key, "*")]
    groups: dict = defaultdict(lambda: defaultdict(list))
    for r in moving:
        groups[r["pipeline"]][_value(r[key])].append(r)
    out = {}
    for pipe, by_x in groups.items():
        xs = list(by_x)
        if all(isinstance(x, float) for x in xs):
            xs.sort()
        out[pipe] = {"x": xs, "n": [len(by_x[x]) for x in xs],
                     "failure_rate": [float(np.nanmean([_float(r["failure_rate"]) for r in by_x[x]])) for x in xs],
                     "error_m": {b: [_nanmean([_float(r[f"error_m_{b}"]) for r in by_x[x]]) for x in xs]
                                 for b in bins}}
    return out


def _nanmean(values: list[float]) -> float:
    a = np.asarray(values, float)
    return float(np.nanmean(a)) if np.isfinite(a).any() else float("nan")


def _rgb(pipe: str) -> tuple[float, float, float]:
    bgr = colour_of(pipe)
    return bgr[2] / 255, bgr[1] / 255, bgr[0] / 255


def plot_parameter(data: dict, key: str, bins: list[str], path: Path) -> Path:
    """The figure of one parameter (module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cats = list(dict.fromkeys(x for d in data.values() for x in d["x"] if not isinstance(x, float)))

    def pos(xs):
        return [cats.index(x) if x in cats else x for x in xs]

    fig, axes = plt.subplots(1, len(bins) + 1, figsize=(3.3 * (len(bins) + 1), 3.2), squeeze=False)
    axes = axes[0]
    for pipe in ordered(data):
        d = data[pipe]
        style = {"color": _rgb(pipe), "marker": "o", "linestyle": "--" if pipe == "no_optical_map" else "-",
                 "label": pipe}
        for ax, b in zip(axes, bins, strict=False):
            ax.plot(pos(d["x"]), d["error_m"][b], **style)
        axes[-1].plot(pos(d["x"]), [100 * f for f in d["failure_rate"]], **style)
    for ax, b in zip(axes, bins, strict=False):
        ax.set_title(f"error {b} m")
        ys = np.array([y for d in data.values() for y in d["error_m"][b]], float)
        top = float(np.nanmax(ys)) if np.isfinite(ys).any() else 1.0
        ax.set_ylim(0, 1.12 * top if top > 0 else 1.0)
    axes[0].set_ylabel("mean lateral error [m]")
    axes[-1].set_title("failure rate")
    axes[-1].set_ylabel("frames failed [%]")
    axes[-1].set_ylim(-3, 103)
    for ax in axes:
        ax.set_xlabel(key)
        ax.grid(alpha=0.3)
        if cats:
            ax.set_xticks(range(len(cats)), cats)
    axes[-1].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)
    return path


def _fmt(v: float, pct: bool = False) -> str:
    if not np.isfinite(v):
        return "-"
    return f"{100 * v:.0f} %" if pct else f"{v:.2f}"


def table(data: dict, key: str, bins: list[str]) -> list[str]:
    """Markdown: per value of ``key`` and pipeline, error at the first bin and the failure rate."""
    pipes = ordered(data)
    xs = list(dict.fromkeys(x for p in pipes for x in data[p]["x"]))
    head = f"| {key} | " + " | ".join(f"{p}: {bins[0]} m (failed)" for p in pipes) + " |"
    lines = [head, "|" + " --- |" * (len(pipes) + 1)]
    for x in xs:
        cells = []
        for p in pipes:
            d = data[p]
            if x in d["x"]:
                i = d["x"].index(x)
                cells.append(f"{_fmt(d['error_m'][bins[0]][i])} ({_fmt(d['failure_rate'][i], pct=True)})")
            else:
                cells.append("-")
        lines.append(f"| {x:g} | " if isinstance(x, float) else f"| {x} | ")
        lines[-1] += " | ".join(cells) + " |"
    return lines


def write_report(out: Path | str) -> Path:
    """Write ``out/report.md`` and ``out/figures/<parameter>.png`` from ``rows.csv`` (module docstring)."""
    from roadpred.bench.sweep import read_rows

    out = Path(out)
    try:
        meta = json.loads((out / "sweep.json").read_text(encoding="utf-8"))
        _, rows = read_rows(out / ROWS)
    except (OSError, ValueError) as exc:
        raise RoadpredError(f"{out}: no sweep results to report ({exc})") from None
    plan = meta["plan"]
    from roadpred.bench.sweep import previous_runs

    runs = previous_runs(out)
    bins = [bin_key(*b) for b in plan["distance_bins_m"]]
    cols = meta["columns"]
    keys = cols[cols.index("varied") + 1:cols.index("pipeline")]  # file order (sweep.json sorts its keys)
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] == "error"]
    md = [f"# Sweep report: `{plan['name']}`", "", plan.get("description", "") or "", "",
          f"Base scene `{Path(plan['base']).name}`, combine `{plan['combine']}`, seeds {plan['seeds']}, "
          f"{plan['frames']} frames per task, pipelines {', '.join(f'`{p}`' for p in plan['pipelines'])}; "
          f"fixed: {plan['set'] or 'nothing'}.", "",
          f"{len(rows)} rows ({len(ok)} ok, {len(failed)} failed) of {meta['tasks']} task(s); roadpred "
          f"{meta['roadpred_version']}.", "",
          "Error: mean absolute lateral error [m] of the estimated ego-lane centre against the true trajectory "
          "over the frames where the pipeline did not fail (the bench's `error_m`); failure rate: share of frames "
          "without an optical map. Each point is the mean over its seeds"
          + (" and the other parameters." if plan["combine"] == "product" else
             "; the other parameters stay at the base scene's value.")
          + " Lines that coincide (at far bins the camera pipelines often have no estimate and use the "
          "digital map, like `no_optical_map`) hide each other; the tables give the numbers.", ""]
    for key in keys:
        data = curves(rows, key, bins)
        if not data:
            continue
        name = key.replace("/", "_")
        plot_parameter(data, key, bins, out / "figures" / f"{name}.png")
        md += [f"## {key}", "", f"![{key}](figures/{name}.png)", "", *table(data, key, bins), ""]
    if failed:
        md += ["## Failed tasks", "", "| task | parameters | seed | error |", "| --- | --- | --- | --- |"]
        seen = set()
        for r in failed:
            if r["task"] in seen:
                continue
            seen.add(r["task"])
            params = ", ".join(f"{k}={r[k]}" for k in keys)
            md.append(f"| {r['task']} | {params} | {r['seed']} | {r['error_kind']}: {r['error_message']} |")
        md.append("")
    md += ["## Runs", "", "| run | backend | workers x threads | tasks run | skipped | failed | wall time |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    md += [f"| {i + 1} | {r.get('backend')}{' ' + r['address'] if r.get('address') else ''} | "
           f"{r.get('workers')} x {r.get('threads_per_worker')} | {r.get('tasks_run')} | {r.get('tasks_skipped')} | "
           f"{r.get('tasks_failed')} | {r.get('wall_s', 0):.0f} s |" for i, r in enumerate(runs)]
    md += ["", "Plan (`sweep.json`):", "", "```json", json.dumps(plan, indent=2, sort_keys=True), "```", ""]
    path = out / "report.md"
    write_bytes_atomic(path, "\n".join(md).encode("utf-8"))
    return path


__all__ = ["curves", "plot_parameter", "table", "write_report"]
