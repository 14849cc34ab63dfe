"""How far a refinement's bound still is from a bound already known, at its own rate.

The chain relaxation (:mod:`nlpsec.relax.chain`) and the budget-exact bound
(:mod:`nlpsec.relax.energy`) refine round by round; each helps only once its bound is
below one the caller already holds. :func:`stalled` says when, at the rate of its recent
rounds, a refinement would not get there in the work it has left, so that the work goes
elsewhere. It decides only when to stop: every round's bound stays valid.
"""

from __future__ import annotations

import math

__all__ = ["STALL_MARGIN", "stalled"]

#: A refinement stops for stalling only when, at its current rate, it would need this many
#: times the work left to get below the known bound: its progress comes in steps (a
#: round that prunes many cells or bins after several that split), so a slow stretch is
#: no proof.
STALL_MARGIN = 2.0


def stalled(history: list[tuple[float, float]], goal: float, left: float) -> bool:
    """True when the bound, still above ``goal``, would not reach it within ``left`` (of
    the history's first coordinate: work units, or seconds) at the rate of the last half
    of the rounds (at least 3 rounds in); ``history``: (work or time, bound) per round."""
    if len(history) < 3:
        return False
    t1, v1 = history[-1]
    if not math.isfinite(v1) or v1 <= goal:
        return False
    t0, v0 = history[len(history) // 2 - 1]
    if not math.isfinite(v0) or t1 <= t0:
        return False
    rate = (v0 - v1) / (t1 - t0)      # bound decrease per unit
    return rate <= 0 or (v1 - goal) / rate > left
