"""Run independent tasks on local worker processes; a failing task never kills the batch.

Design
------
The workers are plain child processes started with ``subprocess``; each runs
:func:`_worker_main` of this module (``python -c "... from nlpsec.parallel import
_worker_main ..."``) and talks to the parent over two pipes (length-prefixed pickles).
``multiprocessing``'s start methods are not used: ``spawn`` and ``forkserver`` re-run
the user's ``__main__`` in every worker (a script without an ``if __name__ ==
"__main__":`` guard then re-enters the solve and dies bootstrapping; ``python - <
script.py`` fails on ``<stdin>``), and ``fork`` copies the parent's threads and solver
state. Here the worker's ``__main__`` is ours, so every entry point works the same: a
script with or without the guard, stdin, ``python -c``, the REPL, Jupyter. The worker
gets the parent's ``sys.path`` (so test modules and ``compare`` import) but never
imports the user's ``__main__``; ``fn`` must therefore be a module-level function of an
importable module (a function defined in ``__main__`` runs in this process, with a
warning).

Why processes, and why this is safe with the solvers: Ipopt's MUMPS (CasADi) is not
thread-safe, so the work is split across processes, one task at a time per worker; each
worker is single-threaded for the solvers and keeps its own caches (one ``nlpsol`` per problem shape, see
:mod:`nlpsec.backends.nlp`; CVXPY/Clarabel problems are built per task). Nothing is
inherited from the parent but the file descriptors of its pipes: no solver object, no
thread, no lock. The only other thread in a worker is a watchdog that blocks on a
"lifeline" pipe and calls ``os._exit`` when the parent is gone; it never touches a
solver.

Lifetime: the pool is started on first use and kept (workers keep their solver caches,
and start-up, about 1 s to import CasADi, is paid once). A worker exits when its task
pipe closes (at the parent's exit, :func:`shutdown`), when its lifeline closes (the
parent died, even by SIGKILL: the watchdog exits as soon as it holds the interpreter
lock, also while the worker is inside Ipopt), and on SIGTERM. Workers ignore SIGINT: Ctrl-C reaches the parent, whose
``KeyboardInterrupt`` kills the workers (SIGTERM, then SIGKILL after 2 s) before it
propagates, so the next call starts a fresh pool. Any other exception raised in the
parent while it waits (``compare.gap`` turns SIGTERM into one) does the same.

Failures, three kinds, kept apart:

- a task raises: its result is a :class:`TaskError` with the exception's last line
  (a bug or a crash in that one solve; the caller decides what it means);
- a worker dies while running a task (e.g. a segfault in a solver): that task's result
  is a :class:`TaskError` saying so, the worker is replaced, the batch goes on;
- the pool itself fails (a worker cannot be started, or dies before it is ready):
  :class:`PoolError`; :func:`run_tasks` then warns (``RuntimeWarning``) and runs the
  tasks that are left in this process. A pool failure is never turned into a task
  result, so it never becomes a solver status.

When the pool is used: ``workers=1``, a single task, or a call from inside a worker run
in this process; otherwise ``workers`` processes (default :func:`default_workers`).
Whether a *solve* is big enough to be worth a pool is decided by :func:`auto_workers`
(used by :func:`nlpsec.solve` when ``workers`` is None): below
:data:`IN_PROCESS_BELOW` starts x slots (or :data:`IN_PROCESS_BELOW_STARTED` once the
pool runs) the start-up or the traffic would cost more than the second core saves.
"""

from __future__ import annotations

import atexit
import collections
import json
import logging
import os
import pickle
import selectors
import signal
import struct
import subprocess
import sys
import threading
import traceback
import warnings
from typing import Any, Callable, Iterable, Iterator

__all__ = ["TaskError", "PoolError", "default_workers", "auto_workers", "pool_running", "run_tasks",
           "iter_tasks", "shutdown", "IN_PROCESS_BELOW", "IN_PROCESS_BELOW_STARTED"]

log = logging.getLogger(__name__)

#: :func:`auto_workers` runs a job in this process when starts x slots is below this and
#: no pool is running yet. A start costs roughly a fixed time per slot, and a new pool
#: costs a start-up of its own (each worker imports nlpsec and CasADi and builds its
#: solvers); on 2 workers a job of W seconds then takes about start-up + W / 2, which
#: beats W only when W exceeds twice the start-up. 4096 slot-starts (up to 68 starts at
#: N = 60, 6 at N = 600) is that break-even on a 2-core machine with some margin for
#: shared cores; ``python benchmarks/bench_nlp.py --pool`` measures the per-slot cost and
#: the start-up on yours.
IN_PROCESS_BELOW = 4096

#: The same threshold when this process's pool is already running: no start-up to pay,
#: only the traffic of sending tasks and results, so smaller jobs pay (8 starts at N = 60
#: still run here).
IN_PROCESS_BELOW_STARTED = 512

