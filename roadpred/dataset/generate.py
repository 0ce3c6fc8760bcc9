"""``roadpred generate``: a resumable, checksummed, parallel data-set export.

Plan. A scene file gives one sequence and its first ``frames`` camera frames; a training mix gives
``ceil(frames / frames_per_sequence)`` sequences drawn from the mix with the run's seed, each
contributing ``frames_per_sequence`` frames spread evenly over its drive. Every exported frame is a
pure function of (sequence scene, sequence seed, frame index in the sequence), so the output does not
depend on the number of workers or on interruptions.

Writing. Images of a frame (NIR, label, depth) are rendered by tasks of :mod:`roadpred.parallel`
(``sequential``, ``processes`` or ``ray``; a task is a chunk of one sequence's frames), each file written to a
temporary name and renamed; when all three are in place the worker writes the frame's checksum record
``.progress/NNNNNN.json`` (atomically). The main process writes the records (``frames.jsonl``), the
lanes, ``map.json`` and ``calib.json``, then ``manifest.json`` (last), and removes ``.progress``.

Resume. ``--resume`` removes stray temporary files, keeps every frame whose files match a checksum
record (``.progress`` or the manifest of a finished run) and regenerates the rest, so a truncated or
corrupted file is never accepted. A folder that holds another data set is refused.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from roadpred import __version__
from roadpred.errors import RoadpredError
from roadpred.io import write_bytes_atomic, write_json_atomic
from roadpred.parallel import TaskError, check_address, check_backend, run_tasks
from roadpred.scene import SceneConfig, load_mix, load_scene

FORMAT = "roadpred.dataset"
VERSION = 1
PROGRESS = ".progress"


@dataclass(frozen=True)
class Sequence:
    index: int
    variant: str
    scene: SceneConfig
    frames: tuple[int, ...]  # frame indices within the sequence
    first: int  # global index of its first exported frame


def _json_bytes(obj) -> bytes:
    return (json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False) + "\n").encode()


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------- plan
def plan(source: Path, frames: int, seed: int | None, frames_per_sequence: int) -> tuple[dict, list[Sequence]]:
    """Resolve the sequences and frames of a run (builds each world once to learn its frame count)."""
    from roadpred.world.world import build_world

    if frames < 1:
        raise RoadpredError(f"--frames {frames}: must be at least 1")
    if frames_per_sequence < 1:
        raise RoadpredError(f"--frames-per-sequence {frames_per_sequence}: must be at least 1")
    data_kind = "mix" if _is_mix(source) else "scene"
    sequences: list[Sequence] = []
    if data_kind == "scene":
        scene = load_scene(source)
        if seed is not None:
            scene = scene.with_seed(seed)
        n = build_world(scene).n_frames
        if frames > n:
            raise RoadpredError(
                f"--frames {frames}: {scene.name} has only {n} camera frames (lengthen road.length_m, or use a "
                "training mix for more)"
            )
        sequences.append(Sequence(0, scene.name, scene, tuple(range(frames)), 0))
    else:
        mix = load_mix(source)
        run_seed = mix.seed_min if seed is None else seed
        n_seq = math.ceil(frames / frames_per_sequence)
        draws = mix.draw(n_seq, np.random.default_rng(np.random.SeedSequence(run_seed)))
        first = 0
        for i, (variant, scene) in enumerate(draws):
            take = min(frames_per_sequence, frames - first)
            n = build_world(scene).n_frames
            picks = tuple(int(v) for v in np.round(np.linspace(0, n - 1, take)).astype(int)) if take > 1 else (0,)
            sequences.append(Sequence(i, variant, scene, picks, first))
            first += take
    cams = {s.scene.camera for s in sequences}
    if len(cams) > 1:
        raise RoadpredError(f"{source}: all variants of a data set must share one [camera] section")
    header = {
        "format": FORMAT, "version": VERSION, "roadpred_version": __version__, "source": source.name,
        "source_kind": data_kind, "seed": seed, "frame_count": frames,
        "sequences": [{"sequence": s.index, "variant": s.variant, "scene": s.scene.to_dict(), "seed": s.scene.seed,
                       "frames": list(s.frames), "first_frame": s.first} for s in sequences],
    }
    return header, sequences


def _is_mix(path: Path) -> bool:
    import tomllib

    try:
        return "mix" in tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError):
        return False  # load_scene reports the problem with the file


def fingerprint(header: dict) -> str:
    return hashlib.sha256(_json_bytes(header)).hexdigest()


# ------------------------------------------------------------------------------------------- workers
def _encode_png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 6])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def render_frames(out: Path, scene_dict: dict, frames: list[tuple[int, int]], backend: str) -> int:
    """Render ``frames`` [(seq_frame, global frame)] of one sequence and write their files + progress records."""
    from roadpred.scene import scene_from_dict
    from roadpred.sensors.gl import make_offscreen_renderer
    from roadpred.sensors.nir import NirRenderer
    from roadpred.sensors.suite import camera_of
    from roadpred.world.world import build_world

    from .records import image_paths

    scene = scene_from_dict(scene_dict, source="manifest")
    world = build_world(scene)
    camera = camera_of(world)
    gl = make_offscreen_renderer(camera.width_px, camera.height_px, backend=backend)
    try:
        renderer = NirRenderer(world, camera, gl)
        for seq_frame, frame in frames:
            nir, label, depth = renderer.render(seq_frame)
            depth_mm = np.clip(np.round(depth.astype(np.float64) * 1000.0), 0, 65535).astype(np.uint16)
            paths = image_paths(frame)
            sums = {}
            for key, image in (("nir", nir), ("label", label), ("depth", depth_mm)):
                data = _encode_png(image)
                write_bytes_atomic(out / paths[key], data)
                sums[paths[key]] = hashlib.sha256(data).hexdigest()
            write_bytes_atomic(out / PROGRESS / f"{frame:06d}.json", _json_bytes(sums))
    finally:
        gl.delete()
    return len(frames)


def _worker(args) -> int:
    return render_frames(*args)


# ---------------------------------------------------------------------------------------------- main
def _check_out(out: Path, header: dict, resume: bool) -> dict[str, str]:
    """Validate the output folder; return the checksums already known (path -> sha)."""
    fp = fingerprint(header)
    if out.exists() and not out.is_dir():
        raise RoadpredError(f"--out {out}: exists and is not a folder")
    entries = [p for p in out.iterdir()] if out.exists() else []
    known: dict[str, str] = {}
    if entries:
        stored = None
        manifest = out / "manifest.json"
        plan_file = out / PROGRESS / "plan.json"
        for f in (manifest, plan_file):
            if f.exists():
                try:
                    stored = json.loads(f.read_text())
                except (OSError, json.JSONDecodeError):
                    stored = None
                if stored is not None:
                    break
        if stored is None or stored.get("format") != FORMAT:
            raise RoadpredError(f"--out {out}: folder is not empty and holds no roadpred data set; choose an empty folder")
        if stored.get("fingerprint") != fp:
            seqs = ", ".join(f"{s['scene']['scene']['name']} seed {s['seed']}" for s in stored.get("sequences", [])[:3])
            raise RoadpredError(
                f"--out {out}: holds a different data set ({stored.get('source')}: {seqs}, "
                f"{stored.get('frame_count')} frames); choose another folder"
            )
        if not resume:
            raise RoadpredError(f"--out {out}: already holds this data set; add --resume to continue or verify it")
        if stored is not None and "files" in stored:
            known.update(stored["files"])
        for rec in sorted((out / PROGRESS).glob("[0-9]*.json")) if (out / PROGRESS).exists() else []:
            try:
                known.update(json.loads(rec.read_text()))
            except (OSError, json.JSONDecodeError):
                rec.unlink(missing_ok=True)  # a torn record: the frame is regenerated
        for tmp in out.rglob(".*.tmp"):
            tmp.unlink(missing_ok=True)
    try:
        (out / PROGRESS).mkdir(parents=True, exist_ok=True)
        probe = out / PROGRESS / ".write-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise RoadpredError(f"--out {out}: cannot write there ({exc.strerror})") from None
    write_json_atomic(out / PROGRESS / "plan.json", header | {"fingerprint": fp})
    return known


def _valid(out: Path, path: str, known: dict[str, str]) -> bool:
    f = out / path
    return path in known and f.is_file() and sha256_file(f) == known[path]


def generate(source: Path, frames: int, out: Path, *, seed: int | None = None, workers: int = 1,
             resume: bool = False, frames_per_sequence: int = 50, backend: str = "egl",
             progress: bool | None = None, parallel: str | None = None, address: str | None = None) -> dict:
    """Write a data set; returns the manifest. ``progress=None``: a bar only on a terminal.

    ``backend`` is the OpenGL backend; ``parallel`` the task backend of :mod:`roadpred.parallel`
    (default: ``sequential`` with one worker, else ``processes``), ``workers`` its pool size and
    ``address`` a Ray cluster (whose nodes must see ``out``). Each task renders a chunk of one
    sequence's frames; the output is byte-identical whatever the backend and the workers.
    """
    from tqdm import tqdm

    from roadpred.sensors.suite import simulate_sensors
    from roadpred.world.world import build_world

    from .records import frame_record, image_paths, openlane_lanes

    if workers < 1:
        raise RoadpredError(f"--workers {workers}: must be at least 1")
    if parallel is not None:
        check_backend(parallel)
    if address is not None:
        if parallel != "ray":
            raise RoadpredError(f"--address {address}: only --backend ray joins a cluster")
        check_address(address)
    header, sequences = plan(source, frames, seed, frames_per_sequence)
    out = Path(out)
    known = _check_out(out, header, resume)

    # images: every frame whose three files are not all verified
    todo: list[tuple[dict, list[tuple[int, int]]]] = []
    for seq in sequences:
        missing = []
        for j, f in enumerate(seq.frames):
            g = seq.first + j
            p = image_paths(g)
            if not all(_valid(out, p[k], known) for k in ("nir", "label", "depth")):
                missing.append((f, g))
        chunk = max(1, math.ceil(len(missing) / workers)) if missing else 1
        for i in range(0, len(missing), chunk):
            todo.append((seq.scene.to_dict(), missing[i : i + chunk]))
    n_todo = sum(len(t[1]) for t in todo)
    bar = tqdm(total=n_todo, desc="render", unit="frame", disable=None if progress is None else not progress)
    if parallel is None:
        parallel = "sequential" if workers == 1 or len(todo) <= 1 else "processes"
    # processes / ray: spawned workers, each making its own GL context after it starts, one chunk each
    results = run_tasks(_worker, [(out, s, fr, backend) for s, fr in todo], backend=parallel, workers=workers,
                        address=address, max_tasks_per_worker=1,
                        on_result=lambda _, n: bar.update(n) if isinstance(n, int) else None)
    bar.close()
    errors = [r for r in results if isinstance(r, TaskError)]
    if errors:
        e = errors[0]
        raise RoadpredError(f"rendering failed in {len(errors)} of {len(todo)} chunk(s) (frames done are kept for "
                            f"--resume); first: {e.kind}: {e.message}")

    # records, lanes, map and calibration (cheap: no rendering), then the manifest
    files: dict[str, str] = {}
    lines: list[bytes] = []
    maps = []
    calib = None
    for seq in sequences:
        world = build_world(seq.scene)
        suite = simulate_sensors(world)
        calib = calib or suite.camera.to_json()
        maps.append({"sequence": seq.index, "scene": seq.scene.name, "seed": seq.scene.seed,
                     "utm_origin_easting_m": seq.scene.map.utm_origin_easting_m,
                     "utm_origin_northing_m": seq.scene.map.utm_origin_northing_m} | suite.map_db.to_dict())
        for j, f in enumerate(seq.frames):
            g = seq.first + j
            rec = frame_record(world, suite, f, g, seq.index)
            lines.append(_json_bytes(rec))
            p = image_paths(g)
            lane_bytes = _json_bytes(openlane_lanes(world, suite, f, p["nir"]))
            if not _valid(out, p["lanes"], known):
                write_bytes_atomic(out / p["lanes"], lane_bytes)
            files[p["lanes"]] = hashlib.sha256(lane_bytes).hexdigest()
            for k in ("nir", "label", "depth"):
                files[p[k]] = sha256_file(out / p[k])
    for name, data in (("frames.jsonl", b"".join(lines)), ("map.json", _json_bytes({"sequences": maps})),
                       ("calib.json", calib.encode())):
        write_bytes_atomic(out / name, data)
        files[name] = hashlib.sha256(data).hexdigest()
    manifest = header | {"fingerprint": fingerprint(header), "files": dict(sorted(files.items()))}
    write_json_atomic(out / "manifest.json", manifest)
    shutil.rmtree(out / PROGRESS, ignore_errors=True)
    return manifest


def verify(out: Path) -> list[str]:
    """Paths whose content does not match the manifest (empty: the data set is intact)."""
    manifest = json.loads((Path(out) / "manifest.json").read_text())
    return [p for p, h in manifest["files"].items() if not (Path(out) / p).is_file() or sha256_file(Path(out) / p) != h]
