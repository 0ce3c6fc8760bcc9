"""Run independent tasks on one of three backends: in this process, a local process pool, or Ray.

:func:`run_tasks` is the one engine behind ``roadpred sweep``, ``roadpred generate --backend`` and
``roadpred train --all --backend``. A task is ``fn(task)`` with ``fn`` a top-level (picklable) function
and ``task`` a picklable value, so it runs the same anywhere; results come back in task order, and a
task that raises becomes a :class:`TaskError` in its place instead of stopping the others.

Backends (:data:`BACKENDS`):

* ``sequential`` - in the calling process, one after another (debugging; no pinning, no pickling);
* ``processes`` - ``workers`` local processes made with the *spawn* start method (never fork: a
  process that already holds a GL context must not be copied; each worker makes its own after it
  starts). A worker runs at most ``max_tasks_per_worker`` tasks and is then replaced by a fresh one,
  which caps the memory a renderer can accumulate. A worker that dies (segfault, out of memory) turns
  the task it held into a :class:`TaskError` (kind ``WorkerDied``) and is replaced;
* ``ray`` - Ray tasks. With no ``address`` a private local instance is started
  (``ray.init(address="local", num_cpus=workers * threads_per_worker, include_dashboard=False)``,
  its workers at the caller's priority rather than Ray's default of +15) and shut down afterwards; with an address (``host:port``, ``ray://host:port`` or ``auto``) the user's
  cluster is joined and left running. An address that does not answer within
  :data:`CONNECT_TIMEOUT_S` is a one-line :class:`~roadpred.errors.RoadpredError` before any task
  starts. On a cluster, ``roadpred`` must be importable on every node and the files a task names
  (scenes, models, output folders) must be visible there (a shared file system).

Pinning. Workers of ``processes`` and ``ray`` are pinned to ``threads_per_worker`` threads: the
environment variables of :data:`THREAD_ENV` (OpenMP, MKL, OpenBLAS, numexpr, Accelerate, and
``LP_NUM_THREADS`` for Mesa's llvmpipe rasterizer) are in the worker's environment from its start,
before anything heavy is imported, and before each task ``torch.set_num_threads`` and
``cv2.setNumThreads`` are called where those modules are loaded.

``on_result(index, result_or_error)`` is called in the calling process as each task finishes (in
completion order), so a caller can append a row atomically and resume after an interruption.

Progress inside a task. A task may call :func:`report_progress` (or use a :class:`TaskProgress`,
which has the ``update`` / ``add_total`` of :class:`roadpred.progress.Progress`): with ``sequential``
and ``processes`` each report reaches ``on_progress(index, kind, n)`` in the calling process (a pool
worker sends it down the pipe its result takes), so a bench counts frames across workers. Ray tasks'
reports are dropped (their progress is their completion). Reports change nothing a task computes.

No orphans (``processes``). A worker dies with the process that spawned it, however that ends: it
first asks Linux for ``SIGKILL`` when its parent goes (``prctl(PR_SET_PDEATHSIG)``), then checks that
the parent has not gone already (the race before the ``prctl``), and a daemon thread watches the
parent's pipe and pid (every :data:`PARENT_POLL_S`) where ``prctl`` is missing (other systems).
Linux sends that signal when the parent *thread* that spawned the worker ends, so :func:`run_tasks`
must be called from a thread that lives as long as its pool (it spawns, and replaces, its workers in
the calling thread and returns only after they are gone). When the run is interrupted (Ctrl-C,
``KeyboardInterrupt``, the command line's ``Terminated`` on SIGTERM, or an error in ``on_result``),
every worker is sent SIGTERM at once, those still alive after :data:`TERMINATE_GRACE_S` SIGKILL, and
:func:`run_tasks` re-raises only when all are reaped: no worker writes after it returns.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from roadpred.errors import RoadpredError, positive_int

BACKENDS = ("sequential", "processes", "ray")
#: environment variables that pin a worker's thread pools (llvmpipe: LP_NUM_THREADS)
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS",
              "VECLIB_MAXIMUM_THREADS", "LP_NUM_THREADS")
#: seconds to wait for a Ray address to accept a connection before giving up
CONNECT_TIMEOUT_S = 3.0
#: seconds an interrupted run gives its workers between SIGTERM and SIGKILL
TERMINATE_GRACE_S = 2.0
#: seconds between two looks of a worker's watch thread at its parent (the fallback to prctl)
PARENT_POLL_S = 0.5
#: seconds a finished pool waits for an idle worker to exit before it is terminated
RETIRE_TIMEOUT_S = 10.0
#: Linux prctl option: the signal a process gets when its parent (thread) dies (<linux/prctl.h>)
PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class TaskError:
    """A task that raised (or whose worker died): its index in the task list, the exception's class
    name (``WorkerDied`` for a lost worker) and its message (one line)."""

    index: int
    kind: str
    message: str


def check_backend(backend: str) -> str:
    """``backend`` unchanged if it is one of :data:`BACKENDS`, else a one-line RoadpredError."""
    if backend not in BACKENDS:
        raise RoadpredError(f"--backend {backend!r}: unknown; allowed: {', '.join(BACKENDS)}")
    return backend


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one, else the CPU count), >= 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def thread_env(threads: int) -> dict[str, str]:
    """The environment that pins a worker to ``threads`` threads (:data:`THREAD_ENV`)."""
    return dict.fromkeys(THREAD_ENV, str(int(threads)))


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _pin_loaded_libraries(threads: int) -> None:
    """Pin the thread pools of torch and OpenCV if the task's module loaded them."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != threads:
        torch.set_num_threads(threads)
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        cv2.setNumThreads(threads)


