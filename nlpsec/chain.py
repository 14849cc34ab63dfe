"""The chain relaxation: a certified bound that couples consecutive slots.

Why: :func:`nlpsec.bound.upper_bound` relaxes the trajectory to independent points
q_n ∈ S_n (each slot's reachable set). Where the UAV must turn before it reaches Bob,
every slot then sits at the tip of its own set, and the real path, which must bend
toward the turn, loses a little in *every* slot (measured at T = 42 s, L = 400: the
bound's slot values exceed those of the best design's slots by 0.002-0.006 bits on the
out and back legs and by 0.037 bits at the turn; pairwise or star coupling around one
slot recovers little because the loss is spread along the whole path).

What: at a fixed multiplier λ of (3a) (step 2 of :mod:`nlpsec.bound`), the Lagrangian
bound is

    AESR* <= (1 - eps_b) [ λ P_bar + (1/N) max_{q feasible for (1)} Σ_n g(q_n) ],
    g(q) = max(0, max_{0 <= P <= P_max} R(q, P) - λP),

and g depends on the position only. Partition each S_n into cells (boxes clipped to
S_n). With v_n(C) >= max of g over C ∩ S_n (the branch and bound of step 3 restricted
to the cell, :func:`nlpsec.bound._branch_and_bound` with a zero-radius pivot box), and
cells C, C' of slots n, n+1 *compatible* when their boxes are at most v_max dt apart
(every feasible move joins compatible cells), dynamic programming over the cells gives

    max_{q feasible} Σ_n g(q_n) <= max over chains C_1 ... C_N of compatible cells of Σ v_n(C_n),

because a feasible trajectory passes through one chain of cells (its points lie in
them) whose values bound its own. Forward values F_n and backward values B_n give, for
each cell, the best chain through it, F_n + B_n - v_n.

Adaptive refinement: a cell whose best chain is at most a threshold t is pruned for
good, and the bound becomes max(t, best chain over the cells left): a trajectory
through a pruned cell was bounded by t when the cell was pruned (all its cells were
still present then), any other one by the final chains. Any t gives a valid bound; t
lies just below the target the caller asks for (above the incumbent, a feasible
design's value), so the bound can still reach the target, and the cells whose chains
lie between the incumbent and the target, most cells late in a run, leave the DP.
Cells whose best chain is in the top quarter of the remaining slack are split in four
(a child's value is at most its parent's), so cells become small (against v_max dt)
only where the path can still go, and stay large elsewhere; of those, a round splits only
the cells whose extents are at least ``SLACK_SHARE`` of the largest (a cell already small
against the others adds little to any move, and splitting it lowers no chain). Each
round's value is a valid bound; the smallest is kept.

Idle slots: a slot whose cells are all worth at most ``IDLE_VALUE`` (no positive rate
anywhere in its set, as for most slots of a short flight) leaves the dynamic programme.
Its largest cell value is added as a constant, and its neighbours in the chain become
compatible when their boxes are at most k v_max dt apart, k the number of moves between
them: a relaxation (the idle slots' own sets are dropped), so still a valid bound, with
the cells spent where the value is.

Skippable slots: where the positive rate is confined to a small region (tiny optima on
random geometries), most cells of the slots near it are zero cells (worth at most
``IDLE_VALUE``), and their best chains equal the best chain: they were split round after
round (the geometry study's geometry 47, seed 0, T = 50 s, L = 400: 194,000 of 206,000
cells, 62,000 of them in one slot with no positive cell left, the bound stalled 6 % above
the design). A slot that is at least ``ZERO_SHARE`` zero cells becomes skippable: its
zero cells leave the DP for good, and a chain may jump over it, from a cell of slot n to
one of slot m when their boxes are at most (m - n) v_max dt apart, adding ``IDLE_VALUE``
per skippable slot. A trajectory whose point in slot j lies in a dropped zero cell is
then covered by the chain of its other points (it earns at most ``IDLE_VALUE`` there, and
its points in slots n and m are at most (m - n) v_max dt apart); a chain must still visit
a cell of every other slot, may start in the first slot after which only skippable ones
lie before it, and end likewise. The predecessors of a slot are then all slots back to
the last kept one (a chain DP over those pairs; none more where no slot is skippable).
Measured there, the global backend with a 30 s limit and the same design (0.004469),
with ZERO_SHARE at 0.5 then: chain bound 0.004648 instead of 0.004776, with 108,000
cells instead of 206,000.

Frames along the motion: a move between two cells of size h can be longer than
v_max dt by about h, and the bound pays that slack in every move of a path that must
turn (T = 25 s: the best chain's moves were 10.1-10.2 m for v_max dt = 10 m). Only the
extent along the move costs to first order; across it a cell of width w adds w^2 / D
(plus w times the sine of half the turn). So each slot's cells are boxes in a frame
rotated to the best design's motion at that slot, and a cell is split across the axis
that adds more slack. Boxes of two slots then lie in different frames; their distance is
bounded below by the distance of their projections on either frame's axes (projection
never lengthens a distance), which keeps every feasible move between compatible cells.
Measured on the paper's T = 25 s, L = 400 at λ = 1.107 (the chain alone, commit
b62f22f): 2.16 % certified gap in 31 s against 3.24 % in 38 s with boxes in x, y.

Rounding: the cell values come rounded outward from the box bounds; the chain sums add
at most N values, and the final value gets a relative margin far above their rounding.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numba import njit

from .bound import _REL, _branch_and_bound, _Slots
from .model import LN2
from .scenario import Scenario

__all__ = ["ChainRelaxation", "ChainState", "design_lambda", "lagrangian_bound", "split_allocations"]

log = logging.getLogger(__name__)

#: Initial cells per slot: a grid of this many per side over S_n's bounding box.
INITIAL_SPLITS = 8
#: Cells whose best chain is above threshold + this fraction of the slack are split.
SPLIT_FRACTION = 0.75
#: The new cells' branch-and-bound tolerance is this share of the relative gap left
#: (at least ``cell_rtol``, at most 1 %).
GAP_SHARE = 0.05
#: A slot whose cells are all at most this [bits/channel use] leaves the chain (its
#: bound enters as a constant): far below the tolerances, above the rounding margins.
IDLE_VALUE = 1e-9
#: A round splits at most this many cells, or ``SPLITS_PER_CELL`` of the cells alive if
#: that is more, so that a round (and the time limit's granularity) stays short.
MAX_SPLITS_PER_ROUND = 8000
#: Late rounds are mostly their DP (the paper's T = 25 s, L = 400: 18.3 s of a 19.2 s
#: round at 400k cells), whose cost grows with the cells, so a round that splits more
#: pays for it with fewer rounds; a round then adds up to about 0.375 times the cells
#: alive. The chain alone, 40 s from the global designs, two threads, one run each after
#: the other (0 against 0.125): the study's five geometries left open, T = 61, 87, 94,
#: 99, 112 s, 0.210 / 0.164 %, 0.242 / 0.212 %, 0.205 / 0.183 %, 0.626 / 0.486 %,
#: 0.597 / 0.632 % (worse); the paper's T = 25 s, L = 400: 1.213 / 1.200 %. Gains of the
#: size of the run-to-run spread.
SPLITS_PER_CELL = 0.125
#: In frames along the motion, a cell is split across one axis only when that axis's
#: slack (:meth:`ChainRelaxation._split`) is this many times the other's, else in four.
SPLIT_RATIO = 2.0
#: Boxes the branch and bound of each new cell keeps open, over its rounds, at most: a
#: cell whose value is still open then keeps its open boxes' bounds (valid, looser) and
#: is split if it matters (large cells far from Bob cost thousands of boxes each, and a
#: cell shrunk to a sliver where no feasible point is found would cost without end).
#: Small: the chain's own splits refine a cell where its value matters, and its DP is
#: what they cost (the paper's six turning cases, T = 40 and 42 s, the chain alone to
#: 0.1 % as in benchmarks/bench_chain.py but from the global backend's designs, the
#: other changes of this commit not yet made: 57 s in all at 20, 80 s at 2000).
BOXES_PER_CELL: int | None = 20
#: Cells are pruned where their best chain is below the target less this fraction of the
#: gap between target and incumbent (so that the pruned cells never hold the bound above
#: the target through the outward rounding of the chain sums).
PRUNE_MARGIN = 1e-3
#: The chain DP runs its two passes in two threads from this many cells on (below, a
#: thread's start costs more than it saves).
THREAD_CELLS = 5000
#: A slot whose cells are at least this share zero cells (worth at most ``IDLE_VALUE``)
#: becomes skippable: its zero cells leave the chain, which may jump over the slot.
#: High, so that jumps stay short where zero and positive cells mix (the paper's
#: T = 40 s: slots 9-11 and 28-30 only); at 0.5 as at 0.9 the study's geometries 47 and
#: 36 (seed 0) are certified.
ZERO_SHARE = 0.9
#: Of the cells worth splitting, a round splits only those whose extents
#: (:meth:`ChainRelaxation._move_slack`) are at least this share of the largest:
#: splitting a cell already small against the others lowers no chain (the geometry
#: study's T = 34 s: 136,000 of 162,000 cells in the four slots before q_F, 0.002-0.02 m
#: along the motion, while the best chain gained its 0.3 % in the middle slots, whose
#: cells were 0.04-0.1 m by 0.2-0.5 m). The study's geometries left uncertified at
#: 60 s, the chain alone for 40 s from their designs, two threads: without the rule
#: 0.294 % (T = 34 s), 0.252 % (T = 105 s), 1.697 % (T = 112 s); at 0.25 certified,
#: certified, 1.248 %. One thread, on nine of them: 0.1 gave the lowest bound on six
#: (T = 112 s: 1.19 % at 0.1, 2.24 % at 0.25, 3.68 % at 0.5), 0.25 on two (T = 99 s:
#: 0.64 % against 0.81 %), and both certified T = 34 s.
SLACK_SHARE = 0.1
#: The smallest cell edge [m] that :meth:`ChainRelaxation.refine` goes down to when every
#: cell worth splitting is at ``min_size``.
MIN_SIZE_FLOOR = 1e-4
#: The next chain DP is allowed this many times the last one's time per cell (it cannot
#: be cut, and its time per cell varies from round to round: 5.2-7.0 µs on the study's
#: T = 61 s, L = 1000, one thread, over its last four rounds).
DP_MARGIN = 1.5
#: Cells alive at most (memory: a few MB per 10k cells; time: the chain DP).
MAX_CELLS = 1_000_000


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
    #: why the last call stopped: "target", "time", "stalled", "empty", "no split" or
    #: "cell budget" (only "time" means more time could still lower the bound)
    reason: str = "time"


class ChainRelaxation:
    """Dynamic programming over cells of the slots' reachable sets (module docstring).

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
        (their values then looser, still valid).
    along : array (N, 2) [m], optional
        A trajectory (the best design's): each slot's cells are boxes in a frame whose
        first axis follows its motion at that slot, split so that they are thin along the
        motion and long across it (:meth:`_split`). Any frames give a valid bound; the
        default is the identity (boxes in x, y, split in four).
    threads : int
        1, or 2: the chain DP's forward and backward passes side by side, and the new
        cells' branch and bound in two halves (the same values as with 1, unless
        ``deadline`` cuts a branch and bound, which depends on timing either way).
    """

    def __init__(self, scenario: Scenario, lam: float, *, feas_tol: float = 1e-6,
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
        self.s = _Slots.of(scenario, feas_tol)
        self._frames(along)
        self.cell_rtol, self.cell_atol = cell_rtol, cell_atol
        self.rtol_now = cell_rtol     # the tolerance of the next cells' branch and bounds
        self.atol_now = cell_atol     # and its absolute part [bits/channel use]
        self.min_size = float(min_size)
        self.max_boxes = int(max_boxes)
        self.boxes = 0
        # perf_counter() by which the cells' branch and bounds must end (the initial ones
        # here: a cut value is looser, still valid); refine() sets it per round
        self.deadline: float | None = deadline
        self.last_dp = 0.0                   # wall time of the last chain DP [s]
        self.dp_per_cell = 0.0               # and per cell it had [s]
        # the last DP's (total, through, path) while no cell was split since: pruning keeps
        # it exact (a cell's best chain never passes a pruned cell, whose chains are all
        # below the threshold), so a call that starts where the last one stopped reuses it
        self._dp: tuple | None = None
        self.history: list[tuple[float, float]] = []   # (perf_counter(), best bound) per round
        self.rounds = 0
        self.pruned = 0
        self.pruned_max = -math.inf     # largest best-chain value of a pruned cell (sum units)
        self.best_value = math.inf      # smallest bound so far [bits/channel use]
        self.best_path: np.ndarray | None = None
        N = self.s.N
        # per slot: cells as (u0, u1, v0, v1) rows in the slot's frame and their values v
        x_lo, x_hi, y_lo, y_hi = self._local_box()
        cells, slots = [], []
        t = np.linspace(0.0, 1.0, INITIAL_SPLITS + 1)
        for n in range(N):
            k = 1 if n in (0, N - 1) else INITIAL_SPLITS
            tx = x_lo[n] + t[:: INITIAL_SPLITS // k] * (x_hi[n] - x_lo[n])
            ty = y_lo[n] + t[:: INITIAL_SPLITS // k] * (y_hi[n] - y_lo[n])
            for i in range(k):
                for j in range(k):
                    cells.append((tx[i], tx[i + 1], ty[j], ty[j + 1]))
                    slots.append(n)
        self.slot = np.asarray(slots, dtype=int)
        self.cells = _shrink_to_set(self.s, self.slot, np.asarray(cells, dtype=float), centres=self.centres)
        self.value = self._values(self.slot, self.cells)
        self._drop(np.isneginf(self.value))   # certified empty
        # slots with no cell above IDLE_VALUE leave the chain: each adds at most its
        # largest cell value (a constant), and the moves across them become one move
        # of several steps (a relaxation: their own sets are dropped). On short flights
        # most slots have no positive rate anywhere (paper T = 25 s: 18 of 25).
        top = np.full(N, -np.inf)
        np.maximum.at(top, self.slot, self.value)
        idle = np.isfinite(top) & (top <= IDLE_VALUE)
        self.idle_sum = float(np.sum(np.maximum(top[idle], 0.0)))
        self.active = np.flatnonzero(~idle & (top > -np.inf))
        self._drop(idle[self.slot])
        # skippable slots (module docstring): a chain may jump over them
        self.skip = np.zeros(N, dtype=bool)
        self._skip_zero_cells()

    # ---- pieces --------------------------------------------------------------
    def _frames(self, along) -> None:
        """Each slot's frame: its first axis along the motion of the trajectory ``along``
        at that slot (central difference), so that cells can be thin along the motion and
        long across it (see :meth:`_split`); the identity without ``along``."""
        s = self.s
        N = s.N
        theta = np.zeros(N)
        self.turn = np.ones(N)            # sin of half the turn at each slot (1: unknown)
        if along is not None:
            q = np.asarray(along, dtype=float).reshape(N, 2)
            d = np.zeros((N, 2))
            if N > 1:
                d[1:-1] = q[2:] - q[:-2]
                d[0], d[-1] = q[1] - q[0], q[-1] - q[-2]
            ok = np.hypot(d[:, 0], d[:, 1]) > 1e-9 * max(s.step_relaxed, 1e-300)
            theta[ok] = np.arctan2(d[ok, 1], d[ok, 0])
            for n in range(1, N):   # a hover keeps the last direction
                if not ok[n]:
                    theta[n] = theta[n - 1]
            m = np.diff(q, axis=0)
            a = np.arctan2(m[:, 1], m[:, 0])
            moving = np.hypot(m[:, 0], m[:, 1]) > 1e-6 * s.step_relaxed
            half = np.abs(np.angle(np.exp(1j * (a[1:] - a[:-1])))) / 2
            self.turn[1:-1] = np.where(moving[1:] & moving[:-1], np.sin(half), 1.0)
        self.rotated = along is not None and bool(np.any(theta != 0))
        self.cos, self.sin = np.cos(theta), np.sin(theta)
        if not self.rotated:
            self.cos, self.sin = np.ones(N), np.zeros(N)
        # the discs' centres, Bob and Eve in each slot's frame
        self.centres = [self._to_local(c) for c, _ in s.discs]
        # the per-slot relaxation with each slot's positions in its frame (distances, and
        # so every bound, are those of the original positions)
        self.s_local = s if not self.rotated else dataclasses.replace(
            s, bob=np.column_stack(self._to_local(s.bob)), eve=np.column_stack(self._to_local(s.eve)),
            discs=tuple((np.column_stack(cen), r) for cen, (_, r) in zip(self.centres, s.discs)),
            frame=(self.cos, self.sin))
        # rotating Bob, Eve and the discs' centres into the frames rounds them by a few
        # ulps of the coordinates; where those are huge against the altitude (1e5 m at
        # H = 0.01 m) that moves the rate by more than the bounds' margins. Each cell
        # value gets the rate's Lipschitz constant in q times that rounding, generously:
        # |dR/du| <= (1/ln 2 + 0.3 c_b) / u (γ sqrtV'(γ) <= 0.22), |grad u| <= 2 sqrt(u),
        # u >= H^2, and the same for Eve with w
        self.frame_margin = 0.0
        if self.rotated:
            size = 1.0 + max(float(np.max(np.abs(np.r_[c, s.bob, s.eve]))) + float(np.max(r))
                             for c, r in s.discs)
            lipschitz = 2.0 * (2.0 / LN2 + 0.3 * (s.c_b + s.c_e)) / math.sqrt(s.h2)
            self.frame_margin = lipschitz * 64.0 * np.finfo(float).eps * size

    def _to_local(self, point) -> tuple[np.ndarray, np.ndarray]:
        x, y = float(point[0]), float(point[1])
        return self.cos * x + self.sin * y, -self.sin * x + self.cos * y

    def _to_global(self, slot, u, v) -> tuple[np.ndarray, np.ndarray]:
        c, sn = self.cos[slot], self.sin[slot]
        return c * u - sn * v, sn * u + c * v

    def _local_box(self) -> tuple[np.ndarray, ...]:
        """(u_lo, u_hi, v_lo, v_hi) per slot: the bounding box of S_n in its frame."""
        r = [rr for _, rr in self.s.discs]
        return (np.max([cu - rr for (cu, _), rr in zip(self.centres, r)], axis=0),
                np.min([cu + rr for (cu, _), rr in zip(self.centres, r)], axis=0),
                np.max([cv - rr for (_, cv), rr in zip(self.centres, r)], axis=0),
                np.min([cv + rr for (_, cv), rr in zip(self.centres, r)], axis=0))

    def _values(self, slot: np.ndarray, cells: np.ndarray, chunk: int = 20000) -> np.ndarray:
        """v_n(C) >= max of g over C ∩ S_n for each (slot, cell); -inf if C ∩ S_n is empty;
        +inf if a non-finite number appeared (never pruned, never trusted)."""
        out = np.empty(slot.size)
        s = self.s_local

        def value(k):
            sl, c = slot[k], cells[k]
            piv = (c[:, 0], c[:, 1], c[:, 2], c[:, 3], np.zeros(sl.size))
            bb = _branch_and_bound(s, self.lam, sl, rtol=self.rtol_now, atol=self.atol_now,
                                   max_boxes=self.max_boxes, max_rounds=200, g_pivot=piv, splits_q=1,
                                   deadline=self.deadline, max_per_group=BOXES_PER_CELL,
                                   split_by_first=True)
            v = bb["upper"] + self.frame_margin
            out[k] = np.where(np.isnan(v), np.inf, v)
            return bb["boxes"]

        def run(idx):
            return sum(value(idx[a:a + chunk]) for a in range(0, idx.size, chunk))

        # in two threads, two halves side by side (each cell's value is its own branch and bound)
        every = np.arange(slot.size)
        threaded = self._threaded(slot.size)
        one, two = np.array_split(every, 2) if threaded else (every, every[:0])
        self.boxes += sum(_side_by_side(threaded, lambda: run(one), lambda: run(two)))
        return out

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

    def _chains(self):
        """Forward and backward chain values per cell, and the best chain's cells."""
        N = self.s.N
        act = self.active
        # the idle slots' largest values and IDLE_VALUE per skippable slot, in every chain
        const = self.idle_sum + IDLE_VALUE * np.count_nonzero(self.skip)
        if act.size == 0:   # every slot idle or skipped: the chain sum is that constant
            return const, np.zeros(0), None
        order = np.argsort(self.slot, kind="stable")
        self.cells, self.slot, self.value = self.cells[order], self.slot[order], self.value[order]
        starts = np.searchsorted(self.slot, np.arange(N + 1))

        def reach2(moves):
            return (moves * self.s.step_relaxed * (1 + _REL)) ** 2

        F = np.full(self.slot.size, -np.inf)
        Bk = np.full(self.slot.size, -np.inf)
        arg = np.full(self.slot.size, -1)
        K = act.size
        # a chain visits a cell in every kept slot and may jump over skippable ones: the
        # predecessors of active slot k are those back to the last kept one (all of them,
        # and the start, if none is kept before k); the successors likewise
        kept = np.r_[-1, np.flatnonzero(~self.skip[act]), K]
        last_kept = kept[np.searchsorted(kept, np.arange(K), side="left") - 1]   # the last kept < k, or -1
        next_kept = kept[np.searchsorted(kept, np.arange(K), side="right")]      # the first kept > k, or K

        def best_of(k, others, values, open_end):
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
                got, at = _max_compatible(self.cells[a0:a1], values[a0:a1], self.cells[b0:b1],
                                          reach2(abs(m - n)), frames=self._pair_frames(n, m),
                                          floor=best if (i or open_end) else None)
                better = got > best
                best[better], src[better] = got[better], a0 + at[better]
            return best, src

        def forward():
            for k in range(K):
                m = act[k]
                b0, b1 = starts[m], starts[m + 1]
                best, src = best_of(k, range(k - 1, max(last_kept[k], 0) - 1, -1), F, last_kept[k] < 0)
                F[b0:b1] = self.value[b0:b1] + best
                arg[b0:b1] = src

        def backward():
            for k in range(K - 1, -1, -1):
                n = act[k]
                a0, a1 = starts[n], starts[n + 1]
                best, _ = best_of(k, range(k + 1, min(next_kept[k], K - 1) + 1), Bk, next_kept[k] >= K)
                Bk[a0:a1] = self.value[a0:a1] + best

        # the two passes are independent: with a second core, the backward one runs in a
        # thread beside the forward one (the tree search is compiled with nogil, and numpy
        # releases the GIL in its array loops; measured with session 10's block scans at 141k
        # cells on the paper's T = 40 s: 3.94 s one after the other, 2.50 s)
        _side_by_side(self._threaded(self.slot.size), forward, backward)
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
            c = self.cells[idx]
            gx, gy = self._to_global(self.slot[idx], 0.5 * (c[:, 0] + c[:, 1]), 0.5 * (c[:, 2] + c[:, 3]))
            # the other slots' points: straight between the chain's cells (and the ends)
            at = np.r_[0, self.slot[idx], N - 1]
            pts = np.vstack([self.scenario.q_start, np.column_stack([gx, gy]), self.scenario.q_end])
            n = np.arange(N)
            path = np.column_stack([np.interp(n, at, pts[:, 0]), np.interp(n, at, pts[:, 1])])
        through = F + Bk - self.value + const
        through = np.where(np.isfinite(self.value), through, np.where(self.value > 0, np.inf, -np.inf))
        return total + const, through, path

    def _pair_frames(self, n: int, m: int):
        """(cos, sin) of slots n and m (the boxes' frames), or None when both are the identity."""
        if not self.rotated:
            return None
        return (self.cos[n], self.sin[n]), (self.cos[m], self.sin[m])

    def _to_aesr(self, total_sum: float) -> float:
        """(1 - eps_b) [λ P_bar + total / N], rounded outward (sum units -> AESR)."""
        s = self.s
        mean = max(total_sum, 0.0) / s.N
        v = (1.0 - self.scenario.eps_bob) * (self.lam * s.p_avg + mean)
        return v * (1.0 + 1e3 * _REL) + 1e3 * _REL

    def _from_aesr(self, aesr_value: float) -> float:
        """The chain-sum threshold below which a cell cannot beat ``aesr_value``."""
        s = self.s
        return (aesr_value / (1.0 - self.scenario.eps_bob) - self.lam * s.p_avg) * s.N * (1 - 1e3 * _REL) \
            - 1e3 * _REL * s.N

    # ---- the loop ----------------------------------------------------------------
    def refine(self, incumbent: float, *, target: float, time_limit: float,
               max_cells: int = MAX_CELLS, useful_below: float | None = None,
               horizon: float | None = None) -> ChainState:
        """Prune and split until the bound is at most ``target`` or ``time_limit`` [s] is
        spent; ``incumbent`` is the AESR of a feasible design (where the slack that the
        splits share out starts).

        ``useful_below``: a bound already known (e.g. :func:`nlpsec.upper_bound`'s). The
        chain only helps once its own bound is below it, so the loop also stops when, at
        the rate of its last rounds, it would not get there within the time left (checked
        after ``STALL_AFTER`` seconds of rounds over all calls: its first rounds are not a
        rate). ``horizon`` [s]: the time the caller may still give the chain over all its
        calls (default ``time_limit``), which that rule compares with.

        Cells are pruned at (just below) ``target``: a later call with a lower target
        cannot get below that one (its cells are gone; the bound stays valid). The
        global backend's targets only rise with its incumbent.

        Returns the state after the last round (its ``value`` is the best bound so far)."""
        t0 = time.perf_counter()
        horizon = time_limit if horizon is None else max(horizon, time_limit)
        thr = self._from_aesr(max(incumbent, 0.0)) if incumbent > 0 else -math.inf
        # cells are pruned at the target, not at the incumbent: a chain through a pruned cell
        # is then worth at most (nearly) the target, so the bound max(best chain, pruned) can
        # still reach it, and the cells whose chains lie between the two (most cells late
        # in a run) leave the DP. Splits still share out the slack above the incumbent.
        prune_at = max(incumbent, 0.0) + max(target - max(incumbent, 0.0), 0.0) * (1.0 - PRUNE_MARGIN)
        thr_prune = max(thr, self._from_aesr(prune_at)) if prune_at > 0 else thr
        if self.rounds and (0.0 if self._dp_stands() else self.last_dp) + DP_MARGIN * self.last_dp > time_limit:
            # no room for a DP (unless the last one stands), splits and the next DP
            return self._state(t0, "time")
        while True:
            if self._dp_stands():
                total, through, path = self._dp
            else:
                t_dp = time.perf_counter()
                total, through, path = self._chains()
                self.last_dp = time.perf_counter() - t_dp
                self.dp_per_cell = self.last_dp / max(self.cells.shape[0], 1)
                self.rounds += 1
            bound_sum = max(total, self.pruned_max)
            value = self._to_aesr(bound_sum) if math.isfinite(bound_sum) else (
                0.0 if bound_sum == -math.inf else math.inf)
            if value < self.best_value:
                self.best_value, self.best_path = value, path
            # prune cells that no chain above the threshold passes
            dead = through <= thr_prune
            if np.any(dead):
                self.pruned_max = max(self.pruned_max, float(np.max(through[dead])))
                self.pruned += int(np.count_nonzero(dead))
                self._drop(dead)
                through = through[~dead]
            self._dp = (total, through, path)
            log.info("chain round %d: bound %.6f, incumbent %.6f, cells %d (pruned %d), boxes %d, DP %.2f s",
                     self.rounds, self.best_value, incumbent, self.cells.shape[0], self.pruned, self.boxes,
                     self.last_dp)
            if self.best_value <= target or self.cells.shape[0] == 0:
                reason = "target" if self.best_value <= target else "empty"
                break
            # new cells need values only as exact as the gap left: a cell's looseness adds
            # at most its rtol to the chain sum's relative value (T = 67 s: gap 4-7 %)
            if incumbent > 0 and math.isfinite(self.best_value) and self.best_value > 0:
                gap = (self.best_value - incumbent) / self.best_value
                self.rtol_now = min(max(self.cell_rtol, GAP_SHARE * gap), 1e-2)
            # and a chain adds one cell per active slot: an absolute tolerance of rtol times
            # the mean slot value adds at most rtol to the sum's relative value as well, and
            # spares the cells of small value (T = 42 s: cells worth 0.003-0.1 bits at the
            # active part's ends took 1000-1900 boxes each at rtol alone)
            if math.isfinite(total) and total > 0:
                self.atol_now = max(self.cell_atol, self.rtol_now * total / max(self.active.size, 1))
            now = time.perf_counter()
            elapsed = now - t0
            self.history.append((now, self.best_value))
            ran = now - self.history[0][0]
            if (useful_below is not None and ran >= min(STALL_AFTER, 0.5 * horizon)
                    and _stalled(self.history, useful_below, horizon - elapsed)):
                log.info("chain: stopped at %.6f, above the known bound %.6f, and not getting there "
                         "in the %.1f s left at its current rate", self.best_value, useful_below,
                         horizon - elapsed)
                reason = "stalled"
                break
            # split the cells whose best chain is in the upper part of the slack
            size = np.maximum(self.cells[:, 1] - self.cells[:, 0], self.cells[:, 3] - self.cells[:, 2])
            lo = thr if math.isfinite(thr) else float(np.min(through))
            cut = lo + SPLIT_FRACTION * (total - lo) if math.isfinite(total) else lo
            split = (through >= cut) & (size > self.min_size)
            if np.count_nonzero(split) == 0:
                split = (through > thr) & (size > self.min_size)
            while np.count_nonzero(split) == 0 and self.min_size > MIN_SIZE_FLOOR:
                # every cell that matters is at the smallest size: go smaller. Tiny optima
                # at the edge of reach need it (the geometry study's geometry 47, seed 0,
                # T = 50 s, L = 400: the rate changes by about 1 of its own value per metre,
                # and the chain stopped at 0.02 m cells 0.5 % above the design)
                self.min_size = max(self.min_size / 4.0, MIN_SIZE_FLOOR)
                split = (through >= cut) & (size > self.min_size)
            if np.count_nonzero(split) == 0:
                reason = "no split"
                break
            # of those, only the cells that add most to a move's length (SLACK_SHARE)
            slack = self._move_slack()
            split &= slack >= SLACK_SHARE * float(np.max(slack[split]))
            per_round = max(MAX_SPLITS_PER_ROUND, int(SPLITS_PER_CELL * self.cells.shape[0]))
            budget = min(max_cells - self.cells.shape[0], 3 * per_round)
            if 3 * np.count_nonzero(split) > budget:
                # keep to the budget (and each round short): the cells with the best chains first
                idx = np.flatnonzero(split)
                k = budget // 3
                if k < 1:
                    reason = "cell budget"   # the bound so far stands
                    break
                keep = idx[np.argsort(-through[idx])[:k]]
                split = np.zeros_like(split)
                split[keep] = True
            # the next round's chain DP cannot be cut: allow it the last DP's time per cell
            # times the cells after the splits (at most 4 per split cell), with a margin,
            # and stop the new cells' branch and bounds in time for it (their values then
            # looser, still valid)
            next_dp = DP_MARGIN * self.dp_per_cell * (self.cells.shape[0] + 3 * np.count_nonzero(split))
            if time.perf_counter() - t0 + next_dp > time_limit:
                reason = "time"
                break
            self.deadline = t0 + time_limit - next_dp
            self._split(split)
        return self._state(t0, reason)

    def _dp_stands(self) -> bool:
        """Whether the last DP's result still holds (no cell split since; pruning keeps it)."""
        return self._dp is not None and self._dp[1].size == self.cells.shape[0]

    def _move_slack(self) -> np.ndarray:
        """Per cell [m]: its extents' sum, the most they add to a move's length in any
        direction. Not :meth:`_split`'s estimate along the best design's motion: the
        best chain can run elsewhere (the study's T = 112 s, L = 400: moves of 10.5 m for
        v_max dt = 10 m, cells 0.1-0.3 m along by 0.6-1 m across)."""
        return (self.cells[:, 1] - self.cells[:, 0]) + (self.cells[:, 3] - self.cells[:, 2])

    def _state(self, t0: float, reason: str) -> ChainState:
        return ChainState(value=self.best_value, rounds=self.rounds, cells=int(self.cells.shape[0]),
                          pruned=self.pruned, boxes=self.boxes, path=self.best_path,
                          wall_time=time.perf_counter() - t0, reason=reason)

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
        if self.rotated:
            slack_v = hv * hv / self.s.step_relaxed + hv * self.turn[sl]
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
        kids = _shrink_to_set(self.s, kslot, kids, centres=self.centres)
        kval = np.minimum(self._values(kslot, kids), kpar)   # a child is inside its parent
        self._drop(mask)
        self.cells = np.concatenate([self.cells, kids])
        self.slot = np.concatenate([self.slot, kslot])
        self.value = np.concatenate([self.value, kval])
        self._drop(np.isneginf(self.value))   # certified empty
        self._skip_zero_cells()


