"""The per-slot branch and bound (nlpsec.relax.bnb): its limits loosen, never invalidate.

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""


import numpy as np

from nlpsec import Scenario
from nlpsec.relax.bnb import branch_and_bound
from nlpsec.relax.slots import Slots


def test_a_per_group_box_budget_gives_valid_looser_values():
    # the chain's cells each get at most BOXES_PER_CELL boxes (one hard cell, a sliver
    # where no feasible point is found, cannot spend the others' share): a group stopped
    # by its budget keeps its open boxes' bounds, which stay above its maximum

    s = Slots.of(Scenario.paper(T=42.0), 1e-6)
    groups = np.arange(s.N)
    kw = dict(rtol=1e-6, atol=1e-9, max_boxes=4_000_000, max_rounds=200)
    fine = branch_and_bound(s, 6.0, groups, **kw)
    capped = branch_and_bound(s, 6.0, groups, max_per_group=100, **kw)
    assert fine.closed and not capped.closed
    assert capped.boxes < fine.boxes
    # the fine values are within their tolerance of each slot's maximum
    assert np.all(capped.upper >= fine.upper - 1e-6 * np.abs(fine.upper) - 1e-9)
    assert np.all(capped.upper >= fine.lower)
