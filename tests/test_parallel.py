"""roadpred.parallel: the three backends give the same results in task order, errors become TaskError,
workers are pinned and recycled, bad input is one line before any task starts; workers die with their
parent, and an interrupted pool stops its workers before it returns."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from roadpred.errors import RoadpredError
from roadpred.parallel import BACKENDS, TaskError, check_address, default_workers, rounds_makespan, run_tasks


def square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError(f"task {x} is invalid\nsecond line")
    return x * x


def worker_facts(_: int) -> tuple[int, str | None, str | None]:
    return os.getpid(), os.environ.get("OMP_NUM_THREADS"), os.environ.get("LP_NUM_THREADS")


def die(x: int) -> int:
    if x == 1:
        os._exit(7)
    return x


EXPECTED = [0, 1, 4, TaskError(3, "ValueError", "task 3 is invalid second line"), 16]


@pytest.mark.parametrize("backend", ["sequential", "processes"])
def test_results_in_order_and_errors_become_task_errors(backend):
    seen = []
    out = run_tasks(square_or_fail, range(5), backend=backend, workers=2,
                    on_result=lambda i, r: seen.append((i, r)))
    assert out == EXPECTED
    assert sorted(seen, key=lambda t: t[0]) == list(enumerate(EXPECTED))


def test_ray_local_instance_gives_the_same_results():
    pytest.importorskip("ray")
    import ray

    out = run_tasks(square_or_fail, range(5), backend="ray", workers=2)
    assert out == EXPECTED
    assert not ray.is_initialized()  # the local instance it started is shut down


def test_processes_are_pinned_and_recycled():
    facts = run_tasks(worker_facts, range(4), backend="processes", workers=2, threads_per_worker=1,
                      max_tasks_per_worker=1)
    assert len({pid for pid, _, _ in facts}) == 4  # a fresh worker per task
    assert {(omp, lp) for _, omp, lp in facts} == {("1", "1")}
    assert os.getpid() not in {pid for pid, _, _ in facts}
    reused = run_tasks(worker_facts, range(4), backend="processes", workers=1, max_tasks_per_worker=4)
    assert len({pid for pid, _, _ in reused}) == 1


def test_a_dying_worker_is_its_task_error_and_the_rest_complete():
    out = run_tasks(die, range(4), backend="processes", workers=2)
    assert out[0] == 0 and out[2:] == [2, 3]
    assert isinstance(out[1], TaskError) and out[1].kind == "WorkerDied" and "exit code 7" in out[1].message


def test_bad_input_is_one_line():
    with pytest.raises(RoadpredError, match="allowed: sequential, processes, ray"):
        run_tasks(square_or_fail, [1], backend="dask")
    with pytest.raises(RoadpredError, match="workers"):
        run_tasks(square_or_fail, [1], backend="processes", workers=0)
    with pytest.raises(RoadpredError, match="only the ray backend"):
        run_tasks(square_or_fail, [1], backend="processes", address="127.0.0.1:6379")
    assert BACKENDS == ("sequential", "processes", "ray")


def test_unreachable_address_is_refused_before_any_task():
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    calls = []
    with pytest.raises(RoadpredError, match="no Ray cluster answers") as err:
        run_tasks(square_or_fail, [1], backend="ray", address=f"127.0.0.1:{port}",
                  on_result=lambda i, r: calls.append(i))
    assert "\n" not in str(err.value) and calls == []
    with pytest.raises(RoadpredError, match="expected host:port"):
        check_address("nonsense")


@pytest.mark.parametrize("value", [0, -3, 1.5, "2", True, None])
def test_positive_int_refuses_what_is_not_a_count(value):
    from roadpred.errors import positive_int

    with pytest.raises(RoadpredError, match=r"^--workers .*: expected an integer >= 1 \(sequences\)$"):
        positive_int("--workers", value, "sequences")
    assert positive_int("workers =", 3) == 3


def test_rounds_makespan_counts_shared_cores() -> None:
    assert rounds_makespan(5, 2, 2) == 3.0  # A B | C D | E alone, one core idle
    assert rounds_makespan(5, 3, 2) == 2.5  # A B C on two cores (1.5), then D E
    assert rounds_makespan(5, 5, 2) == 2.5
    assert rounds_makespan(4, 4, 2) == 2.0
    assert rounds_makespan(1, 1, 2) == 1.0


@pytest.mark.parametrize(("cpus", "sequences", "expected"), [
    (2, None, 2), (2, 1, 1), (2, 2, 2), (2, 3, 3), (2, 5, 3), (2, 10, 2), (2, 6, 2), (4, 5, 5), (1, 5, 1),
])
def test_default_workers_leaves_no_core_idle_in_the_last_round(monkeypatch, cpus, sequences, expected) -> None:
    import roadpred.parallel

    monkeypatch.setattr(roadpred.parallel, "usable_cpus", lambda: cpus)
    assert default_workers(sequences) == expected


# ------------------------------------------------------------------------------------ no orphans
POOL_SCRIPT = '''
import os, signal, sys, time
from pathlib import Path

import roadpred.parallel as parallel

if os.environ.get("POOL_TEST_NO_PRCTL") == "1":
    # spawn imports this file in each worker before the worker starts: there it hides prctl, as on a
    # system without it, and leaves the watch thread
    parallel._set_pdeathsig = lambda: False


def stubborn(path):
    """A task that ignores SIGTERM and keeps writing; its pid goes to ``path`` first."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    Path(path + ".tmp").write_text(str(os.getpid()))
    os.replace(path + ".tmp", path)
    while True:
        with open(path + ".beat", "a") as f:
            f.write(".")
        time.sleep(0.05)


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even where the test runner ignores SIGINT
    out = Path(sys.argv[1])
    try:
        parallel.run_tasks(stubborn, [str(out / f"w{i}.pid") for i in range(2)], backend="processes", workers=2)
    except KeyboardInterrupt:
        (out / "returned").write_text("")  # run_tasks is back: its workers must be gone by now
        time.sleep(600)