_EXECUTOR: ThreadPoolExecutor | None = None


def _executor() -> ThreadPoolExecutor:
    """One thread beside the caller's, started on first use: the chain DP's backward
    pass, and half of the new cells' branch and bound (``threads=2``)."""
    global _EXECUTOR
    if _EXECUTOR is None:
        _EXECUTOR = ThreadPoolExecutor(max_workers=1, thread_name_prefix="nlpsec-chain")
    return _EXECUTOR


def _side_by_side(threaded: bool, first, second) -> tuple:
    """(first(), second()): with ``threaded``, second runs in the chain's thread while
    first runs in the caller's; else one after the other. An exception of either
    propagates."""
    if not threaded:
        return first(), second()
    other = _executor().submit(second)
    return first(), other.result()


def _forget_executor() -> None:
    # a forked child has the executor but not its thread (fork copies only the calling
    # thread): it would wait on it for ever, so the child starts its own
    global _EXECUTOR
    _EXECUTOR = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_executor)


def _rate_grid(scenario: Scenario, trajectory, points: int) -> tuple[np.ndarray, np.ndarray]:
    """(P, R): ``points`` powers [W] from 0 to P_max and the bracket of (4) at each slot of
    ``trajectory`` and each of them (N, points) [bits/channel use], NaN read as 0."""
    from .model import dispersion_coefficients, distances_sq, rate_bracket

    P = np.linspace(0.0, scenario.p_max, points)
    g_b, g_e = (scenario.xi0 * P[None, :] / d[:, None] for d in distances_sq(scenario, trajectory))
    return P, np.nan_to_num(rate_bracket(g_b, g_e, *dispersion_coefficients(scenario)), nan=0.0)