#: where :func:`report_progress` sends, per thread, while a task runs (``fn(kind, n)``; unset: nowhere)
_SINK = threading.local()
#: the kinds of progress report: more units expected, more units done
PROGRESS_KINDS = ("total", "done")


def report_progress(kind: str, n: int = 1) -> None:
    """From inside a task: ``n`` more units expected (``kind="total"``) or done (``"done"``); reaches the
    caller's ``on_progress`` (module docstring, "Progress inside a task"), nowhere outside a task."""
    if kind not in PROGRESS_KINDS:
        raise ValueError(f"progress kind {kind!r}: expected one of {', '.join(PROGRESS_KINDS)}")
    sink = getattr(_SINK, "fn", None)
    if sink is not None:
        sink(kind, int(n))


class TaskProgress:
    """A progress counter for code that runs as a task: :func:`report_progress` behind the
    ``update(n)`` / ``add_total(n)`` of :class:`roadpred.progress.Progress`."""

    def update(self, n: int = 1) -> None:
        report_progress("done", n)

    def add_total(self, n: int) -> None:
        report_progress("total", n)


@dataclass(frozen=True)
class _Report:
    """A progress report of task ``index``, sent by a pool worker ahead of the task's result."""

    index: int
    kind: str
    n: int


def _call(fn: Callable, task: Any, index: int, threads: int | None, sink: Callable | None = None) -> tuple[bool, Any]:
    """Run one task: ``(True, result)`` or ``(False, TaskError)``; never raises (but for interrupts).

    ``sink(kind, n)`` receives the task's :func:`report_progress` calls."""
    if threads is not None:
        _pin_loaded_libraries(threads)
    _SINK.fn = sink
    try:
        return True, fn(task)
    except Exception as exc:  # noqa: BLE001 - every task error becomes a row, the sweep goes on
        return False, TaskError(index, type(exc).__name__, _one_line(exc))
    finally:
        _SINK.fn = None


def rounds_makespan(tasks: int, workers: int, cpus: int) -> float:
    """Wall time of ``tasks`` equal tasks on ``workers`` one-thread workers sharing ``cpus`` cores.

    In units of one task's time alone on a core: the tasks go out in rounds of ``workers``; a round of
    ``k`` takes ``max(1, k / cpus)`` (more workers than cores share them). A model, not a measurement:
    it leaves out set-up and contention (``benchmarks/perf_workers.py`` measures those for the bench).
    """
    total, left = 0.0, tasks
    while left > 0:
        k = min(workers, left)
        total += max(1.0, k / cpus)
        left -= k
    return total


