"""The Lagrangian of the average-power budget (3a): the dual's value from slot bounds, and
the heuristics that choose a multiplier λ for the chain relaxation.

For every λ >= 0 [1/W] and every feasible design, mean_n R_n <= λ P_bar + mean_n (R_n - λ P_n),
so with g_n(λ) >= max over slot n's reachable set and 0 <= P <= P_max of [R]^+ - λP,

    AESR* <= (1 - eps_b) [ λ P_bar + mean_n g_n(λ) ]          (:func:`dual_value`).

Any λ gives a valid bound; the choice of λ only affects how tight it is. The rates are
not concave in P for finite L (zero, then a convex rise, then concave), so the dual
bounds the problem with each slot's rate replaced by its concave envelope in P.
"""

from __future__ import annotations

import numpy as np

from ..model import LN2, dispersion_coefficients, distances_sq, rate_bracket
from ..scenario import Scenario
from .slots import REL, Slots

__all__ = ["dual_value", "lambda_ceiling", "rate_grid", "lagrangian", "lagrangian_bound", "design_lambda",
           "split_allocations"]


def dual_value(s: Slots, lam: float, slot_upper: np.ndarray, eps_bob: float) -> float:
    """(1 - eps_b) [λ P_bar + mean_n max(0, g_n)] with outward rounding: the dual's
    bound [bits/channel use] from certified slot values ``slot_upper`` (module docstring)."""
    g = np.maximum(slot_upper, 0.0)
    total = lam * s.p_avg + float(np.mean(g))
    return (1.0 - eps_bob) * total * (1.0 + REL) + REL


def lambda_ceiling(s: Slots) -> float:
    """A λ [1/W] at and above which every slot's best is P = 0 (no transmission).

    R(q, P) <= log2(1 + aP) <= aP / ln2 with a <= xi0 / H^2, so R - λP <= 0 for every
    λ >= xi0 / (H^2 ln 2): the dual's minimiser lies in [0, this].
    """
    return s.xi0 / s.h2 / LN2


def rate_grid(scenario: Scenario, trajectory, points: int) -> tuple[np.ndarray, np.ndarray]:
    """(P, R): ``points`` powers [W] from 0 to P_max and the bracket of (4) at each slot of
    ``trajectory`` and each of them (N, points) [bits/channel use], NaN read as 0."""
    P = np.linspace(0.0, scenario.p_max, points)
    g_b, g_e = (scenario.xi0 * P[None, :] / d[:, None] for d in distances_sq(scenario, trajectory))
    return P, np.nan_to_num(rate_bracket(g_b, g_e, *dispersion_coefficients(scenario)), nan=0.0)


def lagrangian(scenario: Scenario, P: np.ndarray, R: np.ndarray, lam: float) -> float:
    """λ P_bar + (1/N) Σ_n max(0, max_P R_n(P) - λ P) on the grid (P, R) of
    :func:`rate_grid`, λ [1/W]: the Lagrangian of (3a) at one trajectory, without the
    factor 1 - eps_bob [bits/channel use] (a grid value: a heuristic's measure, not a
    certified bound)."""
    return lam * scenario.p_avg + float(np.mean(np.maximum(np.max(R - lam * P, axis=1), 0.0)))


def lagrangian_bound(scenario: Scenario, trajectory, lam: float, *, points: int = 2001) -> float:
    """(1 - eps_bob) times the Lagrangian of (3a) at ``trajectory`` ((N, 2) [m]) and
    multiplier ``lam`` [1/W], on ``points`` powers per slot [bits/channel use]: at least
    the AESR (4) of every design that flies this trajectory within the budget (weak
    duality, up to the grid); what :func:`design_lambda` minimises, less that factor."""
    return (1.0 - scenario.eps_bob) * lagrangian(scenario, *rate_grid(scenario, trajectory, points), lam)