def _dual(scenario: Scenario, P: np.ndarray, R: np.ndarray, lam: float) -> float:
    """λ P_bar + (1/N) Σ_n max(0, max_P R_n(P) - λ P) on the grid (P, R) of
    :func:`_rate_grid`, λ [1/W]: the Lagrangian of (3a) at one trajectory, without the
    factor 1 - eps_bob [bits/channel use]."""
    return lam * scenario.p_avg + float(np.mean(np.maximum(np.max(R - lam * P, axis=1), 0.0)))


def lagrangian_bound(scenario: Scenario, trajectory, lam: float, *, points: int = 2001) -> float:
    """(1 - eps_bob) times the Lagrangian of (3a) at ``trajectory`` ((N, 2) [m]) and
    multiplier ``lam`` [1/W], on ``points`` powers per slot [bits/channel use]: at least
    the AESR (4) of every design that flies this trajectory within the budget (weak
    duality, up to the grid); what :func:`design_lambda` minimises, less that factor."""
    return (1.0 - scenario.eps_bob) * _dual(scenario, *_rate_grid(scenario, trajectory, points), lam)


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
    grids = [_rate_grid(scenario, q, points) for q in (trajectory, *others)]

    def dual(lam: float) -> float:
        return max(_dual(scenario, P, R, lam) for P, R in grids)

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
    P, R = _rate_grid(scenario, trajectory, points)
    out = []
    for lam1 in (lam * (1.0 + step), lam * (1.0 - step)):
        V = R - lam1 * P
        k = np.argmax(V, axis=1)
        alloc = np.where(V[np.arange(V.shape[0]), k] > 0, P[k], 0.0)
        if abs(float(np.mean(alloc)) - scenario.p_avg) > 1e-3 * scenario.p_avg and np.any(alloc > 0):
            out.append(alloc)
    return out


