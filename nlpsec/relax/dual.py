"""The certified upper bound of steps 1-4 (:func:`upper_bound`) and its result
(:class:`Bound`).

1. Reachable sets (:mod:`nlpsec.relax.slots`) relax the mobility constraints (1a), (1b).
2. The Lagrangian dual of the average-power budget (3a) (:mod:`nlpsec.relax.lagrangian`):
   the bound (1 - eps_b) [λ P_bar + mean_n g_n(λ)] is convex in λ and minimised here by
   bisection on the sign of a subgradient, P_bar - mean_n P_n(λ), using coarse branch and
   bounds; the final λ (the bisection's, or 0 where the slots' best powers at 0 fit
   the budget, or where every λ tried left power unspent and 0 bounds no worse) is
   certified at the fine tolerance. Every λ tried is a valid
   bound and the smallest is kept, so the search only affects tightness, never validity.
3. Per-slot branch and bound for g_n(λ) (:mod:`nlpsec.relax.bnb`).
4. The pivot search for short flights (:mod:`nlpsec.relax.pivot`), and the zero
   certificates (:mod:`nlpsec.relax.zero`).

Symbols: ``S_n`` reachable set of slot n; ``λ`` ("lam") multiplier of (3a) [1/W];
``g_n`` per-slot dual value [bits/channel use]; ``a, b`` channel gains xi0/d² [1/W].
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..model import FEAS_TOL
from ..scenario import Scenario
from .bnb import BnBResult, slot_duals
from .lagrangian import dual_value, lambda_ceiling
from .pivot import PIVOT_RTOL, PIVOT_WINDOW, PivotResult, pivot_search, pivot_slot
from .slots import REL, Slots
from .zero import ZERO_TRY, eve_closer_everywhere, rate_ceiling, rate_never_positive

__all__ = ["Bound", "BoundOptions", "BOUND_STATUSES", "COARSE_RTOL", "WORK_LIMIT", "upper_bound"]

#: A bound's status says how far its computation went, not how close the bound is to the
#: optimum (:class:`nlpsec.Certificate` and ``Solution.certified_gap`` say that).
#: ``optimal``: the relaxation is solved to the tolerance asked for: every slot's branch
#: and bound at the reported λ closed to ``rtol``, ``atol``. ``max_iter``: the work limit,
#: or a box or round limit of a branch and bound, stopped it; ``time_limit``: the clock
#: did; either way the value is still a valid (looser) bound. ``solver_error``: a
#: non-finite number appeared; ``value`` is inf.
BOUND_STATUSES = ("optimal", "max_iter", "time_limit", "solver_error")

#: Tolerance of the branch and bounds that only steer the λ search.
COARSE_RTOL = 1e-3
#: Boxes :func:`upper_bound` examines at most by default (then a valid, looser bound with
#: status ``max_iter``): about a minute of a 2-core machine, so that no input runs without end.
WORK_LIMIT = 50_000_000


@dataclass(frozen=True)
class BoundOptions:
    """The arguments of one :func:`upper_bound` call (see its docstring)."""

    rtol: float = 2e-5
    atol: float = 1e-7
    lam: float | None = None
    lam_iters: int = 16
    max_boxes: int = 4_000_000
    max_rounds: int = 200
    feas_tol: float = FEAS_TOL
    pivot_evals: int = 384
    time_limit: float | None = None
    work_limit: int | None = WORK_LIMIT

    @property
    def coarse_rtol(self) -> float:
        """The tolerance of the λ search's branch and bounds."""
        return max(self.rtol, COARSE_RTOL)

    @property
    def pivot_rtol(self) -> float:
        """The tolerance of the pivot cells' branch and bounds."""
        return max(self.rtol, PIVOT_RTOL)

    def check(self) -> None:
        """ValueError naming the first argument out of its range."""
        for name in ("rtol", "atol", "feas_tol"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.lam is not None and not (math.isfinite(self.lam) and self.lam >= 0):
            raise ValueError(f"lam must be a finite number >= 0 [1/W], got {self.lam!r}")
        for name in ("lam_iters", "max_boxes", "max_rounds", "pivot_evals"):
            value = getattr(self, name)
            if int(value) != value or value < (0 if name in ("lam_iters", "pivot_evals") else 1):
                raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
        t = self.time_limit
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float)) or not t > 0):
            raise ValueError(f"time_limit must be a number of seconds > 0 or None, got {t!r}")
        w = self.work_limit
        if w is not None and (isinstance(w, bool) or not isinstance(w, (int, np.integer)) or w < 1):
            raise ValueError(f"work_limit must be an integer number of boxes >= 1 or None, got {w!r}")