# a worker that does not report ready in this time counts as a pool failure [s]
_STARTUP_TIMEOUT = 120.0
# after SIGTERM, how long a worker gets before SIGKILL [s]
_KILL_GRACE = 2.0
# start-up failures tolerated in one call before it is a pool failure
_MAX_STARTUP_FAILURES = 2

_IN_WORKER = False


class TaskError:
    """Stands in for the result of a task that raised, or whose worker died running it."""

    def __init__(self, message: str) -> None:
        self.message = message

    def __repr__(self) -> str:
        return f"TaskError({self.message!r})"


class PoolError(RuntimeError):
    """The worker pool itself failed (not a task): workers could not start or run."""


def default_workers() -> int:
    """Worker processes to use by default: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def auto_workers(starts: int, slots: int) -> int:
    """Workers for a job of ``starts`` independent solves of ``slots`` slots each.

    1 (this process, no pool) when there is one start, or when ``starts * slots`` is
    below :data:`IN_PROCESS_BELOW` (no pool running yet: the job would not pay for its
    start-up) or :data:`IN_PROCESS_BELOW_STARTED` (this process's pool is running, from
    an earlier call: it is reused); otherwise :func:`default_workers`.
    """
    below = IN_PROCESS_BELOW_STARTED if pool_running() else IN_PROCESS_BELOW
    if starts <= 1 or starts * slots < below:
        return 1
    return default_workers()


def pool_running() -> bool:
    """Whether this process's shared pool has at least two live workers (started by an
    earlier call and kept: a job sent to it pays no start-up)."""
    pool = _POOL
    if pool is None or pool.pid != os.getpid():
        return False
    return sum(w.proc.poll() is None for w in list(pool.workers)) >= 2


def _guarded(fn: Callable, arg: Any) -> Any:
    try:
        return fn(arg)
    except Exception as exc:  # a task's failure becomes its result, not the batch's
        return TaskError(_last_line(exc))


def _last_line(exc: BaseException) -> str:
    return traceback.format_exception_only(type(exc), exc)[-1].strip()


# ----------------------------------------------------------------------------------
# framing: 8-byte length, then a pickle
# ----------------------------------------------------------------------------------
_HEADER = struct.Struct("!Q")


def _send(fd: int, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    _send_bytes(fd, data)


def _send_bytes(fd: int, data: bytes) -> None:
    view = memoryview(_HEADER.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view):]


def _read_exact(fd: int, n: int) -> bytes | None:
    chunks, left = [], n
    while left:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _recv(fd: int) -> Any:
    """The next message on ``fd``; None at end of file (the other side is gone)."""
    head = _read_exact(fd, _HEADER.size)
    if head is None:
        return None
    data = _read_exact(fd, _HEADER.unpack(head)[0])
    return None if data is None else pickle.loads(data)


# ----------------------------------------------------------------------------------
# the worker side
# ----------------------------------------------------------------------------------
class _ForwardHandler(logging.Handler):
    """Sends a worker's log records to the parent, which re-emits them."""

    def __init__(self, fd: int) -> None:
        super().__init__()
        self.fd = fd

    def emit(self, record: logging.LogRecord) -> None:
        try:
            d = dict(record.__dict__)
            d["msg"] = record.getMessage()
            d["args"] = None
            if record.exc_info:
                d["exc_text"] = logging.Formatter().formatException(record.exc_info)
            d["exc_info"] = None
            _send(self.fd, ("log", d))
        except Exception:  # pragma: no cover - logging must never break a task
            self.handleError(record)


def _watch_parent(fd: int) -> None:
    try:
        while os.read(fd, 1):
            pass
    finally:
        os._exit(1)  # the parent is gone: stop now, even in the middle of a task


