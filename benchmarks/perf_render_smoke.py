"""Render-speed smoke benchmark: ms per pass of a small night road scene, one reused renderer.

Scene (ego frame, rendered through the project's CameraModel, default 640x480, 48 deg HFOV): a 7 m wide
road plane and a grass plane out to 200 m, 4 boxes (two cars, two roadside posts) and 2 headlight spot
lights. Passes: flat (unlit colours), lit (spot lights, no shadows), lit with spot shadows,
segmentation (flat colour per node) and depth only. Each is rendered ``--warmup`` times untimed, then
timed ``--repeats`` times; the median is reported.

Floor (``versus_floor``, of every pass): a bare ``renderer.render`` (flat) of an empty scene of the same
size -- the same camera and background, no geometry, no lights -- timed the same way with the same
renderer (after at least one warm-up render): what any pass of this renderer costs at least
(clearing the frame, one colour and depth read-back of ``--width`` x ``--height``), so the ratio is
what the scene's geometry, lighting and shadows add on top. The machine block (``host``,
:func:`benchmarks.common.machine`) is measured before and after.

    .venv/bin/python -m benchmarks.perf_render_smoke [--backend egl] [--repeats 30] [--json out.json]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from benchmarks.common import floor_line, machine, machine_after, machine_line, versus_floor, write_json
from roadpred.records.camera import CameraModel
from roadpred.sensors.nir import backend


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=backend.BACKENDS, default="egl")
    parser.add_argument("--width", type=int, default=640, help="image width [px]")
    parser.add_argument("--height", type=int, default=480, help="image height [px]")
    parser.add_argument("--repeats", type=int, default=30, help="timed renders per pass")
    parser.add_argument("--warmup", type=int, default=3, help="untimed renders per pass first")
    parser.add_argument("--json", type=Path, help="also write the results here")
    return parser


def _pose(position, rotation=None) -> np.ndarray:
    pose = np.eye(4)
    if rotation is not None:
        pose[:3, :3] = rotation
    pose[:3, 3] = position
    return pose


def _aim(position, target) -> np.ndarray:
    """Pose of a light at ``position`` shining down its -z axis at ``target`` (ego frame)."""
    back = np.asarray(position, float) - np.asarray(target, float)
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    return _pose(position, np.column_stack([right, np.cross(back, right), back]))


def build_scene(pyrender, trimesh, camera: CameraModel):
    """The benchmark scene in the ego frame; returns ``(scene, seg_node_map)``."""

    def material(rgb):
        return pyrender.MetallicRoughnessMaterial(
            baseColorFactor=[*rgb, 1.0], metallicFactor=0.0, roughnessFactor=0.9
        )

    def quad(x0, x1, y0, y1, z=0.0):
        return trimesh.Trimesh(
            vertices=[[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], faces=[[0, 1, 2], [0, 2, 3]]
        )

    scene = pyrender.Scene(ambient_light=[0.02, 0.02, 0.02], bg_color=[0.0, 0.0, 0.0, 1.0])
    seg = {}
    road = scene.add(pyrender.Mesh.from_trimesh(quad(-5, 200, -3.5, 3.5, 0.01), material=material((0.3,) * 3)))
    grass = scene.add(pyrender.Mesh.from_trimesh(quad(-5, 200, -60, 60), material=material((0.2, 0.5, 0.2))))
    seg[road], seg[grass] = (255, 0, 0), (0, 255, 0)
    boxes = [((25.0, 1.8, 0.75), (4.5, 1.8, 1.5)), ((60.0, -1.8, 0.75), (4.5, 1.8, 1.5)),
             ((15.0, 5.0, 0.6), (0.2, 0.2, 1.2)), ((40.0, -5.0, 0.6), (0.2, 0.2, 1.2))]
    for centre, extents in boxes:
        node = scene.add(
            pyrender.Mesh.from_trimesh(trimesh.creation.box(extents=extents), material=material((0.7,) * 3)),
            pose=_pose(centre),
        )
        seg[node] = (0, 0, 255)
    for side in (0.7, -0.7):
        light = pyrender.SpotLight(color=[1.0, 1.0, 1.0], intensity=600.0, innerConeAngle=0.15, outerConeAngle=0.45)
        scene.add(light, pose=_aim((3.6, side, 0.7), (40.0, side, 0.0)))
    scene.add(
        pyrender.IntrinsicsCamera(**camera.pyrender_intrinsics(0.1, 500.0)), pose=camera.opengl_pose()
    )
    return scene, seg


def empty_scene(pyrender, camera: CameraModel):
    """The floor's scene: the benchmark scene's camera and background, nothing else."""
    scene = pyrender.Scene(ambient_light=[0.02, 0.02, 0.02], bg_color=[0.0, 0.0, 0.0, 1.0])
    scene.add(pyrender.IntrinsicsCamera(**camera.pyrender_intrinsics(0.1, 500.0)), pose=camera.opengl_pose())
    return scene


def time_pass(render, repeats: int, warmup: int) -> tuple[float, object]:
    """Median wall time [ms] of ``render()`` over ``repeats`` calls, and the last result."""
    for _ in range(warmup):
        result = render()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = render()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times), result


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    host = machine()
    camera = CameraModel.from_hfov(48.0, args.width, args.height)
    backend.use_backend(args.backend)
    renderer = backend.make_offscreen_renderer(camera.width_px, camera.height_px, args.backend)
    import pyrender  # after use_backend
    import trimesh

    scene, seg_map = build_scene(pyrender, trimesh, camera)
    empty = empty_scene(pyrender, camera)
    flags = pyrender.RenderFlags
    passes = {
        "flat": lambda: renderer.render(scene, flags=flags.FLAT),
        "lit": lambda: renderer.render(scene),
        "lit_spot_shadows": lambda: renderer.render(scene, flags=flags.SHADOWS_SPOT),
        "segmentation": lambda: renderer.render(scene, flags=flags.SEG, seg_node_map=seg_map),
        "depth_only": lambda: renderer.render(scene, flags=flags.DEPTH_ONLY),
    }
    results = {}
    print(f"{camera.width_px}x{camera.height_px}, backend {args.backend}, median of {args.repeats} renders")
    for name, render in passes.items():
        ms, out = time_pass(render, args.repeats, args.warmup)
        image = out if name == "depth_only" else out[0]
        results[name] = {"median_ms": round(ms, 3), "image_mean": round(float(np.mean(image)), 3)}
        print(f"  {name:18s} {ms:8.2f} ms   (mean pixel {np.mean(image):.2f})")
    floor_ms, _ = time_pass(lambda: renderer.render(empty, flags=flags.FLAT), args.repeats, max(1, args.warmup))
    renderer.delete()
    host = machine_after(host)
    what = f"bare renderer.render (flat) of an empty scene at {camera.width_px}x{camera.height_px}"
    floors = {name: versus_floor(1e-3 * r["median_ms"], 1e-3 * floor_ms, what) for name, r in results.items()}
    for name, vs in floors.items():
        print(floor_line(f"  {name}", vs))
    print(machine_line(host))
    if args.json is not None:
        write_json(args.json, {"width_px": camera.width_px, "height_px": camera.height_px, "backend": args.backend,
                               "repeats": args.repeats, "passes": results, "floor_ms": round(floor_ms, 3),
                               "versus_floor": floors, "host": host})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
