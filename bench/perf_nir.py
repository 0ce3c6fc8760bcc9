"""NIR renderer speed: frames per second for NIR + labels + depth, and milliseconds per stage.

Renders ``--frames`` consecutive camera frames of a scene (default A_regular at the scene's camera
size, 640x480) with one :class:`roadpred.sensors.nir.NirRenderer` (one GL context), after
``--warmup`` untimed frames. Stages: ``update`` (camera, agent poses, chunk culling), ``label_pass``
(GL, labels + depth), ``attribute_pass`` (GL, material attributes), ``shading`` (numpy headlight
photometry, texture, wet road, lying snow), ``lights_weather`` (fog veil, oncoming headlamp
glare and wet mirror images, falling snow and rain),
``sensor`` (noise, vignetting, gamma). Reports the median ms of each stage
and fps from the median total, and the process RSS after the warm-up and at the end (frames
cycle through the sequence, so ``--frames 10000`` is a memory soak).

    .venv/bin/python bench/perf_nir.py [--scene scenes/A_regular.toml] [--frames 60] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a source tree

from roadpred.scene import load_scene  # noqa: E402
from roadpred.sensors import gl  # noqa: E402
from roadpred.sensors.camera import CameraModel  # noqa: E402

STAGES = ("update", "label_pass", "attribute_pass", "shading", "lights_weather", "sensor")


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
    parser.add_argument("--backend", choices=gl.BACKENDS, default="egl")
    parser.add_argument("--frames", type=int, default=60, help="timed frames")
    parser.add_argument("--warmup", type=int, default=3, help="untimed frames first")
    parser.add_argument("--start", type=int, default=0, help="first frame")
    parser.add_argument("--cull-m", type=float, default=400.0,
                        help="hide static chunks farther than this from the camera [m]; 1e9 = no culling")
    parser.add_argument("--json", type=Path, help="also write the results here")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    gl.use_backend(args.backend)
    from roadpred.sensors.nir import NirRenderer
    from roadpred.world.world import build_world

    scene = load_scene(args.scene)
    t0 = time.perf_counter()
    world = build_world(scene)
    t_world = time.perf_counter() - t0
    c = scene.camera
    camera = CameraModel.from_hfov(c.hfov_deg, c.width_px, c.height_px, mount_x_m=c.mount_x_m,
                                   mount_height_m=c.mount_height_m, pitch_deg=c.pitch_deg)
    renderer = gl.make_offscreen_renderer(camera.width_px, camera.height_px, args.backend)
    t0 = time.perf_counter()
    nr = NirRenderer(world, camera, renderer, cull_m=args.cull_m)
    t_init = time.perf_counter() - t0
    frames = [(args.start + i) % world.n_frames for i in range(args.warmup + args.frames)]
    per_stage: dict[str, list[float]] = {s: [] for s in STAGES}
    totals = []
    rss_start = None
    for i, f in enumerate(frames):
        if i == args.warmup:
            rss_start = _rss_mb()
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        nr.render(f, timings)
        total = 1e3 * (time.perf_counter() - t0)
        if i >= args.warmup:
            totals.append(total)
            for s in STAGES:
                per_stage[s].append(timings[s])
    rss_end = _rss_mb()
    renderer.delete()
    med = {s: statistics.median(v) for s, v in per_stage.items()}
    total = statistics.median(totals)
    result = {
        "scene": str(args.scene), "size_px": [camera.width_px, camera.height_px], "frames": args.frames,
        "triangles": nr.n_triangles, "world_build_s": round(t_world, 3), "renderer_init_s": round(t_init, 3),
        "ms_per_stage_median": {s: round(v, 2) for s, v in med.items()},
        "ms_per_frame_median": round(total, 2), "fps": round(1e3 / total, 2), "cull_m": args.cull_m,
        "rss_mb_after_warmup": rss_start, "rss_mb_end": rss_end,
    }
    print(json.dumps(result, indent=2))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
