"""Step 3 of the certified bound: branch and bound per slot problem.

For each group (a slot n, optionally restricted to a pivot set), a certified upper bound
on

    max over q ∈ S_n, 0 <= P <= P_max of [R(q, P)]^+ - λP,

R the bracket of eq. (4), over boxes of (x, y, P) with the bounds of
:mod:`nlpsec.relax.kernels`. A box is dropped when it misses one of S_n's discs, or when
its bound is within the tolerance of the best feasible value found in its group; the
group's certified value is the largest bound of any box it dropped that way (so pruning
never depends on the incumbent being exact). When a limit stops the search, every open
box counts at its bound: the value stays valid, only looser.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .boxes import SPLITS_Q, Boxes, bisect, feasible_point, initial_boxes, misses_discs
from .kernels import box_bound, box_bound_first, box_bound_second
from .slots import Slots

__all__ = ["BnBResult", "branch_and_bound", "slot_duals"]


@dataclass(frozen=True)
class BnBResult:
    """What :func:`branch_and_bound` established, per group (arrays over the groups).

    ``upper``: certified upper bounds [bits/channel use] (-inf where the group's set is
    certified empty); ``lower``: values of feasible points found, at (``arg_x``,
    ``arg_y``) [m] and power ``arg_p`` [W] (x, y NaN where none was found); ``boxes``:
    boxes examined; ``closed``: False if a limit stopped the search (``upper`` is still
    valid)."""

    upper: np.ndarray
    lower: np.ndarray
    arg_x: np.ndarray
    arg_y: np.ndarray
    arg_p: np.ndarray
    boxes: int
    closed: bool


def branch_and_bound(s: Slots, lam: float, g_slot, *, rtol: float, atol: float,
                     max_boxes: int, max_rounds: int, g_pivot=None, splits_q: int = SPLITS_Q,
                     deadline: float | None = None, max_per_group: int | None = None,
                     split_by_first: bool = False, box_budget: int | None = None, g_prange=None,
                     power_only: bool = False) -> BnBResult:
    """Certified bounds on max over q ∈ S_n, 0 <= P <= P_max of [R(q, P)]^+ - λP for
    each group g: slot n = ``g_slot[g]``; with ``g_pivot`` = (bx0, bx1, by0, by1, rho)
    arrays, group g also requires q within rho[g] of the box [bx0, bx1] x [by0, by1]; with
    ``g_prange`` = (p_lo, p_hi) arrays [W], group g's power lies in [p_lo[g], p_hi[g]]
    instead of [0, P_max] (its bound stays valid: a group's value is the largest bound of
    the boxes it dropped, and at least 0, whatever its feasible points say).

    Each group stops when its open boxes' bounds are within ``atol + rtol * |best value
    found|`` of that value. ``max_boxes`` (open boxes at once) and ``max_rounds``
    (bisection rounds) stop the whole search, and so do ``box_budget`` (boxes examined:
    a limit that is the same on every machine) and ``deadline`` (a ``time.perf_counter()``
    value: a cap whose result depends on the machine's speed); ``max_per_group`` stops it for each group that has kept that many boxes
    open over its rounds (they count at their bounds), so that one hard group cannot
    spend the others' share (a chain cell shrunk to a sliver where no feasible point is
    found could cost without end). ``split_by_first``: boxes are bisected by the
    first-order bound alone (:func:`nlpsec.relax.boxes.bisect`), for small boxes such as
    the chain's cells; ``power_only``: in P alone.
    """
    boxes = initial_boxes(s, g_slot, g_pivot, splits_q, g_prange)
    n_groups = g_slot.size
    lower = np.full(n_groups, -np.inf)
    arg_p = np.zeros(n_groups)
    arg_x = np.full(n_groups, np.nan)
    arg_y = np.full(n_groups, np.nan)
    upper = np.full(n_groups, -np.inf)   # largest bound of a box dropped for being close
    empty = np.ones(n_groups, dtype=bool)
    examined = 0
    spent = np.zeros(n_groups, dtype=np.int64)   # boxes kept open per group so far
    closed = True
    for _ in range(max_rounds):
        slot = g_slot[boxes.group]
        piv = None if g_pivot is None else tuple(a[boxes.group] for a in g_pivot)
        keep = ~misses_discs(s, slot, boxes.x0, boxes.x1, boxes.y0, boxes.y1, piv)
        boxes, slot = boxes[keep], slot[keep]
        if len(boxes) == 0:
            break
        examined += len(boxes)
        # the cheap first-order bound first; the second-order one only where that one
        # cannot drop the box (below)
        ub = box_bound_first(s, lam, *boxes.extent, slot)
        grp = boxes.group
        piv = None if g_pivot is None else tuple(a[grp] for a in g_pivot)
        values, found = _feasible_values(s, lam, boxes, slot, piv)
        empty[grp[found[2]]] = False
        _keep_best(grp, values, found, lower, arg_x, arg_y, arg_p)
        # no feasible point yet: compare with the floor 0 (P = 0) instead of -inf
        ref = np.where(np.isfinite(lower[grp]), lower[grp], 0.0)
        close = ref + atol + rtol * np.abs(ref)
        need = ~(ub <= close)
        if np.any(need):
            ub[need] = np.minimum(ub[need], box_bound_second(s, lam, *boxes[need].extent, slot[need]))
        done = ub <= close
        if np.any(done):
            np.maximum.at(upper, grp[done], ub[done])
        live = ~done
        boxes, ub = boxes[live], ub[live]
        if max_per_group is not None and len(boxes):
            spent += np.bincount(boxes.group, minlength=n_groups)
            over = spent[boxes.group] > max_per_group
            if np.any(over):
                closed = False
                np.maximum.at(upper, boxes.group[over], ub[over])
                boxes, ub = boxes[~over], ub[~over]
        if len(boxes) == 0:
            break
        if (2 * len(boxes) > max_boxes or (box_budget is not None and examined >= box_budget)
                or (deadline is not None and time.perf_counter() > deadline)):
            closed = False
            np.maximum.at(upper, boxes.group, ub)
            boxes = boxes[:0]
            break
        boxes = bisect(s, lam, g_slot[boxes.group], boxes, bound=box_bound_first if split_by_first else box_bound,
                       power_only=power_only)
    else:
        if len(boxes):
            closed = False
            np.maximum.at(upper, boxes.group, box_bound(s, lam, *boxes.extent, g_slot[boxes.group]))
    # a group whose set is not certified empty is worth at least 0 (P = 0)
    upper = np.where(empty & ~np.isfinite(upper), upper, np.maximum(upper, 0.0))
    upper = np.maximum(upper, lower)
    return BnBResult(upper=upper, lower=lower, arg_x=arg_x, arg_y=arg_y, arg_p=arg_p,
                     boxes=examined, closed=closed)


def _feasible_values(s: Slots, lam: float, boxes: Boxes, slot, piv):
    """Feasible values [R]^+ - λP of each box: its centre moved into the set
    (:func:`nlpsec.relax.boxes.feasible_point`), at the middle power and at the lowest
    (where [R]^+ - λP >= -λ p0), and at P = 0 (exactly 0). Returns (values, (x, y, ok,
    P)): -inf where no feasible point was found (``ok`` False)."""
    x0, x1, y0, y1, p0, p1 = boxes.extent
    cx, cy, ok = feasible_point(s, slot, 0.5 * (x0 + x1), 0.5 * (y0 + y1), piv)
    pc = 0.5 * (p0 + p1)
    at_mid = s.rate(cx, cy, pc, slot) - lam * pc
    use_mid = at_mid >= -lam * p0
    val = np.where(use_mid, at_mid, -lam * p0)
    # and at P = 0, where the value is exactly 0: a group with a feasible point is worth
    # at least 0 (else a group whose maximum is 0, a pivot cell's part of S_n where no
    # rate is positive, compares its boxes' bounds of 1e-11 with a negative value found
    # at P > 0 and never closes)
    off = val < 0.0
    val = np.where(ok, np.where(off, 0.0, val), -np.inf)
    p_val = np.where(off, 0.0, np.where(use_mid, pc, p0))
    return val, (cx, cy, ok, p_val)


def _keep_best(grp, val, found, lower, arg_x, arg_y, arg_p) -> None:
    """Per group, the best of ``val`` replaces ``lower`` (and its point) where higher."""
    cx, cy, _, p_val = found
    order = np.lexsort((val, grp))
    last = np.r_[grp[order][1:] != grp[order][:-1], True]
    best_idx = order[last]
    better = val[best_idx] > lower[grp[best_idx]]
    gi, bi = grp[best_idx][better], best_idx[better]
    lower[gi], arg_p[gi], arg_x[gi], arg_y[gi] = val[bi], p_val[bi], cx[bi], cy[bi]


def slot_duals(s: Slots, lam: float, **limits) -> BnBResult:
    """g_n(λ) of the dual (:mod:`nlpsec.relax.dual`) for every slot: one group per slot,
    P ∈ [0, P_max]."""
    return branch_and_bound(s, lam, np.arange(s.N), **limits)
