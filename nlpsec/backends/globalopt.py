"""Backend ``"global"``: a design of problem (7) (``P1``) with a certified upper bound.

The method is branch and bound on our own relaxation (:mod:`nlpsec.relax`), with the
local backends as its primal search:

1. **Bound**: :func:`nlpsec.relax.upper_bound` (reachable sets, the dual of (3a), per-slot
   branch and bound). Its value bounds the AESR of every design that passes
   :func:`nlpsec.check_feasible`; it is exactly 0.0 where no reachable point has a
   positive rate.
2. **Primal**: the NLP backend's multi-start and local search (:mod:`.nlp`), the SCA
   backend's design (:mod:`.sca`) refined by Ipopt, and the heuristics of
   :mod:`nlpsec.primal` built from what the bound knows: for each of the slots whose
   relaxed optimum is best, a trajectory through that slot's best point
   (:func:`~nlpsec.primal.via_point_design`), and the slots that the bound's price of
   power λ rejects switched off (:func:`~nlpsec.primal.dual_pruned_power`), each refined
   by Ipopt. A zero-power design is always a candidate. Every candidate is compared by
   the exact AESR on a point that passed the feasibility check (:class:`CandidatePool`),
   so the result is never below any point it saw or ``init``.
3. **Chain relaxation** (:class:`nlpsec.relax.ChainRelaxation`) while the gap is open:
   dynamic programming over cells of the slots' reachable sets, pruned by the incumbent
   and refined where the best chains go. It runs at its own multiplier λ, the one whose
   Lagrangian bound is smallest at the best design's trajectory and at the trajectories
   the NLP flies for the budgets of the two allocations at that λ's kink
   (:func:`nlpsec.relax.design_lambda`, :func:`nlpsec.relax.split_allocations`): the
   chain's bound is at least the largest Lagrangian over all trajectories. Each slot's
   cells lie in a frame along the best design's motion. Its best chain seeds another
   Ipopt start.
4. **Budget-exact bound** (:class:`nlpsec.relax.energy.EnergyRefinement`) where the
   dual of (3a) is what stays open: power bins charged their lower ends and a knapsack
   over the slots, the bins refined where the knapsack's best assignments go. It runs
   before the chain (with up to ``ENERGY_SHARE`` of the work) when the Lagrangian at the
   best design's trajectory lies above the exact allocation on it, and after the chain
   with the work the chain leaves when the chain stops short of the work limit (it
   finished, stalled, reached its cell budget, or a call lowered its bound by less than
   ``CHAIN_PROGRESS`` of the gap).

The status is ``optimal`` iff upper_bound - aesr <= max(tol * upper_bound, atol), else
``max_iter`` with the best design and bound found (``time_limit`` when the clock ended
the run); :class:`nlpsec.Certificate` says what was certified and what ended the run.

Work, not time: the relaxation's effort is counted in work units that do not depend on
the machine (a box bounded, the chain's DP by its cells and the tree nodes it visits,
:data:`~nlpsec.relax.chain.refine.DP_WEIGHT`, or
:data:`~nlpsec.relax.energy.DP_ENTRIES_PER_UNIT` entries of the budget-exact bound's
knapsack), and the local solves are counted (every start, every
refinement), so the same call on the same inputs returns the same design, bound and
status on one machine whatever its load, in one or several processes. ``time_limit`` is
only a cap: where it ends a run first, the status says so and the result depends on the
machine's speed at that moment.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from ..certificate import Certificate
from ..model import FEAS_TOL, aesr as exact_aesr, check_feasible
from ..multistart import check_run_arguments
from ..parallel import auto_workers, default_workers
from ..primal import (best_power, budget_power, dual_pruned_power, feasible_blend, priced_power, project_path,
                      via_point_design)
from ..relax import (Bound, ChainRelaxation, Slots, design_lambda, lagrangian_bound, lambda_ceiling,
                     split_allocations, upper_bound)
from ..relax.energy import MAX_TABLE_BYTES, EnergyRefinement, first_table_bytes
from ..relax.chain.refine import BYTES_PER_CELL
from ..scenario import Scenario
from ..solution import SOLUTION_PRESENT, Solution
from ..trajectories import line_segment
from . import nlp, sca
from ._common import check_init, merge_options

__all__ = ["solve", "Candidate", "CandidatePool", "fitted_design"]

log = logging.getLogger(__name__)

#: Work units [boxes and the chain's DPs, :data:`nlpsec.relax.chain.refine.DP_WEIGHT`] of a run
#: by default. The time they take depends on the machine and the scenario:
#: ``python benchmarks/bench_global.py`` measures it on hard cases.
WORK_LIMIT = 100_000_000
#: Memory [bytes] the chain relaxation's cells may take by default.
MEMORY_LIMIT = 2 * 1024**3
#: Fractions of the work limit (and of ``time_limit``, if given) the first bound may
#: take, and of ``time_limit`` after which the multi-start takes no new start.
BOUND_SHARE = 0.5
SEARCH_SHARE = 0.8
#: Fraction of ``time_limit`` kept back from the chain relaxation: its last round runs
#: past the cap.
CHAIN_RESERVE = 0.05
#: The chain runs in calls of this fraction of the work limit (at least 6 DPs of its
#: cells: a call starts with one and must leave room for splits and the next), each
#: followed by an Ipopt start from its best path when that path is new.
CHAIN_SLICE = 0.25
#: A full call of the chain (after its first, at least half of CHAIN_SLICE) that lowers
#: its bound by less than this share of the gap left ends the chain, and the work left
#: goes to the budget-exact bound (where the chain sits at its λ's Lagrangian, only that
#: one can get below it).
CHAIN_PROGRESS = 0.02
#: The chain's cells get this share of ``tol`` as their branch-and-bound tolerance.
CELL_TOL_SHARE = 0.25
#: The budget-exact bound's share of the work limit before the chain runs, at most (the
#: chain needs the rest where the trajectory's coupling is what is open); after the
#: chain, it may refine on with the work the chain left.
ENERGY_SHARE = 0.2

_DEFAULTS = {"tol": 1e-3, "atol": 1e-7, "work_limit": WORK_LIMIT, "time_limit": None,
             "memory_limit": MEMORY_LIMIT, "chain": True, "seeds": 4, "sca": True,
             "bound_options": None, "bound": None, "nlp": None}


@dataclass(frozen=True)
class Candidate:
    """A feasible design (trajectory [m] (N, 2), power [W] (N,)), its exact AESR and the
    heuristic that found it."""

    aesr: float
    trajectory: np.ndarray
    power: np.ndarray
    how: str


class CandidatePool:
    """Every feasible design the run saw; the best is the run's answer.

    A design enters only if it passes :func:`nlpsec.check_feasible` at ``feas_tol`` (the
    tolerance the bound covers), with its AESR from the exact model."""

    def __init__(self, scenario: Scenario, feas_tol: float) -> None:
        self.scenario, self.feas_tol = scenario, feas_tol
        self.items: list[Candidate] = []

    def consider(self, q, P, how: str) -> None:
        if q is None or P is None:
            return
        q, P = np.asarray(q, float), np.maximum(np.asarray(P, float), 0.0)
        if check_feasible(self.scenario, q, P, tol=self.feas_tol).ok:
            self.items.append(Candidate(exact_aesr(self.scenario, q, P), q, P, how))

    @property
    def best(self) -> Candidate:
        """The design of highest AESR (the first of equals)."""
        return max(self.items, key=lambda c: c.aesr)

    @property
    def value(self) -> float:
        return max((c.aesr for c in self.items), default=-math.inf)


class _Budget:
    """The run's work budget and its optional time cap.

    ``work_limit``: work units of the relaxation (the first bound's boxes, the chain's
    boxes and DPs, the budget-exact bound's boxes and knapsack entries);
    ``time_limit`` [s] or None: the cap, with the longest single
    Ipopt refinement so far (under a cap, a new one starts only if that still fits)."""

    def __init__(self, work_limit: int, time_limit: float | None) -> None:
        self.work_limit, self.spent = int(work_limit), 0
        self.limit = None if time_limit is None else float(time_limit)
        self.t0 = time.perf_counter()
        self.deadline = None if time_limit is None else self.t0 + self.limit
        self.longest = 0.0
        self.timed_out = False   # the cap cut a step of the run

    def work_left(self) -> int:
        return max(self.work_limit - self.spent, 0)

    def share_end(self, share: float) -> float | None:
        """The ``time.perf_counter()`` value at ``share`` of the cap (None: no cap)."""
        return None if self.deadline is None else self.t0 + share * self.limit

    def fits(self, reserve: float = 0.0) -> bool:
        """Whether one more Ipopt refinement fits before the cap less ``reserve`` [s]
        (always, without a cap)."""
        if self.deadline is None:
            return True
        ok = time.perf_counter() + self.longest < self.deadline - reserve
        self.timed_out |= not ok
        return ok

    def timed(self, fn, *args, **kwargs):
        """``fn(*args, **kwargs)``, its time counted in :attr:`longest`."""
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        self.longest = max(self.longest, time.perf_counter() - t)
        return out

    def reserve(self) -> float:
        """The cap's reserve for the chain's last round and the result [s]."""
        return 0.0 if self.limit is None else CHAIN_RESERVE * self.limit

    def time_left(self) -> float:
        return math.inf if self.deadline is None else self.deadline - time.perf_counter() - self.reserve()


@dataclass
class _Run:
    """What the steps of :func:`solve` share."""

    scenario: Scenario
    opts: dict
    seed: int
    budget: _Budget
    pool: CandidatePool
    bound: Bound
    ub: float
    #: boxes examined by the chain's and the budget-exact bound's branch and bounds
    chain_boxes: int = 0
    energy_boxes: int = 0

    def closed(self) -> bool:   # a failed (infinite) bound never closes the gap
        tol, atol = self.opts["tol"], self.opts["atol"]
        return math.isfinite(self.ub) and self.ub - self.pool.value <= max(tol * self.ub, atol)

    def ipopt_from(self, q, P) -> Solution:
        """One NLP start (two Ipopt starts and the local search) from the design (q, P)."""
        return self.budget.timed(_nlp, self.scenario, starts=1, seed=self.seed, workers=1, init=(q, P))

    def refine_from(self, q, P, how: str) -> None:
        """(q, P) as a candidate, and the NLP's design from it while one fits."""
        self.pool.consider(q, P, how)
        if self.budget.fits():
            r = self.ipopt_from(q, P)
            self.pool.consider(r.trajectory, r.power, how + " + ipopt")

    def refine_path(self, q, lam: float, how: str) -> None:
        """A trajectory with the budget's powers and with the powers priced at ``lam``
        (:func:`nlpsec.primal.priced_power`) as candidates, and the NLP's design from the
        better of the two."""
        powers = [budget_power(self.scenario, q), priced_power(self.scenario, q, lam)]
        values = [exact_aesr(self.scenario, q, P) for P in powers]
        self.pool.consider(q, powers[1], how + ", priced power")
        self.refine_from(q, powers[int(np.argmax(values))], how)


def _nlp(scenario: Scenario, *, starts: int, seed: int, workers, init=None, callback=None) -> Solution:
    """The NLP backend on the joint problem (its ``workers`` as :func:`nlpsec.solve` picks them)."""
    if workers is None:
        workers = auto_workers(starts, scenario.N)
    return nlp.solve(scenario, None, scheme="jtpo", starts=starts, seed=seed, workers=workers, init=init,
                     callback=callback)


def fitted_design(scenario: Scenario, trajectory, power, seed: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The NLP's design (trajectory [m], powers [W]) for the budget that ``power`` [W]
    spends (its mean, capped at P_max): one multi-start of the NLP backend with
    ``starts=1`` and ``init`` = (``trajectory``, ``power`` scaled down to the budget
    where rounding put it above), i.e. two Ipopt starts and the local search; None when
    that budget is no scenario (0 W) or the NLP finds no feasible point. Its trajectory
    chooses the chain's λ (:func:`nlpsec.relax.design_lambda`); the design is feasible
    for that budget only, and a candidate where that budget is at most P_bar."""
    mean = float(np.mean(power))
    if not mean > 0:
        return None
    try:
        other = scenario.replace(p_avg_dbm=min(10.0 * math.log10(mean / 1e-3), scenario.p_max_dbm))
    except ValueError:
        return None
    P = np.asarray(power, float) * min(1.0, other.p_avg / mean)
    r = _nlp(other, starts=1, seed=seed, workers=1, init=(trajectory, P))
    return (r.trajectory, r.power) if r.status in SOLUTION_PRESENT else None


def _check_options(scenario: Scenario, scheme_trajectory, scheme: str, options: dict, starts) -> dict:
    """The run's options, checked (ValueError naming the option) before any solver runs."""
    if scheme_trajectory is not None or scheme != "jtpo":
        raise ValueError(f"backend 'global' certifies the joint problem only: scheme must be 'jtpo', got {scheme!r}")
    opts = merge_options("global", options, _DEFAULTS, starts)
    for name in ("tol", "atol"):
        value = opts[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 <= value < 1):
            raise ValueError(f"{name} must be a number in [0, 1), got {value!r}")
    limit = opts["time_limit"]
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, (int, float))
                              or not (limit > 0 and math.isfinite(limit))):
        raise ValueError(f"time_limit must be a finite number of seconds > 0 or None, got {limit!r}")
    for name in ("work_limit", "memory_limit"):
        value = opts[name]
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1 ({'work units' if name == 'work_limit' else 'bytes'}), "
                             f"got {value!r}")
    if isinstance(opts["seeds"], bool) or not isinstance(opts["seeds"], int) or opts["seeds"] < 0:
        raise ValueError(f"seeds must be an integer >= 0, got {opts['seeds']!r}")
    bound_options = dict(opts["bound_options"] or {})
    given = opts["bound"]
    if given is not None:
        if not isinstance(given, Bound) or given.scenario != scenario:
            raise ValueError("bound must be a nlpsec.Bound computed for this scenario (upper_bound(scenario))")
        if given.options.feas_tol != bound_options.get("feas_tol", FEAS_TOL):
            raise ValueError("bound was computed at another feas_tol than bound_options asks for")
    given_nlp = opts["nlp"]
    if given_nlp is not None and not (isinstance(given_nlp, Solution) and given_nlp.backend == "nlp"
                                      and given_nlp.scheme == "jtpo" and given_nlp.scenario == scenario):
        raise ValueError("nlp must be the Solution of backend 'nlp', scheme 'jtpo', for this scenario "
                         "(nlpsec.solve(scenario, backend='nlp'))")
    bound_options.setdefault("work_limit", int(BOUND_SHARE * opts["work_limit"]))
    if limit is not None:
        bound_options.setdefault("time_limit", BOUND_SHARE * limit)
    if opts["chain"]:
        # the chain couples the slots along the whole path and ends below the pivot
        # search's bound wherever that one runs, so with the chain on the first bound
        # skips the pivot search
        bound_options.setdefault("pivot_evals", 0)
    return {**opts, "bound_options": bound_options}


