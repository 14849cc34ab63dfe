"""The chain relaxation: a certified bound that couples consecutive slots.

Why: :func:`nlpsec.relax.upper_bound` relaxes the trajectory to independent points
q_n ∈ S_n (each slot's reachable set). Where the UAV must turn before it reaches Bob,
every slot then sits at the tip of its own set, and the real path, which must bend toward
the turn, loses a little in *every* slot, so pairwise or star coupling around one slot
recovers little: the loss is spread along the whole path.

What: at a fixed multiplier λ of (3a), the Lagrangian bound

    AESR* <= (1 - eps_b) [ λ P_bar + (1/N) max_{q feasible for (1)} Σ_n g(q_n) ],
    g(q) = max(0, max_{0 <= P <= P_max} R(q, P) - λP),

depends on the positions only through g. Partition each S_n into cells (boxes clipped to
S_n, :mod:`.cells`) with values v_n(C) >= max of g over C ∩ S_n (the branch and bound of
:mod:`nlpsec.relax.bnb` restricted to the cell); cells of consecutive slots are
compatible when their boxes are at most v_max dt apart (:mod:`.compat`: every feasible
move joins compatible cells); dynamic programming over the cells (:mod:`.programme`)
gives

    max_{q feasible} Σ_n g(q_n) <= max over chains C_1 ... C_N of compatible cells of Σ v_n(C_n),

because a feasible trajectory passes through one chain of cells whose values bound its
own. :class:`ChainRelaxation` (:mod:`.refine`) prunes and splits the cells round by round
where the best chains go; each round's value is a valid bound.
"""

from .cells import Frames
from .programme import IDLE_VALUE
from .refine import MAX_CELLS, ChainRelaxation, ChainState

__all__ = ["ChainRelaxation", "ChainState", "Frames", "IDLE_VALUE", "MAX_CELLS"]
