"""Progress and logs (issue 21): the shared progress helper, progress reports from worker processes,
``-v/-q`` on the command line, a non-terminal bench run that logs its frames across workers, and no
library module writing to stdout/stderr itself.

Cost: three runs of a two-sequence, six-frame, no-camera suite (~5-10 s each on 2 cores).
"""

from __future__ import annotations

import ast
import logging
import re
import time
from pathlib import Path

import pytest

import roadpred.progress as progress_mod
from roadpred.cli import main
from roadpred.logs import cli_logging
from roadpred.parallel import TaskProgress, report_progress, run_tasks
from roadpred.progress import Progress, format_duration, progress_line

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "roadpred"


# ------------------------------------------------------------------------------------ the helper
def test_progress_line_reads_as_documented():
    # 130 s for 412 of 2061 frames: 1649 left at 412 per 130 s = 520 s
    assert progress_line("bench", 412, 2061, "frame", 130.0, "3 of 5 sequences") == \
        "bench: 412/2061 frames, 3 of 5 sequences, 2 min 10 s, ~8 min 40 s left"
    assert progress_line("train", 0, None, "step", 5.2) == "train: 0 steps, 5 s"
    assert progress_line("x", 7, 7, "task", 3725.0, finished=True) == "x: 7/7 tasks, done in 1 h 2 min"
    assert progress_line("x", 1, 10, "frame", 1.0, estimated=True) == "x: 1/~10 frames, 1 s, ~9 s left"
    assert [format_duration(s) for s in (0, 59.4, 60, 3599, 3600)] == ["0 s", "59 s", "1 min 0 s", "59 min 59 s",
                                                                       "1 h 0 min"]


def _records(logger_name: str, level: int = logging.INFO):
    records: list[logging.LogRecord] = []
    handler = logging.Handler()
    handler.emit = records.append
    logger = logging.getLogger(logger_name)
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False
    return logger, records, handler


def test_log_mode_gives_periodic_lines_and_a_final_one():
    logger, records, handler = _records("roadpred.test_progress.a")
    try:
        with Progress("job", unit="frame", logger=logger, every_s=0.05, parts=2) as p:
            assert p.mode == "log"  # pytest's stderr is not a terminal
            p.add_total(10)
            assert p.total == 20 and p.estimated  # one part of two known: extrapolated
            p.add_total(30)
            assert p.total == 40 and not p.estimated
            p.update(4)
            p.detail("1 of 2 sequences")
            time.sleep(0.3)
    finally:
        logger.removeHandler(handler)
    lines = [r.getMessage() for r in records]
    assert len(lines) >= 3 and all(r.levelno == logging.INFO for r in records)
    assert "job: 4/40 frames, 1 of 2 sequences" in lines[-2]
    assert lines[-1].startswith("job: 4/40 frames, 1 of 2 sequences, done in ")


def test_quiet_logger_show_false_or_a_short_job_give_no_line_and_an_error_no_final_line():
    logger, records, handler = _records("roadpred.test_progress.b", logging.WARNING)
    try:
        with Progress("job", 3, logger=logger, every_s=0.01) as p:
            assert p.mode == "off"
            p.update(3)
            time.sleep(0.05)
        logger.setLevel(logging.INFO)
        assert Progress("job", logger=logger, show=False).mode == "off"
        with Progress("short", 3, logger=logger, every_s=10.0) as p:  # over before its first line
            p.update(3)
        assert records == []
        with pytest.raises(ValueError), Progress("job", 3, logger=logger, every_s=0.01):
            time.sleep(0.05)
            raise ValueError("boom")
    finally:
        logger.removeHandler(handler)
    lines = [r.getMessage() for r in records]
    assert lines and not any("done in" in ln for ln in lines)


# ------------------------------------------------------------------ reports from inside tasks
def count_to(n: int) -> int:
    """A task that reports its length, then each unit done."""
    TaskProgress().add_total(n)
    for _ in range(n):
        report_progress("done", 1)
    return n


@pytest.mark.parametrize("backend", ["sequential", "processes"])
def test_tasks_report_progress_to_the_caller(backend):
    seen: list[tuple[int, str, int]] = []
    out = run_tasks(count_to, [2, 3], backend=backend, workers=2, on_progress=lambda i, k, n: seen.append((i, k, n)))
    assert out == [2, 3]
    for i, n in enumerate((2, 3)):
        mine = [(k, m) for j, k, m in seen if j == i]
        assert mine == [("total", n)] + [("done", 1)] * n  # in order, none lost
    with pytest.raises(ValueError, match="expected one of total, done"):
        report_progress("half", 1)
    report_progress("done", 1)  # outside a task: goes nowhere