@dataclass(frozen=True)
class Bound:
    """A certified upper bound on the optimal AESR of (7) for ``scenario``.

    Attributes
    ----------
    value : float
        The bound [bits/channel use]: every feasible design's AESR is <= value.
    status : str
        One of :data:`BOUND_STATUSES`.
    lam : float
        The multiplier λ of (3a) [1/W] at which ``value`` was certified.
    slot_values : ndarray (N,)
        Certified upper bounds on g_n(λ) [bits/channel use].
    slot_lower : ndarray (N,)
        Best feasible values of the slot problems found (so ``slot_values - slot_lower``
        is each slot's branch-and-bound gap).
    boxes : int
        Boxes examined by all branch and bounds.
    wall_time : float
        [s].
    options : BoundOptions
        The arguments of the call.
    dual_value : float
        The bound of steps 1-3 (before the pivot search and the zero certificate).
    lam_tried : tuple of float
        Every multiplier λ [1/W] the search certified a bound at.
    zero_certificate : bool
        True when the value 0 was certified by a zero certificate.
    pivot : PivotResult or None
        The pivot search's result, when it ran.
    slot_points : ndarray (N, 3) or None
        Each slot's best feasible point of its slot problem, x [m], y [m], P [W] (x, y NaN
        and P 0 where none was found); a primal search can start from these.
    """

    value: float
    status: str
    lam: float
    slot_values: np.ndarray = field(repr=False)
    slot_lower: np.ndarray = field(repr=False)
    boxes: int
    wall_time: float
    message: str = ""
    scenario: Scenario | None = field(default=None, repr=False)
    options: BoundOptions = field(default_factory=BoundOptions, repr=False)
    dual_value: float = math.nan
    lam_tried: tuple = ()
    zero_certificate: bool = False
    pivot: PivotResult | None = field(default=None, repr=False)
    slot_points: np.ndarray | None = field(default=None, repr=False)

    @property
    def params(self) -> dict:
        """The options and what the search did, as one plain dict (the form of
        :meth:`to_dict`'s ``params``)."""
        o = self.options
        out = dict(rtol=o.rtol, atol=o.atol, lam_iters=o.lam_iters, max_boxes=o.max_boxes,
                   max_rounds=o.max_rounds, feas_tol=o.feas_tol, lam_given=o.lam, coarse_rtol=o.coarse_rtol,
                   lam_tried=list(self.lam_tried), pivot_evals=o.pivot_evals, pivot_rtol=o.pivot_rtol,
                   dual_value=self.dual_value, time_limit=o.time_limit, work_limit=o.work_limit)
        if self.zero_certificate:
            out["zero_certificate"] = True
        if self.pivot is not None:
            out.update(pivot_slot=self.pivot.slot, pivot_value=self.pivot.value, pivot_cells=self.pivot.cells,
                       pivot_evaluated=self.pivot.evaluated)
        return out

    def to_dict(self) -> dict:
        return {
            "value": self.value, "status": self.status, "message": self.message,
            "lam": self.lam, "boxes": self.boxes, "wall_time": self.wall_time,
            "params": self.params,
            "slot_values": [float(v) for v in self.slot_values],
            "slot_lower": [float(v) for v in self.slot_lower],
        }


