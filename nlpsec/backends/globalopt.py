"""Backend ``"global"``: a design of problem (7) (``P1``) with a certified upper bound.

The method is branch and bound on our own relaxation, with the NLP as its primal search:

1. **Bound**: :func:`nlpsec.upper_bound` (reachable sets, the dual of (3a), per-slot
   branch and bound, the pivot search for short flights). Its value bounds the AESR of
   every design that passes :func:`nlpsec.check_feasible`; it is exactly 0.0 where Eve
   is at least as close as Bob at every reachable point.
2. **Primal**: the NLP backend's multi-start and local search (:mod:`.nlp`), the SCA
   backend's design (:mod:`.sca`) refined by Ipopt, plus starts
   built from what the bound knows: for each of the slots whose relaxed optimum is best,
   a trajectory through that slot's best point (straight at constant speed from q_start
   and on to q_end: feasible because the point lies in the slot's reachable set), with
   the power budget spent on the slots of positive rate, each evaluated as it is and
   refined by Ipopt from there. A zero-power design is always a candidate. And a move
   Ipopt cannot make: switch off the slots that the bound's price of power λ rejects
   (:func:`dual_pruned_power`) and re-solve from there. Every
   candidate is compared by the exact AESR on a point that passed the feasibility
   check, and the best is kept, so the result is never below any point it saw or
   ``init``.
3. **Chain relaxation** (:class:`nlpsec.chain.ChainRelaxation`) while the gap is open and
   time is left: dynamic programming over cells of the slots' reachable sets, pruned by
   the incumbent and refined where the best chains go. It runs at its own multiplier λ,
   the one whose Lagrangian bound is smallest at the best design's trajectory
   (:func:`nlpsec.chain.design_lambda`) and at the trajectories the NLP flies for the
   budgets of the two allocations at that λ's kink (:func:`nlpsec.chain.split_allocations`,
   :func:`_fitted_design`): the chain's bound is at least the largest Lagrangian over
   all trajectories. Each slot's cells lie in a frame along the best design's motion.
   Its best chain seeds another Ipopt start.

The status is ``optimal`` iff upper_bound - aesr <= max(tol * upper_bound, atol), else
``time_limit`` with the best design and bound found; ``certified_gap`` is
(upper_bound - aesr) / upper_bound, or 0.0 when upper_bound <= atol.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from ..model import aesr as exact_aesr
from ..model import check_feasible, secrecy_rates
from ..scenario import Scenario
from ..solution import SOLUTION_PRESENT, Solution
from ..trajectories import along_polyline, line_segment
from ._common import check_init, merge_options

__all__ = ["solve", "via_point_design", "budget_power", "dual_pruned_power"]

log = logging.getLogger(__name__)

#: Fractions of ``time_limit`` by which the first bound and the multi-start must end.
BOUND_SHARE = 0.5
SEARCH_SHARE = 0.8
#: Fraction of ``time_limit`` kept back from the chain relaxation: its last round runs
#: past its own limit (0.6 s at 55k cells on issue 10's T = 67 s geometry; with 3 % one
#: of 50 random geometries ended at 60.58 s of 60).
CHAIN_RESERVE = 0.05
#: The chain runs in calls of this fraction of ``time_limit`` (at least 6 of its last
#: DPs: a call starts with one and must leave room for splits and the next), each followed
#: by an Ipopt start from its best path when that path is new.
CHAIN_SLICE = 0.25
#: The chain's cells get this share of ``tol`` as their branch-and-bound tolerance.
CELL_TOL_SHARE = 0.25

_DEFAULTS = {"tol": 1e-3, "atol": 1e-5, "time_limit": 60.0, "chain": True, "seeds": 4,
             "sca": True, "bound_options": None, "bound": None}


def via_point_design(scenario: Scenario, k: int, point) -> tuple[np.ndarray, np.ndarray] | None:
    """A feasible design through ``point`` [m] at 0-based slot ``k``: straight lines at
    constant speed q_start -> point (k moves) -> q_end (N-1-k moves), power from
    :func:`budget_power`. ``point`` is first moved into slot k's reachable set by
    alternating projections; None when that fails or the design fails the check."""
    s = scenario
    N = s.N
    if not 0 <= k < N:
        raise ValueError(f"k must be a slot index in [0, {N - 1}], got {k}")
    qs, qe = np.asarray(s.q_start, float), np.asarray(s.q_end, float)
    w = np.asarray(point, dtype=float)
    if not np.all(np.isfinite(w)):
        return None
    for _ in range(50):
        moved = False
        for c, r in ((qs, k * s.step), (qe, (N - 1 - k) * s.step)):
            d = float(np.hypot(*(w - c)))
            if d > r:
                w = c + (w - c) * (r / d) * (1 - 1e-12) if d > 0 else c.copy()
                moved = True
        if not moved:
            break
    t_out = np.linspace(0.0, 1.0, k + 1)[:, None]
    t_back = np.linspace(0.0, 1.0, N - k)[1:, None]
    q = np.vstack([qs + t_out * (w - qs), w + t_back * (qe - w)])
    P = budget_power(s, q)
    if not check_feasible(s, q, P).ok:
        return None
    return q, P


def budget_power(scenario: Scenario, trajectory) -> np.ndarray:
    """Powers [W] for a fixed trajectory: P_max on the slots of best rate at P_max (only
    those with a positive rate), in that order, until the budget N * P_bar is spent
    (the last one gets the remainder). Feasible for (3a), (3b) by construction."""
    s = scenario
    N = s.N
    rate = secrecy_rates(s, trajectory, np.full(N, s.p_max), clip=False)
    budget = N * s.p_avg
    P = np.zeros(N)
    for n in np.argsort(-rate):
        if rate[n] <= 0 or budget <= 0:
            break
        P[n] = min(s.p_max, budget)
        budget -= P[n]
    return P


def dual_pruned_power(scenario: Scenario, trajectory, power, lam: float) -> np.ndarray | None:
    """Powers [W] with the slots switched off that the Lagrangian of (3a) at ``lam``
    [1/W] rejects, R_n(P_n) - λ P_n < 0 (a slot that costs more power than it earns at
    the bound's price), their power spread over the other transmitting slots in
    proportion (capped at P_max). None when no slot is rejected.

    Ipopt cannot make this move: P = 0 is a KKT point of every slot (the dispersion
    slope), and a transmitting slot stays on. Measured on a random geometry (T = 62 s,
    L = 100): the 32-start NLP powers 4 slots at 34-51 mW that this rejects."""
    q = np.asarray(trajectory, float)
    P = np.asarray(power, float)
    rate = secrecy_rates(scenario, q, P, clip=False)
    off = (P > 0) & (rate - lam * P < 0)
    if not np.any(off):
        return None
    new = np.where(off, 0.0, P)
    on = new > 0
    if not np.any(on):
        return new
    freed = float(P[off].sum())
    for _ in range(20):   # spread, capping at P_max, until nothing is left to spread
        room = np.where(on, scenario.p_max - new, 0.0)
        weight = np.where(room > 0, new, 0.0)
        if freed <= 1e-15 * scenario.p_max or weight.sum() <= 0:
            break
        add = np.minimum(freed * weight / weight.sum(), room)
        new = new + add
        freed -= float(add.sum())
    return np.minimum(new, scenario.p_max)


def _feasible_blend(scenario: Scenario, path: np.ndarray, anchor: np.ndarray):
    """The point nearest ``path`` on the segment to the feasible trajectory ``anchor``
    that passes the mobility check: (1 - θ) path + θ anchor with the smallest θ found by
    bisection (θ = 1 is feasible). Positions only; None if even θ = 1 fails."""
    ok = lambda q: check_feasible(scenario, q, np.zeros(scenario.N)).ok
    path = np.array(path, dtype=float)
    path[0], path[-1] = scenario.q_start, scenario.q_end
    if ok(path):
        return path
    if not ok(anchor):
        return None
    lo, hi = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if ok((1 - mid) * path + mid * anchor):
            hi = mid
        else:
            lo = mid
    return (1 - hi) * path + hi * anchor


def project_path(scenario: Scenario, path, tol: float = 1e-6) -> np.ndarray | None:
    """The trajectory nearest ``path`` [m] (least squares over all slots) with
    q[1] = q_start, q[N] = q_end and every move at most v_max dt: a convex QP with one
    second-order cone per move (each given a margin of up to 1e-7 of a move), solved by
    Clarabel. Returned only if it passes :func:`nlpsec.check_feasible` at ``tol`` (Clarabel's
    tolerance can exceed the margin: a reviewer's far-off paths, 1e4 moves of noise, came
    back up to 4e-5 too fast); None otherwise, and when Clarabel fails (it reports such
    far-off paths infeasible). When q_start and q_end are N - 1 full moves apart the
    straight flight at v_max is the only trajectory, and is returned.

    Why not :func:`_feasible_blend`: the chain's best path moves up to about (1 + 1e-3)
    v_max dt, and when the anchor flies at full speed too, every blend but the anchor
    itself is too fast. Measured on the geometry study's geometry 47 (seed 0, T = 50 s,
    L = 400): the blend gave 0.004469 (the anchor's value), this projection of the same
    path 0.004623, 0.5 % below the chain's bound there."""
    import clarabel
    import scipy.sparse as sp

    s = scenario
    p = np.array(path, dtype=float)
    p[0], p[-1] = s.q_start, s.q_end
    N, D = p.shape[0], s.step
    if N < 2:
        return p
    # the cones' margin, below the reach's own slack (at exactly full reach the margin
    # would make the QP infeasible: the straight flight is then the answer)
    slack = 1.0 - float(np.linalg.norm(np.subtract(s.q_end, s.q_start))) / ((N - 1) * D)
    if slack <= 1e-9:
        line = along_polyline([s.q_start, s.q_end], np.linspace(0.0, (N - 1) * D, N))
        line[-1] = s.q_end
        return line if check_feasible(s, line, np.zeros(N), tol=tol).ok else None
    margin = min(1e-7, 0.5 * slack)
    # unknowns u = (q - p) / D, interleaved (x, y) per slot; Clarabel's form A u + z = b
    n2 = 2 * N
    rows_eq = sp.csc_matrix((np.ones(4), ([0, 1, 2, 3], [0, 1, n2 - 2, n2 - 1])), shape=(4, n2))
    m = N - 1
    r, c, v = [], [], []
    for axis in (0, 1):   # z = (1, d + u[n+1] - u[n]): rows 3k+1+axis
        row = 3 * np.arange(m) + 1 + axis
        r += [row, row]
        c += [2 * np.arange(1, N) + axis, 2 * np.arange(m) + axis]
        v += [-np.ones(m), np.ones(m)]
    A_soc = sp.csc_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))), shape=(3 * m, n2))
    b_soc = np.zeros(3 * m)
    b_soc[0::3] = 1.0 - margin
    d = np.diff(p, axis=0) / D
    b_soc[1::3], b_soc[2::3] = d[:, 0], d[:, 1]
    A = sp.vstack([rows_eq, A_soc]).tocsc()
    b = np.concatenate([np.zeros(4), b_soc])
    cones = [clarabel.ZeroConeT(4)] + [clarabel.SecondOrderConeT(3)] * m
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    sol = clarabel.DefaultSolver(sp.identity(n2, format="csc") * 2.0, np.zeros(n2), A, b, cones, settings).solve()
    if str(sol.status) not in ("Solved", "SolverStatus.Solved"):
        return None
    q = p + D * np.asarray(sol.x).reshape(N, 2)
    q[0], q[-1] = s.q_start, s.q_end
    if not np.all(np.isfinite(q)) or not check_feasible(s, q, np.zeros(N), tol=tol).ok:
        return None
    return q