def _worker_main(task_fd: int, result_fd: int, lifeline_fd: int) -> None:
    """A worker's loop: read a task, run it, send the result; exit at end of file."""
    global _IN_WORKER
    _IN_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for the parent to handle
    threading.Thread(target=_watch_parent, args=(lifeline_fd,), daemon=True).start()
    logging.getLogger().addHandler(_ForwardHandler(result_fd))
    _send(result_fd, ("ready", os.getpid()))
    while True:
        msg = _recv(task_fd)
        if msg is None:
            return
        task_id, payload, levels = msg
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)
        try:
            fn, arg = pickle.loads(payload)
        except Exception as exc:
            reply = (task_id, False, f"cannot load the task in the worker: {_last_line(exc)}")
        else:
            try:
                reply = (task_id, True, fn(arg))
            except Exception as exc:
                reply = (task_id, False, _last_line(exc))
        try:  # the value is pickled on its own, so that the parent can fail on it alone
            data = pickle.dumps(reply[2], protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # e.g. an unpicklable result
            reply, data = (task_id, False), pickle.dumps(f"cannot send the result: {_last_line(exc)}")
        _send(result_fd, ("done", reply[0], reply[1], data))


_BOOT = ("import json, sys; sys.path[:] = json.loads(sys.argv[1]); "
         "from nlpsec.parallel import _worker_main; "
         "_worker_main(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))")


# ----------------------------------------------------------------------------------
# the parent side
# ----------------------------------------------------------------------------------
class _Worker:
    def __init__(self) -> None:
        task_r, self.task_w = os.pipe()
        self.result_r, result_w = os.pipe()
        life_r, self.life_w = os.pipe()
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", _BOOT, json.dumps(sys.path), str(task_r), str(result_w), str(life_r)],
                stdin=subprocess.DEVNULL, pass_fds=(task_r, result_w, life_r), close_fds=True)
        except BaseException:
            for fd in (self.task_w, self.result_r, self.life_w):
                os.close(fd)
            raise
        finally:
            for fd in (task_r, result_w, life_r):
                os.close(fd)
        self.ready = False
        self.task: int | None = None

    def describe_exit(self) -> str:
        try:
            code = self.proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            return "pipe closed"
        if code < 0:
            try:
                return f"killed by {signal.Signals(-code).name}"
            except ValueError:
                return f"killed by signal {-code}"
        return f"exit code {code}"

    def close_pipes(self) -> None:
        for name in ("task_w", "result_r", "life_w"):
            fd = getattr(self, name)
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, None)


class _Pool:
    """Worker processes, started as calls need them; one task in flight per worker."""

    def __init__(self) -> None:
        self.pid = os.getpid()
        self.workers: list[_Worker] = []
        self.lock = threading.Lock()

    def _start(self) -> _Worker:
        try:
            w = _Worker()
        except (OSError, ValueError) as exc:  # ValueError: no pass_fds (not POSIX)
            raise PoolError(f"cannot start a worker process: {exc}") from exc
        self.workers.append(w)
        log.debug("worker %d started", w.proc.pid)
        return w

    def imap(self, fn: Callable, tasks: list, n: int) -> Iterator[tuple[int, Any]]:
        """(index, result) for every task, as they finish, on ``n`` workers."""
        levels = _log_levels(fn)
        pending = collections.deque(range(len(tasks)))
        sel = selectors.DefaultSelector()
        startup_failures = 0
        finished = 0
        try:
            for w in [w for w in self.workers if w.proc.poll() is not None]:  # died while idle
                log.debug("worker %d had exited (%s)", w.proc.pid, w.describe_exit())
                w.close_pipes()
                self.workers.remove(w)
            while len(self.workers) < n:
                self._start()
            workers = self.workers[:n]
            for w in workers:
                sel.register(w.result_r, selectors.EVENT_READ, w)
            while finished < len(tasks):
                for w in workers:
                    if w.task is None and pending:
                        i = pending.popleft()
                        try:
                            payload = pickle.dumps((fn, tasks[i]), protocol=pickle.HIGHEST_PROTOCOL)
                        except Exception as exc:
                            finished += 1
                            yield i, TaskError(f"cannot send the task to a worker: {_last_line(exc)}")
                            continue
                        w.task = i
                        try:
                            _send(w.task_w, (i, payload, levels))
                        except OSError:
                            pass  # it died; its pipe's end of file says so below
                events = sel.select(timeout=None if all(w.ready for w in workers) else _STARTUP_TIMEOUT)
                if not events:
                    raise PoolError(f"no worker process became ready within {_STARTUP_TIMEOUT:g} s")
                for key, _ in events:
                    w = key.data
                    msg = _recv(w.result_r)
                    if msg is None:  # the worker is gone
                        why = w.describe_exit()
                        sel.unregister(w.result_r)
                        w.close_pipes()
                        self.workers.remove(w)
                        if not w.ready:
                            startup_failures += 1
                            if w.task is not None:
                                pending.appendleft(w.task)  # not the task's fault
                            if startup_failures > _MAX_STARTUP_FAILURES:
                                raise PoolError(f"worker processes die while starting ({why}); "
                                                f"run one by hand: {sys.executable} -c 'import nlpsec.parallel'")
                        elif w.task is not None:
                            finished += 1
                            log.warning("worker %d died running task %d (%s)", w.proc.pid, w.task, why)
                            yield w.task, TaskError(f"worker process died while running this task ({why})")
                        new = self._start()
                        workers[workers.index(w)] = new
                        sel.register(new.result_r, selectors.EVENT_READ, new)
                        continue
                    kind = msg[0]
                    if kind == "ready":
                        w.ready = True
                    elif kind == "log":
                        _emit(msg[1])
                    elif kind == "done":
                        _, i, ok, data = msg
                        w.task = None
                        finished += 1
                        try:
                            value = pickle.loads(data)
                        except Exception as exc:
                            ok, value = False, f"cannot load the result in the parent: {_last_line(exc)}"
                        yield i, (value if ok else TaskError(value))
        except BaseException:
            # interrupted (Ctrl-C, SIGTERM turned into an exception, the caller stopped
            # iterating) or the pool failed: tasks may be in flight, so end the workers
            sel.close()
            self.close(kill=True)
            raise
        sel.close()

    def close(self, kill: bool = False) -> None:
        workers, self.workers = self.workers, []
        if os.getpid() != self.pid:  # a forked copy: the workers are the parent's
            return
        for w in workers:
            w.close_pipes()  # an idle worker exits at end of file
            if kill and w.proc.poll() is None:
                try:
                    w.proc.send_signal(signal.SIGTERM)
                except OSError:
                    pass
        for w in workers:
            try:
                w.proc.wait(timeout=_KILL_GRACE)
            except subprocess.TimeoutExpired:
                w.proc.kill()
                w.proc.wait()


