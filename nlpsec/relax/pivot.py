"""Step 4 of the certified bound, for short flights: branch on where one slot is.

When the slots' relaxed optima are more than 1.5 moves apart (the UAV must turn before
it reaches Bob, and each slot's best point is the tip of its own reachable set), the
reachable sets of step 1 are loose around the turn. Then one slot m is branched on: the
cells C of a partition of S_m's bounding box each give a bound with the extra
constraint dist(q_n, C) <= |n - m| v_max dt for the slots within ``PIVOT_WINDOW`` of m
(the others keep their step-3 bound, which is valid for a smaller set too), and the
largest over the cells bounds every trajectory, since each passes through one cell.
Cells are split best first (the largest bound in four); a cell that misses S_m or
empties a slot's set holds no trajectory. The chain relaxation
(:mod:`nlpsec.relax.chain`) couples all the slots and supersedes this where it runs.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np

from .bnb import BnBResult, branch_and_bound
from .boxes import misses_discs
from .lagrangian import dual_value
from .slots import REL, Slots

__all__ = ["PIVOT_RTOL", "PIVOT_WINDOW", "PIVOT_BATCH", "PivotResult", "pivot_slot", "pivot_search", "row_value"]

#: Tolerance of the branch and bounds of the pivot cells (many cells, each a full bound).
PIVOT_RTOL = 2e-4
#: Slots within this many slots of the pivot get the pivot's constraint.
PIVOT_WINDOW = 6
#: Pivot cells split per round of the pivot search (best first).
PIVOT_BATCH = 4


@dataclass(frozen=True)
class PivotResult:
    """What :func:`pivot_search` established: ``value``, the bound [bits/channel use]
    over every trajectory (-inf: none passes any cell) with the pivot at slot ``slot``
    (0-based); ``cells`` leaves left and ``evaluated`` cells valued; ``boxes`` examined;
    ``closed``: False if a limit cut a cell's branch and bound (the value stays valid)."""

    slot: int
    value: float
    cells: int
    evaluated: int
    boxes: int
    closed: bool


def pivot_slot(s: Slots, bb: BnBResult) -> int | None:
    """The slot whose best point is farthest from its neighbours' beyond one move, or
    None when every slot's best point is within 1.5 moves of its neighbours' (then the
    slots' relaxed optima nearly form a path and a pivot gains little).
    """
    x, y = bb.arg_x, bb.arg_y
    ok = np.isfinite(x) & np.isfinite(y) & (bb.lower > 0)
    gap = np.hypot(np.diff(x), np.diff(y)) - s.step_relaxed
    gap = np.where(ok[1:] & ok[:-1], gap, -np.inf)
    # half a move: incumbents are only near-optimal, so hovering or travelling slots
    # can be a little over one move apart without any real conflict
    if gap.size == 0 or not np.max(gap) > 0.5 * s.step_relaxed:
        return None
    k = int(np.argmax(gap))
    return k + 1 if k + 1 < s.N - 1 else k


def pivot_values(s: Slots, lam: float, m: int, cells: np.ndarray, eps_bob: float,
                  plain: np.ndarray, window: int, **limits):
    """The bound of step 2 for each pivot cell (rows of ``cells``: x0, x1, y0, y1 [m]):
    every trajectory with q_m in the cell has q_n within |n - m| moves of the cell.

    Slots more than ``window`` slots from m keep their ``plain`` bound g_n (valid: their
    set only shrinks), which saves most of the work where the pivot constrains little.
    """
    near = np.flatnonzero(np.abs(np.arange(s.N) - m) <= window)
    n, k = near.size, cells.shape[0]
    g_slot = np.tile(near, k)
    cell = np.repeat(np.arange(k), n)
    rho = np.abs(g_slot - m) * s.step_relaxed * (1 + REL)
    g_pivot = (cells[cell, 0], cells[cell, 1], cells[cell, 2], cells[cell, 3], rho)
    bb = branch_and_bound(s, lam, g_slot, g_pivot=g_pivot, **limits)
    up = np.tile(plain, (k, 1))
    up[:, near] = np.minimum(bb.upper.reshape(k, n), plain[near])
    values = np.array([row_value(s, lam, row, eps_bob) for row in up])
    return values, bb.boxes, bb.closed


def row_value(s: Slots, lam: float, row: np.ndarray, eps_bob: float) -> float:
    """The bound of step 2 from one cell's slot bounds: -inf when a slot's set is
    certified empty (no trajectory passes the cell), +inf when any bound is NaN or +inf
    (nothing is certified there, so the cell must count as unbounded, never be dropped)."""
    if np.any(np.isnan(row)) or np.any(row == np.inf):
        return math.inf
    if np.any(row == -np.inf):
        return -math.inf
    return dual_value(s, lam, row, eps_bob)


def pivot_search(s: Slots, lam: float, m: int, eps_bob: float, budget: int,
                 plain: np.ndarray, window: int, box_budget: int | None = None, **limits) -> PivotResult:
    """Branch on where slot m is: a tighter bound than step 1 for short flights.

    The cells partition S_m's bounding box; for a cell C, every feasible trajectory with
    q_m ∈ C has |q_n - q_m| <= |n - m| v_max dt, so q_n lies within that distance of C.
    Adding that set to every slot's S_n gives a valid bound for the trajectories through
    C, and the largest over the cells bounds them all. Best first: the cell with the
    largest bound is split in four, ``budget`` cells evaluated in all, or fewer when the
    cells' branch and bounds have examined ``box_budget`` boxes. Cells that miss
    S_m (or make a slot's set empty) hold no trajectory and are dropped.
    """
    x_lo, x_hi, y_lo, y_hi = (float(a[m]) for a in s.bounding_box())
    tx, ty = np.linspace(x_lo, x_hi, 5), np.linspace(y_lo, y_hi, 5)
    cells = np.array([(tx[i], tx[i + 1], ty[j], ty[j + 1]) for i in range(4) for j in range(4)])
    leaves: list[tuple[float, tuple]] = []
    boxes, closed, evaluated = 0, True, 0

    def add(batch):
        nonlocal boxes, closed, evaluated
        batch = np.asarray(batch, dtype=float)
        slot_m = np.full(batch.shape[0], m)
        batch = batch[~misses_discs(s, slot_m, *batch.T)]
        if batch.size == 0:
            return
        left = None if box_budget is None else max(box_budget - boxes, 0)
        values, b, c = pivot_values(s, lam, m, batch, eps_bob, plain, window, box_budget=left, **limits)
        boxes += b
        closed = closed and c
        evaluated += batch.shape[0]
        for v, cell in zip(values, batch):
            if v > -np.inf:
                heapq.heappush(leaves, (-v, tuple(cell)))

    add(cells)
    deadline = limits.get("deadline")
    while (leaves and evaluated < budget and not (box_budget is not None and boxes >= box_budget)
           and not (deadline is not None and time.perf_counter() > deadline)):
        # the PIVOT_BATCH largest leaves at once: one branch and bound for all their
        # children (a call has a fixed cost of its rounds, whatever its size)
        kids = []
        for _ in range(min(PIVOT_BATCH, len(leaves), max(1, (budget - evaluated) // 4))):
            _, (x0, x1, y0, y1) = heapq.heappop(leaves)
            xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            kids += [(x0, xm, y0, ym), (xm, x1, y0, ym), (x0, xm, ym, y1), (xm, x1, ym, y1)]
        add(kids)
    value = -leaves[0][0] if leaves else -np.inf
    return PivotResult(slot=m, value=float(value), boxes=boxes, closed=closed, evaluated=evaluated,
                       cells=len(leaves))