def _multistart(run: _Run, starts: int, workers, init, callback) -> Solution:
    """The NLP's multi-start, stopped by the user's callback or, under a time cap, at
    ``SEARCH_SHARE`` of it; the ``nlp`` option's Solution instead, when given."""
    if run.opts["nlp"] is not None:
        sol = run.opts["nlp"]
        run.pool.consider(sol.trajectory, sol.power, "nlp multi-start")
        run.budget.longest = max([run.budget.longest, *(r.wall_time for r in sol.starts)])
        return sol
    search_end = run.budget.share_end(SEARCH_SHARE)

    def search_callback(r) -> bool:
        if callback is not None and callback(r):
            return True
        late = search_end is not None and time.perf_counter() > search_end
        run.budget.timed_out |= late
        return late

    sol = _nlp(run.scenario, starts=starts, seed=run.seed, workers=workers, init=init, callback=search_callback)
    run.pool.consider(sol.trajectory, sol.power, "nlp multi-start")
    log.info("global: nlp multi-start %.6f, bound %.6f", run.pool.value, run.ub)
    # the first estimate of one Ipopt refinement: the longest start of the multi-start
    run.budget.longest = max([run.budget.longest, *(r.wall_time for r in sol.starts)])
    return sol


def _heuristics(run: _Run) -> None:
    """The SCA's design, the dual-pruned candidates and the via-point designs, each
    refined by Ipopt while the gap is open and a refinement fits."""
    scenario, pool, bound = run.scenario, run.pool, run.bound
    if not run.closed() and run.opts["sca"] and run.budget.fits():
        # the paper's Algorithm 1 lands elsewhere than Ipopt's starts on some geometries
        r = sca.solve(scenario, None, scheme="jtpo", seed=run.seed, workers=1)
        if r.trajectory is not None:
            run.refine_from(r.trajectory, r.power, "sca")
    # the bound's price of power rejects slots the local optima keep on: cheap (no
    # solver) on every candidate; Ipopt then refines the best of them while time is left
    for _ in range(3):
        if run.closed():
            break
        value0 = pool.value
        for c in list(pool.items):
            P1 = dual_pruned_power(scenario, c.trajectory, c.power, bound.lam)
            if P1 is not None:
                pool.consider(c.trajectory, P1, c.how + ", dual-pruned")
        top = pool.best
        if top.aesr > value0 and not run.closed() and run.budget.fits():
            r = run.ipopt_from(top.trajectory, top.power)
            pool.consider(r.trajectory, r.power, top.how + " + ipopt")
        if pool.value <= value0:
            break
    # the relaxation's own allocation of the budget on the best trajectory, refined; and the
    # exact allocation on it (a knapsack of energy), refined
    if not run.closed() and bound.lam > 0:
        top = pool.best
        run.refine_path(top.trajectory, bound.lam, top.how + ", priced")
    if not run.closed():
        top = pool.best
        run.refine_from(top.trajectory, best_power(scenario, top.trajectory), top.how + ", best power")
    # starts from the relaxation: the best slots' relaxed optima as via points
    pts = bound.slot_points
    if not run.closed() and pts is not None and run.opts["seeds"]:
        order = np.argsort(-np.nan_to_num(bound.slot_lower, nan=-np.inf), kind="stable")
        for k in order[: run.opts["seeds"]]:
            if not np.isfinite(bound.slot_lower[k]) or bound.slot_lower[k] <= 0:
                continue
            if not run.budget.fits():
                break
            d = via_point_design(scenario, int(k), pts[k, :2])
            if d is not None:
                run.refine_from(*d, f"via slot {k}")


