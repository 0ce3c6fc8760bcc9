"""roadpred.parallel: the three backends give the same results in task order, errors become TaskError,
workers are pinned and recycled, bad input is one line before any task starts."""

from __future__ import annotations

import os
import socket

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
