"""Killing a parallel run leaves no process behind, and ``--resume`` still ends in the uninterrupted output.

``roadpred bench`` (two sequences on two workers) and ``roadpred generate`` (two render chunks on two
workers) are each run once without interruption (the reference, and the time a run takes), then started
in their own session and killed :data:`KILLS` times at seeded random moments between 1 s and that time,
half with SIGTERM (``timeout``, a cancelled CI job) and half with SIGKILL, each sent to the parent
alone: its workers must find out by themselves (``roadpred.parallel``, "No orphans"). After each kill
no process of the session may be left within 5 s; the next run resumes into the same folder (and is
killed in turn). A run that finishes before its moment, and a last resume after the tenth kill, must
leave output byte-identical to the reference (bench: results.json; generate: manifest.json and every
file it lists); the run after a finished one starts a fresh folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from tests.test_parallel import needs_proc, session_processes, wait_until

pytestmark = [pytest.mark.slow, needs_proc]

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
KILLS = 10
SEED = 6
GONE_WITHIN_S = 5.0


@contextlib.contextmanager
def sources_unchanged():
    """Re-raise a failure unless roadpred's sources changed meanwhile (someone editing the working tree):
    then the runs were made by different code, which ``--resume`` refuses and whose output differs."""
    import roadpred
    from roadpred.provenance import fingerprint_of

    root = Path(roadpred.__file__).resolve().parent
    before = fingerprint_of(root)
    try:
        yield
    except AssertionError:
        if fingerprint_of(root) != before:
            pytest.skip("roadpred's sources changed while the test ran; run it again on a quiet tree")
        raise


def roadpred_command() -> list[str]:
    """The installed console script (what a user runs), else the same entry point through python -c."""
    script = Path(sys.executable).with_name("roadpred")
    if script.is_file():
        return [str(script)]
    return [sys.executable, "-c", "import sys; from roadpred.cli import main; sys.exit(main())"]


def start(args: list[str], log: Path) -> subprocess.Popen:
    with log.open("ab") as f:
        f.write(f"\n$ roadpred {' '.join(args)}\n".encode())
        f.flush()
        return subprocess.Popen(roadpred_command() + args, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=f,
                                stderr=subprocess.STDOUT, start_new_session=True)


def tail(log: Path, lines: int = 15) -> str:
    return "\n".join(log.read_text(errors="replace").splitlines()[-lines:])


def run_to_end(args: list[str], log: Path) -> float:
    """Run to completion (exit status 0); its wall time in seconds."""
    t0 = time.monotonic()
    proc = start(args, log)
    assert proc.wait() == 0, tail(log)
    return time.monotonic() - t0


def kill_and_resume(args: list[str], root: Path, duration_s: float, log: Path, seed: int,
                    same_as_reference: Callable[[Path], None]) -> list[str]:
    """Run ``args --resume`` into a folder under ``root`` until :data:`KILLS` runs were killed, each at a
    seeded moment, each resuming the folder the last left; a run that finishes first is checked with
    ``same_as_reference(folder)`` and the next starts a fresh folder. A last resume finishes the last
    folder, checked too. Returns what happened to each run, e.g. ``"run1 SIGKILL at 3.2 s (4 processes, exit -9)"``."""
    rng = np.random.default_rng(seed)
    signals = list(rng.permutation([signal.SIGTERM] * (KILLS // 2) + [signal.SIGKILL] * (KILLS - KILLS // 2)))
    events: list[str] = []
    folders = 1
    while signals and len(events) < 3 * KILLS:
        out = root / f"run{folders}"
        moment = float(rng.uniform(1.0, max(1.5, duration_s)))
        proc = start(args + ["--resume", "--out", str(out)], log)
        t0 = time.monotonic()
        while proc.poll() is None and time.monotonic() - t0 < moment:
            time.sleep(0.02)
        if proc.poll() is not None:
            assert proc.returncode == 0, tail(log)
            events.append(f"{out.name} finished before {moment:.1f} s")
            same_as_reference(out)
            folders += 1
            continue
        signum = signals.pop()
        name = signal.Signals(signum).name
        sid = proc.pid  # start_new_session: the session's id is the parent's pid
        running = len(session_processes(sid))
        proc.send_signal(signum)  # the parent alone, as `kill PID` or the OOM killer
        gone = wait_until(lambda: not session_processes(sid), GONE_WITHIN_S)  # noqa: B023 - called here
        left = session_processes(sid)
        if not gone:
            os.killpg(sid, signal.SIGKILL)
        proc.wait()
        assert gone, f"{name} at {moment:.1f} s: processes {left} of the run still there after {GONE_WITHIN_S} s"
        events.append(f"{out.name} {name} at {moment:.1f} s ({running} processes, exit {proc.returncode})")
    assert not signals, f"only {KILLS - len(signals)} of {KILLS} runs lived long enough to be killed: {events}"
    run_to_end(args + ["--resume", "--out", str(root / f"run{folders}")], log)
    same_as_reference(root / f"run{folders}")
    return events


def test_killed_bench_leaves_no_process_and_resumes_to_the_same_results(tmp_path):
    args = ["bench", "--suite", str(DATA / "kill_suite.toml"), "--workers", "2", "--no-report"]
    log = tmp_path / "bench.log"
    reference = tmp_path / "reference"

    def same_as_reference(out: Path) -> None:
        assert (out / "results.json").read_bytes() == (reference / "results.json").read_bytes()

    with sources_unchanged():
        duration = run_to_end(args + ["--out", str(reference)], log)
        events = kill_and_resume(args, tmp_path / "killed", duration, log, SEED, same_as_reference)
    print(f"bench: uninterrupted {duration:.1f} s; " + "; ".join(events))


def test_killed_generate_leaves_no_process_and_resumes_to_the_same_files(tmp_path):
    args = ["generate", "--scene", str(ROOT / "bench" / "scenes" / "tiny_A.toml"), "--frames", "4", "--workers", "2"]
    log = tmp_path / "generate.log"
    reference = tmp_path / "reference"

    def same_as_reference(out: Path) -> None:
        manifest = (reference / "manifest.json").read_bytes()
        files = sorted(json.loads(manifest)["files"])
        assert len(files) > 4
        assert (out / "manifest.json").read_bytes() == manifest
        assert [f for f in files if (out / f).read_bytes() != (reference / f).read_bytes()] == []

    with sources_unchanged():
        duration = run_to_end(args + ["--out", str(reference)], log)
        events = kill_and_resume(args, tmp_path / "killed", duration, log, SEED + 1, same_as_reference)
    print(f"generate: uninterrupted {duration:.1f} s; " + "; ".join(events))
