"""The chain relaxation's dynamic programme over cells.

A feasible trajectory passes through one chain of cells, one per slot, each compatible
with the next (:mod:`nlpsec.relax.chain.compat`), so the largest sum of cell values over
such chains bounds the largest Σ_n g(q_n) over feasible trajectories. Forward values F_n
and backward values B_n give, for each cell, the best chain through it, F_n + B_n - v_n.

Idle slots (every cell worth at most ``IDLE_VALUE``) are out of the programme: their
largest value enters as a constant, and their neighbours in the chain become compatible
when their boxes are at most k v_max dt apart, k the moves between them. Skippable slots
(:mod:`nlpsec.relax.chain.refine`) may be jumped over: a slot's predecessors are all the
slots back to the last kept one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..slots import REL
from ..threads import side_by_side
from .cells import Frames
from .compat import max_compatible

__all__ = ["IDLE_VALUE", "Programme", "ChainDP", "best_chains"]

#: A slot whose cells are all at most this [bits/channel use] leaves the chain (its
#: bound enters as a constant): far below the tolerances, above the rounding margins.
IDLE_VALUE = 1e-9


@dataclass(frozen=True)
class Programme:
    """The DP's input: ``cells`` (M, 4) rows u0, u1, v0, v1 [m] in their slots' frames,
    sorted by ``slot`` (M,); their values ``value`` (M,) [bits/channel use, sum units];
    the ``active`` slots (in the DP) and the ``skip`` mask (N,) of skippable ones;
    ``idle_sum``, the idle slots' constant; ``step``, the longest move v_max dt widened
    [m]; the start and end [m]; ``threaded``: the two passes in two threads."""

    N: int
    cells: np.ndarray
    slot: np.ndarray
    value: np.ndarray
    active: np.ndarray
    skip: np.ndarray
    idle_sum: float
    step: float
    frames: Frames
    q_start: tuple
    q_end: tuple
    threaded: bool = False


@dataclass(frozen=True)
class ChainDP:
    """The DP's result: ``total``, the best chain's sum (constants included, -inf if no
    chain exists); ``through`` (M,), each cell's best chain through it (+inf where a cell
    value is +inf, never pruned); ``path`` (N, 2) [m]: the best chain's cell centres, the
    other slots straight between them, or None; ``visits``: the tree nodes its searches
    for compatible cells visited (:func:`~nlpsec.relax.chain.compat.max_compatible`), the
    measure of its work."""

    total: float
    through: np.ndarray
    path: np.ndarray | None
    visits: int = 0


def best_chains(p: Programme) -> ChainDP:
    """The DP over ``p``'s cells (sorted by slot): forward values F, backward values B
    per cell, the best chain's value and path, and each cell's best chain through it."""
    N = p.N
    act = p.active
    # the idle slots' largest values and IDLE_VALUE per skippable slot, in every chain
    const = p.idle_sum + IDLE_VALUE * np.count_nonzero(p.skip)
    if act.size == 0:   # every slot idle or skipped: the chain sum is that constant
        return ChainDP(const, np.zeros(0), None, 0)
    cells, slot, value = p.cells, p.slot, p.value
    starts = np.searchsorted(slot, np.arange(N + 1))

    def reach2(moves):
        return (moves * p.step * (1 + REL)) ** 2

    F = np.full(slot.size, -np.inf)
    Bk = np.full(slot.size, -np.inf)
    arg = np.full(slot.size, -1)
    K = act.size
    # a chain visits a cell in every kept slot and may jump over skippable ones: the
    # predecessors of active slot k are those back to the last kept one (all of them,
    # and the start, if none is kept before k); the successors likewise
    kept = np.r_[-1, np.flatnonzero(~p.skip[act]), K]
    last_kept = kept[np.searchsorted(kept, np.arange(K), side="left") - 1]   # the last kept < k, or -1
    next_kept = kept[np.searchsorted(kept, np.arange(K), side="right")]      # the first kept > k, or K

    # the nodes each pass's searches visit (one counter per pass: they may run side by side)
    seen_forward, seen_backward = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)

    def best_of(k, others, values, open_end, seen):
        """For each cell of active slot k: the largest value over the compatible cells
        of the active slots ``others`` (nearest first), and that cell's index (-1 if
        none); at least 0 (index -1) if ``open_end`` (the chain may start or end here)."""
        m = act[k]
        b0, b1 = starts[m], starts[m + 1]
        best = np.full(b1 - b0, 0.0 if open_end else -np.inf)
        src = np.full(b1 - b0, -1)
        for i, j in enumerate(others):
            n = act[j]
            a0, a1 = starts[n], starts[n + 1]
            # a jump only serves the cells it can still raise: most cells have their
            # best from the nearest slot, and the others leave at once
            got, at = max_compatible(cells[a0:a1], values[a0:a1], cells[b0:b1],
                                     reach2(abs(m - n)), frames=p.frames.pair(n, m),
                                     floor=best if (i or open_end) else None, visits=seen)
            better = got > best
            best[better], src[better] = got[better], a0 + at[better]
        return best, src

    def forward():
        for k in range(K):
            m = act[k]
            b0, b1 = starts[m], starts[m + 1]
            best, src = best_of(k, range(k - 1, max(last_kept[k], 0) - 1, -1), F, last_kept[k] < 0,
                                seen_forward)
            F[b0:b1] = value[b0:b1] + best
            arg[b0:b1] = src

    def backward():
        for k in range(K - 1, -1, -1):
            n = act[k]
            a0, a1 = starts[n], starts[n + 1]
            best, _ = best_of(k, range(k + 1, min(next_kept[k], K - 1) + 1), Bk, next_kept[k] >= K,
                              seen_backward)
            Bk[a0:a1] = value[a0:a1] + best

    # the two passes are independent: with a second core, the backward one runs in a
    # thread beside the forward one (the tree search is compiled with nogil, and numpy
    # releases the GIL in its array loops)
    side_by_side(p.threaded, forward, backward)
    ends = np.concatenate([np.arange(starts[act[k]], starts[act[k] + 1]) for k in range(K) if next_kept[k] >= K])
    total = float(np.max(F[ends], initial=-np.inf))
    path = None
    if math.isfinite(total):
        k = int(ends[np.argmax(F[ends])])
        idx = [k]
        while arg[k] >= 0:
            k = arg[k]
            idx.append(k)
        idx = np.asarray(idx[::-1])
        c = cells[idx]
        gx, gy = p.frames.to_global(slot[idx], 0.5 * (c[:, 0] + c[:, 1]), 0.5 * (c[:, 2] + c[:, 3]))
        # the other slots' points: straight between the chain's cells (and the ends)
        at = np.r_[0, slot[idx], N - 1]
        pts = np.vstack([p.q_start, np.column_stack([gx, gy]), p.q_end])
        n = np.arange(N)
        path = np.column_stack([np.interp(n, at, pts[:, 0]), np.interp(n, at, pts[:, 1])])
    through = F + Bk - value + const
    through = np.where(np.isfinite(value), through, np.where(value > 0, np.inf, -np.inf))
    return ChainDP(total + const, through, path, int(seen_forward[0] + seen_backward[0]))
