"""Running a study's cases: one case is every (scheme, backend) solve of one scenario,
run in a worker (local processes of :mod:`nlpsec.parallel`, or a Dask cluster).

A solver failure is that row's status (``solver_error`` for a crash); a failure of the
machinery (a worker that dies, a lost scheduler) is never a solver status: the case is
reported as failed and the others go on.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import sys
import time

import nlpsec
from nlpsec import SCHEMES, Scenario, solve
from nlpsec.backends.globalopt import BOUND_SHARE, WORK_LIMIT
from nlpsec.parallel import TaskError, iter_tasks

from .records import BoundRecord, Row, case_bound, case_record, fmt_L
from .sampler import random_geometries

log = logging.getLogger("compare.gap")

#: [s] the time cap per case of the certified bound and of the global backend: none by
#: default, so that two runs of a study give the same numbers (a cap is for the user who
#: must bound the wall time, and makes the results depend on the machine where it binds)
DEFAULT_TIME_LIMIT = None
#: Work units per case of the global backend (its default; the first bound gets half)
DEFAULT_WORK_LIMIT = WORK_LIMIT
DEFAULT_T = (40.0, 42.0, 45.0, 50.0, 55.0, 60.0, 65.0, 70.0, 75.0, 80.0)
DEFAULT_L = (100.0, 400.0, 1000.0)
DEFAULT_STARTS = 32
DEFAULT_BACKENDS = ("nlp", "sca", "global")


@dataclasses.dataclass(frozen=True)
class Task:
    """One case to run in a worker: every (scheme, backend) solve of one scenario.

    ``key`` is ``("case", i)`` (the i-th (T, L) of the study) or ``("geometry", j)`` (the
    j-th random scenario); ``scenario`` is ``Scenario.to_dict``; ``bound``: compute
    :func:`nlpsec.upper_bound` first; ``work_limit`` (work units) and ``time_limit`` [s]
    (a cap, or None) of the bound and of the global backend's run.
    """

    key: tuple
    scenario: dict
    schemes: tuple
    backends: tuple
    starts: int
    seed: int
    bound: bool = True
    time_limit: float | None = DEFAULT_TIME_LIMIT
    work_limit: int = DEFAULT_WORK_LIMIT


@dataclasses.dataclass(frozen=True)
class Study:
    """What a study is: every (T, L) of ``T`` x ``L`` on the ``base`` scenario (a
    ``Scenario.to_dict``; T [s], L [channel uses], ``inf`` allowed), solved with every
    scheme and backend, plus ``geometries`` random whole scenarios of
    :func:`compare.sampler.random_geometries` (jtpo only) drawn with ``seed``.

    Two runs of equal studies compute the same numbers (timings aside). ``scenario_file``
    names the file the base came from, for the command line only.
    """

    base: dict
    T: tuple
    L: tuple
    schemes: tuple = SCHEMES
    backends: tuple = DEFAULT_BACKENDS
    starts: int = DEFAULT_STARTS
    seed: int = 0
    bound: bool = True
    time_limit: float | None = DEFAULT_TIME_LIMIT
    work_limit: int = DEFAULT_WORK_LIMIT
    geometries: int = 0
    scenario_file: str | None = dataclasses.field(default=None, compare=False)

    def __post_init__(self):
        # one study, one form: T and L sorted, without repeats
        object.__setattr__(self, "T", tuple(sorted({float(t) for t in self.T})))
        object.__setattr__(self, "L", tuple(sorted({float(v) for v in self.L})))
        object.__setattr__(self, "schemes", tuple(s for s in SCHEMES if s in self.schemes))
        rank = {b: i for i, b in enumerate(DEFAULT_BACKENDS)}
        object.__setattr__(self, "backends", tuple(sorted(set(self.backends), key=lambda b: (rank.get(b, 99), b))))

    def scenarios(self) -> list[Scenario]:
        """The study's (T, L) scenarios, T outer; ValueError (naming T or L) for a bad one."""
        base = Scenario.from_dict(self.base)
        return [base.replace(T=T, L=L) for T in self.T for L in self.L]

    def tasks(self) -> list[Task]:
        """Every case of the study, in study order: the (T, L) cases, then the geometries."""
        common = dict(starts=self.starts, seed=self.seed, bound=self.bound, time_limit=self.time_limit,
                      work_limit=self.work_limit)
        tasks = [Task(("case", i), s.to_dict(), self.schemes, self.backends, **common)
                 for i, s in enumerate(self.scenarios())]
        tasks += [Task(("geometry", j), g.to_dict(), ("jtpo",), self.backends, **common)
                  for j, g in enumerate(random_geometries(self.geometries, self.seed))]
        return tasks

    def to_dict(self) -> dict:
        """The study as JSON-ready data (L = inf as "inf"), with its :meth:`command`."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.compare}
        d["T"], d["L"] = list(self.T), [fmt_L(v) if math.isinf(v) else v for v in self.L]
        d["schemes"], d["backends"] = list(self.schemes), list(self.backends)
        return {**d, "command": self.command()}

    def command(self) -> str:
        """The shortest ``python -m compare.gap`` command line that runs this study."""
        paper = Scenario.paper().to_dict()
        words = ["python -m compare.gap"]
        if self.scenario_file is not None or self.base != paper:
            words.append(f"--scenario {self.scenario_file or 'FILE.json'}")
        base_T, base_L = float(self.base["T"]), Scenario.from_dict(self.base).L
        default_T = DEFAULT_T if self.base == paper else (base_T,)
        default_L = DEFAULT_L if self.base == paper else (base_L,)
        if self.T != tuple(default_T):
            words.append("--T " + " ".join(f"{t:g}" for t in self.T))
        if self.L != tuple(default_L):
            words.append("--L " + " ".join(fmt_L(v) for v in self.L))
        for flag, value, default in (("--schemes", self.schemes, SCHEMES), ("--backends", self.backends,
                                                                            DEFAULT_BACKENDS)):
            if tuple(value) != tuple(default):
                words.append(f"{flag} {' '.join(value)}")
        for flag, value, default in (("--starts", self.starts, DEFAULT_STARTS), ("--seed", self.seed, 0),
                                     ("--time-limit", self.time_limit, DEFAULT_TIME_LIMIT),
                                     ("--work-limit", self.work_limit, DEFAULT_WORK_LIMIT),
                                     ("--geometries", self.geometries, 0)):
            if value != default:
                words.append(f"{flag} {value}" if isinstance(value, int) else f"{flag} {value:g}")
        if not self.bound:
            words.append("--no-bound")
        return " ".join(words)


def compute_bound(scenario: Scenario, time_limit: float | None = None, work_limit: int | None = None):
    """nlpsec.upper_bound(scenario) within ``work_limit`` boxes and the cap ``time_limit``
    [s] (a cut bound is valid and looser, status max_iter or time_limit), or the
    :class:`BoundRecord` of its crash; never raises."""
    t0 = time.perf_counter()
    try:
        return nlpsec.upper_bound(scenario, time_limit=time_limit, work_limit=work_limit)
    except Exception as exc:  # a crash is that case's bound status, the solves stand
        return BoundRecord.crashed(exc, time.perf_counter() - t0)


def bound_record(b) -> BoundRecord:
    """The record of a Bound, or ``b`` itself when it is already a record (a crash)."""
    return b if isinstance(b, BoundRecord) else BoundRecord.from_bound(b)


def run_case(task: Task) -> dict:
    """Solve every (scheme, backend) of one scenario; never raises for a solver failure."""
    scenario = Scenario.from_dict(task.scenario)
    rows = []
    # the bound first: the global backend starts from it instead of computing it again,
    # and from the NLP's multi-start of the same starts and seed
    limit = task.time_limit
    bound = compute_bound(scenario, limit, int(BOUND_SHARE * task.work_limit)) if task.bound else None
    nlp_solution = None
    for scheme in task.schemes:
        for backend in task.backends:
            if backend == "global" and scheme != "jtpo":
                continue   # the certificate is for the joint problem (7) only
            t0 = time.perf_counter()
            try:
                kw = {"starts": task.starts, "workers": 1} if backend in ("nlp", "global") else {}
                if backend == "global":
                    kw.update(time_limit=limit, work_limit=task.work_limit)
                    if isinstance(bound, nlpsec.Bound) and math.isfinite(bound.value):
                        kw["bound"] = bound
                    if nlp_solution is not None:
                        kw["nlp"] = nlp_solution
                sol = solve(scenario, backend=backend, scheme=scheme, seed=task.seed, **kw)
                if backend == "nlp" and scheme == "jtpo":
                    nlp_solution = sol
                row = Row.from_solution(sol)
            except Exception as exc:  # a crash in one solve is that row's status
                row = Row.crashed(scheme, backend, exc, time.perf_counter() - t0)
            rows.append(row)
    return case_record(list(task.key), task.scenario, rows, None if bound is None else bound_record(bound))


@dataclasses.dataclass(frozen=True)
class CaseFailure:
    """A case that the machinery lost (its worker died, the task could not run): never a
    solver status. ``key`` as in :class:`Task`; ``reason`` says what happened."""

    key: tuple
    reason: str

    def to_dict(self) -> dict:
        return {"key": list(self.key), "reason": self.reason}


#: How long to wait for a Dask scheduler to answer (``distributed.Client``'s timeout).
CONNECT_TIMEOUT = "10s"


def connect(address: str, timeout: str | None = None):
    """A ``distributed.Client`` of the scheduler at ``address``, waiting ``timeout``
    (default :data:`CONNECT_TIMEOUT`); raises what ``distributed`` raises when it cannot
    connect (OSError, TimeoutError)."""
    from distributed import Client  # an optional dependency: the caller checked that it is installed

    return Client(address, timeout=timeout or CONNECT_TIMEOUT, set_as_default=False)


def local_cases(tasks: list[Task], workers: int | None = None):
    """Each case's record (or :class:`CaseFailure`) as it finishes, on local worker
    processes (:func:`nlpsec.parallel.iter_tasks`, which never re-imports ``__main__``
    and kills its workers when the iteration is interrupted)."""
    for i, res in iter_tasks(run_case, tasks, workers):
        if isinstance(res, TaskError):
            log.warning("case %s failed: %s", tasks[i].key, res.message)
            yield CaseFailure(tasks[i].key, res.message)
        else:
            yield res


#: [s] how long a study waits with no Dask worker connected before it records the cases
#: left as failed: a cluster that lost every worker would otherwise wait forever.
NO_WORKER_GRACE_S = 120.0
#: [s] how often the Dask loop looks for finished cases and connected workers
POLL_S = 0.2


class SchedulerLost(RuntimeError):
    """The Dask scheduler stopped answering: a failure of the machinery, not of a case."""


def _workers(client) -> int:
    try:
        return len(client.nthreads())
    except Exception as exc:   # distributed raises OSError, CommClosedError, TimeoutError
        raise SchedulerLost(f"lost the Dask scheduler at {client.scheduler.address} "
                            f"({type(exc).__name__}: {exc})") from exc


def _dask_result(fut, task: Task):
    """The case record of a finished future, or a :class:`CaseFailure` with the reason:
    ``KilledWorker`` when the workers running it died more often than the scheduler's
    ``distributed.scheduler.allowed-failures`` (3 by default: a task whose worker dies is
    rescheduled on another worker until then), or the exception a worker raised."""
    try:
        return fut.result()
    except Exception as exc:
        log.warning("case %s failed: %s: %s", task.key, type(exc).__name__, exc)
        return CaseFailure(task.key, f"{type(exc).__name__}: {exc}")


def dask_cases(client, tasks: list[Task], no_worker_grace: float | None = None):
    """Each case's record (or :class:`CaseFailure`) as it finishes, on the Dask cluster
    of ``client``. A case whose worker dies is run again on another worker by the
    scheduler (up to its ``allowed-failures``), else it is a failure with the reason; when
    no worker is connected for ``no_worker_grace`` [s] (default
    :data:`NO_WORKER_GRACE_S`), every case left is a failure, so the study never hangs.
    A scheduler that stops answering raises :class:`SchedulerLost`. The futures left are
    cancelled when the iteration stops."""
    from distributed import as_completed

    grace = NO_WORKER_GRACE_S if no_worker_grace is None else no_worker_grace
    # only the futures not yet collected are referenced: a collected result is released on
    # the cluster, so a worker that dies later holds nothing the scheduler must recompute
    pending = {client.submit(run_case, t, pure=False): t for t in tasks}
    try:
        done = as_completed(list(pending), loop=client.loop)
        alone_since = None
        while pending:
            batch = done.next_batch(block=False)
            for fut in batch:
                yield _dask_result(fut, pending.pop(fut))
            if batch:
                del batch, fut   # no reference left to a collected future
                continue
            if _workers(client):
                alone_since = None
            elif alone_since is None:
                alone_since = time.monotonic()
            elif time.monotonic() - alone_since > grace:
                for fut, task in list(pending.items()):
                    yield CaseFailure(task.key, f"no Dask worker connected to the scheduler for {grace:g} s")
                    del pending[fut]
                return
            time.sleep(POLL_S)
    finally:
        if pending:
            try:
                client.cancel(list(pending))
            except Exception:   # the scheduler is gone: nothing left to cancel
                pass


def case_line(case: dict) -> str:
    """One line for a finished case: its scenario, each row's AESR, and the bound of the
    tables (``gap.md``): the smaller of nlpsec.upper_bound's and the global backend's."""
    s = case["scenario"]
    where = f"T = {s['T']:g} s, L = {fmt_L(float(s['L']))}"
    if case["key"][0] == "geometry":
        where = f"geometry {case['key'][1]}: bob ({s['bob'][0]:.1f}, {s['bob'][1]:.1f}), " + where
    rows = ", ".join(f"{r['scheme']} {r['backend']} " + ("-" if r["aesr"] is None else f"{r['aesr']:.5f}")
                     for r in case["rows"])
    bound = case_bound(case)
    return f"{where}: {rows}" + ("" if bound is None else f"; bound {bound:.5f}")


class Terminated(BaseException):
    """SIGTERM, raised in the main thread like ``KeyboardInterrupt`` for SIGINT."""


def raise_terminated(signum, frame):
    """A SIGTERM handler: raise :class:`Terminated`."""
    raise Terminated()


class _NoBar:
    shown = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, n):
        pass


class _Bar:
    """tqdm on stderr, with log records written above it instead of through it."""

    shown = True

    def __init__(self, total: int) -> None:
        self.total = total

    def __enter__(self):
        from tqdm import tqdm
        from tqdm.contrib.logging import logging_redirect_tqdm

        self._redirect = logging_redirect_tqdm()
        self._redirect.__enter__()
        self._bar = tqdm(total=self.total, unit="case", desc="cases", file=sys.stderr)
        return self

    def __exit__(self, *exc):
        self._bar.close()
        self._redirect.__exit__(*exc)
        return False

    def update(self, n):
        self._bar.update(n)


def progress(total: int):
    """A progress bar on stderr when it is a terminal, else a stand-in that shows nothing
    (``shown`` False: the caller logs one line per case instead)."""
    return _Bar(total) if sys.stderr.isatty() else _NoBar()