def _shrink_to_set(s: _Slots, slot: np.ndarray, cells: np.ndarray, sweeps: int = 2,
                   centres=None) -> np.ndarray:
    """Each cell (rows x0, x1, y0, y1 [m]) shrunk to a box that still contains its part
    of S_n (slot n = ``slot``): within the rows y0..y1 a disc of centre c and radius r
    spans |x - c_x| <= sqrt(r² - dy²), dy the rows' distance to c_y, and the same with x
    and y swapped, for both discs, ``sweeps`` times. Only points outside S_n are cut, so
    every feasible point stays in its cell, and the compatibility test (distance between
    boxes) no longer counts the part of a boundary cell that lies outside the set, which
    is where the tips of the sets, the turn, are. A cell whose part is empty comes back
    degenerate (zero width), and the branch and bound of its value certifies it empty.
    ``centres``: the discs' centres per slot in the cells' frames, [(cu (N,), cv (N,)), ...]
    (default: the discs' own, the identity frame).
    """
    x0, x1, y0, y1 = (cells[:, k].copy() for k in range(4))
    if centres is None:
        centres = [(np.full(s.N, c[0]), np.full(s.N, c[1])) for c, _ in s.discs]
    for _ in range(sweeps):
        for (cu, cv), (_, r) in zip(centres, s.discs):
            c = (cu[slot], cv[slot])
            # outward, also by the rounding of coordinates of 1e5 m: the cut never takes a set point
            rr = r[slot] * (1 + 1e-9) + 1e-9 + 1e-12 * (np.abs(c[0]) + np.abs(c[1]) + r[slot])
            for lo_a, hi_a, lo_b, hi_b, ca, cb in ((x0, x1, y0, y1, c[0], c[1]), (y0, y1, x0, x1, c[1], c[0])):
                db = np.maximum(np.maximum(lo_b - cb, cb - hi_b), 0.0)
                half = np.sqrt(np.maximum(rr * rr - db * db, 0.0)) * (1 + 1e-9) + 1e-9
                new_lo, new_hi = np.maximum(lo_a, ca - half), np.minimum(hi_a, ca + half)
                empty = (db > rr) | (new_lo > new_hi)
                lo_a[:], hi_a[:] = np.where(empty, lo_a, new_lo), np.where(empty, lo_a, new_hi)
    return np.column_stack([x0, x1, y0, y1])