def default_workers(tasks: int | None = None) -> int:
    """Worker processes for ``tasks`` equal one-thread tasks (``roadpred bench``'s default: its sequences).

    One per usable CPU; with the number of ``tasks`` known, the count in ``[cpus, min(tasks, 2 x cpus)]``
    with the shortest :func:`rounds_makespan`, the fewest on a tie. Five tasks on two cores get three
    workers: two would run the fifth task alone while one core idles (model: 3 rounds against 2.5).
    Never more than ``tasks``.
    """
    cpus = usable_cpus()
    if tasks is None:
        return cpus
    if tasks <= cpus:
        return max(1, tasks)
    candidates = range(cpus, min(tasks, 2 * cpus) + 1)
    return min(candidates, key=lambda w: (rounds_makespan(tasks, w, cpus), w))


def _check_args(workers: int, threads_per_worker: int, max_tasks_per_worker: int) -> None:
    for name, value in (("workers", workers), ("threads_per_worker", threads_per_worker),
                        ("max_tasks_per_worker", max_tasks_per_worker)):
        positive_int(f"{name} =", value)


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence[Any], *, backend: str = "sequential", workers: int = 1,
              address: str | None = None, threads_per_worker: int = 1, max_tasks_per_worker: int = 1,
              on_result: Callable[[int, Any], None] | None = None,
              on_progress: Callable[[int, str, int], None] | None = None) -> list:
    """Run ``fn(task)`` for every task (module docstring); returns results (or TaskError) in task order.

    Parameters
    ----------
    fn : top-level function of one argument (picklable by reference)
    tasks : sequence of picklable task values
    backend : one of :data:`BACKENDS`
    workers : int >= 1
        Processes of the local pool, CPUs of a local Ray instance, or (with ``address``) the most tasks
        in flight at once on the cluster.
    address : str or None
        Ray only: the cluster to join (None: start a local instance). Refused with other backends.
    threads_per_worker : int >= 1
        Threads each worker may use (module docstring, "Pinning"); Ray tasks ask for as many CPUs.
    max_tasks_per_worker : int >= 1
        Tasks a worker process runs before it is replaced (``processes``; Ray's ``max_calls``).
    on_result : callable(index, result_or_error), optional
        Called in this process as each task finishes.
    on_progress : callable(index, kind, n), optional
        Called in this process with each :func:`report_progress` of a task (not on Ray).
    """
    check_backend(backend)
    _check_args(workers, threads_per_worker, max_tasks_per_worker)
    if address is not None and backend != "ray":
        raise RoadpredError(f"--address {address}: only the ray backend joins a cluster (got --backend {backend})")
    tasks = list(tasks)
    results: list = [None] * len(tasks)

    def done(i: int, value: Any) -> None:
        results[i] = value
        if on_result is not None:
            on_result(i, value)

    if backend == "ray":
        _run_ray(fn, tasks, done, workers, address, threads_per_worker, max_tasks_per_worker)
    elif not tasks:
        pass
    elif backend == "sequential":
        for i, task in enumerate(tasks):
            sink = None if on_progress is None else (lambda kind, n, i=i: on_progress(i, kind, n))
            done(i, _call(fn, task, i, None, sink)[1])
    else:
        _run_processes(fn, tasks, done, workers, threads_per_worker, max_tasks_per_worker, on_progress)
    return results


