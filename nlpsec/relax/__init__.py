"""The certified relaxation: upper bounds on the optimal AESR of problem (7) that hold for
every design :func:`nlpsec.model.check_feasible` accepts.

Both local backends find designs; this subpackage bounds what *any* feasible design can
reach, so ``(bound - AESR) / bound`` is a distance from the global optimum. The argument,
piece by piece, and where each piece lives:

==========================================  ==========================================
piece                                       module
==========================================  ==========================================
reachable sets S_n, relaxing (1a), (1b)     :mod:`nlpsec.relax.slots`
box bounds of eq. (4) over (x, y, P)        :mod:`nlpsec.relax.kernels`
boxes: cuts, feasible points, bisection     :mod:`nlpsec.relax.boxes`
per-slot branch and bound                   :mod:`nlpsec.relax.bnb`
Lagrangian of the budget (3a), λ choices    :mod:`nlpsec.relax.lagrangian`
the λ search and :func:`upper_bound`        :mod:`nlpsec.relax.dual`
pivot search for short flights              :mod:`nlpsec.relax.pivot`
zero certificates (optimum exactly 0)       :mod:`nlpsec.relax.zero`
chain relaxation (slots coupled by a DP)    :mod:`nlpsec.relax.chain`
==========================================  ==========================================

Every piece is valid under exact arithmetic, and every computed quantity is rounded
outward by margins far above the rounding of numpy's operations
(:data:`nlpsec.relax.slots.REL`). The sets are widened by the feasibility check's
tolerance (:data:`nlpsec.model.FEAS_TOL`), so the bound covers every design that check
accepts, not only exactly feasible ones.
"""

from .chain import ChainRelaxation, ChainState
from .dual import BOUND_STATUSES, Bound, BoundOptions, upper_bound
from .lagrangian import design_lambda, lagrangian_bound, lambda_ceiling, split_allocations
from .slots import Slots

__all__ = ["Bound", "BoundOptions", "BOUND_STATUSES", "upper_bound", "ChainRelaxation", "ChainState",
           "Slots", "design_lambda", "lagrangian_bound", "lambda_ceiling", "split_allocations"]
