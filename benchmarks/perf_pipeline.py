"""Per-stage ms per frame of the road-course pipeline without the CNN, and its road-course error at 0-30 m.

Usage::

    .venv/bin/python -m benchmarks.perf_pipeline [--dataset DIR | --frames 300] [--json OUT.json]

Runs :class:`roadpred.pipeline.RoadCoursePipeline` over a data set of scene A (``--dataset``, or one
generated into a temporary folder with ``roadpred generate --scene scenes/A_regular.toml --frames
N``) in these configurations:

* ``none``: no optical map (the digital map seen from the matched pose);
* ``labels``: exact label images as the class map, matched pose;
* ``labels+reference``: exact labels and the *true* pose (perfect localization; the geometry chain);
* ``labels+map-tracking``: exact labels, borders tracked in the map frame with the matched pose;
* ``lane_based``: the lane-marking detector (when ``roadpred.perception.lanes`` exists).

For each: the median and mean ms per frame of each stage (:data:`roadpred.pipeline.STAGES`; the
CNN is the one thing not run here: its class map is the label image; the issue's target is
<= 10 ms for all stages together), and the mean absolute error at 0-30 m (per frame, then over the
frames) of the fused ego-lane centre against the true trajectory and the true lane centre, and of
the optical map's ego-lane centre against the true lane centre; the failure rate. Image loading is
not timed. The first 5 frames are left out of the timings (warm-up).

Floor (``versus_floor``, of the total ms per frame, per configuration), judged per stage: the bare
passes over the same frames' inputs that the configuration cannot skip, timed after its run, frame by
frame (median): the digital map's road course at the frame's pose (``digital_road_courses`` on the
localizer's last map, at the pipeline's look-ahead grid: the course every configuration outputs,
without the particle filter), plus, for the class-map configurations, a bare ``cv2.findContours`` of
the label image's road mask (:func:`benchmarks.perf_fusion.bare_contours`), and for ``lane_based``
a bare ``cv2.remap`` of the NIR frame to the detector's bird's-eye grid and one ``cv2.Sobel``
(:func:`benchmarks.perf_lanes.bare_features`). The machine block (``host``,
:func:`benchmarks.common.machine`) is measured before and after.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import ROOT, floor_line, machine, machine_after, machine_line, versus_floor, write_json
from benchmarks.perf_fusion import bare_contours
from benchmarks.perf_lanes import bare_features
from roadpred.bench.sources import truth_from_dataset, with_reference_poses
from roadpred.fusion.lane_fusion import digital_road_courses
from roadpred.pipeline import STAGES, PipelineConfig, RoadCoursePipeline
from roadpred.records.recording import frames_from_dataset, sequence_info_from_dataset

WARMUP = 5


def _has_lanes() -> bool:
    return importlib.util.find_spec("roadpred.perception.lanes") is not None


def configurations() -> dict[str, tuple[dict, bool]]:
    """name -> (PipelineConfig keywords, feed the true pose)."""
    out = {
        "none": ({"variant": "none"}, False),
        "labels": ({"variant": "labels"}, False),
        "labels+reference": ({"variant": "labels", "pose_source": "reference"}, True),
        "labels+map-tracking": ({"variant": "labels", "tracking_frame": "map"}, False),
    }
    if _has_lanes():
        out["lane_based"] = ({"variant": "lane_based"}, False)
    return out


def _near_mean(est_y: np.ndarray, truth_y: np.ndarray, near: np.ndarray) -> float:
    err = np.abs(est_y - truth_y)[:, near]
    rows = np.isfinite(err).any(axis=1)  # frames with an estimate somewhere in the bin
    return float(np.mean(np.nanmean(err[rows], axis=1))) if rows.any() else float("nan")


def floor_s(pipe: RoadCoursePipeline, frames: list, est: list) -> tuple[float, str]:
    """Median per-frame wall time [s] of the bare passes of ``pipe``'s configuration (module docstring) over
    ``frames`` after the warm-up (the poses of ``est``), and what they are, in words."""
    variant, dmap = pipe.config.variant, pipe.localizer.localizer.map if pipe.localizer.localizer else None
    x = pipe.config.lookahead_m
    parts = ["digital_road_courses at the pose" if dmap is not None else None,
             "bare cv2.findContours of the label road mask" if variant == "labels" else None,
             "bare cv2.remap to the bird's-eye grid + one cv2.Sobel" if variant == "lane_based" else None]
    times = []
    for frame, e in zip(frames[WARMUP:], est[WARMUP:], strict=True):
        t0 = time.perf_counter()
        if dmap is not None and np.isfinite(e.pose).all():
            digital_road_courses(dmap, e.pose, x)
        if variant == "labels" and frame.class_map is not None:
            bare_contours(frame.class_map)
        if variant == "lane_based" and frame.image is not None:
            bare_features(frame.image, pipe.detector.grid.map_u, pipe.detector.grid.map_v)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), ", ".join(p for p in parts if p) + " (per frame)"


def run(dataset: Path) -> dict:
    info = sequence_info_from_dataset(dataset)
    truth = truth_from_dataset(dataset)
    near = truth.x_m <= 30.0
    results = {}
    for name, (kw, reference) in configurations().items():
        cfg = PipelineConfig(**kw)
        frames = list(frames_from_dataset(dataset, images=cfg.variant == "lane_based", labels=cfg.variant == "labels"))
        if reference:
            frames = list(with_reference_poses(frames, truth.pose))
        t0 = time.perf_counter()
        pipe = RoadCoursePipeline(cfg)
        est = list(pipe.run(info, frames))
        wall = time.perf_counter() - t0
        bare_s, bare_what = floor_s(pipe, frames, est)
        ms = {s: np.array([e.diagnostics.timings_ms[s] for e in est[WARMUP:]]) for s in STAGES}
        total = np.sum([ms[s] for s in STAGES], axis=0)
        fused = np.array([e.centre.lateral_m for e in est])
        nan = np.full(len(truth.x_m), np.nan)
        optical = np.array([nan if e.optical is None else e.optical.centre.y_m for e in est])
        n = len(est)
        results[name] = {
            "frames": n,
            "wall_s": round(wall, 2),
            "stage_ms": {s: {"median": round(float(np.median(v)), 3), "mean": round(float(np.mean(v)), 3)}
                         for s, v in ms.items()},
            "total_ms": {"median": round(float(np.median(total)), 3), "mean": round(float(np.mean(total)), 3),
                         "p95": round(float(np.percentile(total, 95)), 3)},
            "error_0_30_m": {
                "fused_vs_trajectory": round(_near_mean(fused, truth.lateral_m["trajectory"][:n], near), 4),
                "fused_vs_lane_centre": round(_near_mean(fused, truth.lateral_m["ego_lane_centre"][:n], near), 4),
                "optical_vs_lane_centre": (round(_near_mean(optical, truth.lateral_m["ego_lane_centre"][:n], near), 4)
                                           if np.isfinite(optical).any() else None),
            },
            "failure_rate": round(float(np.mean([e.diagnostics.failed for e in est])), 4),
            "versus_floor": versus_floor(1e-3 * float(np.median(total)), bare_s, bare_what),
        }
    return results


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", type=Path, default=None, help="a data set of one sequence (default: generate one)")
    p.add_argument("--frames", type=int, default=300, help="frames to generate without --dataset (default 300)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    host = machine()
    with tempfile.TemporaryDirectory() as tmp:
        dataset = args.dataset
        if dataset is None:
            dataset = Path(tmp) / "A"
            subprocess.run([sys.executable, "-m", "roadpred.cli", "generate", "--scene",
                            str(ROOT / "scenes/A_regular.toml"), "--frames", str(args.frames), "--out", str(dataset)],
                           cwd=ROOT, check=True)
        results = run(dataset)
    host = machine_after(host)
    for name, r in results.items():
        stages = "  ".join(f"{s} {v['median']:.2f}" for s, v in r["stage_ms"].items())
        e = r["error_0_30_m"]
        opt = "-" if e["optical_vs_lane_centre"] is None else f"{e['optical_vs_lane_centre']:.3f}"
        print(f"{name:20s} {r['frames']} frames  total median {r['total_ms']['median']:.2f} ms "
              f"(mean {r['total_ms']['mean']:.2f}, p95 {r['total_ms']['p95']:.2f})  [{stages}]")
        print(f"{'':20s} error 0-30 m: fused vs trajectory {e['fused_vs_trajectory']:.3f} m, vs lane centre "
              f"{e['fused_vs_lane_centre']:.3f} m, optical vs lane centre {opt} m; failure rate {r['failure_rate']:.2f}")
        print(floor_line(f"{'':20s} total", r["versus_floor"]))
    print(machine_line(host))
    if args.json is not None:
        write_json(args.json, {**results, "versus_floor": {k: r["versus_floor"] for k, r in results.items()},
                               "host": host})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
