"""Feasible designs built from what the relaxation knows: the global backend's primal
heuristics (:mod:`nlpsec.backends.globalopt`), and starts for any local method.

numpy and the exact model only (and Clarabel for :func:`project_path`): no local solver
is called here. Every function returns a design that passed
:func:`nlpsec.model.check_feasible`, or None.
"""

from __future__ import annotations

import numpy as np

from .knapsack import max_plus
from .model import FEAS_TOL, check_feasible, secrecy_rates
from .scenario import Scenario
from .trajectories import along_polyline

__all__ = ["via_point_design", "budget_power", "priced_power", "best_power", "dual_pruned_power", "feasible_blend",
           "project_path"]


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
    those with a positive rate), in that order (equal rates in slot order), until the
    budget N * P_bar is spent (the last one gets the remainder). Feasible for (3a), (3b) by construction."""
    s = scenario
    N = s.N
    rate = secrecy_rates(s, trajectory, np.full(N, s.p_max), clip=False)
    budget = N * s.p_avg
    P = np.zeros(N)
    for n in np.argsort(-rate, kind="stable"):
        if rate[n] <= 0 or budget <= 0:
            break
        P[n] = min(s.p_max, budget)
        budget -= P[n]
    return P


def priced_power(scenario: Scenario, trajectory, lam: float, points: int = 401) -> np.ndarray:
    """Powers [W] for a fixed trajectory at the price ``lam`` [1/W] of the budget (3a):
    each slot's power maximises its bracket of (4) less λP over ``points`` powers in
    [0, P_max] (0 where no power earns more than it costs), the relaxation's own
    allocation; where that spends more than the budget N P_bar, the slots that earn least
    per watt are switched off, the last one kept at what is left. Feasible for (3a),
    (3b) by construction.

    Why: the NLP and :func:`budget_power` put P_max or Ipopt's powers where a weak link
    earns most at a lower power in more slots, or in fewer; the dual's ranking is what
    the bound itself pays for."""
    s = scenario
    grid = np.linspace(0.0, s.p_max, points)
    q = np.asarray(trajectory, float)
    rate = np.stack([secrecy_rates(s, q, np.full(s.N, p), clip=False) for p in grid], axis=1)
    value = rate - lam * grid[None, :]
    k = np.argmax(value, axis=1)
    P = np.where(value[np.arange(s.N), k] > 0.0, grid[k], 0.0)
    budget = s.N * s.p_avg
    if P.sum() > budget:
        earned = rate[np.arange(s.N), k]
        per_watt = np.where(P > 0, earned / np.where(P > 0, P, 1.0), -np.inf)
        keep = np.zeros(s.N)
        for n in np.argsort(-per_watt, kind="stable"):
            if P[n] <= 0 or budget <= 0:
                break
            keep[n] = min(P[n], budget)
            budget -= keep[n]
        P = keep
    return np.minimum(P, s.p_max)


def best_power(scenario: Scenario, trajectory, levels: int = 200) -> np.ndarray:
    """The best powers [W] for a fixed trajectory on the grid P = j P_max / ``levels``
    (j = 0..levels): the largest Σ_n [R_n(P_n)]^+ of eq. (4) with the budget (3a) kept
    exactly, by a knapsack over the slots (:func:`nlpsec.knapsack.max_plus`). Feasible for
    (3a), (3b) by construction.

    Why: on a fixed trajectory the problem is a knapsack of energy, and a weak link's
    best use of it (one slot at P_max and none else, say) is not a local search's; this
    is the exact optimum up to the grid, and against the Lagrangian at the same
    trajectory it shows how much the budget's dual leaves open there."""
    s = scenario
    q = np.asarray(trajectory, float)
    grid = np.arange(levels + 1) * (s.p_max / levels)
    rate = np.stack([secrecy_rates(s, q, np.full(s.N, p)) for p in grid], axis=1)   # [.]^+
    on = np.flatnonzero(rate.max(axis=1) > 0.0)
    P = np.zeros(s.N)
    if on.size == 0:
        return P
    budget = int(np.floor(s.N * s.p_avg / (s.p_max / levels) * (1.0 - 1e-12)))
    _, choice = max_plus(rate[on], min(budget, on.size * levels), keep=True)
    P[on] = grid[choice]
    return np.minimum(P, s.p_max)


def dual_pruned_power(scenario: Scenario, trajectory, power, lam: float) -> np.ndarray | None:
    """Powers [W] with the slots switched off that the Lagrangian of (3a) at ``lam``
    [1/W] rejects, R_n(P_n) - λ P_n < 0 (a slot that costs more power than it earns at
    the bound's price), their power spread over the other transmitting slots in
    proportion (capped at P_max). None when no slot is rejected.

    Ipopt cannot make this move: P = 0 is a KKT point of every slot (the dispersion
    slope), and a transmitting slot stays on, even one that spends more of the budget
    than it earns."""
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


def feasible_blend(scenario: Scenario, path: np.ndarray, anchor: np.ndarray):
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


def project_path(scenario: Scenario, path, tol: float = FEAS_TOL) -> np.ndarray | None:
    """The trajectory nearest ``path`` [m] (least squares over all slots) with
    q[1] = q_start, q[N] = q_end and every move at most v_max dt: a convex QP with one
    second-order cone per move (each given a margin of up to 1e-7 of a move), solved by
    Clarabel. Returned only if it passes :func:`nlpsec.check_feasible` at ``tol`` (Clarabel's
    tolerance can exceed the margin on paths far from any feasible one); None otherwise,
    and when Clarabel fails (it reports such far-off paths infeasible). When q_start and q_end are N - 1 full moves apart the
    straight flight at v_max is the only trajectory, and is returned.

    Why not :func:`feasible_blend`: the chain's best path moves up to about (1 + 1e-3)
    v_max dt, and when the anchor flies at full speed too, every blend but the anchor
    itself is too fast, while the projection keeps the path's shape."""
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
