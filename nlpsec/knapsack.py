"""The multiple-choice knapsack of a power budget: max Σ_n v[n, k_n] subject to
Σ_n k_n <= B, one choice k_n in 0..K per slot (numpy only).

Both the certified bound that keeps the average-power budget (3a) exactly
(:mod:`nlpsec.relax.energy`, with charges rounded down) and the exact power allocation
on a fixed trajectory (:func:`nlpsec.primal.best_power`, on a grid of powers) are this
problem.
"""

from __future__ import annotations

import numpy as np

__all__ = ["max_plus"]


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
    for i in range(n):
        new = dp + values[i, 0]
        arg = np.zeros(budget + 1, dtype=np.int32) if keep else None
        for k in range(1, min(k1 - 1, budget) + 1):
            cand = dp[:-k] + values[i, k]
            better = cand > new[k:]
            if np.any(better):
                new[k:] = np.where(better, cand, new[k:])
                if keep:
                    arg[k:][better] = k
        dp = new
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