def _max_compatible(A: np.ndarray, FA: np.ndarray, B: np.ndarray, reach2: float,
                    frames=None, floor=None) -> tuple[np.ndarray, np.ndarray]:
    """For each box B[j] (rows x0, x1, y0, y1 [m]): the largest FA[i] over the boxes A[i]
    at most sqrt(reach2) from it (-inf if none) and that i (-1 if none; of equal values,
    the first in a stable sort by decreasing FA). The reach is widened by 4e-6 of the
    boxes' scale (see below): never a compatible pair less.

    The same maximum as over every compatible pair, without listing the pairs: the A
    boxes are ranked by decreasing FA, put in a k-d tree (:class:`_Tree`), and for each
    B box :func:`_best_ranks` searches it for the best rank in reach, leaving every
    subtree whose best rank cannot win or whose hull is out of reach. On the paper's
    T = 25 s, L = 400 at 348k cells: 267 nodes and 78 box tests per B box, and a DP of
    3.1 s (4.2-4.8 s before :func:`_views` was compiled too) where the block scans of
    numpy arrays that this replaces took 9.6-9.8 s (one thread, one process after the
    other).

    ``frames`` = ((cos, sin) of A's frame, (cos, sin) of B's): the boxes are in frames
    rotated by those angles. The distance between two boxes is then bounded below by
    the distance of their projections on either frame's axes (projection shortens every
    distance), the larger of the two; in one frame that is the exact distance.

    ``floor`` (one value per B box, optional): only the A boxes above floor[j] count for
    B[j] (its result is -inf if none of them is in reach): exact wherever the caller keeps
    the larger of the result and floor[j].
    """
    best = np.full(B.shape[0], -np.inf)
    src = np.full(B.shape[0], -1)
    order = np.argsort(-FA, kind="stable")
    order = order[FA[order] > -np.inf]          # -inf cannot be a maximum
    if not order.size or not B.shape[0]:
        return best, src
    # per view (A's frame, then B's): the boxes' intervals (lo u, hi u, lo v, hi v), A's
    # in rank order, with coordinates centred on B's boxes; the reach is widened by far
    # more than the rounding of any gap (4e-6 of the geometry's scale, against a few ulps)
    two = frames is not None and not (frames[0][0] == frames[1][0] and frames[0][1] == frames[1][1])
    (ca, sa), (cb, sb) = frames if frames is not None else ((1.0, 0.0), (1.0, 0.0))
    a0, b0, a1, b1, scale = _views(np.ascontiguousarray(A, dtype=float), order, np.ascontiguousarray(B, dtype=float),
                                   float(ca), float(sa), float(cb), float(sb), two, 1 + 4 * _REL)
    scale = max(scale, math.sqrt(reach2))
    limit = (math.sqrt(reach2) * (1 + 1e3 * _REL) + 4e-6 * scale) ** 2
    # only the A boxes above floor[j] count for B[j]: the first cap[j] ranks
    FAs = FA[order]
    cap = np.full(B.shape[0], order.size, dtype=np.int64)
    if floor is not None:
        cap = np.searchsorted(-FAs, -np.asarray(floor, dtype=float), side="left").astype(np.int64)
    tree = _Tree.of(a0, a1)
    out = np.empty(B.shape[0], dtype=np.int64)
    _best_ranks(a0, b0, a1, b1, two, limit, tree.items, tree.hull, tree.minrank, tree.leaf0,
                LEAF_BOXES, cap, out)
    hit = out < cap
    best[hit], src[hit] = FAs[out[hit]], order[out[hit]]
    return best, src


