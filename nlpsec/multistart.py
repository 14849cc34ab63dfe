"""The one multi-start driver of every backend: build the starts, run them, keep the best.

A backend provides

- ``run_start(scenario, task, fixed, options) -> StartResult``: solve from one start
  (a :class:`StartTask`; ``fixed``: the trajectory is held at the task's, the POFT
  scheme), building its solver once per process and problem shape;
- optionally ``refine(scenario, results, fixed, options, workers) -> (results, info)``:
  more candidates from the starts' results (the NLP's active-set local search) and a
  dict of diagnostics for ``Solution.info``.

The driver (:func:`solve`) owns everything else, the same way for every backend:

1. Starts: :func:`nlpsec.starts.initial_guess` for ``k = 0..starts-1``, then the
   user's ``init`` appended as a start of its own (kind ``"init"``).
2. Each start's final point is repaired (:func:`repair`: P >= 0 exactly, power off in
   slots whose exact bracket of eq. (4) is negative) and valued by the exact model
   (:func:`nlpsec.model.aesr`) if it passes :func:`nlpsec.model.check_feasible`.
3. The best point: the highest AESR among starts that converged; a start that did not
   converge only if none did. Then ``refine``.
4. The primal guarantee: the returned AESR is never below that of any feasible point
   seen (every start's final point, every refined point, the ``init`` itself): if one
   of those is better than the choice of step 3, it is returned instead.

In-process when ``workers == 1`` or ``starts == 1`` (the init, if any, then runs in
this process too), else on :func:`nlpsec.parallel.run_tasks`. ``callback(result)`` receives each
:class:`~nlpsec.solution.StartResult` as it finishes (on the pool: in task order, as the
results of each batch of ``workers`` starts are collected); returning True stops the run
(the remaining starts are skipped, no refinement, the best so far is returned).
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from .backends import get_backend
from .model import check_feasible, aesr as exact_aesr, secrecy_rates
from .parallel import TaskError, run_tasks
from .scenario import Scenario
from .solution import Solution, SolverStats, StartResult, count_local_optima
from .starts import initial_guess

__all__ = ["StartTask", "StartResult", "repair", "evaluate", "best_result", "make_tasks", "run_all", "solve",
           "check_run_arguments"]

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class StartTask:
    """One start: its index, seed, kind (see :data:`nlpsec.starts.START_KINDS`, or
    ``"init"``) and initial point (trajectory [m], power [W]); ``near_solution``: the
    point is presumably close to a local optimum (the user's init), which a backend may
    use to warm-start (the NLP starts Ipopt's barrier small)."""

    index: int
    seed: int
    kind: str
    trajectory: np.ndarray
    power: np.ndarray
    near_solution: bool = False


@dataclass(frozen=True)
class _Job:
    """What travels to a worker: one start for one backend (a module-level record, so
    it pickles)."""

    backend: str
    scenario: Scenario
    task: StartTask
    fixed: bool
    options: dict


def repair(scenario: Scenario, trajectory, power) -> np.ndarray:
    """Power [W] of a feasible design with tiny negatives clipped to 0.0 and the slots
    whose exact bracket of eq. (4) is negative switched off.

    Such a slot adds nothing to the AESR (its [.]^+ is 0) and spends budget, so off keeps
    (3a), (3b) and the AESR; the clip makes P >= 0 exactly (:func:`check_feasible`
    accepts -tol P_max).
    """
    P = np.maximum(np.asarray(power, dtype=float), 0.0)
    with np.errstate(invalid="ignore"):
        return np.where(secrecy_rates(scenario, trajectory, P, clip=False) < 0.0, 0.0, P)


def evaluate(scenario: Scenario, result: StartResult) -> StartResult:
    """``result`` with its point repaired (:func:`repair`) and its AESR set by the exact
    model when the point passes :func:`check_feasible`, else ``aesr=None``."""
    if result.trajectory is None or result.power is None:
        return replace(result, aesr=None, feasible=False)
    q = np.asarray(result.trajectory, dtype=float)
    P = np.asarray(result.power, dtype=float)
    if q.shape != (scenario.N, 2) or P.shape != (scenario.N,) or not check_feasible(scenario, q, P).ok:
        return replace(result, trajectory=q, power=P, aesr=None, feasible=False)
    P = repair(scenario, q, P)
    return replace(result, trajectory=q, power=P, aesr=exact_aesr(scenario, q, P), feasible=True)


def best_result(results) -> StartResult | None:
    """The highest AESR among converged results; among feasible ones if none converged;
    ``None`` if none is feasible. Ties go to the earliest."""
    pool = [r for r in results if r.converged] or [r for r in results if r.aesr is not None]
    return max(pool, key=lambda r: r.aesr) if pool else None


def make_tasks(scenario: Scenario, starts: int, seed: int, init, scheme_trajectory) -> list[StartTask]:
    """Starts ``0..starts-1`` of :func:`nlpsec.starts.initial_guess`, then ``init`` (a
    checked (trajectory, power) or None) as a start of its own; with
    ``scheme_trajectory`` every start flies it."""
    guesses = [initial_guess(scenario, k, seed) for k in range(starts)]
    if init is not None:
        guesses.append(("init", init[0], init[1]))
    if scheme_trajectory is not None:
        q = np.asarray(scheme_trajectory, dtype=float)
        guesses = [(kind, q, P) for kind, _, P in guesses]
    return [StartTask(k, seed, kind, q, P, near_solution=kind == "init") for k, (kind, q, P) in enumerate(guesses)]


def _run_job(job: _Job) -> StartResult:
    return get_backend(job.backend).run_start(job.scenario, job.task, job.fixed, job.options)


def run_all(fn: Callable, tasks: list, workers: int | None) -> list:
    """``[fn(t) for t in tasks]`` on :func:`nlpsec.parallel.run_tasks`, in task order.

    A solver's failure is already a status in ``fn``'s result, so an exception is a
    failure of our own machinery: a task that the pool could not run (it raised or its
    worker died) is run again in this process, with a warning, and either gives its
    result or raises the real error.
    """
    out = run_tasks(fn, tasks, workers)
    for k, r in enumerate(out):
        if isinstance(r, TaskError):
            log.warning("task %d did not run on the worker pool (%s); running it in this process", k, r.message)
            out[k] = fn(tasks[k])
    return out


def _batches(jobs: list, workers: int | None, callback) -> list[list]:
    """Jobs in-process one at a time, on the pool all at once, or in batches of
    ``workers`` (CPU count if None) when a callback may stop the run."""
    if workers == 1 or len(jobs) <= 1:
        return [[j] for j in jobs]
    size = workers or os.cpu_count() or 1
    return [jobs[i:i + size] for i in range(0, len(jobs), size)] if callback else [jobs]


def _run_batch(batch: list, workers: int | None) -> list[StartResult]:
    if workers == 1 or len(batch) == 1:
        return [_run_job(j) for j in batch]
    return run_all(_run_job, batch, workers)


def _log_start(r: StartResult) -> None:
    value = "none" if r.aesr is None else f"{r.aesr:.6f}"
    log.debug("start %d (%s): %s, AESR %s, %.3f s", r.index, r.kind, r.status, value, r.wall_time)


def _init_point(scenario: Scenario, init) -> StartResult | None:
    """The user's init itself as a candidate (it is feasible: checked on input)."""
    if init is None:
        return None
    point = StartResult(index=-1, seed=0, kind="init-point", status="inaccurate",
                        message="the init point itself: no solver point was better",
                        aesr=None, wall_time=0.0, trajectory=init[0], power=init[1])
    return evaluate(scenario, point)


def _run_starts(scenario: Scenario, jobs: list, workers, callback) -> tuple[list[StartResult], int | None]:
    """(every start's evaluated result in task order, the index at which the callback
    stopped the run or None)."""
    results: list[StartResult] = []
    for batch in _batches(jobs, workers, callback):
        for r in _run_batch(batch, workers):
            r = evaluate(scenario, r)
            results.append(r)
            _log_start(r)
            if callback is not None and callback(r):
                return results, r.index
    return results, None


def _never_below_a_seen_point(best: StartResult | None, seen) -> StartResult | None:
    """``best``, or the feasible point of ``seen`` with a higher AESR (compared exactly,
    so the init's AESR <= the returned one with no margin)."""
    top = max((r for r in seen if r is not None and r.aesr is not None), key=lambda r: r.aesr, default=None)
    if top is None or (best is not None and top.aesr <= best.aesr):
        return best
    if best is not None:
        log.info("kept a seen point (%s, AESR %.6g) over the chosen one (AESR %.6g)", top.kind, top.aesr, best.aesr)
    return top


def check_run_arguments(seed, workers, callback) -> None:
    """ValueErrors, before any solver runs, for the arguments every backend shares."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1):
        raise ValueError(f"workers must be an integer >= 1 or None (CPU count), got {workers!r}")
    if callback is not None and not callable(callback):
        raise ValueError(f"callback must be callable (StartResult -> bool) or None, got {callback!r}")


def solve(scenario: Scenario, backend: str, scheme: str, scheme_trajectory=None, *, starts: int,
          seed: int, workers: int | None, init, callback: Callable | None, options: dict) -> Solution:
    """Multi-start ``backend`` on problem (7) (module docstring); a complete Solution.

    Parameters
    ----------
    scenario : Scenario
    backend, scheme : str
        Recorded on the Solution (``backend`` also names the module run per start).
    scheme_trajectory : array (N, 2) or None
        Fixed trajectory [m] (POFT) or None.
    starts, seed, workers
        As in :func:`nlpsec.solve`.
    init : (trajectory [m], power [W]) or None
        Already checked feasible by the caller.
    callback : callable or None
        ``callback(StartResult) -> bool``; True stops the run.
    options : dict
        The backend's options, passed to ``run_start`` and ``refine``.
    """
    check_run_arguments(seed, workers, callback)
    if starts <= 1:  # one start (and the init): no pool to start up for it
        workers = 1
    t0 = time.perf_counter()
    module = get_backend(backend)
    fixed = scheme_trajectory is not None
    tasks = make_tasks(scenario, starts, seed, init, scheme_trajectory)
    jobs = [_Job(backend, scenario, t, fixed, options) for t in tasks]
    results, stopped = _run_starts(scenario, jobs, workers, callback)
    best = best_result(results)
    info: dict = {}
    refined: list[StartResult] = []
    if best is not None and stopped is None and hasattr(module, "refine"):
        info["best_before_refine"] = best.aesr
        refined, extra = module.refine(scenario, results, fixed, options, workers)
        refined = [evaluate(scenario, r) for r in refined]
        info.update(extra)
        best = max([best, *(r for r in refined if r.converged)], key=lambda r: r.aesr)
    best = _never_below_a_seen_point(best, [*results, *refined, _init_point(scenario, init)])
    wall = time.perf_counter() - t0
    ran = [*results, *refined]
    stats = SolverStats(setup_time=sum(r.setup_time for r in ran),
                        solve_time=sum(r.wall_time - r.setup_time for r in ran),
                        iterations=0 if best is None else best.iterations)
    common = dict(backend=backend, scheme=scheme, starts=tuple(results), wall_time=wall, stats=stats)
    if best is None:
        statuses = sorted({r.status for r in results})
        status = "solver_error" if "solver_error" in statuses or not statuses else statuses[0]
        log.info("%s: no start returned a feasible point (%s)", backend, statuses)
        return Solution(scenario=scenario, status=status, n_local_optima=0, best_hits=0, info=info,
                        message=f"no start returned a feasible point (start statuses: {statuses})", **common)
    n_opt, hits = count_local_optima([r.aesr for r in results if r.converged])
    message = best.message
    if stopped is not None:
        message = f"stopped by the callback after start {stopped}; best: {message}"
    log.info("%s %s: %d starts, best AESR %.6f (%s, %s), %.2f s", backend, scheme, len(results),
             best.aesr, best.kind, best.status, wall)
    return Solution.from_design(
        scenario, best.trajectory, best.power, status=best.status, message=message,
        iterations=best.iterations, history=best.history, n_local_optima=n_opt, best_hits=hits,
        info={**best.info, **info}, **common,
    )

