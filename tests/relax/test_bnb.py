"""The per-slot branch and bound (nlpsec.relax.bnb): its limits loosen, never invalidate.

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""


import numpy as np
from conftest import CLOSE58

from nlpsec import Scenario, solve
from nlpsec.relax import design_lambda, lambda_ceiling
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


def test_cells_at_high_snr_bisected_in_power_alone_get_tighter_valid_values():
    # Bob and Eve close together and far away: over a small cell the second-order bound is
    # nearly exact in q and loose in the power's width, so bisecting P alone gives the
    # cells far tighter values for the same boxes than bisecting where the first-order
    # bound says (in q); both stay above each cell's maximum (the exact search's value)

    sc = Scenario.paper(**CLOSE58)
    s = Slots.of(sc)
    sol = solve(sc, backend="nlp", starts=2, workers=1)
    lam = design_lambda(sc, sol.trajectory, lam_hi=lambda_ceiling(s))
    q = sol.trajectory
    cells = np.arange(40, 50)
    h = 0.5
    pivot = (q[cells, 0] - h, q[cells, 0] + h, q[cells, 1] - h, q[cells, 1] + h, np.zeros(cells.size))
    kw = dict(atol=1e-10, max_boxes=4_000_000, max_rounds=200, g_pivot=pivot, splits_q=1, split_by_first=True)
    exact = branch_and_bound(s, lam, cells, rtol=1e-6, **kw)
    by_q = branch_and_bound(s, lam, cells, rtol=2e-4, max_per_group=160, **kw)
    by_p = branch_and_bound(s, lam, cells, rtol=2e-4, max_per_group=160, power_only=True, **kw)
    assert exact.closed and not by_q.closed
    floor = exact.upper - 1e-6 * np.abs(exact.upper) - 1e-10
    assert np.all(by_q.upper >= floor) and np.all(by_p.upper >= floor)
    loose_q, loose_p = (np.sum(b.upper - exact.upper) / np.sum(exact.upper) for b in (by_q, by_p))
    assert loose_p < 0.25 * loose_q


def test_bisecting_the_power_alone_halves_each_box_in_p_and_keeps_q():
    from nlpsec.relax.boxes import bisect, initial_boxes

    s = Slots.of(Scenario.paper(T=42.0))
    boxes = initial_boxes(s, np.arange(5, 8), splits_q=2)
    kids = bisect(s, 1.0, np.repeat(np.arange(5, 8), 16), boxes, power_only=True)
    n = len(boxes)
    for a, b in ((kids.x0, boxes.x0), (kids.x1, boxes.x1), (kids.y0, boxes.y0), (kids.y1, boxes.y1)):
        assert np.array_equal(a[:n], b) and np.array_equal(a[n:], b)
    pm = 0.5 * (boxes.p0 + boxes.p1)
    assert np.array_equal(kids.p0[:n], boxes.p0) and np.array_equal(kids.p1[:n], pm)
    assert np.array_equal(kids.p0[n:], pm) and np.array_equal(kids.p1[n:], boxes.p1)
    assert np.array_equal(kids.group, np.r_[boxes.group, boxes.group])
