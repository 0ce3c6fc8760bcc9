"""Saturation of the NIR images over the shipped sequences A-E: the share of road pixels at full scale.

Issue 19: "No sequence saturates: on every A-E frame, at most 5 % of road pixels at full scale (bright
markings near the car may clip; a snow-covered road must not)". Builds each scene's world as the bench
does (its own seed, :func:`roadpred.world.world.build_world`), renders every ``--every``-th camera
frame with the camera as mounted (:func:`roadpred.sensors.suite.actual_camera_of`, 640x480 for the
shipped scenes) through :meth:`NirRenderer.render` (the whole renderer: optics, exposure loop,
sensor), and per frame takes the share of pixels labelled road whose 8-bit value is 255. Reports per
sequence the max, 95th percentile and mean of that share, the number of frames above ``--limit``
(5 %) and the worst frame; writes ``<out>/saturation.json`` and ``<out>/saturation.md``.

``--compare-optics`` also renders every frame with the windscreen/lens PSF
(:mod:`roadpred.sensors.nir.optics`) switched off, side by side (a second renderer on the same world,
so the exposure loops stay apart), and reports both. Every frame is a pure function of (seed, frame),
so ``--every`` only thins the sample.

    .venv/bin/python -m analysis.nir_saturation [--every 20] [--scenes scenes/A_regular.toml ...] [--out reports/nir]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SCENES = tuple(REPO / "scenes" / f"{n}.toml" for n in ("A_regular", "B_wet", "C_rain", "D_snow", "E_bad_markings"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=Path, nargs="+", default=list(SCENES))
    parser.add_argument("--every", type=int, default=1, help="render every N-th camera frame (1: all)")
    parser.add_argument("--limit", type=float, default=0.05, help="share of road pixels at full scale allowed")
    parser.add_argument("--compare-optics", action="store_true",
                        help="also measure every frame with the windscreen/lens PSF off (side by side)")
    parser.add_argument("--backend", default="egl")
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "nir")
    return parser


def road_full_scale_share(nir: np.ndarray, label: np.ndarray) -> float:
    """Share of the pixels labelled road (:data:`meshes.CLASS_ROAD`) at 255 in ``nir`` (0 when no road)."""
    from roadpred.sensors.nir.meshes import CLASS_ROAD

    road = label == CLASS_ROAD
    n = int(road.sum())
    return float((nir[road] == 255).sum()) / n if n else 0.0


def _summary(frames: list[int], shares: list[float], limit: float) -> dict:
    s = np.asarray(shares)
    return {"max": float(s.max()), "p95": float(np.percentile(s, 95)), "mean": float(s.mean()),
            "frames_above_limit": int((s > limit).sum()), "worst_frame": int(frames[int(np.argmax(s))]),
            "per_frame": {str(f): round(v, 5) for f, v in zip(frames, shares, strict=True)}}


def measure_scene(path: Path, every: int, limit: float, compare: bool, backend: str) -> dict:
    """Per-frame road full-scale shares of one scene (every ``every``-th frame) and their summary
    (``compare``: also without the optics, under ``"no_optics"``)."""
    from roadpred.scene import load_scene
    from roadpred.sensors.nir.backend import make_offscreen_renderer
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.sensors.suite import actual_camera_of
    from roadpred.world.world import build_world

    t0 = time.perf_counter()
    scene = load_scene(path)
    world = build_world(scene)
    camera = actual_camera_of(world)
    gl = make_offscreen_renderer(camera.width_px, camera.height_px, backend=backend)
    frames = list(range(0, world.n_frames, every))
    shares: dict[str, list[float]] = {"optics": [], "no_optics": []}
    try:
        renderers = {"optics": NirRenderer(world, camera, gl)}
        if compare:
            renderers["no_optics"] = NirRenderer(world, camera, gl)
            renderers["no_optics"].optics = None
        for f in frames:
            for name, renderer in renderers.items():
                nir, label, _ = renderer.render(f)
                shares[name].append(road_full_scale_share(nir, label))
        for renderer in renderers.values():
            renderer.close()
    finally:
        gl.delete()
    out = {"scene": path.name, "seed": int(world.seed), "image_px": [camera.width_px, camera.height_px],
           "n_frames": int(world.n_frames), "frames_measured": len(frames), "every": every,
           **_summary(frames, shares["optics"], limit), "seconds": round(time.perf_counter() - t0, 1)}
    if compare:
        out["no_optics"] = _summary(frames, shares["no_optics"], limit)
    return out


def markdown(results: list[dict], limit: float) -> str:
    lines = ["# NIR saturation: share of road pixels at full scale (255) per frame", "",
             f"Issue 19 asks for at most {limit:.0%} on every frame. `python -m analysis.nir_saturation` (whole renderer: "
             "optics PSF, exposure loop, sensor; rows 'no optics': the same frames with the PSF off).", "",
             f"| sequence | frames measured (every) | max | p95 | mean | frames > {limit:.0%} | worst frame |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        for tag, m in (("", r), (" (no optics)", r.get("no_optics"))):
            if m is not None:
                lines.append(f"| {r['scene']}{tag} | {r['frames_measured']} ({r['every']}) | {m['max']:.2%} | "
                             f"{m['p95']:.2%} | {m['mean']:.2%} | {m['frames_above_limit']} | {m['worst_frame']} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    missing = [str(p) for p in args.scenes if not p.is_file()]
    if args.every < 1 or not 0.0 < args.limit < 1.0 or missing:
        what = f"scene file(s) not found: {', '.join(missing)}" if missing else "--every must be >= 1, --limit within (0, 1)"
        print(f"nir_saturation: {what}", file=sys.stderr)
        return 2
    results = []
    for path in args.scenes:
        r = measure_scene(path, args.every, args.limit, args.compare_optics, args.backend)
        results.append(r)
        for tag, m in (("", r), (" no optics", r.get("no_optics"))):
            if m is not None:
                print(f"{r['scene']}{tag}: {r['frames_measured']} frames, road at full scale max {m['max']:.2%} "
                      f"p95 {m['p95']:.2%} mean {m['mean']:.2%}, {m['frames_above_limit']} frames > {args.limit:.0%}",
                      flush=True)
        print(f"  ({r['seconds']} s)", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    doc = {"limit": args.limit, "every": args.every, "sequences": results}
    (args.out / "saturation.json").write_text(json.dumps(doc, indent=1) + "\n")
    (args.out / "saturation.md").write_text(markdown(results, args.limit))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