def _log_levels(fn: Callable) -> dict:
    """The parent's effective levels, for the worker to log what the parent would show."""
    names = {"nlpsec", (getattr(fn, "__module__", None) or "nlpsec").split(".")[0]}
    return {name: logging.getLogger(name).getEffectiveLevel() for name in names}


def _emit(d: dict) -> None:
    record = logging.makeLogRecord(d)
    logger = logging.getLogger(record.name)
    if logger.isEnabledFor(record.levelno):
        logger.handle(record)


_POOL: _Pool | None = None
_POOL_GUARD = threading.Lock()


def _shared_pool() -> _Pool:
    global _POOL
    with _POOL_GUARD:
        if _POOL is None or _POOL.pid != os.getpid():
            _POOL = _Pool()
        return _POOL


def shutdown(kill: bool = False) -> None:
    """Stop the shared pool's workers (``kill``: SIGTERM, then SIGKILL after 2 s)."""
    global _POOL
    with _POOL_GUARD:
        pool, _POOL = _POOL, None
    if pool is not None:
        pool.close(kill=kill)


atexit.register(shutdown)


def _resolve_workers(fn: Callable, workers, n_tasks: int) -> int:
    workers = default_workers() if workers is None else workers
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    workers = min(int(workers), n_tasks)
    if workers <= 1 or _IN_WORKER:
        return 1
    if getattr(fn, "__module__", None) == "__main__":
        warnings.warn(f"{getattr(fn, '__qualname__', fn)!r} is defined in __main__, which worker "
                      "processes do not import; running its tasks in this process (define it in a "
                      "module to use workers)", RuntimeWarning, stacklevel=3)
        return 1
    try:
        pickle.dumps(fn)
    except Exception as exc:
        raise TypeError(f"run_tasks: fn must be a module-level function, got {fn!r} ({_last_line(exc)})") from None
    return workers


def iter_tasks(fn: Callable, tasks: Iterable, workers: int | None = None) -> Iterator[tuple[int, Any]]:
    """``(index, fn(task))`` for every task, in the order they finish.

    Same rules as :func:`run_tasks`. Stopping the iteration early, or an exception in
    the caller while it iterates (e.g. ``KeyboardInterrupt``), kills the workers.
    """
    tasks = list(tasks)
    n = _resolve_workers(fn, workers, len(tasks))
    if n == 1:
        for i, t in enumerate(tasks):
            yield i, _guarded(fn, t)
        return
    pool = _shared_pool()
    private = not pool.lock.acquire(blocking=False)
    if private:  # another thread (or an outer iteration) holds the shared pool
        pool = _Pool()
    done: set[int] = set()
    try:
        for i, res in pool.imap(fn, tasks, n):
            done.add(i)
            yield i, res
    except PoolError as exc:
        warnings.warn(f"nlpsec worker pool failed ({exc}); running the {len(tasks) - len(done)} "
                      "remaining tasks in this process", RuntimeWarning, stacklevel=2)
        for i, t in enumerate(tasks):
            if i not in done:
                yield i, _guarded(fn, t)
    finally:
        if private:
            pool.close()
        else:
            pool.lock.release()


def run_tasks(fn: Callable, tasks: Iterable, workers: int | None = None) -> list:
    """``[fn(t) for t in tasks]`` over ``workers`` processes, results in task order.

    ``fn`` must be a module-level function of an importable module (see the module
    docstring). A task that raises gives a :class:`TaskError` in its place; so does a
    task whose worker died running it. ``workers=1`` (or a single task) runs in this
    process; ``workers=None`` means :func:`default_workers`. If the pool itself fails,
    a ``RuntimeWarning`` says so and the remaining tasks run in this process.
    """
    tasks = list(tasks)
    results: list = [None] * len(tasks)
    for i, res in iter_tasks(fn, tasks, workers):
        results[i] = res
    return results
