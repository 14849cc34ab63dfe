"""The worker pool from every entry point, and its three kinds of failure kept apart."""

import os
import re
import subprocess
import sys

import pytest

import nlpsec
from nlpsec import Scenario, parallel
from nlpsec.parallel import TaskError, run_tasks

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

def _readme_example() -> str:
    """The README's example (its first Python block) as a user saves it, no main guard, up
    to its NLP solve: that solve gets ``starts=2, workers=2`` (an explicit workers >= 2
    always uses the pool), and the last line proves it did."""
    text = open(os.path.join(ROOT, "README.md")).read()
    block = text.split("```python\n", 1)[1].split("```", 1)[0]
    assert "__main__" not in block
    lines = block.splitlines()
    nlp = next(i for i, line in enumerate(lines) if re.search(r'= nlpsec\.solve\(s, backend="nlp", starts=\d+\)', line))
    name = lines[nlp].split("=", 1)[0].strip()
    script = "\n".join(lines[:nlp + 1])
    script = re.sub(r'backend="nlp", starts=\d+\)', 'backend="nlp", starts=2, workers=2)', script)
    return script + f'\nprint("AESR", repr({name}.aesr), {name}.status)\nprint("POOL", len(nlpsec.parallel._POOL.workers))\n'


SCRIPT = _readme_example()


def _env():
    return {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _check(proc, expected):
    assert proc.returncode == 0, proc.stderr
    lines = dict(line.split(" ", 1) for line in proc.stdout.splitlines() if line.startswith(("AESR ", "POOL ")))
    assert lines["AESR"] == f"{expected!r} local_optimum"
    assert int(lines["POOL"]) == 2  # the solve ran on two workers
    assert "Traceback" not in proc.stderr and "Error" not in proc.stderr


@pytest.fixture(scope="module")
def in_process_aesr():
    return nlpsec.solve(Scenario.paper(T=60.0, L=400), backend="nlp", starts=2, workers=1).aesr


def test_script_without_main_guard(tmp_path, in_process_aesr):
    path = tmp_path / "example.py"
    path.write_text(SCRIPT)
    proc = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, env=_env(),
                          cwd=tmp_path, timeout=300)
    _check(proc, in_process_aesr)


def test_script_on_stdin(tmp_path, in_process_aesr):
    proc = subprocess.run([sys.executable, "-"], input=SCRIPT, capture_output=True, text=True,
                          env=_env(), cwd=tmp_path, timeout=300)
    _check(proc, in_process_aesr)


def test_python_c(tmp_path, in_process_aesr):
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          env=_env(), cwd=tmp_path, timeout=300)
    _check(proc, in_process_aesr)


def test_repl(tmp_path):
    # python -i reading stdin is the interactive interpreter: __main__ has no file
    code = ("import nlpsec\n"
            "b = nlpsec.solve(nlpsec.Scenario.paper(T=42.0), starts=2, workers=2, polish=0)\n"
            "print('AESR', repr(b.aesr), b.status); print('POOL', len(nlpsec.parallel._POOL.workers))\n")
    proc = subprocess.run([sys.executable, "-i"], input=code, capture_output=True, text=True, env=_env(),
                          cwd=tmp_path, timeout=300)
    in_process = nlpsec.solve(Scenario.paper(T=42.0), starts=2, workers=1, polish=0).aesr
    assert proc.returncode == 0, proc.stderr
    lines = dict(line.split(" ", 1) for line in proc.stdout.splitlines() if line.startswith(("AESR ", "POOL ")))
    assert lines == {"AESR": f"{in_process!r} local_optimum", "POOL": "2"}
    assert "Traceback" not in proc.stderr


# ---- failures: a task's, a worker's, the pool's ------------------------------------
def _raise(x):
    if x == 2:
        raise ValueError("boom")
    return x * 10


def _die(x):
    if x == 1:
        os._exit(3)
    return x