def design_lambda(scenario: Scenario, trajectory, *, lam_hi: float, points: int = 2001,
                  iters: int = 80, others=()) -> float:
    """The multiplier λ [1/W] of (3a) at which the Lagrangian bound *at this trajectory*,
    λ P_bar + (1/N) Σ_n g(q_n), is smallest (g as in the module docstring; the maximum
    over P on a grid of ``points`` powers, a ternary search over [0, ``lam_hi``] of this
    convex function of λ). With ``others`` (more trajectories, each (N, 2) [m]): the λ at
    which the largest of their Lagrangian bounds is smallest (a maximum of convex
    functions, convex too).

    Why: at any λ the chain's bound is at least this value at every feasible trajectory,
    the best one included, so a λ chosen for the per-slot relaxation (which lets the
    slots sit at their sets' tips) can put the chain's floor far above the optimum
    (paper geometry, T = 25 s, L = 400: λ = 2.60 from :func:`nlpsec.upper_bound` gives
    0.1874 at the best design's trajectory, its AESR 0.1729; λ = 1.10 gives 0.1743). And
    the floor is the largest over *all* feasible trajectories: there, at λ = 1.107, the
    trajectory the NLP flies for 11 slots at P_max (0.88 of the budget) has 0.174702,
    above the 1 % line AESR / 0.99 = 0.174664 (on 20,001 powers and times 1 - eps_bob,
    as the AESR, :func:`lagrangian_bound`; the search below leaves that factor out,
    which does not move its minimum); at λ = 1.052, chosen over the design's and the
    fitted trajectories, those give 0.174373 with 11 slots and with 13 alike
    (``benchmarks/lagrangian_floor.py``: Ipopt's trajectories, so lower estimates of the
    floor; :func:`split_allocations` finds the allocations they are fitted to). A
    heuristic choice only: every λ >= 0 gives a valid bound.
    """
    grids = [rate_grid(scenario, q, points) for q in (trajectory, *others)]

    def dual(lam: float) -> float:
        return max(lagrangian(scenario, P, R, lam) for P, R in grids)

    a, b = 0.0, float(lam_hi)
    for _ in range(iters):
        m1, m2 = a + (b - a) / 3, b - (b - a) / 3
        if dual(m1) <= dual(m2):
            b = m2
        else:
            a = m1
    lam = 0.5 * (a + b)
    return 0.0 if dual(0.0) <= dual(lam) else lam


def split_allocations(scenario: Scenario, trajectory, lam: float, *, points: int = 2001,
                      step: float = 1e-4) -> list[np.ndarray]:
    """The powers [W] per slot that maximise the Lagrangian of (3a),
    Σ_n max(0, R_n(P) - λ'P), at this trajectory on ``points`` powers, for λ' [1/W] just
    above and just below ``lam`` (by the relative ``step``: :func:`design_lambda` finds
    its λ far closer than that), in that order, those whose mean power is not the budget
    P_bar (by more than 1e-3 of it: where the Lagrangian is smooth in λ the allocation's
    energy moves with λ continuously and both stay near P_bar; at a kink, some slots'
    powers jump: two mirror slots at once on the paper's T = 25 s, 11 slots at P_max
    and 13) and that send in some slot; empty when ``lam`` is 0.

    Why: where the Lagrangian of one budget constraint bounds a problem whose slot rates
    are not concave in P, its minimum over λ sits at a kink between allocations of
    different energy (one spends less than the budget, the other more; Shapley-Folkman:
    a convex combination of the two meets it). Each is the best allocation of its own energy, and
    a trajectory fitted to that energy (the NLP at that budget) can have a larger
    Lagrangian than the design's own at the same λ, which :func:`design_lambda` should
    then see.
    """
    if lam <= 0:
        return []
    P, R = rate_grid(scenario, trajectory, points)
    out = []
    for lam1 in (lam * (1.0 + step), lam * (1.0 - step)):
        V = R - lam1 * P
        k = np.argmax(V, axis=1)
        alloc = np.where(V[np.arange(V.shape[0]), k] > 0, P[k], 0.0)
        if abs(float(np.mean(alloc)) - scenario.p_avg) > 1e-3 * scenario.p_avg and np.any(alloc > 0):
            out.append(alloc)
    return out
