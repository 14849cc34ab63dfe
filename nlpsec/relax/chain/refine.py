"""The chain relaxation's adaptive refinement: :class:`ChainRelaxation`.

Each round runs the chain's DP (:mod:`nlpsec.relax.chain.programme`), prunes the cells
no good chain passes and splits those where the best chains go.

Pruning: a cell whose best chain is at most a threshold t is pruned for good, and the
bound becomes max(t, best chain over the cells left): a trajectory through a pruned cell
was bounded by t when the cell was pruned (all its cells were still present then), any
other one by the final chains. Any t gives a valid bound; t lies just below the target
the caller asks for (above the incumbent, a feasible design's value), so the bound can
still reach the target, and the cells whose chains lie between the incumbent and the
target, most cells late in a run, leave the DP.

Splitting: cells whose best chain is in the top quarter of the remaining slack are split
(a child's value is at most its parent's), so cells become small (against v_max dt) only
where the path can still go, and stay large elsewhere; of those, a round splits only the
cells whose extents are at least ``SLACK_SHARE`` of the largest (a cell already small
against the others adds little to any move, and splitting it lowers no chain). A round
costs a DP over every cell alive, so it splits at least as many cells as the boxes of
that DP's work buy (at the boxes per split cell of the round before), the largest of
the cells worth splitting first: late in a run, where a few large cells would set the
share, rounds would otherwise split a few cells each and spend the work on DPs. Near the
end of the work the caller gives (``horizon``), a round keeps only the splits, those with
the best chains first, that fit with the DP after them. In frames along the motion
(:class:`nlpsec.relax.chain.cells.Frames`) a cell is split across the axis that adds
more slack. Each round's value is a valid bound; the smallest is kept.

Idle slots: a slot whose cells are all worth at most ``IDLE_VALUE`` (no positive rate
anywhere in its set, as for most slots of a short flight) leaves the programme: its
largest cell value is added as a constant, and its neighbours become compatible across
it (a relaxation: the idle slots' own sets are dropped). Any slot may leave that way,
at the price of its largest value, so round by round the slots of smallest largest
value leave too while their constants stay within ``IDLE_SHARE`` of the gap between
the incumbent and the target: far from the turn, where no rate is positive but each
cell's branch and bound leaves it a value of about its absolute tolerance, a slot then
costs no cells, and the chain gains no slack on the moves across it (k moves become
one of k v_max dt, whose slack is one cell's, not k).

Skippable slots: where the positive rate is confined to a small region, most cells of
the slots near it are zero cells (worth at most ``IDLE_VALUE``) whose best chains equal
the best chain, and would be split round after round. A slot that is at least
``ZERO_SHARE`` zero cells becomes skippable: its zero cells leave the DP for good, and a
chain may jump over it, from a cell of slot n to one of slot m when their boxes are at
most (m - n) v_max dt apart, adding ``IDLE_VALUE`` per skippable slot. A trajectory whose
point in slot j lies in a dropped zero cell is then covered by the chain of its other
points (it earns at most ``IDLE_VALUE`` there, and its points in slots n and m are at
most (m - n) v_max dt apart).

Cell values: each new cell's branch and bound keeps at most ``BOXES_PER_CELL`` boxes
open and bisects where the first-order bound says (the chain's own splits refine the
cells where their values matter). At high SNR with Bob and Eve close together and far
from the route, that bound loses in q far more than a cell's own variation, and the
second-order one loses only in the power's width: there (``POWER_SPLIT_RATIO``, judged
once at the guiding trajectory) the cells bisect the power alone, with up to
``POWER_SPLIT_BOXES`` boxes. In between (``MIXED_SPLIT_RATIO``), where neither bound
is the looser one everywhere, each box is split where the smaller of the two bounds says
(as the first bound's boxes are), with up to ``MIXED_SPLIT_BOXES`` boxes. Any bisection
gives valid values.

Rounding: the cell values come rounded outward from the box bounds; the chain sums add
at most N values, and the final value gets a relative margin far above their rounding.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from ...model import FEAS_TOL
from ...scenario import Scenario
from ..bnb import branch_and_bound
from ..kernels import box_bound_first, box_bound_second
from ..lagrangian import rate_grid
from ..progress import STALL_MARGIN, stalled
from ..slots import REL, Slots
from ..threads import side_by_side
from .cells import Frames, initial_cells, shrink_to_set
from .programme import IDLE_VALUE, ChainDP, Programme, best_chains

__all__ = ["ChainRelaxation", "ChainState", "MAX_CELLS"]

log = logging.getLogger("nlpsec.relax.chain")

#: Cells whose best chain is above threshold + this fraction of the slack are split.
SPLIT_FRACTION = 0.75
#: The new cells' branch-and-bound tolerance is this share of the relative gap left
#: (at least ``cell_rtol``, at most 1 %).
GAP_SHARE = 0.05
#: A round splits at most this many cells, or ``SPLITS_PER_CELL`` of the cells alive if
#: that is more, so that a round (and the work limit's granularity) stays short.
MAX_SPLITS_PER_ROUND = 8000
#: Late rounds are mostly their DP, whose cost grows with the cells, so a round that
#: splits more pays for it with fewer rounds; a round then adds up to about 0.75 times
#: the cells alive.
SPLITS_PER_CELL = 0.25
#: In frames along the motion, a cell is split across one axis only when that axis's
#: slack (:meth:`ChainRelaxation._split`) is this many times the other's, else in four.
SPLIT_RATIO = 2.0
#: Boxes the branch and bound of each new cell keeps open, over its rounds, at most: a
#: cell whose value is still open then keeps its open boxes' bounds (valid, looser) and
#: is split if it matters (large cells far from Bob cost thousands of boxes each, and a
#: cell shrunk to a sliver where no feasible point is found would cost without end).
#: Small: the chain's own splits refine a cell where its value matters.
BOXES_PER_CELL: int | None = 20
#: Where the first-order box bound, exact in the power, loses at least this many times
#: what the second-order one loses over a small box at the guiding trajectory's points (a
#: tenth of a move wide, at each slot's best power; the median over the slots that
#: transmit), the rate is a small difference of two large terms (high SNR, Bob and Eve
#: close together and far away): the second-order bound is then nearly exact in q and
#: second order in the power's width, so the cells' branch and bounds bisect the power
#: alone, with up to ``POWER_SPLIT_BOXES`` boxes each (the chain's own splits refine q).
#: The regime is the scenario's (its SNR and geometry), hence one median.
POWER_SPLIT_RATIO = 8.0
POWER_SPLIT_BOXES = 160
#: From this ratio up to ``POWER_SPLIT_RATIO``, the power and the position both limit the
#: cells' values: each box is bisected along the variable that the smaller of the two
#: bounds says loosens it most (:func:`nlpsec.relax.boxes.bisect`), with up to
#: ``MIXED_SPLIT_BOXES`` boxes per cell. Below it, the first-order bound decides alone
#: (a third of the cost), with ``BOXES_PER_CELL``.
MIXED_SPLIT_RATIO = 4.0
MIXED_SPLIT_BOXES = 60
#: Cells are pruned where their best chain is below the target less this fraction of the
#: gap between target and incumbent (so that the pruned cells never hold the bound above
#: the target through the outward rounding of the chain sums).
PRUNE_MARGIN = 1e-3
#: The chain DP runs its two passes in two threads from this many cells on (below, a
#: thread's start costs more than it saves).
THREAD_CELLS = 5000
#: A slot whose cells are at least this share zero cells (worth at most ``IDLE_VALUE``)
#: becomes skippable: its zero cells leave the chain, which may jump over the slot.
#: High, so that jumps stay short where zero and positive cells mix.
ZERO_SHARE = 0.9
#: Of the cells worth splitting, a round splits only those whose extents
#: (:meth:`ChainRelaxation._move_slack`) are at least this share of the largest:
#: splitting a cell already small against the others lowers no chain.
SLACK_SHARE = 0.1
#: The smallest cell edge [m] that :meth:`ChainRelaxation.refine` goes down to when every
#: cell worth splitting is at ``min_size``.
MIN_SIZE_FLOOR = 1e-4
#: Work units of the chain's DP. The chain's work is counted in units that do not depend
#: on the machine: one unit per box a cell's branch and bound examines; per DP round,
#: ``DP_WEIGHT`` per cell (its arrays and trees) and one unit per ``VISITS_PER_UNIT`` tree
#: nodes its searches for compatible cells visit (a node visit costs about 1/45 of a box
#: bound; where the cells crowd along the edge of reach, as on short flights that must
#: turn, a search visits hundreds of nodes per cell, and the DP costs as much as that).
#: A run of the same work gives the same bound on every machine.
DP_WEIGHT = 1
#: Tree nodes visited by the DP's searches per work unit (see ``DP_WEIGHT``).
VISITS_PER_UNIT = 45
#: The DP's work per cell [work units] assumed before a DP has measured it (it sizes the
#: global backend's first call of the chain); each DP then sets it to its own.
DP_PRIOR = 5.0
#: Slots whose cells are all worth little leave the programme as idle slots (each adds its
#: largest cell value as a constant) while those constants, beyond the first idle slots',
#: stay within this share of the gap between the incumbent and the target: far from the
#: turn, where no rate is positive but the branch and bound leaves each cell a value of
#: about its absolute tolerance, a slot then costs no cells, and the chain no slack per move.
IDLE_SHARE = 0.02
#: Cells alive at most by default (memory: about :data:`BYTES_PER_CELL` each).
MAX_CELLS = 1_000_000
#: Memory a cell alive costs, generously [bytes]: its box, slot, value and chain values,
#: and its share of the k-d trees and temporaries of the DP.
BYTES_PER_CELL = 512
#: Work units the chain spends (over all calls) before
#: :func:`~nlpsec.relax.progress.stalled` may stop it: its
#: first rounds are not a rate.
STALL_AFTER = 7_500_000


@dataclass(frozen=True)
class ChainState:
    """What one refinement round of :class:`ChainRelaxation` established.

    ``value`` [bits/channel use] bounds the AESR of every design that passes
    ``check_feasible`` (tolerance ``feas_tol``); ``cells`` are the cells left after
    pruning; ``path`` the centres [m] of the best chain's cells (N, 2), or None.
    """

    value: float
    rounds: int
    cells: int
    pruned: int
    boxes: int
    path: np.ndarray | None
    wall_time: float
    #: work units spent over all calls (boxes examined plus the DPs' work, DP_WEIGHT)
    work: int = 0
    #: why the last call stopped: "target", "work" (its work limit), "time" (its
    #: deadline), "stalled", "empty", "no split" or "cell budget" (only "work" and "time"
    #: mean that more could still lower the bound)
    reason: str = "work"


class ChainRelaxation:
    """Dynamic programming over cells of the slots' reachable sets (module docstrings of
    :mod:`nlpsec.relax.chain`).

    At a fixed multiplier λ of (3a), the Lagrangian bound is

        AESR* <= (1 - eps_b) [ λ P_bar + (1/N) max_{q feasible for (1)} Σ_n g(q_n) ],
        g(q) = max(0, max_{0 <= P <= P_max} R(q, P) - λP),

    and g depends on the position only. Each cell C of slot n gets v_n(C) >= max of g over
    C ∩ S_n (the branch and bound of :mod:`nlpsec.relax.bnb` restricted to the cell), and
    the best chain of compatible cells bounds the maximum over feasible trajectories.

    Parameters
    ----------
    scenario : Scenario
    lam : float
        The multiplier λ of (3a) [1/W], >= 0; any value gives a valid bound.
    feas_tol : float
        The relative tolerance of the designs covered (as in :func:`nlpsec.upper_bound`).
    cell_rtol, cell_atol : float
        Tolerances of each cell's branch and bound [relative, bits/channel use].
    min_size : float
        Cells are not split below this edge [m] while others are worth splitting; when
        none is, :meth:`refine` quarters it, down to ``MIN_SIZE_FLOOR``.
    deadline : float, optional
        A ``time.perf_counter()`` value by which the initial cells' branch and bounds stop
        (their values then looser, still valid): a cap whose result depends on the
        machine's speed; without it, the chain's values depend on its inputs only.
    along : array (N, 2) [m], optional
        A trajectory (the best design's): each slot's cells are boxes in a frame whose
        first axis follows its motion at that slot, split so that they are thin along the
        motion and long across it (:meth:`_split`). Any frames give a valid bound; the
        default is the identity (boxes in x, y, split in four).
    threads : int
        1, or 2: the chain DP's forward and backward passes side by side, and the new
        cells' branch and bound in two halves (the same values as with 1, unless a
        deadline cuts a branch and bound, which depends on timing either way).
    """

    def __init__(self, scenario: Scenario, lam: float, *, feas_tol: float = FEAS_TOL,
                 cell_rtol: float = 1e-4, cell_atol: float = 1e-7, min_size: float = 0.02,
                 max_boxes: int = 4_000_000, deadline: float | None = None,
                 along=None, threads: int = 1) -> None:
        if not (math.isfinite(lam) and lam >= 0):
            raise ValueError(f"lam must be a finite number >= 0 [1/W], got {lam!r}")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
        self.scenario = scenario
        self.lam = float(lam)
        self.threads = threads
        self.s = Slots.of(scenario, feas_tol)
        self.frames = Frames.of(self.s, along)
        # how the cells' branch and bounds bisect: "first" (where the first-order bound
        # says), "both" (where the smaller of the two says) or "power" (P alone)
        ratio = self._power_ratio(along)
        self.cell_split = ("power" if ratio >= POWER_SPLIT_RATIO else
                           "both" if ratio >= MIXED_SPLIT_RATIO else "first")
        self.cell_rtol, self.cell_atol = cell_rtol, cell_atol
        self.rtol_now = cell_rtol     # the tolerance of the next cells' branch and bounds
        self.atol_now = cell_atol     # and its absolute part [bits/channel use]
        self.min_size = float(min_size)
        self.max_boxes = int(max_boxes)
        self.boxes = 0
        self.work = 0                        # work units spent (DP_WEIGHT)
        self.dp_per_cell = DP_PRIOR          # the last DP's work per cell [work units]
        # perf_counter() by which the cells' branch and bounds must end (the initial ones
        # here: a cut value is looser, still valid); refine() sets it per call
        self.deadline: float | None = deadline
        self.last_dp = 0.0                   # wall time of the last chain DP [s] (for the log)
        self.boxes_per_split: float | None = None   # of the last round's splits (boxes per split cell)
        # the last DP's result while no cell was split since: pruning keeps it exact (a
        # cell's best chain never passes a pruned cell, whose chains are all below the
        # threshold), so a call that starts where the last one stopped reuses it
        self._dp: ChainDP | None = None
        self.history: list[tuple[float, float]] = []   # (work, best bound) per round
        self.rounds = 0
        self.pruned = 0
        self.pruned_max = -math.inf     # largest best-chain value of a pruned cell (sum units)
        self.best_value = math.inf      # smallest bound so far [bits/channel use]
        self.best_path: np.ndarray | None = None
        N = self.s.N
        # per slot: cells as (u0, u1, v0, v1) rows in the slot's frame and their values v
        self.slot, self.cells = initial_cells(self.s, self.frames)
        self.value = self._values(self.slot, self.cells)
        self._drop(np.isneginf(self.value))   # certified empty
        # slots with no cell above IDLE_VALUE leave the chain: each adds at most its
        # largest cell value (a constant), and the moves across them become one move
        # of several steps (a relaxation: their own sets are dropped). On short flights
        # most slots have no positive rate anywhere.
        top = np.full(N, -np.inf)
        np.maximum.at(top, self.slot, self.value)
        idle = np.isfinite(top) & (top <= IDLE_VALUE)
        self.idle_sum = float(np.sum(np.maximum(top[idle], 0.0)))
        self.active = np.flatnonzero(~idle & (top > -np.inf))
        self._drop(idle[self.slot])
        # skippable slots (module docstring): a chain may jump over them
        self.skip = np.zeros(N, dtype=bool)
        self._skip_zero_cells()
        self.idle_extra = 0.0     # the constants of the slots made idle since (sum units)
        self._idle_room = 0.0     # what those may add up to (IDLE_SHARE of the gap)

    # ---- pieces --------------------------------------------------------------
    def _values(self, slot: np.ndarray, cells: np.ndarray, chunk: int = 20000) -> np.ndarray:
        """v_n(C) >= max of g over C ∩ S_n for each (slot, cell); -inf if C ∩ S_n is empty;
        +inf if a non-finite number appeared (never pruned, never trusted)."""
        out = np.empty(slot.size)
        s = self.frames.local

        split = self.cell_split
        cap = None if BOXES_PER_CELL is None else {
            "first": BOXES_PER_CELL, "both": MIXED_SPLIT_BOXES, "power": POWER_SPLIT_BOXES}[split]

        def value(k):
            sl, c = slot[k], cells[k]
            piv = (c[:, 0], c[:, 1], c[:, 2], c[:, 3], np.zeros(sl.size))
            bb = branch_and_bound(s, self.lam, sl, rtol=self.rtol_now, atol=self.atol_now,
                                  max_boxes=self.max_boxes, max_rounds=200, g_pivot=piv, splits_q=1,
                                  deadline=self.deadline,
                                  max_per_group=cap, split_by_first=split == "first",
                                  power_only=split == "power")
            v = bb.upper + self.frames.margin
            out[k] = np.where(np.isnan(v), np.inf, v)
            return bb.boxes

        def run(idx):
            return sum(value(idx[a:a + chunk]) for a in range(0, idx.size, chunk))

        # in two threads, two halves side by side (each cell's value is its own branch and bound)
        every = np.arange(slot.size)
        threaded = self._threaded(slot.size)
        one, two = np.array_split(every, 2) if threaded else (every, every[:0])
        boxes = sum(side_by_side(threaded, lambda: run(one), lambda: run(two)))
        self.boxes += boxes
        self.work += boxes
        return out

    def _power_ratio(self, along) -> float:
        """The median over the transmitting slots of what the first-order box bound loses
        against the second-order one (:data:`POWER_SPLIT_RATIO`, :data:`MIXED_SPLIT_RATIO`),
        at the points of ``along`` ((N, 2) [m]) and the power that earns most there at λ
        (of 201, :func:`nlpsec.relax.lagrangian.rate_grid`); 0 without ``along`` or where
        no slot transmits. Any choice it makes gives valid values; it decides only where
        the cells' boxes go."""
        s, N = self.s, self.s.N
        if along is None:
            return 0.0
        q = np.asarray(along, dtype=float).reshape(N, 2)
        slots = np.arange(N)
        grid, R = rate_grid(self.scenario, q, 201)
        with np.errstate(all="ignore"):
            vals = R - self.lam * grid[None, :]
            best = np.argmax(vals, axis=1)
            g, P = vals[slots, best], grid[best]
            h, dp = 0.05 * s.step_relaxed, 1e-4 * s.p_max
            box = (q[:, 0] - h, q[:, 0] + h, q[:, 1] - h, q[:, 1] + h,
                   np.maximum(P - dp, 0.0), np.minimum(P + dp, s.p_max), slots)
            first = box_bound_first(s, self.lam, *box) - g
            second = box_bound_second(s, self.lam, *box) - g
            on = (P > 0) & (g > 0) & np.isfinite(first) & np.isfinite(second)
            if not np.any(on):
                return 0.0
            return float(np.median(first[on] / np.maximum(second[on], 1e-300)))

    def _threaded(self, cells: int) -> bool:
        """Whether work on this many cells runs in two threads."""
        return self.threads > 1 and cells >= THREAD_CELLS

    def _drop(self, mask: np.ndarray) -> None:
        keep = ~mask
        self.cells, self.slot, self.value = self.cells[keep], self.slot[keep], self.value[keep]

    def _skip_zero_cells(self) -> None:
        """Make the active slots that are mostly zero cells skippable, and drop the zero
        cells of every skippable slot (a chain jumps over the slot where a trajectory
        lies in one of them; each skippable slot adds ``IDLE_VALUE`` to every chain);
        a skippable slot left without cells leaves the DP like an idle one."""
        N = self.s.N
        zero = self.value <= IDLE_VALUE
        count = np.bincount(self.slot, minlength=N)
        zeros = np.bincount(self.slot[zero], minlength=N)
        newly = np.zeros(N, dtype=bool)
        newly[self.active] = (zeros[self.active] > 0) & (zeros[self.active] >= ZERO_SHARE * count[self.active])
        self.skip |= newly
        drop = zero & self.skip[self.slot]
        if np.any(drop):
            self._dp = None
            self._drop(drop)
            count = np.bincount(self.slot, minlength=N)
            self.active = self.active[~self.skip[self.active] | (count[self.active] > 0)]

    def _idle_slots(self) -> None:
        """Make idle the active slots of smallest largest cell value while their values add
        up to at most ``_idle_room`` (:data:`IDLE_SHARE`): each leaves the programme and
        adds its largest cell value (``IDLE_VALUE`` at least, if skippable) to every chain,
        the same relaxation as for the first idle slots."""
        room = self._idle_room - self.idle_extra
        if room <= 0 or self.active.size == 0:
            return
        N = self.s.N
        top = np.full(N, -np.inf)
        np.maximum.at(top, self.slot, self.value)
        top = np.where(self.skip, np.maximum(top, IDLE_VALUE), top)[self.active]
        order = np.argsort(top, kind="stable")
        take = order[np.cumsum(np.maximum(top[order], 0.0)) <= room]
        take = take[np.isfinite(top[take])]
        if take.size == 0:
            return
        slots = self.active[take]
        added = float(np.sum(np.maximum(top[take], 0.0)))
        self.idle_extra += added
        self.idle_sum += added
        gone = np.zeros(N, dtype=bool)
        gone[slots] = True
        self.skip[slots] = False
        self.active = self.active[~gone[self.active]]
        self._dp = None
        self._drop(gone[self.slot])

    def _chains(self) -> ChainDP:
        """The DP over the cells (sorted by slot first, in place)."""
        order = np.argsort(self.slot, kind="stable")
        if self.active.size:
            self.cells, self.slot, self.value = self.cells[order], self.slot[order], self.value[order]
        dp = best_chains(Programme(
            N=self.s.N, cells=self.cells, slot=self.slot, value=self.value, active=self.active, skip=self.skip,
            idle_sum=self.idle_sum, step=self.s.step_relaxed, frames=self.frames,
            q_start=self.scenario.q_start, q_end=self.scenario.q_end, threaded=self._threaded(self.slot.size)))
        cells = self.cells.shape[0]
        work = DP_WEIGHT * cells + dp.visits // VISITS_PER_UNIT
        self.work += work
        if cells:
            self.dp_per_cell = work / cells
        return dp

    def dp_cost(self, cells: int | None = None) -> int:
        """The work units [:data:`DP_WEIGHT`] a DP over ``cells`` cells (default: those
        alive) is expected to cost, at the last DP's work per cell."""
        return int(math.ceil(self.dp_per_cell * (self.cells.shape[0] if cells is None else cells)))

    def _to_aesr(self, total_sum: float) -> float:
        """(1 - eps_b) [λ P_bar + total / N], rounded outward (sum units -> AESR)."""
        s = self.s
        mean = max(total_sum, 0.0) / s.N
        v = (1.0 - self.scenario.eps_bob) * (self.lam * s.p_avg + mean)
        return v * (1.0 + 1e3 * REL) + 1e3 * REL

    def _from_aesr(self, aesr_value: float) -> float:
        """The chain-sum threshold below which a cell cannot beat ``aesr_value``."""
        s = self.s
        return (aesr_value / (1.0 - self.scenario.eps_bob) - self.lam * s.p_avg) * s.N * (1 - 1e3 * REL) \
            - 1e3 * REL * s.N

    # ---- the loop ----------------------------------------------------------------
    def refine(self, incumbent: float, *, target: float, work_limit: int,
               max_cells: int = MAX_CELLS, useful_below: float | None = None,
               horizon: int | None = None, deadline: float | None = None) -> ChainState:
        """Prune and split until the bound is at most ``target`` or this call has spent
        ``work_limit`` work units (:data:`DP_WEIGHT`); ``incumbent`` is the AESR of a
        feasible design (where the slack that the splits share out starts).

        ``useful_below``: a bound already known (e.g. :func:`nlpsec.upper_bound`'s). The
        chain only helps once its own bound is below it, so the loop also stops when, at
        the rate of its last rounds (bound per work unit), it would not get there within
        the work left (checked after ``STALL_AFTER`` units over all calls: its first
        rounds are not a rate). ``horizon``: the work the caller may still give the chain
        over all its calls (default ``work_limit``), which that rule compares with.
        ``max_cells``: the cells alive at most (memory). ``deadline``: a
        ``time.perf_counter()`` value at which the call stops too (a cap: where it binds,
        the result depends on the machine's speed).

        Cells are pruned at (just below) ``target``: a later call with a lower target
        cannot get below that one (its cells are gone; the bound stays valid). The
        global backend's targets only rise with its incumbent.

        Returns the state after the last round (its ``value`` is the best bound so far)."""
        t0, w0 = time.perf_counter(), self.work
        horizon = work_limit if horizon is None else max(horizon, work_limit)
        self.deadline = deadline
        thr = self._from_aesr(max(incumbent, 0.0)) if incumbent > 0 else -math.inf
        # cells are pruned at the target, not at the incumbent: a chain through a pruned cell
        # is then worth at most (nearly) the target, so the bound max(best chain, pruned) can
        # still reach it, and the cells whose chains lie between the two (most cells late
        # in a run) leave the DP. Splits still share out the slack above the incumbent.
        prune_at = max(incumbent, 0.0) + max(target - max(incumbent, 0.0), 0.0) * (1.0 - PRUNE_MARGIN)
        thr_prune = max(thr, self._from_aesr(prune_at)) if prune_at > 0 else thr
        goal = min(target, self.best_value)
        if incumbent > 0 and math.isfinite(goal) and goal > incumbent:
            # the gap in sum units (before the outward rounding, which _to_aesr adds)
            gap = (goal - incumbent) / (1.0 - self.scenario.eps_bob) * self.s.N
            self._idle_room = max(self._idle_room, IDLE_SHARE * gap)
            self._idle_slots()
        dp_cost = self.dp_cost()
        if self.rounds and (0 if self._dp_stands() else dp_cost) + dp_cost > work_limit:
            # no room for a DP (unless the last one stands), splits and the next DP
            return self._state(t0, "work")
        while True:
            dp = self._round(incumbent, thr_prune)
            if self.best_value <= target or self.cells.shape[0] == 0:
                reason = "target" if self.best_value <= target else "empty"
                break
            self._retune(incumbent, dp.total)
            used = self.work - w0
            self.history.append((self.work, self.best_value))
            ran = self.work - self.history[0][0]
            if (useful_below is not None and ran >= min(STALL_AFTER, 0.5 * horizon)
                    and stalled(self.history, useful_below, (horizon - used) * STALL_MARGIN)):
                log.info("chain: stopped at %.6f, above the known bound %.6f, and not getting there "
                         "in the %d work units left at its current rate", self.best_value, useful_below,
                         horizon - used)
                reason = "stalled"
                break
            if deadline is not None and time.perf_counter() > deadline:
                reason = "time"
                break
            split, reason = self._choose_splits(dp, thr, max_cells)
            if split is None:
                break
            # the next round's DP cannot be cut: start the round only if its DP fits
            # (at most 4 cells per split cell)
            if used + self.dp_cost(self.cells.shape[0] + 3 * np.count_nonzero(split)) > work_limit:
                reason = "work"
                break
            split = self._within(split, dp.through, horizon - used)
            if split is None:
                reason = "work"
                break
            self._split(split)
        return self._state(t0, reason)

    def _within(self, split: np.ndarray, through: np.ndarray, left: float) -> np.ndarray | None:
        """The splits of ``split`` whose boxes and the DP after them fit in ``left`` work
        units (the caller's work over all its calls), at the last round's boxes per split
        cell and the last DP's work per cell, grown as the square root of the cells: all
        of them, or as many of those with the best chains as fit, or None if not one fits.
        Before the first split round, all of them."""
        if self.boxes_per_split is None:
            return split
        cells = self.cells.shape[0]

        def cost(k):   # k splits' boxes and the DP after them (up to 3 more cells each)
            more = cells + 3 * k
            # a search visits about sqrt(cells per slot) nodes along the edge of reach (a
            # k-d tree's range search): the DP's work per cell grows so with the cells
            return k * self.boxes_per_split + self.dp_cost(more) * math.sqrt(max(more / max(cells, 1), 1.0))

        n = int(np.count_nonzero(split))
        if cost(n) <= left:
            return split
        lo, hi = 0, n            # the most splits that fit: cost is increasing in k
        while lo < hi:
            mid = (lo + hi + 1) // 2
            lo, hi = (mid, hi) if cost(mid) <= left else (lo, mid - 1)
        k = lo
        if k < 1:
            return None
        idx = np.flatnonzero(split)
        out = np.zeros_like(split)
        out[idx[np.argsort(-through[idx], kind="stable")[:k]]] = True
        return out

    def _round(self, incumbent: float, thr_prune: float) -> ChainDP:
        """One round's DP (or the last one, when it still stands), the bound it gives,
        and the cells it prunes; the DP's result over the cells left."""
        if self._dp_stands():
            dp = self._dp
        else:
            t_dp = time.perf_counter()
            dp = self._chains()
            self.last_dp = time.perf_counter() - t_dp
            self.rounds += 1
        bound_sum = max(dp.total, self.pruned_max)
        value = self._to_aesr(bound_sum) if math.isfinite(bound_sum) else (
            0.0 if bound_sum == -math.inf else math.inf)
        if value < self.best_value:
            self.best_value, self.best_path = value, dp.path
        # prune cells that no chain above the threshold passes
        through = dp.through
        dead = through <= thr_prune
        if np.any(dead):
            self.pruned_max = max(self.pruned_max, float(np.max(through[dead])))
            self.pruned += int(np.count_nonzero(dead))
            self._drop(dead)
            through = through[~dead]
        self._dp = ChainDP(dp.total, through, dp.path, dp.visits)
        log.info("chain round %d: bound %.6f, incumbent %.6f, cells %d (pruned %d), boxes %d, DP %.2f s",
                 self.rounds, self.best_value, incumbent, self.cells.shape[0], self.pruned, self.boxes,
                 self.last_dp)
        return self._dp

    def _retune(self, incumbent: float, total: float) -> None:
        """The next cells' branch-and-bound tolerances, from the gap left."""
        # new cells need values only as exact as the gap left: a cell's looseness adds
        # at most its rtol to the chain sum's relative value
        if incumbent > 0 and math.isfinite(self.best_value) and self.best_value > 0:
            gap = (self.best_value - incumbent) / self.best_value
            self.rtol_now = min(max(self.cell_rtol, GAP_SHARE * gap), 1e-2)
        # and a chain adds one cell per active slot: an absolute tolerance of rtol times
        # the mean slot value adds at most rtol to the sum's relative value as well, and
        # spares the cells of small value
        if math.isfinite(total) and total > 0:
            self.atol_now = max(self.cell_atol, self.rtol_now * total / max(self.active.size, 1))

    def _choose_splits(self, dp: ChainDP, thr: float, max_cells: int) -> tuple[np.ndarray | None, str]:
        """(mask of the cells to split this round, "") or (None, why no split is made)."""
        through, total = dp.through, dp.total
        size = np.maximum(self.cells[:, 1] - self.cells[:, 0], self.cells[:, 3] - self.cells[:, 2])
        lo = thr if math.isfinite(thr) else float(np.min(through))
        cut = lo + SPLIT_FRACTION * (total - lo) if math.isfinite(total) else lo
        split = (through >= cut) & (size > self.min_size)
        if np.count_nonzero(split) == 0:
            split = (through > thr) & (size > self.min_size)
        while np.count_nonzero(split) == 0 and self.min_size > MIN_SIZE_FLOOR:
            # every cell that matters is at the smallest size: go smaller (tiny optima at
            # the edge of reach, where the rate changes by about its own value per metre)
            self.min_size = max(self.min_size / 4.0, MIN_SIZE_FLOOR)
            split = (through >= cut) & (size > self.min_size)
        if np.count_nonzero(split) == 0:
            return None, "no split"
        # of those, only the cells that add most to a move's length (SLACK_SHARE), but at
        # least as many as a DP over the cells alive costs in boxes (at the last round's
        # boxes per split cell), the largest first: a round's DP costs as much however few
        # it splits
        slack = self._move_slack()
        worth = np.flatnonzero(split)
        split &= slack >= SLACK_SHARE * float(np.max(slack[split]))
        fill = 0 if self.boxes_per_split is None else int(self.dp_cost() / self.boxes_per_split)
        if np.count_nonzero(split) < fill:
            split[worth[np.argsort(-slack[worth], kind="stable")[:fill]]] = True
        per_round = max(MAX_SPLITS_PER_ROUND, int(SPLITS_PER_CELL * self.cells.shape[0]))
        budget = min(max_cells - self.cells.shape[0], 3 * per_round)
        if 3 * np.count_nonzero(split) > budget:
            # keep to the budget (and each round short): the cells with the best chains first
            idx = np.flatnonzero(split)
            k = budget // 3
            if k < 1:
                return None, "cell budget"   # the bound so far stands
            keep = idx[np.argsort(-through[idx], kind="stable")[:k]]
            split = np.zeros_like(split)
            split[keep] = True
        return split, ""

    def _dp_stands(self) -> bool:
        """Whether the last DP's result still holds (no cell split since; pruning keeps it)."""
        return self._dp is not None and self._dp.through.size == self.cells.shape[0]

    def _move_slack(self) -> np.ndarray:
        """Per cell [m]: its extents' sum, the most they add to a move's length in any
        direction. Not :meth:`_split`'s estimate along the best design's motion: the
        best chain can run elsewhere."""
        return (self.cells[:, 1] - self.cells[:, 0]) + (self.cells[:, 3] - self.cells[:, 2])

    def _state(self, t0: float, reason: str) -> ChainState:
        return ChainState(value=self.best_value, rounds=self.rounds, cells=int(self.cells.shape[0]),
                          pruned=self.pruned, boxes=self.boxes, path=self.best_path,
                          wall_time=time.perf_counter() - t0, work=self.work, reason=reason)

    def _split(self, mask: np.ndarray) -> None:
        """Split each masked cell in four, or, in frames along the motion, in two across
        the axis that adds more to a move's slack: a move between cells can be longer
        than v_max dt by about the cells' extent h_u along the motion, and by h_v² / D
        (D = v_max dt) plus h_v sin(half the turn) for the extent h_v across it; cells
        thin along and long across need far fewer cells for the same slack where the
        path runs straight."""
        self._dp = None
        c, sl, parent = self.cells[mask], self.slot[mask], self.value[mask]
        xm, ym = 0.5 * (c[:, 0] + c[:, 1]), 0.5 * (c[:, 2] + c[:, 3])
        hu, hv = c[:, 1] - c[:, 0], c[:, 3] - c[:, 2]
        if self.frames.rotated:
            slack_v = hv * hv / self.s.step_relaxed + hv * self.frames.turn[sl]
            only_u = (hu > SPLIT_RATIO * slack_v) & (hu > self.min_size)
            only_v = ~only_u & (slack_v > SPLIT_RATIO * hu) & (hv > self.min_size)
        else:
            only_u = only_v = np.zeros(sl.size, dtype=bool)
        four = ~(only_u | only_v)
        q4, qu, qv = c[four], c[only_u], c[only_v]
        kids = np.concatenate([
            np.column_stack([q4[:, 0], xm[four], q4[:, 2], ym[four]]),
            np.column_stack([xm[four], q4[:, 1], q4[:, 2], ym[four]]),
            np.column_stack([q4[:, 0], xm[four], ym[four], q4[:, 3]]),
            np.column_stack([xm[four], q4[:, 1], ym[four], q4[:, 3]]),
            np.column_stack([qu[:, 0], xm[only_u], qu[:, 2], qu[:, 3]]),
            np.column_stack([xm[only_u], qu[:, 1], qu[:, 2], qu[:, 3]]),
            np.column_stack([qv[:, 0], qv[:, 1], qv[:, 2], ym[only_v]]),
            np.column_stack([qv[:, 0], qv[:, 1], ym[only_v], qv[:, 3]]),
        ])
        kslot = np.concatenate([np.tile(sl[four], 4), np.tile(sl[only_u], 2), np.tile(sl[only_v], 2)])
        kpar = np.concatenate([np.tile(parent[four], 4), np.tile(parent[only_u], 2), np.tile(parent[only_v], 2)])
        kids = shrink_to_set(self.s, kslot, kids, centres=self.frames.centres)
        boxes0 = self.boxes
        kval = np.minimum(self._values(kslot, kids), kpar)   # a child is inside its parent
        self.boxes_per_split = max((self.boxes - boxes0) / max(c.shape[0], 1), 1.0)
        self._drop(mask)
        self.cells = np.concatenate([self.cells, kids])
        self.slot = np.concatenate([self.slot, kslot])
        self.value = np.concatenate([self.value, kval])
        self._drop(np.isneginf(self.value))   # certified empty
        self._skip_zero_cells()
        self._idle_slots()