#: A boxes per leaf of :class:`_Tree`, at most.
LEAF_BOXES = 8


@dataclass(frozen=True)
class _Tree:
    """A k-d tree over the A boxes (rank order): node k's children are 2k + 1 and 2k + 2,
    the nodes from ``leaf0`` on are the leaves; leaf k holds the ranks
    items[(k - leaf0) LEAF_BOXES : ... + LEAF_BOXES] (ascending; n = none). Each inner
    node splits its boxes at the median of their centres along the axis where they
    spread most. ``minrank[k]`` is the smallest rank under node k (n if none),
    ``hull[k]`` the hull of its boxes in both views (lo u, hi u, lo v, hi v in the first,
    then in the second). Any grouping gives the same answers (a hull holds its boxes);
    the spatial split only makes the search short."""

    items: np.ndarray
    hull: np.ndarray
    minrank: np.ndarray
    leaf0: int

    @classmethod
    def of(cls, a0: np.ndarray, a1: np.ndarray) -> "_Tree":
        n = a0.shape[0]
        leaves = 1 << max(0, math.ceil(math.log2(max(n, 1) / LEAF_BOXES)))
        items = np.full(leaves * LEAF_BOXES, n, dtype=np.int64)
        hull = np.empty((2 * leaves - 1, 8))
        minrank = np.empty(2 * leaves - 1, dtype=np.int64)
        _build_tree(np.ascontiguousarray(a0), np.ascontiguousarray(a1), items, hull, minrank, leaves, LEAF_BOXES)
        return cls(items, hull, minrank, leaves - 1)