# ---------------------------------------------------------------------------------------- processes
@contextlib.contextmanager
def _environment(env: dict[str, str]) -> Iterator[None]:
    """Set ``env`` in this process while spawning workers (a spawned child copies it at start)."""
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _set_pdeathsig() -> bool:
    """Ask Linux to SIGKILL this process when its parent thread ends; False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):  # no libc, or a libc without prctl
        return False


def _parent_gone(parent_pid: int, parent: Any) -> bool:
    """True once this process has been re-parented or ``parent`` (its pipe to the spawner) is closed."""
    return os.getppid() != parent_pid or (parent is not None and not parent.is_alive())


def _watch_parent(parent_pid: int) -> None:
    """Daemon thread of a worker: end the process (no clean-up) as soon as its parent is gone."""
    import multiprocessing as mp

    parent = mp.parent_process()  # its sentinel turns ready when the spawner's end of the pipe closes
    while not _parent_gone(parent_pid, parent):
        if parent is not None:
            parent.join(PARENT_POLL_S)
        else:
            time.sleep(PARENT_POLL_S)
    os._exit(1)


def _die_with_parent(parent_pid: int) -> None:
    """Make this worker end with ``parent_pid`` (module docstring, "No orphans")."""
    _set_pdeathsig()
    if os.getppid() != parent_pid:  # the parent died before the prctl: nobody waits for this worker
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="roadpred-watch-parent", daemon=True).start()


def _worker_main(conn, threads: int, parent_pid: int) -> None:
    """A pool worker: receive ``(index, fn, task)``, send back ``(index, ok, value)``; ``None`` ends it."""
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the pool's terminate() ends it at once
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError, KeyboardInterrupt):
            return
        if msg is None:
            return
        index, fn, task = msg
        try:
            ok, value = _call(fn, task, index, threads, lambda kind, n, i=index: conn.send(_Report(i, kind, n)))
        except KeyboardInterrupt:  # Ctrl-C reaches the whole process group: the parent reports it
            return
        try:
            conn.send((index, ok, value))
        except (BrokenPipeError, ConnectionResetError):  # the parent is gone
            return
        except Exception as exc:  # noqa: BLE001 - an unpicklable result is the task's error
            conn.send((index, False, TaskError(index, type(exc).__name__, f"result not picklable: {_one_line(exc)}")))


@dataclass
class _Slot:
    process: Any
    conn: Any
    index: int | None = None  # the task it holds
    served: int = 0


def _stop(processes: Sequence[Any]) -> None:
    """SIGTERM every live process at once, SIGKILL those left after :data:`TERMINATE_GRACE_S`; reap all.

    A second interrupt during the grace period skips the rest of it (SIGKILL now) and is re-raised."""
    alive = [p for p in processes if p.is_alive()]
    for p in alive:
        with contextlib.suppress(OSError):
            p.terminate()
    try:
        deadline = time.monotonic() + TERMINATE_GRACE_S
        for p in alive:
            p.join(max(0.0, deadline - time.monotonic()))
    finally:
        for p in alive:
            if p.is_alive():
                with contextlib.suppress(OSError):
                    p.kill()
        for p in alive:
            p.join()


def _retire(slot: _Slot) -> None:
    """End an idle worker: ask it to exit, wait :data:`RETIRE_TIMEOUT_S`, then stop it."""
    with contextlib.suppress(OSError):
        slot.conn.send(None)
    slot.process.join(timeout=RETIRE_TIMEOUT_S)
    _stop([slot.process])
    slot.conn.close()


def _run_processes(fn, tasks, done, workers, threads, max_tasks, on_progress=None) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    env = thread_env(threads)
    pending = list(range(len(tasks)))[::-1]  # pop() takes the lowest index first
    slots: list[_Slot] = []
    started: list = []  # every worker this run may still have, whether or not a slot holds it yet

    def spawn() -> _Slot:
        started[:] = [p for p in started if p.is_alive()]
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker_main, args=(child, threads, os.getpid()), daemon=True)
        with _environment(env):
            proc.start()
            started.append(proc)
        child.close()
        return _Slot(proc, parent)

    def feed(slot: _Slot) -> None:
        i = pending.pop()
        slot.index = i
        slot.served += 1
        try:
            slot.conn.send((i, fn, tasks[i]))
        except Exception as exc:  # noqa: BLE001 - an unpicklable task is that task's error
            slot.index = None
            done(i, TaskError(i, type(exc).__name__, f"task not picklable: {_one_line(exc)}"))

    try:
        for _ in range(min(workers, len(tasks))):
            slots.append(spawn())
        for s in slots:
            while s.index is None and pending:
                feed(s)
        _serve(slots, pending, done, max_tasks, spawn, feed, on_progress)
    except BaseException:  # interrupted (Ctrl-C, Terminated) or on_result raised: stop every worker now
        _stop(list(dict.fromkeys(started + [s.process for s in slots])))
        for s in slots:
            s.conn.close()
        raise
    for s in slots:
        _retire(s)


def _serve(slots: list[_Slot], pending: list, done, max_tasks: int, spawn, feed, on_progress=None) -> None:
    """The pool's loop: collect results (and progress reports), replace dead and worn-out workers, feed
    them until all is done."""
    from multiprocessing.connection import wait

    while any(s.index is not None for s in slots):
        busy = [s for s in slots if s.index is not None]
        ready = wait([s.conn for s in busy] + [s.process.sentinel for s in busy])
        for s in busy:
            result = None
            if s.conn in ready:
                with contextlib.suppress(EOFError, OSError):
                    result = s.conn.recv()
            elif s.process.sentinel not in ready:
                continue
            if isinstance(result, _Report):  # the task goes on
                if on_progress is not None:
                    on_progress(result.index, result.kind, result.n)
                continue
            if result is None:  # the worker died holding its task
                s.process.join(timeout=1)
                code = s.process.exitcode
                done(s.index, TaskError(s.index, "WorkerDied", f"worker process died (exit code {code})"))
                s.index = None
                s.conn.close()
                fresh = spawn()
                s.process, s.conn, s.served = fresh.process, fresh.conn, 0
            else:
                i, _, value = result
                s.index = None
                done(i, value)
                if s.served >= max_tasks and pending:
                    _retire(s)
                    fresh = spawn()
                    s.process, s.conn, s.served = fresh.process, fresh.conn, 0
            while s.index is None and pending:
                feed(s)


# ---------------------------------------------------------------------------------------------- ray
def check_address(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Refuse (one line) a ``host:port`` / ``ray://host:port`` address that does not accept a TCP
    connection within ``timeout_s``; ``auto`` and ``local`` are left to Ray."""
    if address in ("auto", "local"):
        return
    text = address.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise RoadpredError(f"--address {address!r}: expected host:port, ray://host:port or auto")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise RoadpredError(f"--address {address}: no Ray cluster answers there ({reason} within "
                            f"{timeout_s:g} s); start one with `ray start --head` or omit --address") from None