'''


def session_processes(sid: int) -> list[int]:
    """Live (not zombie) processes whose session id is ``sid``, from /proc."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rpartition(")")[2].split()
        except OSError:  # the process ended while we looked
            continue
        if fields[0] != "Z" and int(fields[3]) == sid:
            pids.append(int(stat.parent.name))
    return sorted(pids)


def pid_alive(pid: int) -> bool:
    try:
        return (Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]) != "Z"
    except OSError:
        return False


def wait_until(predicate, timeout_s: float) -> bool:
    """Poll ``predicate`` every 50 ms for up to ``timeout_s``; its last value."""
    end = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < end:
        time.sleep(0.05)
    return bool(predicate())


@contextlib.contextmanager
def pool_parent(tmp_path: Path, no_prctl: bool = False):
    """The pool script running in its own session, its two workers started; yields (process, worker pids)."""
    script = tmp_path / "pool_parent.py"
    script.write_text(POOL_SCRIPT)
    env = os.environ | {"POOL_TEST_NO_PRCTL": "1" if no_prctl else "0"}
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path)], env=env, start_new_session=True)
    try:
        pid_files = [tmp_path / f"w{i}.pid" for i in range(2)]
        assert wait_until(lambda: all(f.exists() for f in pid_files), 120), "the workers did not start"
        yield proc, [int(f.read_text()) for f in pid_files]
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        wait_until(lambda: not session_processes(proc.pid), 5)


needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")


@needs_proc
@pytest.mark.parametrize("no_prctl", [False, True], ids=["prctl", "watch-thread"])
def test_workers_die_with_a_killed_parent(tmp_path, no_prctl):
    with pool_parent(tmp_path, no_prctl) as (proc, workers):
        assert all(pid_alive(w) for w in workers)
        proc.kill()
        proc.wait()
        assert wait_until(lambda: not session_processes(proc.pid), 5), session_processes(proc.pid)


@needs_proc
def test_an_interrupted_pool_stops_its_workers_before_it_returns(tmp_path):
    # the tasks ignore SIGTERM: the pool must not wait for them (SIGKILL after TERMINATE_GRACE_S)
    with pool_parent(tmp_path) as (proc, workers):
        proc.send_signal(signal.SIGINT)  # KeyboardInterrupt in the parent only, as the CLI's Terminated
        assert wait_until(lambda: (tmp_path / "returned").exists(), 5), "run_tasks did not return"
        assert [w for w in workers if pid_alive(w)] == []
        assert proc.poll() is None  # the parent lives on; nothing of the pool does (so nothing writes)