def upper_bound(
    scenario: Scenario,
    *,
    rtol: float = 2e-5,
    atol: float = 1e-7,
    lam: float | None = None,
    lam_iters: int = 16,
    max_boxes: int = 4_000_000,
    max_rounds: int = 200,
    feas_tol: float = FEAS_TOL,
    pivot_evals: int = 384,
    time_limit: float | None = None,
    work_limit: int | None = WORK_LIMIT,
) -> Bound:
    """A certified upper bound on the optimal AESR of problem (7) [bits/channel use].

    Parameters
    ----------
    scenario : Scenario
    rtol, atol : float
        Each slot's branch and bound stops when its bound is within
        ``atol + rtol * |best value found|`` [bits/channel use] of that value.
    lam : float, optional
        Certify at this multiplier of (3a) [1/W] only (no search).
    lam_iters : int
        Bisection steps of the λ search, each a branch and bound at tolerance
        ``max(rtol, COARSE_RTOL)``; the final λ is then certified at ``rtol``.
    max_boxes, max_rounds : int
        Limits of one branch and bound; hitting one leaves a valid, looser bound and
        status ``max_iter``.
    feas_tol : float
        The relative constraint tolerance of the designs the bound must cover
        (:func:`nlpsec.model.check_feasible`'s default, :data:`nlpsec.model.FEAS_TOL`).
    pivot_evals : int
        Cells the pivot search (:func:`nlpsec.relax.pivot.pivot_search`) evaluates (up
        to 3 more: cells are split in four). It runs when two consecutive slots' relaxed
        optima are more than 1.5 moves apart (short flights that turn before reaching
        Bob); 0 turns it off.
    time_limit : float, optional
        Wall-clock limit [s]. When it is spent, the λ search and the pivot search stop
        and each branch and bound counts its open boxes at their box bounds: the value
        is still a valid (looser) bound, with status ``time_limit``. Where it binds, the
        result depends on the machine's speed at that moment.
    work_limit : int or None
        Boxes all branch and bounds may examine together (default :data:`WORK_LIMIT`;
        None: no limit): the same cut as ``time_limit``'s (status ``max_iter``), the same
        on every machine.

    Returns
    -------
    Bound
        ``value`` >= the AESR of every design that passes
        ``check_feasible(scenario, ..., tol=feas_tol)``.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a nlpsec.Scenario, got {type(scenario).__name__}")
    opts = BoundOptions(rtol=rtol, atol=atol, lam=lam, lam_iters=lam_iters, max_boxes=max_boxes,
                        max_rounds=max_rounds, feas_tol=feas_tol, pivot_evals=pivot_evals, time_limit=time_limit,
                        work_limit=work_limit)
    opts.check()
    t0 = time.perf_counter()
    s = Slots.of(scenario, feas_tol)
    settled = _settled_at_once(s, opts, t0)
    if settled is not None:
        return settled
    ceiling = (1.0 - scenario.eps_bob) * rate_ceiling(s) * (1.0 + 1e3 * REL)
    deadline = None if time_limit is None else t0 + float(time_limit)

    def out_of_time() -> bool:
        return deadline is not None and time.perf_counter() > deadline

    limits = dict(atol=atol, max_boxes=max_boxes, max_rounds=max_rounds, deadline=deadline)
    work = _Work(work_limit)
    evals = _lambda_search(s, opts, limits, lambda: out_of_time() or work.spent(), work)
    finite = [k for k in evals if math.isfinite(evals[k][0])] or list(evals)
    best_lam, best_tol = min(finite, key=lambda k: evals[k][0])
    value, bb = evals[best_lam, best_tol]
    boxes = work.boxes
    closed = bb.closed
    common = dict(options=opts, dual_value=float(value), lam_tried=tuple(sorted({k[0] for k in evals})),
                  scenario=scenario)
    if (0.0 < value <= ZERO_TRY and not out_of_time() and not work.spent()
            and rate_never_positive(s, deadline=deadline)):
        # the bound is its rounding margins only: certify that no reachable point has a
        # positive rate at any power, and the bound is exactly 0
        n = scenario.N
        return Bound(
            value=0.0, status="optimal", lam=float(best_lam), slot_values=np.zeros(n), slot_lower=bb.lower,
            boxes=int(boxes), wall_time=time.perf_counter() - t0, zero_certificate=True,
            message="no reachable point has a positive rate at any power: every design has AESR 0", **common,
        )
    stopped = out_of_time() or work.spent()
    pivot = pivot_slot(s, bb) if pivot_evals and math.isfinite(value) and not stopped else None
    pv = None
    if pivot is not None:
        pv = pivot_search(s, best_lam, pivot, scenario.eps_bob, pivot_evals, bb.upper,
                          PIVOT_WINDOW, rtol=opts.pivot_rtol, box_budget=work.left(), **limits)
        work.add(pv.boxes)
        closed = closed and not ((out_of_time() or work.spent()) and pv.evaluated < pivot_evals)
        boxes = work.boxes
        closed = closed and pv.closed
        value = min(value, pv.value)
    value = min(value, ceiling)   # every rate is below it: valid whatever the search found
    status, message = _status(value, out_of_time(), work.spent() and not closed, closed, opts, len(evals), pv)
    return Bound(
        value=float(value) if math.isfinite(value) else math.inf, status=status, lam=float(best_lam),
        slot_values=bb.upper, slot_lower=bb.lower, boxes=int(boxes), wall_time=time.perf_counter() - t0,
        message=message, pivot=pv, slot_points=np.column_stack([bb.arg_x, bb.arg_y, bb.arg_p]), **common,
    )


def _settled_at_once(s: Slots, opts: BoundOptions, t0: float) -> Bound | None:
    """The bound where the geometry alone settles it, or None: 0 where Eve is at least as
    close as Bob at every reachable point; the ceiling of every rate where Bob and Eve
    (nearly) coincide and it is below ``atol``."""
    scenario, n = s.scenario, s.N
    common = dict(slot_lower=np.zeros(n), boxes=0, scenario=scenario, options=opts)
    if eve_closer_everywhere(s):
        return Bound(value=0.0, status="optimal", lam=0.0, slot_values=np.zeros(n), dual_value=0.0,
                     zero_certificate=True, wall_time=time.perf_counter() - t0,
                     message="Eve is at least as close as Bob at every reachable point: no design has a "
                             "positive rate", **common)
    ceiling = (1.0 - scenario.eps_bob) * rate_ceiling(s) * (1.0 + 1e3 * REL)
    if ceiling <= opts.atol:
        # Bob and Eve (nearly) coincide: no rate exceeds the ceiling anywhere, at any power
        return Bound(value=float(ceiling), status="optimal", lam=0.0, slot_values=np.full(n, ceiling),
                     dual_value=float(ceiling), wall_time=time.perf_counter() - t0,
                     message=f"Bob and Eve are {math.hypot(*(s.eve - s.bob)):.3g} m apart: no design's rate "
                             f"exceeds {ceiling:.3g} bits/channel use", **common)
    return None


class _Work:
    """Boxes examined so far, against an optional limit."""

    def __init__(self, limit: int | None) -> None:
        self.limit, self.boxes = limit, 0

    def add(self, boxes: int) -> None:
        self.boxes += int(boxes)

    def spent(self) -> bool:
        return self.limit is not None and self.boxes >= self.limit

    def left(self) -> int | None:
        return None if self.limit is None else max(self.limit - self.boxes, 0)


def _lambda_search(s: Slots, opts: BoundOptions, limits: dict, stop, work: _Work) -> dict:
    """{(λ, rtol): (dual value, BnBResult)} of every multiplier certified: the bisection
    of step 2 at the coarse tolerance (unless ``opts.lam`` is given, or ``stop()`` says
    the time or the work is spent), then the chosen λ at ``opts.rtol``."""
    evals: dict[tuple[float, float], tuple[float, BnBResult]] = {}
    coarse = opts.coarse_rtol

    def certify(l: float, tol: float):
        if (l, tol) not in evals:
            bb = slot_duals(s, l, rtol=tol, box_budget=work.left(), **limits)
            work.add(bb.boxes)
            evals[l, tol] = (dual_value(s, l, bb.upper, s.scenario.eps_bob), bb)
        return evals[l, tol]

    lam = opts.lam
    if lam is None and opts.lam_iters and not stop() and _budget_slack(s, certify(0.0, coarse)[1]) >= 0.0:
        # the slots' best powers at λ = 0 fit the budget: a subgradient of the dual there
        # is >= 0, so its minimum is at λ = 0 (a bisection would only halve towards it)
        lam = 0.0
    if lam is None:
        # bisection on the sign of a subgradient of the convex dual, P_bar - mean P_n(λ),
        # with P_n(λ) the power of each slot's best point; each step is a valid bound
        a, b = 0.0, lambda_ceiling(s)
        for _ in range(opts.lam_iters):
            if stop():
                break   # every λ tried is a valid bound: stopping early costs tightness only
            mid = 0.5 * (a + b)
            if _budget_slack(s, certify(mid, coarse)[1]) > 0.0:
                b = mid
            else:
                a = mid
        lam = 0.5 * (a + b)
        # the bisection only approaches 0; where no slot gains from any power the
        # minimiser is λ = 0 itself (then the bound is 0 up to the tolerances)
        zero = certify(0.0, coarse)[0]
        if a == 0.0 and (b, coarse) in evals and zero <= evals[b, coarse][0]:
            # every λ tried left power unspent, and λ = 0 bounds no worse than the
            # smallest of them: where the budget barely binds the dual is steep near 0,
            # and the bisection's midpoint, half of that λ, would be certified instead
            lam = 0.0
    certify(lam, opts.rtol)
    return evals


def _budget_slack(s: Slots, bb: BnBResult) -> float:
    """P_bar - mean_n P_n [W], P_n the power of slot n's best point in ``bb``: a
    subgradient of the dual at ``bb``'s λ, whose sign steers the λ search."""
    return s.p_avg - float(np.mean(bb.arg_p))


def _status(value: float, out_of_time: bool, out_of_work: bool, closed: bool, opts: BoundOptions, n_lam: int,
            pv: PivotResult | None) -> tuple[str, str]:
    """The bound's status and message."""
    if not math.isfinite(value):
        return "solver_error", "a non-finite bound appeared"
    if out_of_time:
        return "time_limit", f"the time limit of {opts.time_limit:g} s was spent; the bound is valid but looser"
    if out_of_work:
        return "max_iter", f"the work limit of {opts.work_limit} boxes was spent; the bound is valid but looser"
    if not closed:
        return "max_iter", "a branch and bound hit max_boxes or max_rounds; the bound is valid but looser"
    return "optimal", f"{n_lam} multipliers tried" + (
        f"; pivot slot {pv.slot}: {pv.evaluated} cells evaluated" if pv is not None else "")
