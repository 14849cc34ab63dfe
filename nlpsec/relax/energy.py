"""The average-power budget (3a) kept exactly: a certified bound for weak links, where
the Lagrangian of (3a) is loose.

Why: the rate of a slot is not concave in its power for finite L (zero, then a convex
rise, then concave), so the Lagrangian dual of (3a) (:mod:`nlpsec.relax.lagrangian`)
bounds the problem with each slot's rate replaced by its concave envelope in P. Where
few slots transmit (a weak link: one slot at P_max and the budget's remainder too little
for another), the dual lets the remainder earn as a fraction of a full slot, and the
bound stays above the optimum by up to that fraction of a slot's rate, whatever the
trajectory relaxation does.

What: split [0, P_max'] into K bins of width Δ = P_max' / K (P_max' = P_max (1 +
feas_tol), :class:`~nlpsec.relax.slots.Slots`), and charge a slot whose power lies in bin
k the amount k. Every design :func:`~nlpsec.model.check_feasible` accepts has P_n in some
bin k_n with k_n Δ <= P_n, so Σ_n k_n <= B = floor(N P_bar' / Δ), P_bar' = P_bar (1 +
feas_tol). With w_n(k) >= max over S_n x bin k of [R]^+ (the branch and bound of
:mod:`nlpsec.relax.bnb` on that power range),

    AESR <= (1 - eps_b) max over Σ k_n <= B of Σ_n w_n(k_n) / N,

a knapsack (:func:`nlpsec.knapsack.max_plus`). The slots stay independent (each q_n in
its own S_n): this closes the budget's gap, not the trajectory's. Each transmitting slot
may get up to Δ of energy for free, so K is raised until the bound stops improving.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..knapsack import max_plus
from .bnb import branch_and_bound
from .slots import REL, Slots

__all__ = ["EnergyBound", "energy_bound"]


@dataclass(frozen=True)
class EnergyBound:
    """:func:`energy_bound`'s result: ``value`` [bits/channel use] bounds the AESR of
    every design that passes ``check_feasible`` at the relaxation's ``feas_tol``;
    ``bins`` K; ``boxes`` examined; ``closed``: every bin's branch and bound closed (when
    False, the value is still valid, looser)."""

    value: float
    bins: int
    boxes: int
    closed: bool


def energy_bound(s: Slots, bins: int, *, rtol: float = 1e-4, atol: float = 1e-9,
                 max_boxes: int = 4_000_000, box_budget: int | None = None) -> EnergyBound:
    """The bound of the module docstring with K = ``bins`` power bins per slot.

    ``rtol``, ``atol``: each (slot, bin)'s branch and bound tolerance [relative,
    bits/channel use]; ``box_budget``: boxes all of them may examine together (then a
    valid, looser value)."""
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
        raise ValueError(f"bins must be an integer >= 1, got {bins!r}")
    N = s.N
    delta = s.p_max / bins
    k = np.tile(np.arange(bins), N)
    # each bin widened by 1e-9 of itself on both sides (its ends are rounded products)
    lo = np.maximum(k * delta * (1.0 - 1e-9), 0.0)
    hi = np.where(k == bins - 1, s.p_max, np.minimum((k + 1) * delta * (1.0 + 1e-9), s.p_max))
    slot = np.repeat(np.arange(N), bins)
    bb = branch_and_bound(s, 0.0, slot, rtol=rtol, atol=atol, max_boxes=max_boxes, max_rounds=400,
                          box_budget=box_budget, g_prange=(lo, hi))
    upper = bb.upper.reshape(N, bins)
    if np.any(np.isnan(upper)) or np.any(upper == np.inf):
        return EnergyBound(math.inf, bins, bb.boxes, False)
    w = np.maximum(upper, 0.0)            # an empty set: its slot earns nothing there
    on = np.flatnonzero(w.max(axis=1) > 0.0)
    budget = int(math.floor(N * s.p_avg / delta * (1.0 + 1e-9)))
    total = 0.0 if on.size == 0 else max_plus(w[on], min(budget, on.size * (bins - 1)))
    value = (1.0 - s.scenario.eps_bob) * total / N
    return EnergyBound(value * (1.0 + 1e3 * REL) + 1e3 * REL, bins, bb.boxes, bb.closed)
