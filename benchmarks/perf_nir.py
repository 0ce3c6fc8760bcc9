"""NIR renderer speed: fps for NIR + labels + depth, ms per stage, against the old path and a bare GL floor.

Renders ``--frames`` consecutive camera frames of a scene (default A_regular at the scene's camera
size, 640x480) after ``--warmup`` untimed frames, with one GL context and, side by side on the same
frames (interleaved, so machine load hits both alike):

- ``gl`` (the default path): ``update`` (camera, agent poses, chunk culling), ``label_pass`` (GL,
  labels + depth, read back and linearized), ``attribute_pass`` (GL, 4x multisampled material
  attributes, resolved on the GPU), ``shading`` (GL, once per pixel: headlight photometry, ground
  texture, wet road, water film, lying snow; luminance read back),
  ``lights_weather`` (GL: falling snow and rain, fog veil; numpy: oncoming headlamp glare and wet
  mirror images, rain blur, windscreen drops), ``sensor`` (numpy: noise, vignetting, gamma);
- ``numpy`` (the old path, ``--no-baseline`` skips it): the same stages through pyrender's passes,
  the attributes read back, the shading, the particles and the fog veil in numpy;
- ``floor``: the frame's visible geometry drawn once with a constant-colour shader, no
  multisampling, one 8-bit image read back (what any GL pass of this scene costs at least).

With both paths it also compares their outputs frame by frame: whether labels and depth are identical,
and the mean, 99th and 99.9th percentile and largest |difference| of the 8-bit NIR images [DN].
Reports the median ms of each stage and of the whole frame, fps, the ratios (old / new per frame, new
GL passes / floor, new frame / floor; ``versus_floor``: the GL frame against the bare pass, with the
floor in words), the machine block (``host``, :func:`benchmarks.common.machine`: float32 matmul GFLOP/s
before and after, CPUs, load, date), and the process RSS after the warm-up and at the end (frames
cycle through the sequence, so ``--frames 10000`` is a memory soak).

    .venv/bin/python -m benchmarks.perf_nir [--scene scenes/A_regular.toml] [--frames 60] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import floor_line, machine, machine_after, machine_line, versus_floor, write_json
from roadpred.records.camera import CameraModel
from roadpred.scene import load_scene
from roadpred.sensors.nir import backend

GL_PASSES = ("label_pass", "attribute_pass", "shading")
FLOOR = ("bare GL pass: the frame's visible geometry once with a constant-colour shader, no multisampling, "
         "one 8-bit image read back")


def _rss_mb() -> float | None:
    """Resident set size of this process [MB] (Linux), None elsewhere."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return round(int(line.split()[1]) / 1024.0, 1)
    except OSError:
        return None
    return None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", type=Path, default=Path("scenes/A_regular.toml"))
    parser.add_argument("--backend", choices=backend.BACKENDS, default="egl")
    parser.add_argument("--frames", type=int, default=60, help="timed frames")
    parser.add_argument("--warmup", type=int, default=3, help="untimed frames first")
    parser.add_argument("--start", type=int, default=0, help="first frame")
    parser.add_argument("--cull-m", type=float, default=400.0,
                        help="hide static chunks farther than this from the camera [m]; 1e9 = no culling")
    parser.add_argument("--no-baseline", action="store_true", help="skip the old (numpy shading) path")
    parser.add_argument("--attribute-samples", type=int, choices=(1, 4), default=4,
                        help="samples per pixel of the GL path's attribute pass (1: aliased edges, a look change)")
    parser.add_argument("--json", type=Path, help="also write the results here")
    return parser


def _summary(per_stage: dict[str, list[float]], totals: list[float]) -> dict:
    total = statistics.median(totals)
    return {"ms_per_stage_median": {s: round(statistics.median(v), 2) for s, v in per_stage.items()},
            "ms_per_frame_median": round(total, 2), "fps": round(1e3 / total, 2)}


