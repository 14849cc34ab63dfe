"""The box bounds of eq. (4) (nlpsec.relax.kernels): above the rate at every point of the box.

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""


import numpy as np
import pytest
from conftest import scenarios
from hypothesis import given, settings
from hypothesis import strategies as st

from nlpsec import Scenario
from nlpsec.relax.kernels import box_bound, box_bound_first, box_bound_second
from nlpsec.relax.slots import Slots


def _points_of_boxes(rng, cx, cy, wx, wy, p0, p1, m):
    """m random points (x, y, P) of each box [cx ± wx] x [cy ± wy] x [p0, p1], the first
    ones its corners and power ends, where monotone pieces peak."""
    k = cx.size
    x = (cx - wx)[:, None] + 2 * wx[:, None] * rng.random((k, m))
    y = (cy - wy)[:, None] + 2 * wy[:, None] * rng.random((k, m))
    p = p0[:, None] + (p1 - p0)[:, None] * rng.random((k, m))
    x[:, :4] = np.c_[cx - wx, cx + wx, cx - wx, cx + wx]
    y[:, :4] = np.c_[cy - wy, cy - wy, cy + wy, cy + wy]
    p[:, :2] = np.c_[p0, p1]
    return x, y, p


@settings(max_examples=40)
@given(scenario=scenarios(), data=st.data())
def test_box_bound_is_above_every_point_of_the_box(scenario, data):
    s = Slots.of(scenario, 0.0)
    lam = data.draw(st.floats(0.0, 2.0 * s.xi0 / s.h2))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    # boxes around Bob, of random size, at random power ranges
    k = 64
    cx = scenario.bob[0] + rng.normal(0.0, 300.0, k)
    cy = scenario.bob[1] + rng.normal(0.0, 300.0, k)
    wx, wy = rng.exponential(50.0, k), rng.exponential(50.0, k)
    p0 = rng.uniform(0.0, s.p_max, k) * rng.integers(0, 2, k)  # half the boxes start at P = 0
    p1 = np.minimum(s.p_max, p0 + rng.exponential(0.3, k) * s.p_max)
    ub = box_bound(s, lam, cx - wx, cx + wx, cy - wy, cy + wy, p0, p1)
    x, y, p = _points_of_boxes(rng, cx, cy, wx, wy, p0, p1, 400)
    val = s.rate(x, y, p) - lam * p
    assert np.all(val.max(axis=1) <= ub), float(np.max(val.max(axis=1) - ub))


@settings(max_examples=30)
@given(scenario=scenarios(), data=st.data())
def test_second_order_bound_is_above_every_point_of_box_and_set(scenario, data):
    # boxes on the edges of S_n's discs, where the discs' multipliers enter, and around
    # Bob, from huge to 1e-4 m wide and at P widths down to 1e-5 P_max
    s = Slots.of(scenario, 0.0)
    lam = data.draw(st.floats(0.0, 2.0 * s.xi0 / s.h2))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    k, m = 64, 600
    slot = rng.integers(0, s.N, k)
    (c1, r1), (c2, r2) = s.discs
    ang = rng.uniform(0.0, 2.0 * np.pi, k)
    pick = rng.integers(0, 3, k)
    cx = np.choose(pick, [c1[0] + r1[slot] * np.cos(ang), c2[0] + r2[slot] * np.cos(ang), np.full(k, s.bob[0])])
    cy = np.choose(pick, [c1[1] + r1[slot] * np.sin(ang), c2[1] + r2[slot] * np.sin(ang), np.full(k, s.bob[1])])
    cx, cy = cx + rng.normal(0.0, 3.0, k), cy + rng.normal(0.0, 3.0, k)
    wx = rng.exponential(3.0, k) * rng.choice([1e-4, 1e-2, 1.0, 30.0], k)
    wy = rng.exponential(3.0, k) * rng.choice([1e-4, 1e-2, 1.0, 30.0], k)
    p0 = rng.uniform(0.0, s.p_max, k) * rng.integers(0, 2, k)
    p1 = np.minimum(s.p_max, p0 + rng.exponential(0.1, k) * s.p_max * rng.choice([1e-5, 1e-2, 1.0], k))
    box = (cx - wx, cx + wx, cy - wy, cy + wy, p0, p1)
    ub = box_bound_second(s, lam, *box, slot)
    x, y, p = _points_of_boxes(rng, cx, cy, wx, wy, p0, p1, m)
    inside = np.ones((k, m), dtype=bool)
    for c, r in s.discs:   # only the points of S_n count (the multipliers assume them)
        inside &= (x - c[0]) ** 2 + (y - c[1]) ** 2 <= r[slot][:, None] ** 2
    val = np.where(inside, s.rate(x, y, p) - lam * p, -np.inf)
    assert np.all(val.max(axis=1) <= ub), float(np.max(val.max(axis=1) - ub))


@pytest.mark.parametrize("field", range(6))
def test_a_nan_in_a_box_gives_a_nan_bound_not_a_number(paper42, field):
    # the compiled box bounds must keep numpy's NaN, which the branch and bound never
    # trusts (+inf): numba's max and min may drop a NaN argument
    s = Slots.of(paper42, 1e-6)
    box = [np.array([v, v]) for v in (10.0, 12.0, -3.0, 1.0, 0.01, 0.02)]
    box[field][1] = np.nan
    slot = np.array([20, 20])
    for bound in (box_bound_first, box_bound_second):
        for sl in (None, slot):
            ub = bound(s, 1.5, *box, sl)
            assert np.isfinite(ub[0]) and np.isnan(ub[1]), (bound.__name__, sl, ub)


@settings(max_examples=25)
@given(eps=st.floats(0.3, 0.4999), L=st.floats(1.0, 20.0), data=st.data())
def test_box_bound_holds_with_error_probabilities_near_one_half(eps, L, data):
    s = Slots.of(Scenario.paper(L=L, eps_bob=eps, eps_eve=eps, eve=(200.0, 0.0)), 0.0)
    lam = data.draw(st.floats(0.0, 2.0 * s.xi0 / s.h2))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    k = 48
    cx, cy = rng.normal(100.0, 200.0, k), rng.normal(0.0, 200.0, k)
    wx, wy = rng.exponential(30.0, k), rng.exponential(30.0, k)
    p0 = rng.uniform(0.0, s.p_max, k) * rng.integers(0, 2, k)
    p1 = np.minimum(s.p_max, p0 + rng.exponential(0.3, k) * s.p_max)
    ub = box_bound(s, lam, cx - wx, cx + wx, cy - wy, cy + wy, p0, p1)
    x = (cx - wx)[:, None] + 2 * wx[:, None] * rng.random((k, 300))
    y = (cy - wy)[:, None] + 2 * wy[:, None] * rng.random((k, 300))
    p = p0[:, None] + (p1 - p0)[:, None] * rng.random((k, 300))
    p[:, :2] = np.c_[p0, p1]
    val = s.rate(x, y, p) - lam * p
    assert np.all(val.max(axis=1) <= ub)