def _budget_dual_gap(run: _Run, feas_tol: float) -> float:
    """How far the Lagrangian of (3a) at the best design's trajectory lies above the exact
    best allocation on it (relative), the budget's own dual gap there: where it exceeds
    tol, no relaxation of the trajectory alone can certify the design."""
    scenario, top = run.scenario, run.pool.best
    lam = design_lambda(scenario, top.trajectory, lam_hi=lambda_ceiling(Slots.of(scenario, feas_tol)))
    floor = lagrangian_bound(scenario, top.trajectory, lam)
    exact = exact_aesr(scenario, top.trajectory, best_power(scenario, top.trajectory))
    return (floor - max(exact, top.aesr)) / floor if floor > 0 else 0.0


def _energy(run: _Run, feas_tol: float, refinement: EnergyRefinement | None = None,
            share: float = ENERGY_SHARE) -> EnergyRefinement | None:
    """The budget-exact bound (:class:`nlpsec.relax.energy.EnergyRefinement`), refined
    with up to ``share`` of the work limit (its first bins included) while the gap is
    open; the run's bound becomes the smaller. Without ``refinement`` it starts only when
    the budget's dual gap at the best design's trajectory is above tol and at least half
    the run's gap (else the trajectory's coupling is what is open, which this bound
    leaves as the first bound does), and when its tables fit in
    :data:`~nlpsec.relax.energy.MAX_TABLE_BYTES`. Returns the refinement (to go on with
    later), or None when none ran."""
    budget = run.budget
    if run.closed() or not math.isfinite(run.ub) or run.pool.value <= 0:
        return refinement
    if budget.work_left() <= 0 or budget.time_left() <= 0:
        budget.timed_out |= budget.time_left() <= 0 < budget.work_left()
        return refinement
    left = min(budget.work_left(), int(share * budget.work_limit))
    cap = None if budget.deadline is None else budget.deadline - budget.reserve()
    if refinement is None:
        dual_gap = _budget_dual_gap(run, feas_tol)
        if dual_gap <= run.opts["tol"] or dual_gap < 0.5 * (run.ub - run.pool.value) / run.ub:
            return None
        s = Slots.of(run.scenario, run.bound.options.feas_tol)
        if first_table_bytes(s) > MAX_TABLE_BYTES:
            log.info("global: the budget-exact bound's tables do not fit in %d bytes at N = %d",
                     MAX_TABLE_BYTES, s.N)
            return None
        refinement = EnergyRefinement(s, box_budget=left, deadline=cap)
        budget.spent += refinement.work           # its first bins
        run.energy_boxes = refinement.boxes
        left -= refinement.work
    w0 = refinement.work
    inc = run.pool.value
    tol, atol = run.opts["tol"], run.opts["atol"]
    state = refinement.refine(inc, target=max(inc / (1.0 - tol), inc + atol) * (1 - 1e-9),
                              work_limit=max(left, 0), useful_below=run.ub, deadline=cap)
    budget.spent += refinement.work - w0
    run.energy_boxes = refinement.boxes
    budget.timed_out |= state.reason == "time"
    log.info("global: budget-exact bound %.6f (%d bins, %s)", state.value, state.bins, state.reason)
    run.ub = min(run.ub, state.value)
    return refinement