def _ray_call(fn, task, index, threads):
    return _call(fn, task, index, threads)


def _ray_error(index: int, exc: BaseException) -> TaskError:
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException):
        return TaskError(index, type(cause).__name__, _one_line(cause))
    return TaskError(index, type(exc).__name__, _one_line(exc))


def _run_ray(fn, tasks, done, workers, address, threads, max_tasks) -> None:
    if address is not None:
        check_address(address)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        raise RoadpredError("--backend ray: Ray is not installed (an extra: pip install 'roadpred[ray]'; `make setup` has it)") from None
    import logging

    started = False
    env = {"env_vars": thread_env(threads) | {"RAY_USAGE_STATS_ENABLED": "0"}}
    if not ray.is_initialized():
        kwargs: dict = {"runtime_env": env, "logging_level": logging.WARNING, "log_to_driver": False,
                        "configure_logging": True}
        if address is None:
            # workers at the driver's priority (Ray's default is +15: starved on a shared machine, where
            # the processes backend's workers are not)
            kwargs |= {"address": "local", "num_cpus": workers * threads, "include_dashboard": False,
                       "object_store_memory": 256 * 2**20, "_system_config": {"worker_niceness": 0}}
        else:
            kwargs |= {"address": address}
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            raise RoadpredError(f"--backend ray{'' if address is None else ' --address ' + address}: "
                                f"cannot start or join Ray ({_one_line(exc)})") from None
        started = True
    try:
        remote = ray.remote(num_cpus=threads, max_calls=max_tasks, max_retries=0)(_ray_call)
        fn_ref = ray.put(fn)
        pending = list(range(len(tasks)))[::-1]
        flight: dict = {}
        while pending or flight:
            while pending and len(flight) < workers:
                i = pending.pop()
                flight[remote.remote(fn_ref, tasks[i], i, threads)] = i
            ready, _ = ray.wait(list(flight), num_returns=1)
            for ref in ready:
                i = flight.pop(ref)
                try:
                    _, value = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a lost worker or a Ray error is the task's error
                    value = _ray_error(i, exc)
                done(i, value)
    finally:
        if started:
            ray.shutdown()


__all__ = ["BACKENDS", "CONNECT_TIMEOUT_S", "PARENT_POLL_S", "PROGRESS_KINDS", "TERMINATE_GRACE_S", "THREAD_ENV",
           "TaskError", "TaskProgress", "check_address", "check_backend", "default_workers", "report_progress",
           "rounds_makespan", "run_tasks", "thread_env", "usable_cpus"]