@njit(nogil=True, cache=True)
def _build_tree(a0, a1, items, hull, minrank, leaves, leaf):
    """Fill :class:`_Tree`'s arrays: the boxes' ranks are split at medians (quickselect)
    down to ``leaves`` runs of at most ``leaf``, each run spread over its leaf's slots."""
    n = a0.shape[0]
    cu = 0.5 * (a0[:, 0] + a0[:, 1])
    cv = 0.5 * (a0[:, 2] + a0[:, 3])
    perm = np.arange(n)
    lo = np.zeros(2 * leaves - 1, dtype=np.int64)
    hi = np.zeros(2 * leaves - 1, dtype=np.int64)
    hi[0] = n
    for k in range(leaves - 1):   # the inner nodes, each before its children
        s, e = lo[k], hi[k]
        m = (s + e) // 2
        if e - s > 2:
            su, sv = -np.inf, -np.inf
            mu, mv = np.inf, np.inf
            for p in range(s, e):   # cu, cv, perm stay aligned: sequential reads
                su, mu = max(su, cu[p]), min(mu, cu[p])
                sv, mv = max(sv, cv[p]), min(mv, cv[p])
            if su - mu >= sv - mv:
                _select(cu, cv, perm, s, e, m)
            else:
                _select(cv, cu, perm, s, e, m)
        lo[2 * k + 1], hi[2 * k + 1] = s, m
        lo[2 * k + 2], hi[2 * k + 2] = m, e
    for k in range(2 * leaves - 2, -1, -1):   # each node after its children
        for t in range(8):
            hull[k, t] = np.inf if t % 2 == 0 else -np.inf
        if k >= leaves - 1:
            base = (k - leaves + 1) * leaf
            c = 0
            for p in range(lo[k], hi[k]):   # insertion sort of the run by rank
                r = perm[p]
                i = base + c
                while i > base and items[i - 1] > r:
                    items[i] = items[i - 1]
                    i -= 1
                items[i] = r
                c += 1
                for t in range(4):
                    if t % 2 == 0:
                        hull[k, t] = min(hull[k, t], a0[r, t])
                        hull[k, 4 + t] = min(hull[k, 4 + t], a1[r, t])
                    else:
                        hull[k, t] = max(hull[k, t], a0[r, t])
                        hull[k, 4 + t] = max(hull[k, 4 + t], a1[r, t])
            minrank[k] = items[base]
        else:
            x, y = 2 * k + 1, 2 * k + 2
            minrank[k] = min(minrank[x], minrank[y])
            for t in range(8):
                hull[k, t] = min(hull[x, t], hull[y, t]) if t % 2 == 0 else max(hull[x, t], hull[y, t])