# --------------------------------------------------------------------------- command line
def _mini_suite(tmp_path: Path) -> Path:
    scenes = "".join(f'[[scene]]\npath = "{(ROOT / "bench" / "scenes" / n).as_posix()}"\nsequence = "{k}"\n'
                     for k, n in (("A", "tiny_A.toml"), ("D", "tiny_D.toml")))
    path = tmp_path / "mini.toml"
    path.write_text('[suite]\nname = "mini"\nseed = 0\nvariants = ["no_optical_map"]\nframes = 6\n'
                    'distance_bins_m = [[0, 30], [30, 60]]\n' + scenes)
    return path


def test_bench_without_a_terminal_logs_frames_across_workers_and_q_v_work(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(progress_mod, "LOG_EVERY_S", 0.2)
    suite = _mini_suite(tmp_path)
    common = ["--suite", str(suite), "--no-report"]

    assert main(["bench", *common, "--workers", "2", "--out", str(tmp_path / "two")]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "bench mini:" in ln]
    assert lines, err
    assert all(re.match(r"\d\d:\d\d:\d\d bench mini: \d+", ln) for ln in lines), lines
    # the workers' frames reach the parent: 2 x 6 frames, not "2 sequences"
    assert "bench mini: 12/12 frames, 2 of 2 sequences (2 workers), done in" in lines[-1], lines

    assert main(["-q", "bench", *common, "--workers", "1", "--out", str(tmp_path / "quiet")]) == 0
    assert "bench mini" not in capsys.readouterr().err
    assert (tmp_path / "quiet" / "results.json").read_bytes() == (tmp_path / "two" / "results.json").read_bytes()

    assert main(["bench", "-v", *common, "--workers", "1", "--out", str(tmp_path / "verbose")]) == 0
    err = capsys.readouterr().err
    assert "DEBUG roadpred.bench.sequence: A: world built, 6 frames" in err, err
    assert "bench mini: 12/12 frames" in err
    assert (tmp_path / "verbose" / "results.json").read_bytes() == (tmp_path / "two" / "results.json").read_bytes()


def test_verbosity_flags_on_every_command_and_exclusive(capsys):
    for command in ("preview", "generate", "train", "evaluate", "bench", "sweep", "gate", "budget", "run",
                    "export-lanes"):
        with pytest.raises(SystemExit) as exc:
            main([command, "--help"])
        assert exc.value.code == 0
        text = capsys.readouterr().out
        assert "-v, --verbose" in text and "-q, --quiet" in text, command
    with pytest.raises(SystemExit) as exc:
        main(["bench", "-v", "-q"])
    assert exc.value.code == 2 and "not allowed with argument" in capsys.readouterr().err


def test_cli_logging_is_restored_and_follows_stderr(capsys):
    logger = logging.getLogger("roadpred")
    before = (logger.level, list(logger.handlers), logger.propagate)
    with cli_logging(logging.DEBUG):
        logging.getLogger("roadpred.some.module").debug("hello %d", 3)
    assert (logger.level, list(logger.handlers), logger.propagate) == before
    assert re.fullmatch(r"\d\d:\d\d:\d\d DEBUG roadpred.some.module: hello 3\n", capsys.readouterr().err)
    with cli_logging(logging.WARNING):
        logging.getLogger("roadpred.x").info("not shown")
        logging.getLogger("roadpred.x").warning("shown")
    err = capsys.readouterr().err
    assert "not shown" not in err and err.endswith(" shown\n")


# ------------------------------------------------------------------- no direct writes in the library
def _direct_writes(path: Path) -> list[str]:
    """``file:line`` of each ``sys.stdout/stderr.write`` or ``print`` call outside a command's ``main``
    (``main``, ``_main_*``) and outside an ``if __name__ == "__main__":`` block."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: list[str] = []

    def visit(node: ast.AST, allowed: bool) -> None:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            allowed = node.name == "main" or node.name.startswith("_main")
        if isinstance(node, ast.If) and "__main__" in ast.unparse(node.test):
            allowed = True
        if isinstance(node, ast.Call) and not allowed:
            text = ast.unparse(node.func)
            if text in ("sys.stdout.write", "sys.stderr.write", "print"):
                where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
                found.append(f"{where}:{node.lineno}: {text}")
        for child in ast.iter_child_nodes(node):
            visit(child, allowed)

    visit(tree, False)
    return found


def test_no_library_module_writes_to_stdout_or_stderr():
    files = [p for p in PACKAGE.rglob("*.py") if "cli" not in p.relative_to(PACKAGE).parts]  # the command line writes
    assert len(files) > 50
    found = [hit for p in files for hit in _direct_writes(p)]
    assert found == [], "log through logging.getLogger(__name__) instead:\n" + "\n".join(found)


def test_the_write_finder_finds_writes(tmp_path):
    """The check above can fail: a write in a helper function is found, one in ``main`` is not."""
    probe = tmp_path / "probe.py"
    probe.write_text("import sys\n\ndef helper():\n    sys.stderr.write('x')\n    print('y')\n\n"
                     "def main():\n    sys.stdout.write('ok')\n")
    assert [h.split(": ")[1] for h in _direct_writes(probe)] == ["sys.stderr.write", "print"]