def _compare(new: tuple, old: tuple) -> tuple[bool, bool, np.ndarray]:
    """(labels identical, depth identical, |dDN| (H * W,) int16) of two ``render`` outputs."""
    ddn = np.abs(new[0].astype(np.int16) - old[0].astype(np.int16)).ravel()
    return bool(np.array_equal(new[1], old[1])), bool(np.array_equal(new[2], old[2])), ddn


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.frames < 1 or args.warmup < 0:
        print("perf_nir: --frames must be >= 1 and --warmup >= 0", file=sys.stderr)
        return 2
    backend.use_backend(args.backend)
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.world.world import build_world

    host = machine()
    scene = load_scene(args.scene)
    t0 = time.perf_counter()
    world = build_world(scene)
    t_world = time.perf_counter() - t0
    c = scene.camera
    camera = CameraModel.from_hfov(c.hfov_deg, c.width_px, c.height_px, mount_x_m=c.mount_x_m,
                                   mount_height_m=c.mount_height_m, pitch_deg=c.pitch_deg)
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px, args.backend)
    paths = ("gl",) if args.no_baseline else ("gl", "numpy")
    renderers, t_init = {}, {}
    for path in paths:
        t0 = time.perf_counter()
        samples = args.attribute_samples if path == "gl" else 4
        renderers[path] = NirRenderer(world, camera, renderer, cull_m=args.cull_m, shading=path,
                                      attribute_samples=samples)
        t_init[path] = round(time.perf_counter() - t0, 3)
    frames = [(args.start + i) % world.n_frames for i in range(args.warmup + args.frames)]
    per_stage: dict[str, dict[str, list[float]]] = {p: {} for p in paths}
    totals: dict[str, list[float]] = {p: [] for p in (*paths, "floor")}
    rss_start = None
    compare: list[tuple] = []
    for i, f in enumerate(frames):
        if i == args.warmup:
            rss_start = _rss_mb()
        outputs = {}
        for path in paths:
            timings: dict[str, float] = {}
            t0 = time.perf_counter()
            outputs[path] = renderers[path].render(f, timings)
            total = 1e3 * (time.perf_counter() - t0)
            if i >= args.warmup:
                totals[path].append(total)
                for s, v in timings.items():
                    per_stage[path].setdefault(s, []).append(v)
        if i >= args.warmup and len(outputs) == 2:
            compare.append(_compare(outputs["gl"], outputs["numpy"]))
        t0 = time.perf_counter()
        renderers["gl"].bare_pass(f)
        if i >= args.warmup:
            totals["floor"].append(1e3 * (time.perf_counter() - t0))
    rss_end = _rss_mb()
    for nr in renderers.values():
        nr.close()
    renderer.delete()
    host = machine_after(host)
    result = {
        "scene": str(args.scene), "size_px": [camera.width_px, camera.height_px], "frames": args.frames,
        "triangles": renderers["gl"].n_triangles, "world_build_s": round(t_world, 3), "renderer_init_s": t_init,
        "matmul_gflops_float32": host["matmul_gflops_float32"],
        "cull_m": args.cull_m, "attribute_samples": args.attribute_samples, "rss_mb_after_warmup": rss_start, "rss_mb_end": rss_end,
    }
    for path in paths:
        result[path] = _summary(per_stage[path], totals[path])
    floor = statistics.median(totals["floor"])
    gl_ms = sum(result["gl"]["ms_per_stage_median"][s] for s in GL_PASSES)
    result["floor"] = {"ms_per_frame_median": round(floor, 2)}
    result["ratios"] = {"gl_passes_over_floor": round(gl_ms / floor, 2),
                        "gl_frame_over_floor": round(result["gl"]["ms_per_frame_median"] / floor, 2)}
    result["versus_floor"] = versus_floor(1e-3 * statistics.median(totals["gl"]), 1e-3 * floor, FLOOR)
    result["host"] = host
    if "numpy" in result:
        result["ratios"]["numpy_over_gl_frame"] = round(
            result["numpy"]["ms_per_frame_median"] / result["gl"]["ms_per_frame_median"], 2)
    if compare:
        ddn = np.concatenate([c[2] for c in compare])
        result["equivalence_gl_vs_numpy"] = {
            "frames_labels_identical": sum(c[0] for c in compare), "frames_depth_identical": sum(c[1] for c in compare),
            "frames": len(compare), "mean_abs_ddn": round(float(ddn.mean()), 4),
            "p99_abs_ddn": float(np.percentile(ddn, 99)), "p99_9_abs_ddn": float(np.percentile(ddn, 99.9)),
            "max_abs_ddn": int(ddn.max())}
    print(json.dumps(result, indent=2))
    print(floor_line("gl frame", result["versus_floor"]))
    print(machine_line(host))
    if args.json is not None:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
