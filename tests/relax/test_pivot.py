"""The pivot search for short flights (nlpsec.relax.pivot).

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""

import math

import numpy as np
from conftest import bound_of, random_designs

from nlpsec import Scenario, aesr, solve
from nlpsec.relax.bnb import slot_duals
from nlpsec.relax.pivot import pivot_slot, pivot_values, row_value
from nlpsec.relax.slots import Slots


def test_pivot_tightens_a_short_flight_and_stays_valid():
    # T = 40 s: the UAV turns before it reaches Bob, the case the pivot search is for
    s = Scenario.paper(T=40.0)
    plain = bound_of(s, pivot_evals=0)
    b = bound_of(s)
    sol = solve(s, backend="nlp", starts=8, workers=1)
    assert "pivot_slot" not in plain.params
    assert b.params["pivot_slot"] is not None and b.params["pivot_evaluated"] <= 384 + 3
    assert sol.aesr <= b.value < plain.value
    assert (plain.value - b.value) / plain.value > 0.003      # measured: 0.44 %


def test_pivot_cell_bounds_every_trajectory_through_it():
    # the bound of one small cell around a design's q_m is above that design's AESR

    s = Scenario.paper(T=40.0, L=100.0)
    sl = Slots.of(s, 1e-6)
    lam = bound_of(s, pivot_evals=0).lam
    bb = slot_duals(sl, lam, rtol=2e-5, atol=1e-7, max_boxes=4_000_000, max_rounds=200)
    m = pivot_slot(sl, bb)
    assert m is not None
    rng = np.random.default_rng(3)
    designs = [(sol.trajectory, sol.power) for sol in
               [solve(s, backend="nlp", starts=4, workers=1), solve(s, backend="sca")]]
    designs += list(random_designs(s, rng, 4))
    for q, p in designs:
        cell = np.array([[q[m, 0] - 0.5, q[m, 0] + 0.5, q[m, 1] - 0.5, q[m, 1] + 0.5]])
        for window in (3, 1000):
            value, _, _ = pivot_values(sl, lam, m, cell, s.eps_bob, bb.upper, window,
                                        rtol=2e-4, atol=1e-7, max_boxes=4_000_000, max_rounds=200)
            assert value[0] >= aesr(s, q, p)


def test_no_pivot_when_the_uav_can_hover(paper60):
    assert "pivot_slot" not in bound_of(paper60).params


def test_a_non_finite_slot_bound_counts_as_unbounded_in_the_pivot_search():
    s = Slots.of(Scenario.paper(), 1e-6)
    row = np.ones(s.N)
    assert row_value(s, 1.0, row, 1e-5) < math.inf
    for bad in (math.nan, math.inf):
        r = row.copy()
        r[3] = bad
        assert row_value(s, 1.0, r, 1e-5) == math.inf
    r = row.copy()
    r[3] = -math.inf                      # a certified empty set: no trajectory there
    assert row_value(s, 1.0, r, 1e-5) == -math.inf
