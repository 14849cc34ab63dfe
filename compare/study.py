"""Running a study's cases: one case is every (scheme, backend) solve of one scenario,
run in a worker (local processes of :mod:`nlpsec.parallel`, or a Dask cluster).

A solver failure is that row's status (``solver_error`` for a crash); a failure of the
machinery (a worker that dies, a lost scheduler) is never a solver status: the case is
reported as failed and the others go on.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import math
import sys
import time

import nlpsec
from nlpsec import Scenario, solve
from nlpsec.parallel import TaskError, iter_tasks

from .records import BoundRecord, Row, case_record, fmt_L

log = logging.getLogger("compare.gap")

#: [s] the global backend's time limit per case (its default)
DEFAULT_TIME_LIMIT = 60.0


def compute_bound(scenario: Scenario, time_limit: float | None = None):
    """nlpsec.upper_bound(scenario) within ``time_limit`` [s] (a cut bound is valid and
    looser, status max_iter), or the :class:`BoundRecord` of its crash; never raises."""
    t0 = time.perf_counter()
    try:
        return nlpsec.upper_bound(scenario, time_limit=time_limit)
    except Exception as exc:  # a crash is that case's bound status, the solves stand
        return BoundRecord.crashed(exc, time.perf_counter() - t0)


def bound_record(b) -> BoundRecord:
    """The record of a Bound, or ``b`` itself when it is already a record (a crash)."""
    return b if isinstance(b, BoundRecord) else BoundRecord.from_bound(b)


def run_case(task: dict) -> dict:
    """Solve every (scheme, backend) of one scenario; never raises for a solver failure."""
    scenario = Scenario.from_dict(task["scenario"])
    rows = []
    # the bound first: the global backend starts from it instead of computing it again
    limit = task.get("time_limit", DEFAULT_TIME_LIMIT)
    bound = compute_bound(scenario, limit) if task.get("bound", True) else None
    for scheme in task["schemes"]:
        for backend in task["backends"]:
            if backend == "global" and scheme != "jtpo":
                continue   # the certificate is for the joint problem (7) only
            t0 = time.perf_counter()
            try:
                kw = {"starts": task["starts"], "workers": 1} if backend in ("nlp", "global") else {}
                if backend == "global":
                    kw["time_limit"] = limit
                    if isinstance(bound, nlpsec.Bound) and math.isfinite(bound.value):
                        kw["bound"] = bound
                sol = solve(scenario, backend=backend, scheme=scheme, seed=task["seed"], **kw)
                row = Row.from_solution(sol)
            except Exception as exc:  # a crash in one solve is that row's status
                row = Row.crashed(scheme, backend, exc, time.perf_counter() - t0)
            rows.append(row)
    return case_record(task["key"], task["scenario"], rows, None if bound is None else bound_record(bound),
                       task.get("extra"))


def completed_cases(tasks: list[dict], workers: int | None = None, scheduler: str | None = None):
    """Each case's record as it finishes: on local worker processes
    (:func:`nlpsec.parallel.iter_tasks`, which never re-imports ``__main__`` and kills its
    workers when the iteration is interrupted), or on the Dask cluster at ``scheduler``.
    A case whose worker failed is logged and skipped; the others go on."""
    if not scheduler:
        for i, res in iter_tasks(run_case, tasks, workers):
            if isinstance(res, TaskError):
                log.warning("case %s failed: %s", tasks[i]["key"], res.message)
            else:
                yield res
        return
    from distributed import Client  # an optional dependency: the caller checked that it is installed

    client = Client(scheduler, timeout="10s")
    executor = client.get_executor()
    futures = []
    try:
        futures = [executor.submit(run_case, t) for t in tasks]
        for fut in cf.as_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:  # a worker died: its case is lost, the rest go on
                log.warning("a case failed: %s", exc)
    finally:
        for f in futures:
            f.cancel()
        executor.shutdown(wait=False)  # Dask's executor has no cancel_futures
        client.close()


def case_line(case: dict) -> str:
    """One line for a finished case: its scenario, each row's AESR, the bound."""
    s = case["scenario"]
    where = f"T = {s['T']:g} s, L = {fmt_L(float(s['L']))}"
    if case["key"][0] == "geometry":
        where = f"geometry {case['key'][1]}: bob ({s['bob'][0]:.1f}, {s['bob'][1]:.1f}), " + where
    rows = ", ".join(f"{r['scheme']} {r['backend']} " + ("-" if r["aesr"] is None else f"{r['aesr']:.5f}")
                     for r in case["rows"])
    bound = (case.get("bound") or {}).get("value")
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