def _fitted_design(scenario: Scenario, trajectory, power, seed: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The NLP's design (trajectory [m], powers [W]) for the budget that ``power`` [W]
    spends (its mean, capped at P_max): one multi-start of the NLP backend with
    ``starts=1`` and ``init`` = (``trajectory``, ``power`` scaled down to the budget
    where rounding put it above), i.e. two Ipopt starts and the local search; None when
    that budget is no scenario (0 W) or the NLP finds no feasible point. Its trajectory
    chooses the chain's λ (:func:`nlpsec.chain.design_lambda`); the design is feasible
    for that budget only, and a candidate where that budget is at most P_bar."""
    mean = float(np.mean(power))
    if not mean > 0:
        return None
    try:
        other = scenario.replace(p_avg_dbm=min(10.0 * math.log10(mean / 1e-3), scenario.p_max_dbm))
    except ValueError:
        return None
    P = np.asarray(power, float) * min(1.0, other.p_avg / mean)
    r = _solve_nlp(other, starts=1, seed=seed, workers=1, init=(trajectory, P))
    return (r.trajectory, r.power) if r.status in SOLUTION_PRESENT else None


def _solve_nlp(scenario: Scenario, **kwargs) -> Solution:
    """The NLP backend through the package facade (its public contract)."""
    from .. import solve as facade

    return facade(scenario, backend="nlp", **kwargs)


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
        ``tol`` (relative, default 1e-3) and ``atol`` (bits/channel use, default 1e-5):
        the run stops with status ``optimal`` once upper_bound - aesr <=
        max(tol * upper_bound, atol). ``time_limit`` [s] (default 60) covers the whole
        run: the first bound gets up to half of it (``BOUND_SHARE``; a looser but valid
        bound when it is cut), the multi-start stops taking new starts at
        ``SEARCH_SHARE`` of it, and the SCA, the seeded starts, the NLP solves that
        choose the chain's λ (:func:`_fitted_design`) and the chain relaxation run while
        it lasts (an Ipopt solve starts only if the longest one so far still fits, those
        for λ only if it also leaves the chain's reserve); then the status is
        ``time_limit``. ``chain`` (default
        True) turns the chain relaxation on; ``sca`` (default True) adds the paper's
        Algorithm 1 (backend ``"sca"``) and Ipopt from its design to the primal search;
        ``seeds`` (default 4): how many of the
        relaxation's best slots seed a start; ``bound_options``: a dict passed to
        :func:`nlpsec.upper_bound` (with the chain on, its pivot search is off unless
        ``pivot_evals`` is given: the chain's bound supersedes it); ``bound``: a :class:`nlpsec.Bound` already computed
        for this scenario (at the default ``feas_tol``), used as the first bound instead
        of computing it (the harness computes each case's bound once).

    Returns
    -------
    Solution
        With ``upper_bound`` and ``certified_gap`` set, backend ``"global"``.
    """
    from .. import upper_bound  # the package facade, imported late
    from ..bound import _lambda_ceiling, _Slots
    from ..chain import ChainRelaxation, design_lambda, split_allocations
    from ..parallel import default_workers

    if scheme_trajectory is not None or scheme != "jtpo":
        raise ValueError(f"backend 'global' certifies the joint problem only: scheme must be 'jtpo', got {scheme!r}")
    opts = merge_options("global", options, _DEFAULTS, starts)
    tol, atol, limit = opts["tol"], opts["atol"], opts["time_limit"]
    for name, value in (("tol", tol), ("atol", atol)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 <= value < 1):
            raise ValueError(f"{name} must be a number in [0, 1), got {value!r}")
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not (limit > 0 and math.isfinite(limit)):
        raise ValueError(f"time_limit must be a finite number of seconds > 0, got {limit!r}")
    if isinstance(opts["seeds"], bool) or not isinstance(opts["seeds"], int) or opts["seeds"] < 0:
        raise ValueError(f"seeds must be an integer >= 0, got {opts['seeds']!r}")
    bound_options = dict(opts["bound_options"] or {})
    user = check_init(scenario, init)
    t0 = time.perf_counter()
    deadline = t0 + limit

    given = opts["bound"]
    if given is not None:
        from ..bound import Bound

        if not isinstance(given, Bound) or given.scenario != scenario:
            raise ValueError("bound must be a nlpsec.Bound computed for this scenario (upper_bound(scenario))")
        if given.params.get("feas_tol", 1e-6) != bound_options.get("feas_tol", 1e-6):
            raise ValueError("bound was computed at another feas_tol than bound_options asks for")
    bound_options.setdefault("time_limit", BOUND_SHARE * limit)
    if opts["chain"]:
        # the chain couples the slots along the whole path and ends below the pivot
        # search's bound wherever that one runs (the paper's T = 30 to 42 s: 0.4-8.5 %
        # lower), which costs 4-11 s there; with the chain on, the first bound skips it
        bound_options.setdefault("pivot_evals", 0)
    bound = given if given is not None else upper_bound(scenario, **bound_options)
    ub = bound.value
    # candidates are checked at the bound's own tolerance, so the bound covers each of them
    feas_tol = min(float(bound_options.get("feas_tol", 1e-6)), 1e-6)
    log.info("global: first bound %.6f (%s) in %.2f s", ub, bound.status, bound.wall_time)

    cands: list[tuple[float, np.ndarray, np.ndarray, str]] = []

    def consider(q, P, how: str) -> None:
        if q is None or P is None:
            return
        q, P = np.asarray(q, float), np.maximum(np.asarray(P, float), 0.0)
        if check_feasible(scenario, q, P, tol=feas_tol).ok:   # the designs the bound covers
            cands.append((exact_aesr(scenario, q, P), q, P, how))

    def best_value() -> float:
        return max((c[0] for c in cands), default=-math.inf)

    def closed() -> bool:   # a failed (infinite) bound never closes the gap
        return math.isfinite(ub) and ub - best_value() <= max(tol * ub, atol)

    consider(line_segment(scenario), np.zeros(scenario.N), "zero power")
    if user is not None:
        consider(*user, "init")
    longest = [0.0]   # the longest single Ipopt refinement so far [s]

    def fits() -> bool:
        return time.perf_counter() + longest[0] < deadline

    def ipopt_from(q, P):
        t = time.perf_counter()
        r = _solve_nlp(scenario, starts=1, seed=seed, workers=1, init=(q, P))
        longest[0] = max(longest[0], time.perf_counter() - t)
        return r

    def refine_from(q, P, how: str) -> None:
        consider(q, P, how)
        if fits():
            r = ipopt_from(q, P)
            consider(r.trajectory, r.power, how + " + ipopt")

    search_end = t0 + SEARCH_SHARE * limit

    def search_callback(r) -> bool:   # the user's callback, and the time limit
        return bool(callback is not None and callback(r)) or time.perf_counter() > search_end

    nlp_sol = None
    if not closed():
        nlp_sol = _solve_nlp(scenario, starts=starts, seed=seed, workers=workers, init=init,
                             callback=search_callback)
        consider(nlp_sol.trajectory, nlp_sol.power, "nlp multi-start")
        log.info("global: nlp multi-start %.6f, bound %.6f", best_value(), ub)
        # the first estimate of one Ipopt refinement: the longest start of the multi-start
        longest[0] = max([longest[0], *(r.wall_time for r in nlp_sol.starts)])
    if not closed() and opts["sca"] and fits():
        # the paper's Algorithm 1 lands elsewhere than Ipopt's starts on some geometries
        # (a random one: SCA 0.0292 where the 32-start NLP found 0.0119)
        from .. import solve as facade

        r = facade(scenario, backend="sca", seed=seed, workers=1)
        if r.trajectory is not None:
            refine_from(r.trajectory, r.power, "sca")

    # the bound's price of power rejects slots the local optima keep on: cheap (no
    # solver) on every candidate; Ipopt then refines the best of them while time is left
    for _ in range(3):
        if closed():
            break
        value0 = best_value()
        for c in list(cands):
            P1 = dual_pruned_power(scenario, c[1], c[2], bound.lam)
            if P1 is not None:
                consider(c[1], P1, c[3] + ", dual-pruned")
        value1, q1, P1, how1 = max(cands, key=lambda c: c[0])
        if value1 > value0 and not closed() and fits():
            r = ipopt_from(q1, P1)
            consider(r.trajectory, r.power, how1 + " + ipopt")
        if best_value() <= value0:
            break

    # starts from the relaxation: the best slots' relaxed optima as via points
    pts = bound.slot_points
    if not closed() and pts is not None and opts["seeds"]:
        order = np.argsort(-np.nan_to_num(bound.slot_lower, nan=-np.inf))
        for k in order[: opts["seeds"]]:
            if not np.isfinite(bound.slot_lower[k]) or bound.slot_lower[k] <= 0:
                continue
            if not fits():
                break
            d = via_point_design(scenario, int(k), pts[k, :2])
            if d is not None:
                refine_from(*d, f"via slot {k}")

    chain_state = None
    lam_chain = bound.lam
    if opts["chain"] and not closed() and time.perf_counter() < deadline and math.isfinite(ub):
        # the chain's own multiplier: the one whose Lagrangian bound is smallest at the best
        # design's trajectory (its floor there; the first bound's λ suits independent slots)
        inc0, q0 = max(cands, key=lambda c: c[0])[:2]
        if inc0 > 0:
            hi = _lambda_ceiling(_Slots.of(scenario, feas_tol))
            lam_chain = design_lambda(scenario, q0, lam_hi=hi)
            # and at the trajectories fitted to the allocations on either side of that λ's
            # kink: the chain's floor is the largest Lagrangian over every trajectory
            # (each an NLP solve, within the chain's share of the time; its designs are
            # candidates too: the one of a budget below P_bar as it is, and each
            # trajectory with the budget's powers)
            fitted = []
            for P in split_allocations(scenario, q0, lam_chain):
                if time.perf_counter() + longest[0] >= deadline - CHAIN_RESERVE * limit:
                    break
                t = time.perf_counter()
                d = _fitted_design(scenario, q0, P, seed)
                longest[0] = max(longest[0], time.perf_counter() - t)
                if d is not None:
                    fitted.append(d[0])
                    consider(*d, "fitted to a split allocation")
                    consider(d[0], budget_power(scenario, d[0]), "fitted to a split allocation, budget power")
            if fitted:
                lam_chain = design_lambda(scenario, q0, lam_hi=hi, others=fitted)
        log.info("global: chain at λ = %.6g (the first bound's: %.6g)", lam_chain, bound.lam)
        # cells in frames along that trajectory's motion (thin along it, long across)
        # cells valued to CELL_TOL_SHARE of tol: their looseness adds at most that to the
        # chain's relative value (T = 42 s, L = 400: the chain alone 11.9 s at 1e-4, 9.1 s at 3e-4)
        chain = ChainRelaxation(scenario, lam_chain, feas_tol=bound.params.get("feas_tol", 1e-6),
                                cell_rtol=max(CELL_TOL_SHARE * tol, 1e-6),
                                deadline=deadline - CHAIN_RESERVE * limit, along=q0 if inc0 > 0 else None,
                                threads=2 if workers != 1 and default_workers() >= 2 else 1)
        seeded = None   # the chain path last given to Ipopt
        while not closed():
            inc = max(best_value(), 0.0)
            target = max(inc / (1.0 - tol), inc + atol) * (1 - 1e-9)   # closes the gap
            # a reserve for the round that ends after the limit (its chain DP) and the result
            left = deadline - time.perf_counter() - CHAIN_RESERVE * limit
            if left <= 0:
                break
            # in slices, so that the chain's best path seeds Ipopt while time is left (issue
            # 10's T = 87 s geometry: 0.002049 from one 50 s call, 0.002232 with a seed)
            rounds = chain.rounds
            chain_state = chain.refine(inc, target=target, useful_below=ub, horizon=left,
                                       time_limit=min(left, max(CHAIN_SLICE * limit, 6.0 * chain.last_dp)))
            ub = min(ub, chain_state.value)
            log.info("global: chain bound %.6f, incumbent %.6f, cells %d (%s)", ub, inc, chain_state.cells,
                     chain_state.reason)
            path = chain_state.path
            if (path is not None and (seeded is None or not np.array_equal(path, seeded))
                    and not closed() and fits()):
                seeded = path
                q = project_path(scenario, path, tol=feas_tol)
                if q is None:
                    q = _feasible_blend(scenario, path, max(cands, key=lambda c: c[0])[1])
                if q is not None:
                    refine_from(q, budget_power(scenario, q), "chain path")
            if chain_state.reason != "time" or chain.rounds == rounds:
                break   # the chain is done (or not even one round fits): the bound so far stands

    value, q, P, how = max(cands, key=lambda c: c[0])
    if math.isfinite(ub) and ub < value - atol:
        # a certified bound below a design it covers: a bug of ours, never a 0 % gap
        status, ub_out, gap_out = "solver_error", None, None
        message = f"best design from {how}; the bound {ub:.6g} is below its AESR {value:.6g} (a bug: please report)"
    elif math.isfinite(ub):
        gap = 0.0 if ub <= atol else max((ub - value) / ub, 0.0)
        status = "optimal" if ub - value <= max(tol * ub, atol) else "time_limit"
        message = (f"best design from {how}; bound {ub:.6g} ({bound.status}"
                   + (f", chain {chain_state.rounds} rounds" if chain_state else "") + ")")
        ub_out, gap_out = float(ub), float(gap)
    else:   # no certificate: the design stands, the status says the bound failed
        status, ub_out, gap_out = "solver_error", None, None
        message = f"best design from {how}; the certified bound failed: {bound.message}"
    sol = Solution.from_design(
        scenario, q, P, status=status, message=message, backend="global", scheme="jtpo", tol=feas_tol,
        wall_time=time.perf_counter() - t0,
        starts=tuple(nlp_sol.starts) if nlp_sol is not None else (),
        n_local_optima=nlp_sol.n_local_optima if nlp_sol is not None else None,
        best_hits=nlp_sol.best_hits if nlp_sol is not None else None,
        info={"bound_status": bound.status, "first_bound": bound.value, "lam": bound.lam, "chain_lam": lam_chain,
              "chain_rounds": chain_state.rounds if chain_state else 0,
              "chain_cells": chain_state.cells if chain_state else 0,
              "candidates": len(cands), "best_from": how},
    )
    return dataclasses.replace(sol, upper_bound=ub_out, certified_gap=gap_out)
