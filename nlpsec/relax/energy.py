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
may get up to Δ of energy for free, which finer bins shrink.

:class:`EnergyRefinement` is the same bound with bins of several widths, refined where
the knapsack's best assignments go (branch and bound over the bins): a bin is split in
four only where a good assignment uses it, and a bin that no assignment above a
threshold t can use is pruned for good, the bound becoming max(t, knapsack over the bins
left), as in the chain relaxation (:mod:`nlpsec.relax.chain.refine`). Fine bins, and so
little free energy per slot, then cost only where the power of a good design can lie.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..knapsack import add_slot, max_plus
from .bnb import branch_and_bound
from .progress import STALL_MARGIN, stalled
from .slots import REL, Slots

__all__ = ["EnergyBound", "EnergyRefinement", "EnergyState", "energy_bound", "first_table_bytes"]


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


def _power_ranges(s: Slots, a: np.ndarray, b: np.ndarray, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Bins [a Δ, b Δ] [W] of a grid of ``grid`` units Δ = P_max' / grid, each widened by
    1e-9 of itself on both sides (its ends are rounded products); the last ends at P_max'."""
    delta = s.p_max / grid
    lo = np.maximum(a * delta * (1.0 - 1e-9), 0.0)
    hi = np.where(b >= grid, s.p_max, np.minimum(b * delta * (1.0 + 1e-9), s.p_max))
    return lo, hi


def _budget_units(s: Slots, width: float) -> int:
    """The budget N P_bar' in units of ``width`` [W], rounded down after widening it
    outward (every design's charges, lower bin ends, sum to at most this many units)."""
    return int(math.floor(s.N * s.p_avg / width * (1.0 + 1e-8)))


def _to_aesr(s: Slots, total: float) -> float:
    """(1 - eps_b) total / N [bits/channel use], rounded outward (knapsack sum -> AESR)."""
    v = (1.0 - s.scenario.eps_bob) * max(total, 0.0) / s.N
    return v * (1.0 + 1e3 * REL) + 1e3 * REL


def energy_bound(s: Slots, bins: int, *, rtol: float = 1e-4, atol: float = 1e-9,
                 max_boxes: int = 4_000_000, box_budget: int | None = None) -> EnergyBound:
    """The bound of the module docstring with K = ``bins`` power bins per slot.

    ``rtol``, ``atol``: each (slot, bin)'s branch and bound tolerance [relative,
    bits/channel use]; ``box_budget``: boxes all of them may examine together (then a
    valid, looser value)."""
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
        raise ValueError(f"bins must be an integer >= 1, got {bins!r}")
    N = s.N
    k = np.tile(np.arange(bins), N)
    lo, hi = _power_ranges(s, k, k + 1, bins)
    slot = np.repeat(np.arange(N), bins)
    bb = branch_and_bound(s, 0.0, slot, rtol=rtol, atol=atol, max_boxes=max_boxes, max_rounds=400,
                          box_budget=box_budget, g_prange=(lo, hi))
    upper = bb.upper.reshape(N, bins)
    if np.any(np.isnan(upper)) or np.any(upper == np.inf):
        return EnergyBound(math.inf, bins, bb.boxes, False)
    w = np.maximum(upper, 0.0)            # an empty set: its slot earns nothing there
    on = np.flatnonzero(w.max(axis=1) > 0.0)
    budget = _budget_units(s, s.p_max / bins)
    total = 0.0 if on.size == 0 else max_plus(w[on], min(budget, on.size * (bins - 1)))
    return EnergyBound(_to_aesr(s, total), bins, bb.boxes, bb.closed)


#: Bins of each slot at the start of :class:`EnergyRefinement`.
START_BINS = 40
#: Splits in four, at most, from a start bin to the finest (START_BINS 4^LEVELS bins).
LEVELS = 6
#: The knapsack's budget in units of the finest bins alive, at most, and its tables'
#: memory [bytes] (one float per unit and transmitting slot): bins are not split below
#: the width that keeps both so.
MAX_UNITS = 1 << 18
MAX_TABLE_BYTES = 256 * 1024**2
#: Bins whose best assignment is above threshold + this fraction of the slack are split.
SPLIT_FRACTION = 0.5
#: Rounds without a lower bound after which :meth:`EnergyRefinement.refine` stops
#: ("stalled"): where the trajectory's coupling, not the budget, is what is open, the
#: bins' splits lower nothing.
STALL_ROUNDS = 4
#: A call stops ("stalled") when, at the rate of its last STALL_ROUNDS rounds, the bound
#: would need more than this many rounds to get below the bound the caller already has.
USEFUL_ROUNDS = 10
#: Knapsack entries (one per budget unit, bin and pass) per work unit: a box bound costs
#: about as much as this many entries of a vector operation.
DP_ENTRIES_PER_UNIT = 1000
#: Bins are pruned where their best assignment is below the target less this fraction
#: of the gap between target and incumbent (as in the chain relaxation).
PRUNE_MARGIN = 1e-3
#: Boxes a new bin's branch and bound is expected to take, for the work check before a
#: round (its real count is charged after).
BOXES_PER_NEW_BIN = 50


def first_table_bytes(s: Slots) -> int:
    """Memory [bytes] of :class:`EnergyRefinement`'s first knapsack tables at most (one
    float per budget unit and slot): where it exceeds :data:`MAX_TABLE_BYTES` (long
    flights at fine time steps), the refinement does not fit."""
    return 8 * (_budget_units(s, s.p_max / START_BINS) + 1) * (s.N + 1)


@dataclass(frozen=True)
class EnergyState:
    """What :meth:`EnergyRefinement.refine` established: ``value`` [bits/channel use]
    bounds the AESR of every design that passes ``check_feasible`` at the relaxation's
    ``feas_tol``; ``bins`` alive, ``rounds``, ``work`` (boxes plus knapsack entries /
    :data:`DP_ENTRIES_PER_UNIT`, over all calls); ``reason``: why the call
    stopped: "target", "work", "time", "no split", "stalled" (no progress, or none
    towards the caller's bound), "not finite" (a bin's bound was not finite), "empty" (no
    live bin reaches the pruning threshold: what earlier calls pruned at a higher target
    holds the bound)."""

    value: float
    bins: int
    rounds: int
    work: int
    reason: str


class EnergyRefinement:
    """The budget-exact bound (module docstring) refined by branch and bound over the
    power bins.

    Each slot n's power range [0, P_max'] is covered by bins [a, b] of a grid of G =
    START_BINS 4^LEVELS units of Δ = P_max' / G, each charged its lower end a (a design's
    P_n lies in some bin with a Δ <= P_n, so Σ a_n <= B = floor(N P_bar' / Δ)), and
    valued w >= max over S_n x [a Δ, b Δ] of [R]^+ (:mod:`nlpsec.relax.bnb`; a child bin
    at most its parent). For a bin c of slot n, the best knapsack total with slot n in c
    is w_c + max over e of F_n(e) + G_n(B - a_c - e) (F, G: the best totals of the slots
    before and after n within a charge), so the bins of no assignment above the
    threshold leave, and the bins of the best ones are split.

    Parameters
    ----------
    s : Slots
        The relaxation (its ``feas_tol``).
    rtol, atol : float
        Each bin's branch-and-bound tolerance [relative, bits/channel use].
    box_budget : int, optional
        Boxes the first bins' branch and bound may examine (then their values are valid,
        looser); :meth:`refine` gives the new bins its own work limit.
    deadline : float, optional
        A ``time.perf_counter()`` value at which the first bins' branch and bound stops
        (a cap: their values valid, looser, and dependent on the machine's speed).
    """

    def __init__(self, s: Slots, *, rtol: float = 1e-4, atol: float = 1e-9, box_budget: int | None = None,
                 deadline: float | None = None) -> None:
        self.s, self.rtol, self.atol = s, float(rtol), float(atol)
        self.grid = START_BINS * 4**LEVELS
        self.delta = s.p_max / self.grid
        self.work = 0
        self.boxes = 0                   # boxes its bins' branch and bounds examined
        self.rounds = 0
        self.pruned_max = -math.inf      # largest assignment total through a pruned bin (sum units)
        self.best_value = math.inf
        width = self.grid // START_BINS
        a = np.tile(np.arange(START_BINS, dtype=np.int64) * width, s.N)
        self.slot = np.repeat(np.arange(s.N), START_BINS)
        self.a, self.b = a, a + width
        self.value = self._values(self.slot, self.a, self.b, np.full(a.size, np.inf), box_budget, deadline)

    def _values(self, slot, a, b, parent, box_budget: int | None, deadline: float | None = None) -> np.ndarray:
        """w >= max over S_n x bin of [R]^+ per bin (at most its parent's), >= 0."""
        lo, hi = _power_ranges(self.s, a, b, self.grid)
        bb = branch_and_bound(self.s, 0.0, slot, rtol=self.rtol, atol=self.atol, max_boxes=4_000_000,
                              max_rounds=400, g_prange=(lo, hi), box_budget=box_budget, deadline=deadline)
        self.work += bb.boxes
        self.boxes += bb.boxes
        up = np.where(np.isnan(bb.upper), np.inf, bb.upper)
        return np.minimum(np.maximum(up, 0.0), parent)

    def _units(self) -> tuple[int, int]:
        """(the grid units of one knapsack unit: the narrowest bin alive, the budget B in
        those units), B widened outward."""
        u = int(np.min(self.b - self.a))
        return u, _budget_units(self.s, u * self.delta)

    def _from_aesr(self, value: float) -> float:
        """The sum whose :func:`_to_aesr` is at most ``value`` (its inverse, rounded down)."""
        c = 1e3 * REL
        return (value - c) / (1.0 + c) * self.s.N / (1.0 - self.s.scenario.eps_bob) * (1.0 - 1e-12)

    def _knapsack(self, thr: float) -> tuple[float, np.ndarray]:
        """(total, per-bin best totals through it) over the slots with a positive bin;
        the others add 0 at charge 0. A bin's total is exact where it is above ``thr``
        (sum units), else an upper estimate of it."""
        u, budget = self._units()
        on = np.unique(self.slot[self.value > 0.0])
        if on.size == 0 or not np.all(np.isfinite(self.value)):
            total = 0.0 if on.size == 0 else math.inf
            return total, np.full(self.value.size, total)
        charge = (self.a // u).astype(np.int64)
        rows = [np.flatnonzero(self.slot == n) for n in on]
        # forward[i][e]: best total of the slots on[:i] with charge <= e (-inf: none fits)
        forward = np.empty((on.size + 1, budget + 1))
        forward[0] = 0.0
        for i, r in enumerate(rows):
            forward[i + 1] = add_slot(forward[i], charge[r], self.value[r])[0]
        backward = np.zeros(budget + 1)
        through = np.full(self.value.size, -np.inf)
        exact = 0
        for i in range(on.size - 1, -1, -1):
            r = rows[i]
            f = forward[i]
            # an upper estimate first (both tables are nondecreasing in the charge), the
            # exact value only where the estimate is above the threshold
            t = budget - charge[r]
            fits = t >= 0
            tt = np.maximum(t, 0)
            through[r] = np.where(fits, self.value[r] + f[tt] + backward[tt], -np.inf)
            for k, c in zip(r[fits & (through[r] > thr)], t[fits & (through[r] > thr)]):
                through[k] = self.value[k] + np.max(f[: c + 1] + backward[c::-1])
                exact += c + 1
            backward = add_slot(backward, charge[r], self.value[r])[0]
        self.work += (self.value.size * (budget + 1) * 2 + exact) // DP_ENTRIES_PER_UNIT
        total = float(forward[-1][-1])
        # slots without a positive bin: through = total (they are never pruned or split)
        rest = ~np.isin(self.slot, on)
        through[rest] = total
        return total, through

    def refine(self, incumbent: float, *, target: float, work_limit: int, useful_below: float | None = None,
               deadline: float | None = None) -> EnergyState:
        """Prune and split until the bound is at most ``target`` [bits/channel use], or
        the next round would take this call past ``work_limit`` work units (a round's
        knapsack and its new bins, estimated before it starts). Bins are pruned just
        below ``target`` (above ``incumbent``, a feasible design's AESR), so the bound
        can still reach it; a later call with a lower target cannot get below this one.

        ``useful_below``: a bound already known; the call stops ("stalled") when, at the
        rate of its last :data:`STALL_ROUNDS` rounds, this one would need more than
        :data:`USEFUL_ROUNDS` more to get below it, or, at its rate per work unit over the
        last half of its rounds, more than ``STALL_MARGIN`` times the work left
        (:func:`nlpsec.relax.progress.stalled`, as for the chain): its rounds grow
        costlier as the bins get finer, so a few can take the whole limit. ``deadline``: a
        ``time.perf_counter()`` value at which the call stops ("time"; the new bins'
        branch and bounds stop there too, their values valid, looser): a cap whose
        result depends on the machine's speed."""
        w0 = self.work
        inc = max(incumbent, 0.0)
        prune_at = inc + max(target - inc, 0.0) * (1.0 - PRUNE_MARGIN)
        thr = self._from_aesr(prune_at) if prune_at > 0 else -math.inf
        reason, flat, history = "no split", 0, []   # history: (work, bound) per round
        while True:
            total, through = self._knapsack(thr)
            self.rounds += 1
            value = _to_aesr(self.s, max(total, self.pruned_max)) if math.isfinite(total) else math.inf
            flat = 0 if value < self.best_value * (1.0 - 1e-9) else flat + 1
            self.best_value = min(self.best_value, value)
            history.append((self.work, self.best_value))
            if self.best_value <= target:
                reason = "target"
                break
            if (flat >= STALL_ROUNDS or self._useless(history, useful_below)
                    or (useful_below is not None
                        and stalled(history, useful_below, (work_limit - (self.work - w0)) * STALL_MARGIN))):
                reason = "stalled"
                break
            if deadline is not None and time.perf_counter() > deadline:
                reason = "time"
                break
            if not math.isfinite(total):
                reason = "not finite"      # a bin's bound was not finite: nothing to refine on
                break
            dead = through <= thr
            if np.all(dead):
                # no live assignment reaches the threshold: the bound is what earlier
                # calls pruned at a higher target, which none of these bins can lower
                reason = "empty"
                break
            if np.any(dead):
                self.pruned_max = max(self.pruned_max, float(np.max(through[dead])))
                self._keep(~dead)
                through = through[~dead]
            split, finer = self._choose(through, thr, total)
            if split is None:
                reason = "no split"
                break
            # the new bins' branch and bounds and the next round's knapsack must fit
            n_new = 4 * int(np.count_nonzero(split))
            u, budget = self._units()
            units = 4 * budget + 1 if finer else budget + 1
            knapsack = (self.a.size + n_new - n_new // 4) * units * 2 // DP_ENTRIES_PER_UNIT
            if self.work - w0 + n_new * BOXES_PER_NEW_BIN + knapsack > work_limit:
                reason = "work"
                break
            self._split(split, max(work_limit - (self.work - w0) - knapsack, 1), deadline)
        return EnergyState(self.best_value, int(self.a.size), self.rounds, int(self.work), reason)

    def _choose(self, through: np.ndarray, thr: float, total: float) -> tuple[np.ndarray | None, bool]:
        """(the bins to split, whether a narrowest bin is among them), or (None, False)
        when none is worth splitting or may be split (the knapsack's memory)."""
        width = self.b - self.a
        lo = thr if math.isfinite(thr) else float(np.min(through))
        cut = lo + SPLIT_FRACTION * (total - lo)
        u, budget = self._units()
        n_on = np.unique(self.slot[self.value > 0.0]).size
        finer = 4 * budget + 1
        floor = max(1, u // 4) if finer <= MAX_UNITS and 8 * finer * (n_on + 1) <= MAX_TABLE_BYTES else u
        split = (through >= cut) & (width > 1) & (width // 4 >= floor) & (self.value > 0.0)
        if not np.any(split):
            return None, False
        return split, bool(np.any(width[split] == u))

    @staticmethod
    def _useless(history: list[tuple[int, float]], useful_below: float | None) -> bool:
        """Whether the bound, above ``useful_below``, would take more than USEFUL_ROUNDS
        rounds to get below it at the rate of its last STALL_ROUNDS rounds."""
        values = [v for _, v in history]
        if useful_below is None or len(values) <= STALL_ROUNDS or not values[-1] > useful_below:
            return False
        rate = (values[-1 - STALL_ROUNDS] - values[-1]) / STALL_ROUNDS
        return not math.isfinite(rate) or rate * USEFUL_ROUNDS < values[-1] - useful_below

    def _keep(self, keep: np.ndarray) -> None:
        self.slot, self.a, self.b, self.value = self.slot[keep], self.a[keep], self.b[keep], self.value[keep]

    def _split(self, mask: np.ndarray, box_budget: int, deadline: float | None) -> None:
        sl, a, b, v = self.slot[mask], self.a[mask], self.b[mask], self.value[mask]
        w = (b - a) // 4
        ka = np.concatenate([a + j * w for j in range(4)])
        kb = np.concatenate([a + (j + 1) * w for j in range(4)])
        ks, kv = np.tile(sl, 4), np.tile(v, 4)
        kv = self._values(ks, ka, kb, kv, box_budget, deadline)
        self._keep(~mask)
        order = np.lexsort((np.concatenate([self.a, ka]), np.concatenate([self.slot, ks])))
        self.slot = np.concatenate([self.slot, ks])[order]
        self.a = np.concatenate([self.a, ka])[order]
        self.b = np.concatenate([self.b, kb])[order]
        self.value = np.concatenate([self.value, kv])[order]