def _chain_lambda(run: _Run, q0: np.ndarray, feas_tol: float) -> float:
    """The chain's multiplier: the one whose Lagrangian bound is smallest at the best
    design's trajectory ``q0`` and at the trajectories fitted to the allocations on either
    side of that λ's kink (each an NLP solve, while it leaves the chain's reserve; their
    designs are candidates too: the one of a budget below P_bar as it is, and each
    trajectory with the budget's powers)."""
    scenario, budget = run.scenario, run.budget
    hi = lambda_ceiling(Slots.of(scenario, feas_tol))
    lam = design_lambda(scenario, q0, lam_hi=hi)
    fitted = []
    for P in split_allocations(scenario, q0, lam):
        if not budget.fits(budget.reserve()):
            break
        d = budget.timed(fitted_design, scenario, q0, P, run.seed)
        if d is not None:
            fitted.append(d[0])
            run.pool.consider(*d, "fitted to a split allocation")
            run.pool.consider(d[0], budget_power(scenario, d[0]), "fitted to a split allocation, budget power")
    return design_lambda(scenario, q0, lam_hi=hi, others=fitted) if fitted else lam


def _chain(run: _Run, workers, feas_tol: float):
    """The chain relaxation while the gap is open and time is left; its best paths seed
    Ipopt. Returns (its λ, its last state) or (None, None) when it does not run."""
    scenario, budget, pool, tol, atol = run.scenario, run.budget, run.pool, run.opts["tol"], run.opts["atol"]
    if not (run.opts["chain"] and not run.closed() and budget.time_left() > 0 and budget.work_left() > 0
            and math.isfinite(run.ub)):
        return None, None
    inc0, q0 = pool.best.aesr, pool.best.trajectory
    lam = _chain_lambda(run, q0, feas_tol) if inc0 > 0 else run.bound.lam
    log.info("global: chain at λ = %.6g (the first bound's: %.6g)", lam, run.bound.lam)
    if inc0 > 0 and lam > 0 and not run.closed():
        run.refine_path(q0, lam, pool.best.how + ", priced at the chain's λ")
    # cells in frames along that trajectory's motion (thin along it, long across), valued
    # to CELL_TOL_SHARE of tol: their looseness adds at most that to the chain's value
    cap = None if budget.deadline is None else budget.deadline - budget.reserve()
    max_cells = max(int(run.opts["memory_limit"]) // BYTES_PER_CELL, 1)
    spent0 = budget.spent
    chain = ChainRelaxation(scenario, lam, feas_tol=run.bound.options.feas_tol,
                            cell_rtol=max(CELL_TOL_SHARE * tol, 1e-6),
                            deadline=cap, along=q0 if inc0 > 0 else None,
                            threads=2 if workers != 1 and default_workers() >= 2 else 1)
    budget.spent = spent0 + chain.work
    run.chain_boxes = chain.boxes               # its first cells'
    seeded, state = None, None   # the chain path last given to Ipopt
    last = None                  # the chain's bound after its last call
    while not run.closed():
        inc = max(pool.value, 0.0)
        target = max(inc / (1.0 - tol), inc + atol) * (1 - 1e-9)   # closes the gap
        left = budget.work_left()
        if left <= 0 or budget.time_left() <= 0:
            budget.timed_out |= budget.time_left() <= 0 < left
            break
        # in slices, so that the chain's best path seeds Ipopt while work is left
        rounds, work0 = chain.rounds, chain.work
        state = chain.refine(inc, target=target, useful_below=run.ub, horizon=left, max_cells=max_cells,
                             work_limit=min(left, max(int(CHAIN_SLICE * budget.work_limit),
                                                      6 * chain.dp_cost())),
                             deadline=cap)
        budget.spent = spent0 + chain.work
        run.chain_boxes = chain.boxes
        budget.timed_out |= state.reason == "time"
        run.ub = min(run.ub, state.value)
        log.info("global: chain bound %.6f, incumbent %.6f, cells %d (%s)", run.ub, inc, state.cells, state.reason)
        path = state.path
        if (path is not None and (seeded is None or not np.array_equal(path, seeded))
                and not run.closed() and budget.fits()):
            seeded = path
            q = project_path(scenario, path, tol=feas_tol)
            if q is None:
                q = feasible_blend(scenario, path, pool.best.trajectory)
            if q is not None:
                run.refine_path(q, lam, "chain path")
        if state.reason != "work" or chain.rounds == rounds:
            break   # the chain is done (or not even one round fits): the bound so far stands
        full = chain.work - work0 >= 0.5 * CHAIN_SLICE * budget.work_limit
        if last is not None and full and last - state.value < CHAIN_PROGRESS * (state.value - max(pool.value, 0.0)):
            state = dataclasses.replace(state, reason="stalled")
            break
        last = state.value
    return lam, state


def solve(
    scenario: Scenario,
    scheme_trajectory: np.ndarray | None = None,
    *,
    scheme: str = "jtpo",
    starts: int = 32,
    seed: int = 0,
    workers: int | None = None,
    init=None,
    callback=None,
    **options,
) -> Solution:
    """The best design found for (7) with a certified upper bound on the optimum.

    Parameters
    ----------
    scenario : Scenario
    scheme_trajectory : None
        Only the joint problem (scheme ``jtpo``) is supported.
    scheme : str
        Must be ``"jtpo"``.
    starts, seed, workers, callback :
        The NLP backend's multi-start (its ``starts``, ``seed``, ``workers``; ``callback``
        receives each of its starts' records and may stop the multi-start). Unless
        ``workers`` is 1, the chain relaxation's DP also runs in two threads where this
        process may use two CPUs.
    init : Solution or (trajectory [m], power [W]), optional
        A feasible design; the result is never worse than it.
    **options
        ``tol`` (relative, default 1e-3) and ``atol`` (bits/channel use, default 1e-7):
        the run stops with status ``optimal`` once upper_bound - aesr <=
        max(tol * upper_bound, atol). ``work_limit`` (default :data:`WORK_LIMIT`) work
        units of the relaxation (module docstring): the first bound gets up to half of it
        (``BOUND_SHARE``; a looser but valid bound when it is cut), the budget-exact bound
        up to ``ENERGY_SHARE`` before the chain where it runs, the chain relaxation the
        rest, and the budget-exact bound what the chain leaves; every start of the
        multi-start, the SCA, the seeded starts and the NLP solves that choose the
        chain's λ always run; when the work is spent the status is
        ``max_iter``, the same on every machine. ``memory_limit`` [bytes] (default
        :data:`MEMORY_LIMIT`): the chain's cells at most (then too ``max_iter``).
        ``time_limit`` [s] (default None: no cap) caps the whole run: the first bound
        gets up to half of it, the multi-start takes no new start after ``SEARCH_SHARE``
        of it, an Ipopt refinement starts only if the longest one so far still fits, and
        the chain and the budget-exact bound stop at it; where the cap ends the run
        first, the status is ``time_limit`` and the result depends on the machine's speed. ``chain``
        (default True) turns the chain relaxation on; ``sca`` (default True) adds the
        paper's Algorithm 1 (backend ``"sca"``) and Ipopt from its design to the primal
        search; ``seeds`` (default 4): how many of the relaxation's best slots seed a
        start; ``bound_options``: a dict passed to :func:`nlpsec.upper_bound` (with the
        chain on, its pivot search is off unless ``pivot_evals`` is given: the chain's
        bound supersedes it); ``bound``: a :class:`nlpsec.Bound` already computed for
        this scenario (at the default ``feas_tol``), used as the first bound instead of
        computing it; ``nlp``: the NLP backend's Solution of this scenario (scheme
        ``jtpo``), used as the multi-start's result instead of running it (the harness
        solves each case once per backend: with the same ``starts`` and ``seed`` and no
        ``init``, the result is the same as without it).

    Returns
    -------
    Solution
        Backend ``"global"``, with ``certificate`` (:class:`nlpsec.Certificate`),
        ``upper_bound`` and ``certified_gap`` set.
    """
    opts = _check_options(scenario, scheme_trajectory, scheme, options, starts)
    check_run_arguments(seed, workers, callback)
    user = check_init(scenario, init)
    budget = _Budget(opts["work_limit"], opts["time_limit"])
    bound = opts["bound"] if opts["bound"] is not None else upper_bound(scenario, **opts["bound_options"])
    log.info("global: first bound %.6f (%s) in %.2f s", bound.value, bound.status, bound.wall_time)
    budget.spent = bound.boxes
    budget.timed_out |= bound.status == "time_limit"
    # candidates are checked at the bound's own tolerance, so the bound covers each of them
    feas_tol = min(float(opts["bound_options"].get("feas_tol", FEAS_TOL)), FEAS_TOL)
    run = _Run(scenario, opts, seed, budget, CandidatePool(scenario, feas_tol), bound, bound.value)
    run.pool.consider(line_segment(scenario), np.zeros(scenario.N), "zero power")
    if user is not None:
        run.pool.consider(*user, "init")
    nlp_sol = _multistart(run, starts, workers, init, callback) if not run.closed() else None
    _heuristics(run)
    energy = _energy(run, feas_tol)
    chain_lam, state = _chain(run, workers, feas_tol)
    if energy is not None or (state is not None and state.reason != "work"):
        # the work the chain left (it stopped short of the work limit) goes to the
        # budget-exact bound, where the budget's dual is what is open
        energy = _energy(run, feas_tol, energy, share=1.0)
    value = energy.best_value if energy is not None else math.inf
    return _result(run, nlp_sol, chain_lam, state, feas_tol, value if math.isfinite(value) else None)


def _stopped_by(run: _Run, state) -> str:
    """Why an uncertified run ended (:data:`nlpsec.certificate.STOPPED_BY`)."""
    if run.budget.timed_out:
        return "time_limit"
    if not run.opts["chain"]:
        return "no_chain"
    if state is None or state.reason == "work" or run.budget.work_left() == 0:
        return "work_limit"
    return "memory_limit" if state.reason == "cell budget" else "chain_done"


def _result(run: _Run, nlp_sol: Solution | None, chain_lam, state, feas_tol: float,
            energy: float | None = None) -> Solution:
    """The best candidate as a Solution, with its certificate."""
    scenario, bound, ub = run.scenario, run.bound, run.ub
    tol, atol = run.opts["tol"], run.opts["atol"]
    best = run.pool.best
    value = best.aesr
    boxes = bound.boxes + run.chain_boxes + run.energy_boxes
    common = dict(first_bound=bound.value, first_bound_status=bound.status, lam=bound.lam, chain_lam=chain_lam,
                  energy_bound=energy,
                  chain_rounds=state.rounds if state else 0, chain_cells=state.cells if state else 0,
                  boxes=int(boxes), work=int(run.budget.spent), candidates=len(run.pool.items), best_from=best.how,
                  tol=tol, atol=atol)
    chain_note = f"; the chain: {state.rounds} rounds" if state else ""
    if math.isfinite(ub) and ub < value - atol:
        # a certified bound below a design it covers: a bug of ours, never a 0 % gap
        status = "solver_error"
        cert = Certificate(upper_bound=None, gap=None, certified=False, stopped_by="bound_failed", **common)
        message = (f"best design from {best.how}; the bound {ub:.6g} is below its AESR {value:.6g} "
                   "(a bug: please report)")
    elif math.isfinite(ub):
        gap = 0.0 if ub <= atol else max((ub - value) / ub, 0.0)
        certified = bool(ub - value <= max(tol * ub, atol))
        status = "optimal" if certified else ("time_limit" if run.budget.timed_out else "max_iter")
        stopped = "tol" if certified else _stopped_by(run, state)
        cert = Certificate(upper_bound=float(ub), gap=float(gap), certified=certified, stopped_by=stopped, **common)
        message = (f"best design from {best.how}; bound {ub:.6g}, stopped by {stopped} "
                   f"(the first bound: {bound.status}{chain_note})")
    else:   # no certificate: the design stands, the status says the bound failed
        status = "solver_error"
        cert = Certificate(upper_bound=None, gap=None, certified=False, stopped_by="bound_failed", **common)
        message = f"best design from {best.how}; the certified bound failed: {bound.message}"
    sol = Solution.from_design(
        scenario, best.trajectory, best.power, status=status, message=message, backend="global", scheme="jtpo",
        tol=feas_tol, wall_time=time.perf_counter() - run.budget.t0,
        starts=tuple(nlp_sol.starts) if nlp_sol is not None else (),
        n_local_optima=nlp_sol.n_local_optima if nlp_sol is not None else None,
        best_hits=nlp_sol.best_hits if nlp_sol is not None else None,
    )
    return dataclasses.replace(sol, certificate=cert, upper_bound=cert.upper_bound, certified_gap=cert.gap)
