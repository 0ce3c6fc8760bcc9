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

Provenance. The plan (``manifest.json`` without ``files``) holds ``code_fingerprint``
(:func:`roadpred.provenance.code_fingerprint`: the package sources, the lock and the numeric
libraries), and so does every ``frames.jsonl`` record, beside ``sha256`` {path: sha256} of the
frame's rendered files. ``--resume`` refuses a folder made by other code with one line: a data set
never mixes frames of two code versions. (Readers do not check it: data sets stay readable inputs.)

Resume. ``--resume`` removes stray temporary files, keeps every frame whose files match a checksum
record (``.progress`` or the manifest of a finished run) and regenerates the rest, so a truncated or
corrupted file is never accepted. A folder that holds another data set is refused. A lost or damaged
``manifest.json`` is rebuilt: a ``frames.jsonl`` line byte-identical to the one this code writes for
that frame of this plan vouches for its files' checksums, so only frames whose line or files do not
verify are rendered again (a line of another drive or other code refuses the folder).
Every file is written under a temporary name and renamed, so an ``OSError`` (a full disk, ``ulimit -f``)
leaves earlier files or complete new ones, never a torn one.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from roadpred import __version__
from roadpred.errors import RoadpredError
from roadpred.io import unwritable_reason, write_bytes_atomic, write_json_atomic
from roadpred.parallel import TaskError, check_address, check_backend, report_progress, run_tasks
from roadpred.progress import Progress
from roadpred.provenance import code_fingerprint
from roadpred.records.calib import camera_to_json
from roadpred.records.checks import path_inside
from roadpred.scene import SceneConfig, load_mix, load_scene

log = logging.getLogger(__name__)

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
        "format": FORMAT, "version": VERSION, "roadpred_version": __version__, "code_fingerprint": code_fingerprint(),
        "source": source.name,
        "source_kind": data_kind, "seed": seed, "frame_count": frames,
        "sequences": [{"sequence": s.index, "variant": s.variant, "scene": s.scene.to_dict(), "seed": s.scene.seed,
                       "frames": list(s.frames), "first_frame": s.first} for s in sequences],
    }
    return header, sequences


def _is_mix(path: Path) -> bool:
    import tomllib

    try:
        return "mix" in tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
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
    from roadpred.dataset.frames import image_paths
    from roadpred.scene import scene_from_dict
    from roadpred.sensors.nir.backend import make_offscreen_renderer
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.sensors.suite import actual_camera_of
    from roadpred.world.world import build_world

    scene = scene_from_dict(scene_dict, source="manifest")
    world = build_world(scene)
    camera = actual_camera_of(world)  # images through the camera as mounted; calib.json: the nominal one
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
            report_progress("done", 1)  # reaches the caller's bar (roadpred.parallel, "Progress inside a task")
    finally:
        gl.delete()
    return len(frames)


def _worker(args) -> int:
    return render_frames(*args)


# ---------------------------------------------------------------------------------------------- main
_NOT_PLAN = ("fingerprint", "files", "code_fingerprint")


def _plan_key(header: dict) -> dict:
    """What names the data set (scenes, seeds, frames), without the code fingerprint and the checksums."""
    return {k: v for k, v in json.loads(_json_bytes(header)).items() if k not in _NOT_PLAN}


def _read_stored_manifest(out: Path) -> dict | None:
    return _read_stored(out, names=("manifest.json",))


