"""Top-down plot of a world: borders, markings by quality, roadside objects by class, traffic, ego path.

Rendering is deterministic (Agg backend, fixed size, no timestamps in the PNG metadata), so the same
world gives a byte-identical PNG.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from roadpred.world.roadside import KINDS, LINEAR_KINDS  # noqa: E402
from roadpred.world.world import CLASS_NAMES, World  # noqa: E402

CLASS_COLOURS = {0: "#2e7d32", 1: "#555555", 2: "#1565c0", 3: "#90caf9", 4: "#00897b", 5: "#6a1b9a"}
KIND_MARKERS = {"post": "|", "tree": "o", "sign": "s", "building": "s"}
QUALITY_COLOURS = {"good": "#ffb300", "worn": "#8d6e00", "none": "#999999"}


def _segments(world: World, lateral: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
    a = world.road.centreline.offset_points(lateral, s0)
    b = world.road.centreline.offset_points(lateral, s1)
    return np.stack([a, b], axis=1)


def plot_world(world: World, path: str | Path, frame_ids: list[int] | tuple[int, ...] = (),
               summary: dict | None = None) -> None:
    """Write the top-down plot of ``world`` to ``path`` (PNG); ``summary`` = ``world.summary()`` if known.

    Top: the whole road. Below: a 120 m zoom around the ego at each of (up to four of) ``frame_ids``.
    """
    s = summary if summary is not None else world.summary()
    zoom = list(frame_ids)[:4]
    fig = plt.figure(figsize=(14, 11 if zoom else 7), dpi=100)
    grid = fig.add_gridspec(2 if zoom else 1, max(1, len(zoom)), height_ratios=[1.1, 1] if zoom else [1])
    ax = fig.add_subplot(grid[0, :])
    _draw(ax, world, frame_ids, legend=True)
    ax.set_title(f"{world.scene.name}  seed {world.seed}  length {s['length_m']:.0f} m  "
                 f"min radius {s['min_radius_m'] or float('inf'):.0f} m  {s['n_frames']} frames")
    for i, f in enumerate(zoom):
        axz = fig.add_subplot(grid[1, i])
        _draw(axz, world, [f], legend=False)
        k = int(world.frame_ticks[f])
        h = world.ego.heading_rad[k]
        cx = world.ego.x_m[k] + 40.0 * np.cos(h)
        cy = world.ego.y_m[k] + 40.0 * np.sin(h)
        axz.set_xlim(cx - 60.0, cx + 60.0)
        axz.set_ylim(cy - 60.0, cy + 60.0)
        axz.set_title(f"frame {f} (t = {world.frame_times_s[f]:.1f} s)", fontsize=9)
        axz.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(path, format="png", metadata={"Software": None})
    plt.close(fig)


def _draw(ax, world: World, frame_ids, legend: bool) -> None:
    c = world.road.centreline
    ax.set_facecolor("#f4f1e8")
    for curve in ("left_border", "right_border"):
        p = world.road.curve_points(curve)
        ax.plot(p[:, 0], p[:, 1], color="#333333", lw=0.8)
    verge = world.roadside.verge_width_m + world.road.half_width_m
    for side in (-1, 1):
        p = c.offset_points(side * verge)
        ax.plot(p[:, 0], p[:, 1], color=CLASS_COLOURS[0], lw=0.4, ls=":")
    m = world.markings
    if len(m):
        alpha = np.clip(m.retro_mcd / m.new_retro_mcd, 0.15, 1.0)
        colour = matplotlib.colors.to_rgb(QUALITY_COLOURS[world.scene.markings.quality])
        ax.add_collection(LineCollection(_segments(world, m.lateral_m, m.s_start, m.s_end),
                                         colors=[(*colour, a) for a in alpha], linewidths=1.6))
    lin = world.roadside.linear
    for k, name in enumerate(LINEAR_KINDS):
        sel = lin.kind == k
        for lat, a, b in zip(lin.lateral_m[sel], lin.s_start[sel], lin.s_end[sel], strict=True):
            ss = np.linspace(a, b, max(2, int((b - a) / 2.0)))
            p = c.offset_points(np.full(len(ss), lat), ss)
            ax.plot(p[:, 0], p[:, 1], color=CLASS_COLOURS[5], lw=2.0 if name == "guardrail" else 1.0,
                    ls="-" if name == "guardrail" else "--")
    obj = world.roadside.objects
    if len(obj):
        pos = c.offset_points(obj.lateral_m, obj.s)
        for k, name in enumerate(KINDS):
            sel = obj.kind == k
            if sel.any():
                ax.scatter(pos[sel, 0], pos[sel, 1], s=6 if name == "post" else (14 if name != "building" else 60),
                           marker=KIND_MARKERS[name], c=[CLASS_COLOURS[int(obj.class_id[sel][0])]],
                           label=f"{name} ({CLASS_NAMES[int(obj.class_id[sel][0])]})", linewidths=0.6)
    tr = world.traffic
    for a in range(tr.n_agents):
        on = tr.active[:, a]
        if on.any():
            ax.plot(tr.x_m[on, a], tr.y_m[on, a], color=CLASS_COLOURS[int(tr.class_id[a])], lw=0.5, alpha=0.6)
    ax.plot(world.ego.x_m, world.ego.y_m, color="#d50000", lw=1.0, label="ego path")
    for f in frame_ids:
        k = int(world.frame_ticks[f])
        ax.plot(world.ego.x_m[k], world.ego.y_m[k], marker="^", color="#d50000", ms=8)
        ax.annotate(f"frame {f}", (world.ego.x_m[k], world.ego.y_m[k]), fontsize=8, xytext=(6, 6),
                    textcoords="offset points")
        on = tr.active[k]
        ax.scatter(tr.x_m[k, on], tr.y_m[k, on], s=18, c=[CLASS_COLOURS[int(v)] for v in tr.class_id[on]],
                   marker="D", edgecolors="black", linewidths=0.4)
    if not legend:
        ax.set_aspect("equal", adjustable="box")
        return
    ax.plot([], [], color=QUALITY_COLOURS[world.scene.markings.quality], lw=1.6,
            label=f"markings: {world.scene.markings.quality}")
    ax.plot([], [], color=CLASS_COLOURS[2], lw=0.8, label="vehicles")
    ax.plot([], [], color=CLASS_COLOURS[4], lw=0.8, label="VRUs")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.legend(loc="best", fontsize=7, markerscale=1.2)
    ax.grid(True, lw=0.3, alpha=0.5)
