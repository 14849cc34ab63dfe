"""The certified upper bound (nlpsec.bound): validity first, then tightness.

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nlpsec import Scenario, aesr, solve, upper_bound
from nlpsec.bound import BOUND_STATUSES, _box_bound, _box_bound_first, _box_bound_second, _Slots

from conftest import REFERENCE, bound_of, random_designs, scenarios




# ---- step 3: the box bound is above the function everywhere in the box ---------------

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
    s = _Slots.of(scenario, 0.0)
    lam = data.draw(st.floats(0.0, 2.0 * s.xi0 / s.h2))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    # boxes around Bob, of random size, at random power ranges
    k = 64
    cx = scenario.bob[0] + rng.normal(0.0, 300.0, k)
    cy = scenario.bob[1] + rng.normal(0.0, 300.0, k)
    wx, wy = rng.exponential(50.0, k), rng.exponential(50.0, k)
    p0 = rng.uniform(0.0, s.p_max, k) * rng.integers(0, 2, k)  # half the boxes start at P = 0
    p1 = np.minimum(s.p_max, p0 + rng.exponential(0.3, k) * s.p_max)
    ub = _box_bound(s, lam, cx - wx, cx + wx, cy - wy, cy + wy, p0, p1)
    x, y, p = _points_of_boxes(rng, cx, cy, wx, wy, p0, p1, 400)
    val = s.rate(x, y, p) - lam * p
    assert np.all(val.max(axis=1) <= ub), float(np.max(val.max(axis=1) - ub))


@settings(max_examples=30)
@given(scenario=scenarios(), data=st.data())
def test_second_order_bound_is_above_every_point_of_box_and_set(scenario, data):
    # boxes on the edges of S_n's discs, where the discs' multipliers enter, and around
    # Bob, from huge to 1e-4 m wide and at P widths down to 1e-5 P_max
    s = _Slots.of(scenario, 0.0)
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
    ub = _box_bound_second(s, lam, *box, slot)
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
    s = _Slots.of(paper42, 1e-6)
    box = [np.array([v, v]) for v in (10.0, 12.0, -3.0, 1.0, 0.01, 0.02)]
    box[field][1] = np.nan
    slot = np.array([20, 20])
    for bound in (_box_bound_first, _box_bound_second):
        for sl in (None, slot):
            ub = bound(s, 1.5, *box, sl)
            assert np.isfinite(ub[0]) and np.isnan(ub[1]), (bound.__name__, sl, ub)


# ---- the bound is above every feasible design -----------------------------------------

@settings(max_examples=12)
@given(scenario=scenarios(), seed=st.integers(0, 2**31))
def test_bound_is_above_random_feasible_designs(scenario, seed):
    b = upper_bound(scenario)
    assert b.status in BOUND_STATUSES
    assert b.status == "optimal", b.message
    rng = np.random.default_rng(seed)
    best = max(aesr(scenario, q, p) for q, p in random_designs(scenario, rng, 20))
    assert b.value >= best


@pytest.mark.parametrize("backend", ["nlp", "sca"])
@settings(max_examples=6)
@given(scenario=scenarios())
def test_bound_is_above_the_backends(backend, scenario):
    opts = {"starts": 4, "workers": 1} if backend == "nlp" else {"sca_max_iter": 40}
    sol = solve(scenario, backend=backend, **opts)
    b = upper_bound(scenario)
    assert sol.aesr is not None
    assert b.value >= sol.aesr


def test_bound_covers_designs_at_the_feasibility_tolerance(paper42):
    # check_feasible accepts 1e-6 relative excess; the bound widens its relaxation by as much
    b_exact = bound_of(paper42, feas_tol=0.0, pivot_evals=0)
    b = bound_of(paper42, pivot_evals=0)
    assert b.value >= b_exact.value
    assert b.params["feas_tol"] == 1e-6


# ---- tightness and regression ----------------------------------------------------------

# The values below were measured with this package (see nlpsec.bound); a different
# platform may prune a box in another round, which moves the bound by at most the
# branch-and-bound tolerance: 2e-5 relative per slot, 2e-4 for the pivot cells (T = 42 s
# uses them), so 3e-4 relative here.
BOUND_RTOL = 3e-4


@pytest.mark.parametrize("T", [42.0, 60.0])
def test_bound_regression_and_gap(T):
    key = f"T{T:g}_L400"
    b = bound_of(Scenario.paper(T=T))
    best = REFERENCE["nlp"]["jtpo"][key]
    assert b.status == "optimal", b.message
    assert b.value >= best                     # validity, no tolerance
    assert b.value == pytest.approx(REFERENCE["bound"][key], rel=BOUND_RTOL)
    # certified gap of the best design: 0.37 % at T = 42 s, 0.04 % at T = 60 s
    assert (b.value - best) / b.value < (0.004 if T == 42.0 else 0.0006)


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
    from nlpsec.bound import _pivot_values, _slot_duals, _pivot_slot

    s = Scenario.paper(T=40.0, L=100.0)
    sl = _Slots.of(s, 1e-6)
    lam = bound_of(s, pivot_evals=0).lam
    bb = _slot_duals(sl, lam, rtol=2e-5, atol=1e-7, max_boxes=4_000_000, max_rounds=200)
    m = _pivot_slot(sl, bb)
    assert m is not None
    rng = np.random.default_rng(3)
    designs = [(sol.trajectory, sol.power) for sol in
               [solve(s, backend="nlp", starts=4, workers=1), solve(s, backend="sca")]]
    designs += list(random_designs(s, rng, 4))
    for q, p in designs:
        cell = np.array([[q[m, 0] - 0.5, q[m, 0] + 0.5, q[m, 1] - 0.5, q[m, 1] + 0.5]])
        for window in (3, 1000):
            value, _, _ = _pivot_values(sl, lam, m, cell, s.eps_bob, bb["upper"], window,
                                        rtol=2e-4, atol=1e-7, max_boxes=4_000_000, max_rounds=200)
            assert value[0] >= aesr(s, q, p)


def test_no_pivot_when_the_uav_can_hover(paper60):
    assert "pivot_slot" not in bound_of(paper60).params


def test_infinite_blocklength_bound_is_above_the_finite_one(paper42):
    # dispersion only lowers the rate, pointwise, so the relaxations are nested
    inf = bound_of(paper42.replace(L=math.inf), pivot_evals=0)
    fin = bound_of(paper42, pivot_evals=0)
    assert inf.value >= fin.value


def test_a_limit_gives_a_valid_looser_bound(paper42):
    loose = bound_of(paper42, max_boxes=500, pivot_evals=0)
    fine = bound_of(paper42, pivot_evals=0)
    assert loose.status == "max_iter"
    assert loose.value >= fine.value >= REFERENCE["nlp"]["jtpo"]["T42_L400"]


def test_given_multiplier_is_certified_alone(paper42):
    b = bound_of(paper42, lam=6.0, pivot_evals=0)
    assert b.lam == 6.0 and b.params["lam_tried"] == [6.0]
    assert b.value >= bound_of(paper42, pivot_evals=0).value   # the search can only do better


def test_slot_bounds_are_above_their_feasible_values(paper60):
    b = bound_of(paper60)
    assert b.slot_values.shape == (paper60.N,)
    assert np.all(b.slot_values >= b.slot_lower)
    # the first and last slots are pinned to q_I and q_F, far from Bob: they send nothing
    assert b.slot_values[0] == pytest.approx(0.0, abs=1e-6)
    d = b.to_dict()
    assert d["value"] == b.value and len(d["slot_values"]) == paper60.N


@pytest.mark.parametrize("field, value", [
    ("rtol", -1.0), ("atol", math.nan), ("feas_tol", -1e-6), ("lam", -2.0), ("lam", math.inf),
    ("lam_iters", -1), ("max_boxes", 0), ("max_rounds", 2.5), ("pivot_evals", -3),
])
def test_bad_options_name_the_field(paper42, field, value):
    with pytest.raises(ValueError, match=field):
        upper_bound(paper42, **{field: value})


def test_not_a_scenario():
    with pytest.raises(ValueError, match="Scenario"):
        upper_bound({"T": 60})


@pytest.mark.slow
@settings(max_examples=80)
@given(scenario=scenarios(), seed=st.integers(0, 2**31))
def test_bound_is_above_random_feasible_designs_many(scenario, seed):
    b = upper_bound(scenario)
    rng = np.random.default_rng(seed)
    best = max(aesr(scenario, q, p) for q, p in random_designs(scenario, rng, 50))
    sol = solve(scenario, backend="nlp", starts=4, workers=1)
    assert b.value >= max(best, sol.aesr)