def _read_stored(out: Path, names: tuple[str, ...] = ("manifest.json", f"{PROGRESS}/plan.json")) -> dict | None:
    """The header of the data set in ``out``: its manifest, else the plan of an unfinished run."""
    for f in (out / name for name in names):
        try:
            stored = json.loads(f.read_bytes().decode("utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue
        if isinstance(stored, dict) and stored.get("format") == FORMAT:
            return stored
    return None


def _describe(stored: dict) -> str:
    try:
        seqs = ", ".join(f"{s['scene']['scene']['name']} seed {s['seed']}" for s in stored.get("sequences", [])[:3])
    except (KeyError, TypeError, AttributeError):
        seqs = "unreadable sequences"
    return f"{stored.get('source')}: {seqs}, {stored.get('frame_count')} frames"


def _other_code(out: Path, theirs: object) -> RoadpredError:
    mine = code_fingerprint()
    return RoadpredError(f"--out {out}: made by other roadpred code (fingerprint {str(theirs)[:16]}, this code "
                         f"{mine[:16]}); generate into a new folder")


def _check_same(out: Path, stored: dict, header: dict) -> None:
    """Refuse a stored header of another data set, or of the same data set made by other code."""
    if _plan_key(stored) != _plan_key(header):
        raise RoadpredError(f"--out {out}: holds a different data set ({_describe(stored)}); choose another folder")
    if stored.get("code_fingerprint") != header["code_fingerprint"] or stored.get("fingerprint") != fingerprint(header):
        raise _other_code(out, stored.get("code_fingerprint"))


def _checksum_table(obj: object) -> dict[str, str]:
    """The ``{path: sha256}`` entries of a stored table (anything else is dropped: those files are redone)."""
    if not isinstance(obj, dict):
        return {}
    return {k: v for k, v in obj.items() if isinstance(k, str) and isinstance(v, str)}


def _check_out(out: Path, header: dict, resume: bool) -> tuple[dict[str, str], bool]:
    """Validate the output folder (writes nothing but removes stray temporary files); return the checksums
    already known (path -> sha) and whether the manifest is lost and is rebuilt from ``frames.jsonl``."""
    if out.exists() and not out.is_dir():
        raise RoadpredError(f"--out {out}: exists and is not a folder")
    entries = [p for p in out.iterdir()] if out.exists() else []
    known: dict[str, str] = {}
    rebuild = False
    if entries:
        stored = _read_stored(out)
        if stored is None and not (out / "frames.jsonl").is_file():
            raise RoadpredError(f"--out {out}: folder is not empty and holds no roadpred data set; choose an empty folder")
        if stored is None and not resume:
            raise RoadpredError(f"--out {out}: holds a data set whose manifest.json is missing or damaged; add --resume "
                                "to rebuild it from the files that still verify")
        if stored is not None:
            _check_same(out, stored, header)
        if not resume:
            raise RoadpredError(f"--out {out}: already holds this data set; add --resume to continue or verify it")
        rebuild = _read_stored_manifest(out) is None and (out / "frames.jsonl").is_file()
        known.update(_checksum_table((stored or {}).get("files")))
        for rec in sorted((out / PROGRESS).glob("[0-9]*.json")) if (out / PROGRESS).is_dir() else []:
            try:
                table = json.loads(rec.read_bytes().decode("utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                table = None
            if isinstance(table, dict):
                known.update(_checksum_table(table))
            else:
                rec.unlink(missing_ok=True)  # a torn record: the frame is regenerated
        for tmp in out.rglob(".*.tmp"):
            tmp.unlink(missing_ok=True)
    _probe(out)
    return known, rebuild


def _probe(out: Path) -> None:
    reason = unwritable_reason(out)
    if reason is not None:
        raise RoadpredError(f"--out {out}: cannot write there ({reason})")


def _start(out: Path, header: dict) -> None:
    """Make sure ``out`` can be written and record the plan of this run (``.progress/plan.json``)."""
    _probe(out / PROGRESS)
    write_json_atomic(out / PROGRESS / "plan.json", header | {"fingerprint": fingerprint(header)})


def _valid(out: Path, path: str, known: dict[str, str]) -> bool:
    f = out / path
    return path in known and f.is_file() and sha256_file(f) == known[path]


@dataclass
class _Exported:
    """The cheap part of a data set (no rendering): records, lanes, maps, calibration."""

    records: list[tuple[int, dict]]  # (global frame, record without checksums)
    lanes: dict[str, bytes]
    maps: list[dict]
    calib: str


def _export(sequences: list[Sequence]) -> _Exported:
    from roadpred.dataset.frames import frame_record, image_paths, openlane_lanes
    from roadpred.sensors.suite import simulate_sensors
    from roadpred.world.world import build_world

    done = _Exported([], {}, [], "")
    for seq in sequences:
        world = build_world(seq.scene)
        suite = simulate_sensors(world)
        done.calib = done.calib or camera_to_json(suite.camera)
        done.maps.append({"sequence": seq.index, "scene": seq.scene.name, "seed": seq.scene.seed,
                          "utm_origin_easting_m": seq.scene.map.utm_origin_easting_m,
                          "utm_origin_northing_m": seq.scene.map.utm_origin_northing_m} | suite.map_db.to_dict())
        for j, f in enumerate(seq.frames):
            g = seq.first + j
            p = image_paths(g)
            done.records.append((g, frame_record(world, suite, f, g, seq.index)))
            done.lanes[p["lanes"]] = _json_bytes(openlane_lanes(world, suite, f, p["nir"]))
    return done


def _record_line(rec: dict, sums: dict[str, str]) -> bytes:
    """A ``frames.jsonl`` line: the record, its rendered files' sha256 and the code that made them."""
    return _json_bytes(rec | {"sha256": dict(sorted(sums.items())), "code_fingerprint": code_fingerprint()})


def _recover(out: Path, exported: _Exported) -> dict[str, str]:
    """Checksums of a data set whose manifest is lost, from its ``frames.jsonl`` lines.

    A line counts only if it is byte-identical to the line this code writes for that frame of this plan
    (so it is neither torn nor of another data set or code); its ``sha256`` entries then vouch for the
    files. A line of another drive or other code refuses the folder (it is not this data set)."""
    from roadpred.dataset.frames import image_paths

    by_frame: dict[int, tuple[bytes, dict]] = {}
    try:
        lines = (out / "frames.jsonl").read_bytes().splitlines(keepends=True)
    except OSError:
        lines = []
    for line in lines:
        try:
            rec = json.loads(line)
        except (UnicodeDecodeError, json.JSONDecodeError):
            continue  # torn: that frame is regenerated
        if isinstance(rec, dict) and isinstance(rec.get("frame"), int):
            by_frame[rec["frame"]] = (line, rec)
    known: dict[str, str] = {}
    for g, rec in exported.records:
        if g not in by_frame:
            continue
        line, old = by_frame[g]
        ours = set(image_paths(g).values()) - {image_paths(g)["lanes"]}
        sums = {k: v for k, v in _checksum_table(old.get("sha256")).items() if k in ours}
        if _record_line(rec, sums) == line:
            known.update(sums)
        elif any(old.get(k) != rec[k] for k in ("scene", "seed", "sequence", "seq_frame")):
            raise RoadpredError(f"--out {out}: holds a different data set (frames.jsonl frame {g}: {old.get('scene')} "
                                f"seed {old.get('seed')}, this run {rec['scene']} seed {rec['seed']}); choose another "
                                "folder")
        elif old.get("code_fingerprint") != code_fingerprint():
            raise _other_code(out, old.get("code_fingerprint"))
    return known


def generate(source: Path, frames: int, out: Path, *, seed: int | None = None, workers: int = 1,
             resume: bool = False, frames_per_sequence: int = 50, backend: str = "egl",
             progress: bool | None = None, parallel: str | None = None, address: str | None = None) -> dict:
    """Write a data set; returns the manifest. ``progress``: None, a bar on a terminal or a log line every
    ~30 s elsewhere (nothing when this module's logger is not enabled for INFO); True a bar; False nothing
    (:class:`~roadpred.progress.Progress`).

    ``backend`` is the OpenGL backend; ``parallel`` the task backend of :mod:`roadpred.parallel`
    (default: ``sequential`` with one worker, else ``processes``), ``workers`` its pool size and
    ``address`` a Ray cluster (whose nodes must see ``out``). Each task renders a chunk of one
    sequence's frames; the output is byte-identical whatever the backend and the workers.
    """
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
    known, rebuild = _check_out(out, header, resume)
    exported = _export(sequences)  # cheap (no rendering); a lost manifest is rebuilt from its records
    if rebuild:
        known.update(_recover(out, exported))
    _start(out, header)
    _render_missing(out, sequences, known, workers=workers, backend=backend, parallel=parallel, address=address,
                    progress=progress)
    return _write_outputs(out, header, exported, known)


def _render_missing(out: Path, sequences: list[Sequence], known: dict[str, str], *, workers: int, backend: str,
                    parallel: str | None, address: str | None, progress: bool | None) -> None:
    """Render every frame whose three image files are not all verified."""
    from roadpred.dataset.frames import image_paths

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
    if parallel is None:
        parallel = "sequential" if workers == 1 or len(todo) <= 1 else "processes"
    reported = [0] * len(todo)  # frames each chunk reported while it ran (none on Ray)

    def frame_done(i: int, _kind: str, n: int) -> None:
        reported[i] += n
        bar.update(n)

    def chunk_done(i: int, n) -> None:
        if isinstance(n, int) and n > reported[i]:  # Ray: the chunk's frames count when it finishes
            bar.update(n - reported[i])

    # processes / ray: spawned workers, each making its own GL context after it starts, one chunk each
    with Progress("generate", n_todo, "frame", logger=log, show=progress) as bar:
        results = run_tasks(_worker, [(out, s, fr, backend) for s, fr in todo], backend=parallel, workers=workers,
                            address=address, max_tasks_per_worker=1, on_result=chunk_done, on_progress=frame_done)
    errors = [r for r in results if isinstance(r, TaskError)]
    if errors:
        e = errors[0]
        raise RoadpredError(f"rendering failed in {len(errors)} of {len(todo)} chunk(s) (frames done are kept for "
                            f"--resume); first: {e.kind}: {e.message}")


def _write_outputs(out: Path, header: dict, exported: _Exported, known: dict[str, str]) -> dict:
    """Write lanes, records, map and calibration (each atomically), then the manifest (last)."""
    from roadpred.dataset.frames import image_paths

    files: dict[str, str] = {}
    lines: list[bytes] = []
    for g, rec in exported.records:
        p = image_paths(g)
        if not _valid(out, p["lanes"], known):
            write_bytes_atomic(out / p["lanes"], exported.lanes[p["lanes"]])
        files[p["lanes"]] = hashlib.sha256(exported.lanes[p["lanes"]]).hexdigest()
        sums = {p[k]: sha256_file(out / p[k]) for k in ("nir", "label", "depth")}
        files.update(sums)
        lines.append(_record_line(rec, sums))
    for name, data in (("frames.jsonl", b"".join(lines)), ("map.json", _json_bytes({"sequences": exported.maps})),
                       ("calib.json", exported.calib.encode())):
        write_bytes_atomic(out / name, data)
        files[name] = hashlib.sha256(data).hexdigest()
    manifest = header | {"fingerprint": fingerprint(header), "files": dict(sorted(files.items()))}
    write_json_atomic(out / "manifest.json", manifest)
    shutil.rmtree(out / PROGRESS, ignore_errors=True)
    return manifest


def verify(out: Path) -> list[str]:
    """Paths whose content does not match the manifest (empty: the data set is intact).

    A manifest that cannot be read, or that names a path outside the folder, is a one-line error."""
    out = Path(out)
    try:
        manifest = json.loads((out / "manifest.json").read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RoadpredError(f"{out / 'manifest.json'}: unreadable ({exc})") from None
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(files, dict):
        raise RoadpredError(f"{out / 'manifest.json'}: no 'files' table {{path: sha256}}")
    bad = []
    for p, h in files.items():
        f = path_inside(out, p, where=f"{out / 'manifest.json'}: 'files'")
        if not f.is_file() or not isinstance(h, str) or sha256_file(f) != h:
            bad.append(p)
    return bad
