"""The certified upper bound (nlpsec.relax.dual.upper_bound): validity first, then tightness.

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""

import math

import numpy as np
import pytest
from conftest import REFERENCE, bound_of, random_designs, scenarios, solved
from hypothesis import given, settings
from hypothesis import strategies as st

from nlpsec import Scenario, aesr, check_feasible, solve, upper_bound
from nlpsec.model import dispersion_coefficients, distances_sq, rate_bracket
from nlpsec.relax import BOUND_STATUSES

# The values below were measured with this package (see nlpsec.relax.dual); a different
# platform may prune a box in another round, which moves the bound by at most the
# branch-and-bound tolerance: 2e-5 relative per slot, 2e-4 for the pivot cells (T = 42 s
# uses them), so 3e-4 relative here.
BOUND_RTOL = 3e-4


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
    # a bound stopped by its work limit is still a bound (only looser), and some of these
    # scenarios take the default limit's tens of seconds to close
    b = upper_bound(scenario, work_limit=2_000_000)
    assert sol.aesr is not None
    assert b.value >= sol.aesr


def test_bound_covers_designs_at_the_feasibility_tolerance(paper42):
    # check_feasible accepts 1e-6 relative excess; the bound widens its relaxation by as much
    b_exact = bound_of(paper42, feas_tol=0.0, pivot_evals=0)
    b = bound_of(paper42, pivot_evals=0)
    assert b.value >= b_exact.value
    assert b.params["feas_tol"] == 1e-6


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


def test_slot_bounds_are_above_the_slot_values_of_feasible_designs(paper60):
    # g_n(λ) >= [R(q_n, P)]^+ - λP at every point q_n a feasible trajectory visits and every
    # power: checked on random trajectories and a grid of powers, independently of the
    # branch and bound's own feasible points
    b = bound_of(paper60)
    assert b.slot_values.shape == (paper60.N,)
    grid = np.linspace(0.0, paper60.p_max, 201)
    for q, _ in random_designs(paper60, np.random.default_rng(7), 20):
        g_b, g_e = (paper60.xi0 * grid[None, :] / d[:, None] for d in distances_sq(paper60, q))
        rate = rate_bracket(g_b, g_e, *dispersion_coefficients(paper60))
        g = np.max(np.maximum(rate, 0.0) - b.lam * grid, axis=1)
        assert np.all(g <= b.slot_values)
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


def test_a_cut_bound_is_valid_and_says_so(paper42):
    b = upper_bound(paper42, time_limit=0.05)
    assert b.status == "time_limit" and "time limit" in b.message
    assert b.params["time_limit"] == 0.05
    assert math.isfinite(b.value)
    best = max(aesr(paper42, q, p) for q, p in random_designs(paper42, np.random.default_rng(3), 20))
    assert b.value >= max(best, REFERENCE["nlp"]["jtpo"]["T42_L400"])


def test_a_spent_work_limit_gives_the_same_valid_bound_on_every_run(paper42):
    a = upper_bound(paper42, work_limit=50_000, pivot_evals=0)
    b = upper_bound(paper42, work_limit=50_000, pivot_evals=0)
    assert a.status == "max_iter" and "work limit" in a.message
    assert a.value == b.value and np.array_equal(a.slot_values, b.slot_values)
    assert a.boxes >= 50_000
    assert a.value >= REFERENCE["nlp"]["jtpo"]["T42_L400"]


@pytest.mark.parametrize("value", [0, -1, 2.5, True])
def test_bad_work_limit_names_the_field(paper42, value):
    with pytest.raises(ValueError, match="work_limit"):
        upper_bound(paper42, work_limit=value)


@pytest.mark.parametrize("value", [0, -1.0, math.nan, True, "10"])
def test_bad_time_limit_names_the_field(paper42, value):
    with pytest.raises(ValueError, match="time_limit"):
        upper_bound(paper42, time_limit=value)


def test_designs_at_the_feasibility_tolerance_stay_below_the_bound():
    s = Scenario.paper(T=60.0, L=100.0)
    sol = solved(s, backend="nlp", starts=32)     # test_regression's 60/100 design
    b = bound_of(s)
    tol = 1e-6
    P = np.minimum(sol.power * (1 + 0.9 * tol), s.p_max * (1 + 0.9 * tol))
    assert check_feasible(s, sol.trajectory, P).ok
    assert aesr(s, sol.trajectory, P) <= b.value


def test_a_budget_that_never_binds_is_certified_at_lambda_zero():
    # P_bar = P_max: the slots' best powers at λ = 0 fit the budget, so the dual is
    # smallest there; the search certifies λ = 0 and no other
    s = Scenario.paper(T=42.0, L=400.0, p_avg_dbm=20.0)
    b = upper_bound(s, pivot_evals=0)
    assert b.status == "optimal" and b.lam == 0.0 and b.lam_tried == (0.0,)
    assert b.value <= upper_bound(s, lam=1e-3, pivot_evals=0).value
    d = solve(s, backend="nlp", starts=2, workers=1)
    assert check_feasible(s, d.trajectory, d.power).ok and b.value >= d.aesr
