"""Where a class-map road course's error comes from: optical map, digital map, fusion, each border.

Runs one scene's first frames through the pipeline with a class-map source (the CNN, or exact labels)
and splits the ego-lane-centre error at 0-30 m (against the true trajectory) into

* the optical map where it is valid, and how often it is;
* the digital map (the course without optical map);
* the fused course (what the bench scores);
* each road border of the optical map against the true border: mean absolute error and mean signed
  bias [m] (left positive), per 5 m of look-ahead;
* the measured road width (median).

This is the diagnosis behind ``bench/pattern_misses.md``. The bench may hold truth; the pipeline never
sees it. Usage::

    .venv/bin/python -m analysis.diag_course --scene scenes/E_bad_markings.toml --frames 300
    .venv/bin/python -m analysis.diag_course --scene scenes/E_bad_markings.toml --source labels
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np


def run(scene_path: str, source: str, frames: int, model_path: str | None) -> tuple[np.ndarray, dict]:
    from roadpred.bench.sources import frames_from_suite, sequence_info_from_suite
    from roadpred.perception.inference import cnn_class_map
    from roadpred.perception.modelfile import load_model
    from roadpred.pipeline import PipelineConfig, RoadCoursePipeline, scaled_camera
    from roadpred.scene import load_scene
    from roadpred.sensors.nir.backend import make_offscreen_renderer
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.sensors.suite import simulate_sensors
    from roadpred.world.world import build_world

    scene = load_scene(scene_path)
    world = build_world(scene, scene.seed)
    sensors = simulate_sensors(world)
    info = sequence_info_from_suite(sensors, world)
    model = load_model(model_path) if source == "cnn" else None
    if model is not None:  # the class map at the model's size, the camera scaled to it (as the cnn variant)
        info = replace(info, camera=scaled_camera(info.camera, *model.input_size))
    pipe = RoadCoursePipeline(PipelineConfig(variant="labels"))
    pipe.reset(info)
    x = pipe.config.lookahead_m
    gl = make_offscreen_renderer(sensors.camera.width_px, sensors.camera.height_px)
    renderer = NirRenderer(world, sensors.camera_actual, gl)
    keys = ("opt", "opt_ok", "dig", "fus", "truth", "left", "right", "true_left", "true_right", "width")
    rows: dict[str, list] = {k: [] for k in keys}
    nan = np.full(len(x), np.nan)
    try:
        for frame in frames_from_suite(sensors, world, images=False, limit=frames):
            nir, label, _ = renderer.render(frame.index)
            class_map = cnn_class_map(model, nir) if model is not None else label
            est = pipe.step(replace(frame, class_map=class_map))
            truth = world.road_course(frame.index, x)
            o = est.optical
            rows["opt"].append(o.centre.y_m if o is not None else nan)
            rows["opt_ok"].append(o.centre.valid if o is not None else np.zeros(len(x), bool))
            rows["left"].append(o.left.y_m if o is not None else nan)
            rows["right"].append(o.right.y_m if o is not None else nan)
            rows["width"].append(o.road_width_m if o is not None else np.nan)
            rows["dig"].append(est.digital["centre"][0])
            rows["fus"].append(est.centre.lateral_m)
            rows["truth"].append(truth.lateral_m["trajectory"])
            rows["true_left"].append(truth.lateral_m["left_border"])
            rows["true_right"].append(truth.lateral_m["right_border"])
    finally:
        gl.delete()
    return x, {k: np.asarray(v) for k, v in rows.items()}


def report(x: np.ndarray, d: dict) -> str:
    near = (x >= 0) & (x < 30)
    t = d["truth"][:, near]
    opt = np.where(d["opt_ok"][:, near], np.abs(d["opt"][:, near] - t), np.nan)
    lines = [f"ego-lane centre 0-30 m [m]: optical {np.nanmean(opt):.3f} (valid at {np.mean(d['opt_ok'][:, near]):.0%} "
             f"of the distances), digital {np.nanmean(np.abs(d['dig'][:, near] - t)):.3f}, "
             f"fused {np.nanmean(np.abs(d['fus'][:, near] - t)):.3f}; road width median "
             f"{np.nanmedian(d['width']):.2f} m", "",
             "look-ahead  left |err| / bias   right |err| / bias   centre |err| (optical)"]
    for lo in range(0, 40, 5):
        b = (x >= lo) & (x < lo + 5)
        el = d["left"][:, b] - d["true_left"][:, b]
        er = d["right"][:, b] - d["true_right"][:, b]
        ec = np.where(d["opt_ok"][:, b], np.abs(d["opt"][:, b] - d["truth"][:, b]), np.nan)
        lines.append(f"{lo:3d}-{lo + 5:3d} m   {np.nanmean(np.abs(el)):6.3f} / {np.nanmean(el):+6.3f}    "
                     f"{np.nanmean(np.abs(er)):6.3f} / {np.nanmean(er):+6.3f}    {np.nanmean(ec):6.3f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", required=True, help="scene file")
    p.add_argument("--source", choices=("cnn", "labels"), default="cnn")
    p.add_argument("--model", default=None, help="model file (default: models/default.pt)")
    p.add_argument("--frames", type=int, default=300)
    args = p.parse_args(argv)
    if args.frames < 1:
        p.error(f"--frames must be >= 1, got {args.frames}")
    import warnings

    warnings.simplefilter("ignore", RuntimeWarning)  # empty bins: NaN means are expected
    x, d = run(args.scene, args.source, args.frames, args.model)
    print(report(x, d))
    return 0


if __name__ == "__main__":
    sys.exit(main())
