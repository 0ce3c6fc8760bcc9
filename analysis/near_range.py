"""The first metres: ego-lane-centre error per look-ahead bin, with and without the near-range carry.

Runs each scene's first frames through the bench's real chain (``build_world``, ``simulate_sensors``,
``NirRenderer``, ``frames_from_suite``, :class:`~roadpred.pipeline.RoadCoursePipeline`) for the variants
``labels`` and ``cnn:<model>`` side by side (one localization, as the bench runner shares it), and
prints the mean |estimated ego-lane centre - true trajectory| [m] (the bench's
:func:`~roadpred.bench.metrics.frame_errors`: the digital course where the estimate is invalid) per
look-ahead bin ``[0, 2.5)``, ``[2.5, 5)``, ``[5, 7.5)``, ``[7.5, 10)``, ``[10, 15)``, ``[15, 20)``,
``[20, 30]`` m, plus the error at 0 m and 10 m and its mean over 0-5 m (and the frames whose error jumps at
0 m, :func:`jumps`), once with the near-range carry
(:class:`~roadpred.perception.optical_map.ShapingConfig` ``near_carry=True``, the default) and once without
(``before``: the shaping as it was, a Taylor extension of the border spline).

The bench holds truth; the pipeline never sees it. Usage::

    .venv/bin/python -m analysis.near_range --frames 150
    .venv/bin/python -m analysis.near_range --scenes scenes/A_regular.toml scenes/D_snow.toml --frames 150
    .venv/bin/python -m analysis.near_range --mode after --variants labels
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np

EDGES_M = (0.0, 2.5, 5.0, 7.5, 10.0, 15.0, 20.0, 30.0)
VARIANTS = ("labels", "cnn:topo-5-3-16")


def _pipelines(variants, model_path: str, carry: bool) -> dict:
    from roadpred.perception.modelfile import load_model
    from roadpred.perception.optical_map import ShapingConfig
    from roadpred.pipeline import PipelineConfig, RoadCoursePipeline, parse_variant

    model = None
    out = {}
    for v in variants:
        base, _ = parse_variant(v)
        if base == "cnn" and model is None:
            model = load_model(model_path)
        cfg = PipelineConfig(variant=base, shaping=ShapingConfig(near_carry=carry))
        out[v] = RoadCoursePipeline(cfg, model=model if base == "cnn" else None)
    return out


def run_scene(scene_path: str, variants, frames: int | None, model_path: str, modes) -> dict:
    """``{(mode, variant): errors (F, M) [m]}`` and the look-ahead grid, for one scene."""
    from roadpred.bench.metrics import frame_errors
    from roadpred.bench.sources import frames_from_suite, sequence_info_from_suite
    from roadpred.scene import load_scene
    from roadpred.sensors.nir.backend import make_offscreen_renderer
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.sensors.suite import simulate_sensors
    from roadpred.world.world import build_world

    scene = load_scene(scene_path)
    world = build_world(scene, scene.seed)
    sensors = simulate_sensors(world)
    info = sequence_info_from_suite(sensors, world)
    pipes = {(mode, v): p for mode in modes
             for v, p in _pipelines(variants, model_path, mode == "after").items()}
    for p in pipes.values():
        p.reset(info)
    x = next(iter(pipes.values())).config.lookahead_m
    gl = make_offscreen_renderer(sensors.camera.width_px, sensors.camera.height_px)
    renderer = NirRenderer(world, sensors.camera, gl)
    rows = {k: ([], [], [], []) for k in pipes}
    truth, truth_ok = [], []
    try:
        for frame in frames_from_suite(sensors, world, render=lambda f: renderer.render(f)[:2], labels=True,
                                       limit=frames):
            course = world.road_course(frame.index, x)
            truth.append(course.lateral_m["trajectory"])
            truth_ok.append(course.valid["trajectory"])
            shared = None
            for key, pipe in pipes.items():
                given = replace(frame, image=frame.image if pipe.config.variant == "cnn" else None)
                est = pipe.step(given, localization=shared)
                shared = est.localization
                for col, val in zip(rows[key], (est.centre.lateral_m, est.centre.valid, *est.digital["centre"]),
                                    strict=True):
                    col.append(val)
    finally:
        gl.delete()
    t, tok = np.asarray(truth, float), np.asarray(truth_ok, bool)
    return x, {k: frame_errors(*(np.asarray(c) for c in r), t, tok) for k, r in rows.items()}


def table(x: np.ndarray, errors: dict) -> str:
    """One line per (mode, variant): the mean error [m] per bin, at 0 m and 10 m, over 0-5 m."""
    bins = [(lo, hi) for lo, hi in zip(EDGES_M[:-1], EDGES_M[1:], strict=True)]
    names = [f"{lo:g}-{hi:g}" for lo, hi in bins] + ["@0", "@10", "0-5"]
    width = max(len(f"{m} {v}") for m, v in errors)
    lines = [f"{'mode variant':{width}s} " + " ".join(f"{n:>7s}" for n in names)]
    for (mode, v), e in errors.items():
        cells = []
        for k, (lo, hi) in enumerate(bins):
            sel = (x >= lo) & ((x < hi) if k < len(bins) - 1 else (x <= hi))
            cells.append(np.nanmean(e[:, sel]))
        cells += [np.nanmean(e[:, np.argmin(np.abs(x - 0.0))]), np.nanmean(e[:, np.argmin(np.abs(x - 10.0))]),
                  np.nanmean(e[:, (x >= 0.0) & (x <= 5.0)])]
        lines.append(f"{mode + ' ' + v:{width}s} " + " ".join(f"{c:7.3f}" for c in cells))
    return "\n".join(lines)


#: a frame "jumps at 0 m" when its error there exceeds its error at the next grid point by more than this [m]
JUMP_M = 0.1


def jumps(x: np.ndarray, errors: dict) -> str:
    """One line per (mode, variant): the frames whose error jumps at 0 m (over the next grid point's by more
    than :data:`JUMP_M`), their mean jump, and how much of the mean error's excess at 0 m they make.

    The diagnosis of 2026-12-24 (README, border shaping): on A, 29 of 413 frames of the CNN jumped by
    0.66 m on average, the whole excess at 0 m; there the border composition took one border's own near
    extension while the other border's measured offset won from the next grid point on.
    """
    i0 = int(np.argmin(np.abs(x)))
    lines = []
    for (mode, v), e in errors.items():
        d = e[:, i0] - e[:, i0 + 1]
        big = np.isfinite(d) & (d > JUMP_M)
        excess = float(np.nanmean(d))
        share = float(np.sum(d[big]) / len(d)) if big.any() else 0.0
        lines.append(f"{mode} {v}: jumps at 0 m in {int(big.sum())} of {len(d)} frames"
                     + (f", {float(np.mean(d[big])):.2f} m on average" if big.any() else "")
                     + f"; mean error at 0 m minus at {x[i0 + 1]:g} m {excess:+.3f} m, of which the jumps {share:+.3f} m")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", nargs="+", default=["scenes/A_regular.toml"], help="scene files")
    p.add_argument("--frames", type=int, default=None, help="first N camera frames (default: all)")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    p.add_argument("--model", default="models/default.pt", help="model file of the cnn variant")
    p.add_argument("--mode", choices=("both", "before", "after"), default="both",
                   help="before: near-range carry off; after: on (default both)")
    args = p.parse_args(argv)
    if args.frames is not None and args.frames < 1:
        p.error(f"--frames must be >= 1, got {args.frames}")
    modes = ("before", "after") if args.mode == "both" else (args.mode,)
    import warnings

    warnings.simplefilter("ignore", RuntimeWarning)  # empty bins: NaN means are expected
    for scene in args.scenes:
        t0 = time.perf_counter()
        x, errors = run_scene(scene, args.variants, args.frames, args.model, modes)
        print(f"{scene} ({len(next(iter(errors.values())))} frames, {time.perf_counter() - t0:.0f} s): "
              "mean |ego-lane centre - trajectory| [m] per look-ahead bin [m]")
        print(table(x, errors))
        print(jumps(x, errors), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