def test_a_task_exception_is_that_task_result():
    out = run_tasks(_raise, range(5), workers=2)
    assert [r for i, r in enumerate(out) if i != 2] == [0, 10, 30, 40]  # task order kept
    assert isinstance(out[2], TaskError) and out[2].message == "ValueError: boom"


def test_a_dead_worker_fails_its_task_only():
    out = run_tasks(_die, range(4), workers=2)
    assert isinstance(out[1], TaskError) and "died" in out[1].message and "exit code 3" in out[1].message
    assert [out[0], out[2], out[3]] == [0, 2, 3]  # the worker was replaced, the rest ran
    assert run_tasks(_raise, [1, 3], workers=2) == [10, 30]


def test_a_pool_that_cannot_start_warns_and_runs_here(monkeypatch):
    parallel.shutdown()
    monkeypatch.setattr(parallel.sys, "executable", "/bin/false")  # every worker dies at once
    with pytest.warns(RuntimeWarning, match="worker pool failed.*in this process"):
        out = run_tasks(_raise, range(4), workers=2)
    assert out[:2] == [0, 10] and isinstance(out[2], TaskError) and out[3] == 30


def test_pool_failure_is_not_a_solver_status(monkeypatch, paper42):
    parallel.shutdown()
    monkeypatch.setattr(parallel.sys, "executable", "/nonexistent/python")
    with pytest.warns(RuntimeWarning, match="cannot start a worker process"):
        sol = nlpsec.solve(paper42, starts=3, workers=2, polish=0)
    assert sol.status == "local_optimum" and sol.aesr > 0.8


def test_fn_from_main_runs_here_with_a_warning():
    def local(x):
        return x + 1

    local.__module__ = "__main__"
    with pytest.warns(RuntimeWarning, match="defined in __main__"):
        assert run_tasks(local, [1, 2], workers=2) == [2, 3]


def test_small_jobs_need_no_pool():
    assert parallel.auto_workers(8, 60) == 1           # 480 slot-starts
    assert parallel.auto_workers(1, 6000) == 1         # one start
    assert parallel.auto_workers(128, 60) == parallel.default_workers()


def test_bad_workers():
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        run_tasks(_raise, [1, 2], workers=0)


def test_worker_logs_reach_the_parent(caplog):
    import logging

    with caplog.at_level(logging.DEBUG, logger=__name__):
        run_tasks(_log, [1, 2], workers=2)
    assert {r.getMessage() for r in caplog.records if r.name == __name__} >= {"task 1", "task 2"}
    with caplog.at_level(logging.WARNING, logger=__name__):
        caplog.clear()
        run_tasks(_log, [1, 2], workers=2)
    assert not [r for r in caplog.records if r.name == __name__]


def _log(x):
    import logging

    logging.getLogger(__name__).debug("task %d", x)
    return x


def test_library_prints_nothing_by_default():
    code = ("import nlpsec, logging; logging.getLogger('nlpsec.backends.nlp').warning('x'); "
            "s = nlpsec.Scenario.paper(T=42.0); nlpsec.solve(s, starts=2, workers=2, polish=0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=300)
    assert proc.returncode == 0 and proc.stdout == "" and proc.stderr == "", proc.stderr


class _Unpicklable:
    def __reduce__(self):
        raise TypeError("no pickling")


def _bad_result(x):
    return _Unpicklable() if x == 1 else x


def test_an_unpicklable_result_is_that_task_error():
    out = run_tasks(_bad_result, range(3), workers=2)
    assert out[0] == 0 and out[2] == 2
    assert isinstance(out[1], TaskError) and "cannot send the result" in out[1].message


def test_a_worker_that_died_while_idle_is_replaced_not_blamed():
    import signal

    assert run_tasks(_raise, [1, 3], workers=2) == [10, 30]
    for w in parallel._POOL.workers:
        w.proc.send_signal(signal.SIGKILL)
        w.proc.wait()
    assert run_tasks(_raise, [1, 3], workers=2) == [10, 30]
