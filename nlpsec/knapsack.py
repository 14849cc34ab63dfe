"""The multiple-choice knapsack of a power budget: max Σ_n v[n, k_n] subject to
Σ_n k_n <= B, one choice k_n in 0..K per slot (numpy only).

Both the certified bound that keeps the average-power budget (3a) exactly
(:mod:`nlpsec.relax.energy`, with charges rounded down) and the exact power allocation
on a fixed trajectory (:func:`nlpsec.primal.best_power`, on a grid of powers) are this
problem.
"""

from __future__ import annotations

import numpy as np

__all__ = ["add_slot", "max_plus"]


def max_plus(values: np.ndarray, budget: int, keep: bool = False):
    """The largest Σ_n values[n, k_n] over choices with Σ_n k_n <= ``budget``.

    Parameters
    ----------
    values : ndarray (N, K + 1)
        values[n, k]: what slot n earns with charge k (k = 0 always allowed).
    budget : int
        The largest total charge, >= 0.
    keep : bool
        Also return the choices of a best assignment.

    Returns
    -------
    best : float
        The maximum (``-inf`` if no assignment is finite).
    choices : ndarray (N,) of int, only with ``keep``
        A maximiser's k_n.

    Dynamic programming over the slots, one vector operation per charge: O(N K B).
    """
    values = np.asarray(values, dtype=float)
    n, k1 = values.shape
    budget = int(budget)
    if budget < 0:
        raise ValueError(f"budget must be >= 0, got {budget}")
    dp = np.zeros(budget + 1)          # dp[e]: best sum with total charge <= e
    picks = np.zeros((n, budget + 1), dtype=np.int32) if keep else None
    charges = np.arange(min(k1 - 1, budget) + 1)
    for i in range(n):
        dp, arg = add_slot(dp, charges, values[i, charges], keep=keep)
        if keep:
            picks[i] = arg
    best = float(dp[-1])
    if not keep:
        return best
    choices = np.zeros(n, dtype=int)
    e = budget
    for i in range(n - 1, -1, -1):
        choices[i] = picks[i, e]
        e -= choices[i]
    return best, choices


def add_slot(table: np.ndarray, charges, values, keep: bool = False):
    """One slot added to a knapsack table.

    ``table[e]``: the best sum of the slots so far with total charge <= e (-inf where
    none fits); the slot may take choice c at charge ``charges[c]`` (an integer >= 0)
    for ``values[c]``. Returns ``(new, arg)``: new[e] = max over the choices with
    charges[c] <= e of table[e - charges[c]] + values[c] (-inf where none fits), and,
    with ``keep``, the charge of a best choice per e (else None); of equal sums, the
    first choice is kept."""
    size = table.size
    new = np.full(size, -np.inf)
    arg = np.zeros(size, dtype=np.int32) if keep else None
    for c, v in zip(charges, values):
        c = int(c)
        if c >= size:
            continue
        cand = table[: size - c] + v
        if keep:
            better = cand > new[c:]
            new[c:][better] = cand[better]
            arg[c:][better] = c
        else:
            np.maximum(new[c:], cand, out=new[c:])
    return new, arg