@njit(nogil=True, cache=True)
def _select(key, other, perm, s, e, m):
    """Reorder key[s:e] so that key[m] has the smaller keys before it and the larger
    after it (Hoare's quickselect), ``other`` and ``perm`` along with it."""
    e -= 1
    while s < e:
        pivot = key[(s + e) // 2]
        i, j = s, e
        while i <= j:
            while key[i] < pivot:
                i += 1
            while key[j] > pivot:
                j -= 1
            if i <= j:
                key[i], key[j] = key[j], key[i]
                other[i], other[j] = other[j], other[i]
                perm[i], perm[j] = perm[j], perm[i]
                i += 1
                j -= 1
        if m <= j:
            e = j
        elif m >= i:
            s = i
        else:
            return


@njit(nogil=True, cache=True)
def _best_ranks(a0, b0, a1, b1, two, limit, items, hull, minrank, leaf0, leaf, cap, out):
    """out[j]: the smallest rank of an A box within sqrt(limit) of B box j in both views
    (a0, b0: A's and B's boxes in the first, rows lo u, hi u, lo v, hi v, A in rank
    order; a1, b1 in the second, used when ``two``), among ranks < cap[j]; cap[j] if none.

    A depth-first search of :class:`_Tree`, the child with the better rank first: a node
    is left when its best rank cannot win or its hull is out of reach of the B box (in
    either view); a node whose hull lies wholly within reach gives its best rank at once
    (every box in it is in reach); a leaf is scanned in rank order up to its first box in
    reach. The gap between two boxes on an axis is max(lo_A - hi_B, lo_B - hi_A, 0); a
    pair is within reach when gap_u² + gap_v² <= limit.
    """
    stack = np.empty(2 * int(math.log2(hull.shape[0] + 1)) + 4, dtype=np.int64)
    for j in range(b0.shape[0]):
        best = cap[j]
        lu, hu, lv, hv = b0[j, 0], b0[j, 1], b0[j, 2], b0[j, 3]
        mu, nu, mv, nv = b1[j, 0], b1[j, 1], b1[j, 2], b1[j, 3]
        stack[0] = 0
        top = 1
        while top:
            top -= 1
            k = stack[top]
            if minrank[k] >= best:
                continue
            h = hull[k]
            if _gap2(h[0], h[1], h[2], h[3], lu, hu, lv, hv) > limit:
                continue
            whole = _far2(h[0], h[1], h[2], h[3], lu, hu, lv, hv) <= limit
            if two:
                if _gap2(h[4], h[5], h[6], h[7], mu, nu, mv, nv) > limit:
                    continue
                whole = whole and _far2(h[4], h[5], h[6], h[7], mu, nu, mv, nv) <= limit
            if whole:
                best = minrank[k]
                continue
            if k >= leaf0:
                for p in range((k - leaf0) * leaf, (k - leaf0 + 1) * leaf):
                    r = items[p]
                    if r >= best:
                        break
                    if _apart(a0, r, lu, hu, lv, hv, limit):
                        continue
                    if two and _apart(a1, r, mu, nu, mv, nv, limit):
                        continue
                    best = r
                    break
                continue
            x, y = 2 * k + 1, 2 * k + 2
            if minrank[x] > minrank[y]:
                x, y = y, x
            stack[top] = y      # the better child on top: searched first
            stack[top + 1] = x
            top += 2
        out[j] = best


@njit(nogil=True, cache=True, inline="always")
def _apart(a, r, lu, hu, lv, hv, limit) -> bool:
    """Whether box a[r] is farther than sqrt(limit) from the box (lu, hu, lv, hv)."""
    return _gap2(a[r, 0], a[r, 1], a[r, 2], a[r, 3], lu, hu, lv, hv) > limit


@njit(nogil=True, cache=True, inline="always")
def _gap2(alu, ahu, alv, ahv, lu, hu, lv, hv) -> float:
    """The squared distance between the boxes (alu, ahu, alv, ahv) and (lu, hu, lv, hv)
    (each lo u, hi u, lo v, hi v)."""
    gu = max(alu - hu, lu - ahu, 0.0)
    gv = max(alv - hv, lv - ahv, 0.0)
    return gu * gu + gv * gv


@njit(nogil=True, cache=True, inline="always")
def _far2(alu, ahu, alv, ahv, lu, hu, lv, hv) -> float:
    """The squared distance from the box (lu, hu, lv, hv) to the farthest point of the
    box (alu, ahu, alv, ahv): every point of that box is at most this far from it."""
    fu = max(lu - alu, ahu - hu, 0.0)
    fv = max(lv - alv, ahv - hv, 0.0)
    return fu * fu + fv * fv


@njit(nogil=True, cache=True)
def _views(A, order, B, ca, sa, cb, sb, two, grow):
    """(a0, b0, a1, b1, scale): the boxes A[order] and B (rows x0, x1, y0, y1 in their
    frames, (ca, sa) and (cb, sb)) as intervals (lo u, hi u, lo v, hi v) in A's frame
    (a0, b0) and in B's (a1, b1; the same arrays unless ``two``), each view centred on
    B's boxes; ``scale``, the largest coordinate. A box in the other frame is the
    bounding box of its rotation: half extents hu |cos δ| + hv |sin δ| and
    hu |sin δ| + hv |cos δ|, rounded outward (``grow``, and 1e-9 of the coordinates for
    the rotation's rounding)."""
    n, m = order.shape[0], B.shape[0]
    own_a, own_b = np.empty((n, 4)), np.empty((m, 4))   # centre u, v, half u, v
    for i in range(n):
        r = order[i]
        own_a[i, 0], own_a[i, 1] = 0.5 * (A[r, 0] + A[r, 1]), 0.5 * (A[r, 2] + A[r, 3])
        own_a[i, 2], own_a[i, 3] = 0.5 * (A[r, 1] - A[r, 0]) * grow, 0.5 * (A[r, 3] - A[r, 2]) * grow
    for j in range(m):
        own_b[j, 0], own_b[j, 1] = 0.5 * (B[j, 0] + B[j, 1]), 0.5 * (B[j, 2] + B[j, 3])
        own_b[j, 2], own_b[j, 3] = 0.5 * (B[j, 1] - B[j, 0]) * grow, 0.5 * (B[j, 3] - B[j, 2]) * grow
    if two:
        b_in_a, a_in_b = _rotated(own_b, cb, sb, ca, sa, grow), _rotated(own_a, ca, sa, cb, sb, grow)
        a0, b0, s0 = _intervals(own_a, b_in_a)
        a1, b1, s1 = _intervals(a_in_b, own_b)
        return a0, b0, a1, b1, max(s0, s1)
    a0, b0, s0 = _intervals(own_a, own_b)
    return a0, b0, a0, b0, s0


@njit(nogil=True, cache=True)
def _rotated(box, c_from, s_from, c_to, s_to, grow):
    """Boxes (centre u, v, half u, v) of the frame (c_from, s_from) as bounding boxes in
    the frame (c_to, s_to), rounded outward."""
    out = np.empty_like(box)
    cd = abs(c_from * c_to + s_from * s_to)       # |cos δ|
    sd = abs(s_from * c_to - c_from * s_to)       # |sin δ|
    for i in range(box.shape[0]):
        u, v, hu, hv = box[i, 0], box[i, 1], box[i, 2], box[i, 3]
        x, y = c_from * u - s_from * v, s_from * u + c_from * v          # to global
        pad = 1e-9 * (1.0 + abs(x) + abs(y))                             # the rotation's rounding
        out[i, 0], out[i, 1] = c_to * x + s_to * y, -s_to * x + c_to * y
        out[i, 2], out[i, 3] = (hu * cd + hv * sd) * grow + pad, (hu * sd + hv * cd) * grow + pad
    return out


@njit(nogil=True, cache=True)
def _intervals(a, b):
    """Boxes (centre u, v, half u, v) of one frame as intervals (lo u, hi u, lo v, hi v),
    centred on b's mean centre, and the largest coordinate."""
    ou, ov = 0.0, 0.0
    for j in range(b.shape[0]):
        ou += b[j, 0]
        ov += b[j, 1]
    ou, ov = ou / max(b.shape[0], 1), ov / max(b.shape[0], 1)
    scale = 0.0
    out = []
    for box in (a, b):
        iv = np.empty_like(box)
        for i in range(box.shape[0]):
            u, v = box[i, 0] - ou, box[i, 1] - ov
            iv[i, 0], iv[i, 1], iv[i, 2], iv[i, 3] = u - box[i, 2], u + box[i, 2], v - box[i, 3], v + box[i, 3]
            for t in range(4):
                scale = max(scale, abs(iv[i, t]))
        out.append(iv)
    return out[0], out[1], scale


#: Seconds the chain runs before :func:`_stalled` may stop it. On issue 10's turning
#: geometry (T = 67 s) its bound drops below the first bound after 5 s and stalls after
#: 14 s; on the paper's T = 42 s it stays above the first bound for the whole minute.
STALL_AFTER = 10.0


def _stalled(history: list[tuple[float, float]], goal: float, time_left: float) -> bool:
    """True when the bound, still above ``goal``, would not reach it in ``time_left`` [s]
    at the rate of the last half of the rounds (at least 3 rounds in)."""
    if len(history) < 3:
        return False
    t1, v1 = history[-1]
    if not math.isfinite(v1) or v1 <= goal:
        return False
    t0, v0 = history[len(history) // 2 - 1]
    if not math.isfinite(v0) or t1 <= t0:
        return False
    rate = (v0 - v1) / (t1 - t0)      # bound decrease per second
    return rate <= 0 or (v1 - goal) / rate > time_left
