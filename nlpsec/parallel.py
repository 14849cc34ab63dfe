"""Run independent tasks on local worker processes; a failing task never kills the batch.

Processes, not threads: Ipopt's MUMPS is not thread-safe. Each worker keeps its own
solver cache (see :mod:`nlpsec.backends.nlp`), so a solver is built once per worker
and problem shape.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import traceback
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Iterable

__all__ = ["TaskError", "default_workers", "run_tasks"]


class TaskError:
    """Stands in for the result of a task that raised (or whose worker died)."""

    def __init__(self, message: str) -> None:
        self.message = message

    def __repr__(self) -> str:
        return f"TaskError({self.message!r})"


def default_workers() -> int:
    """Worker processes to use by default: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _guarded(fn: Callable, arg: Any) -> Any:
    try:
        return fn(arg)
    except Exception as exc:  # a task's failure becomes its result, not the batch's
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return TaskError(last)


def _context():
    # forkserver: workers start from a clean process (no inherited solver state or
    # threads), and a crash in one cannot corrupt the parent.
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


_POOL: dict = {}


def _pool(workers: int) -> ProcessPoolExecutor:
    """A process pool of ``workers`` kept for reuse: its workers keep their solver
    caches between calls, and start-up (importing CasADi) is paid once."""
    pool = _POOL.get(workers)
    if pool is None:
        _shutdown()
        pool = _POOL[workers] = ProcessPoolExecutor(max_workers=workers, mp_context=_context())
    return pool


def _shutdown() -> None:
    for pool in _POOL.values():
        pool.shutdown(wait=False, cancel_futures=True)
    _POOL.clear()


atexit.register(_shutdown)


def run_tasks(fn: Callable, tasks: Iterable, workers: int | None = None) -> list:
    """``[fn(t) for t in tasks]`` over ``workers`` processes, results in task order.

    ``fn`` must be a module-level function. A task that raises gives a
    :class:`TaskError` in its place; if a worker process dies, the tasks it left
    unfinished become :class:`TaskError` too. ``workers=1`` runs in this process.
    """
    tasks = list(tasks)
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers == 1 or len(tasks) <= 1:
        return [_guarded(fn, t) for t in tasks]
    results: list = [None] * len(tasks)
    pool = _pool(workers)
    try:
        futures = [pool.submit(_guarded, fn, t) for t in tasks]
    except BrokenProcessPool:
        _shutdown()
        pool = _pool(workers)
        futures = [pool.submit(_guarded, fn, t) for t in tasks]
    broken = False
    for i, fut in enumerate(futures):
        try:
            results[i] = fut.result()
        except BrokenProcessPool as exc:
            broken = True
            results[i] = TaskError(f"worker process died: {exc or 'BrokenProcessPool'}")
        except Exception as exc:  # e.g. an unpicklable result
            results[i] = TaskError(f"{type(exc).__name__}: {exc}")
    if broken:
        _shutdown()
    return results
