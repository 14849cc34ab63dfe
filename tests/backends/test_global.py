"""Backend "global" and the pieces of its certificate (nlpsec.chain, the zero certificate,
the soundness of nlpsec.bound at the edges of what Scenario and check_feasible accept).

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import nlpsec
from nlpsec import Scenario, aesr, check_feasible, solve, trajectories, upper_bound
from nlpsec.backends.globalopt import budget_power, via_point_design
from nlpsec.bound import _box_bound, _row_value, _Slots
from nlpsec.chain import ChainRelaxation

from conftest import assert_valid_solution, bound_of, random_designs, scenarios, solved

# The two geometries of issue 10 (random Bob, Eve, start and end).
TURN67 = dict(T=67.0, L=1000.0, bob=(-276.2, 17.2), eve=(-40.7, -437.7), q_start=(113.1, 282.1),
              q_end=(74.4, -191.9))
HIDDEN87 = dict(T=87.0, L=100.0, bob=(-122.3, 256.3), eve=(284.6, -487.2), q_start=(-162.7, -392.2),
                q_end=(262.0, -311.7))




# ---- soundness at the edges --------------------------------------------------------

@settings(max_examples=25)
@given(eps=st.floats(0.3, 0.4999), L=st.floats(1.0, 20.0), data=st.data())
def test_box_bound_holds_with_error_probabilities_near_one_half(eps, L, data):
    s = _Slots.of(Scenario.paper(L=L, eps_bob=eps, eps_eve=eps, eve=(200.0, 0.0)), 0.0)
    lam = data.draw(st.floats(0.0, 2.0 * s.xi0 / s.h2))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    k = 48
    cx, cy = rng.normal(100.0, 200.0, k), rng.normal(0.0, 200.0, k)
    wx, wy = rng.exponential(30.0, k), rng.exponential(30.0, k)
    p0 = rng.uniform(0.0, s.p_max, k) * rng.integers(0, 2, k)
    p1 = np.minimum(s.p_max, p0 + rng.exponential(0.3, k) * s.p_max)
    ub = _box_bound(s, lam, cx - wx, cx + wx, cy - wy, cy + wy, p0, p1)
    x = (cx - wx)[:, None] + 2 * wx[:, None] * rng.random((k, 300))
    y = (cy - wy)[:, None] + 2 * wy[:, None] * rng.random((k, 300))
    p = p0[:, None] + (p1 - p0)[:, None] * rng.random((k, 300))
    p[:, :2] = np.c_[p0, p1]
    val = s.rate(x, y, p) - lam * p
    assert np.all(val.max(axis=1) <= ub)


def test_error_probabilities_of_one_half_and_above_are_rejected():
    # issue 10: eps_eve = 0.999, L = 1 made a feasible design beat the bound (0.6081 > 0.1275)
    with pytest.raises(ValueError, match=r"eps_eve must be in the open interval \(0, 0.5\)"):
        Scenario.paper(eps_eve=0.999, L=1, eve=(200.0, 0.0))


def test_negative_power_is_never_feasible_and_bound_is_zero_where_eve_is_closer():
    # issue 10: P = -1e-7 W passed the check and beat the bound at L = inf
    s = Scenario.paper(L=math.inf, bob=(5000.0, 5000.0), eve=(200.0, 0.0), p_avg_dbm=0.0)
    q = trajectories.line_segment(s)
    P = np.zeros(s.N)
    P[10:20] = -1e-7
    assert not check_feasible(s, q, P).ok
    b = upper_bound(s)
    assert b.value == 0.0 and b.status == "optimal"
    assert aesr(s, q, np.zeros(s.N)) == 0.0


# geometry 14 of the harness's study (seed 0): Bob is closer than Eve along most of the
# route, but at L = 100 the dispersion terms keep every slot's rate below 0
ZERO14 = dict(T=44.0, L=100.0, bob=(158.7, -5.6), eve=(-71.3, 250.1), q_start=(485.1, 270.3),
              q_end=(582.8, -146.3))


def _rates_on_the_sets(s, rng, k=4000):
    """R(q, P) - the bracket of (4) - at random points of every slot's reachable set, at
    powers spread over [0, P_max] and log-spaced near 0, where the rate turns."""
    sl = _Slots.of(s, 1e-6)
    (c1, r1), (c2, r2) = sl.discs
    out = []
    for n in range(s.N):
        ang, rad = rng.uniform(0, 2 * np.pi, k), r1[n] * np.sqrt(rng.random(k))
        x, y = c1[0] + rad * np.cos(ang), c1[1] + rad * np.sin(ang)
        ok = (x - c2[0]) ** 2 + (y - c2[1]) ** 2 <= r2[n] ** 2
        if not ok.any():
            continue
        x, y = x[ok], y[ok]
        p = np.where(rng.random(x.size) < 0.5, sl.p_max * rng.random(x.size),
                     sl.p_max * 10.0 ** rng.uniform(-12, 0, x.size))
        out.append(sl.rate(x, y, p))
    return np.concatenate(out)


def test_bound_is_exactly_zero_where_no_reachable_point_has_a_positive_rate():
    s = Scenario.paper(**ZERO14)
    b = upper_bound(s)
    assert b.value == 0.0 and b.status == "optimal" and b.params["zero_certificate"]
    assert np.max(_rates_on_the_sets(s, np.random.default_rng(0))) <= 0.0
    sol = solve(s, backend="global", time_limit=20.0)
    assert sol.upper_bound == 0.0 and sol.aesr == 0.0 and sol.status == "optimal"


@pytest.mark.parametrize("seed", range(6))
def test_a_zero_bound_is_never_given_where_some_point_has_a_positive_rate(seed):
    # Bob moved toward the route and the altitude varied: some of these have a positive
    # rate somewhere, some do not; a zero certificate must agree with the sampled rates
    rng = np.random.default_rng(seed)
    s = Scenario.paper(**{**ZERO14, "bob": (158.7 + rng.uniform(0, 250), -5.6 + rng.uniform(-100, 100)),
                          "H": float(rng.uniform(60, 140))})
    b = upper_bound(s, pivot_evals=0)
    rates = _rates_on_the_sets(s, rng)
    if b.value == 0.0:
        assert np.max(rates) <= 0.0
    else:
        assert b.value > 0.0 and not b.params.get("zero_certificate")
    if np.max(rates) > 0.0:
        assert b.value > 0.0


def test_designs_at_the_feasibility_tolerance_stay_below_the_bound():
    s = Scenario.paper(T=60.0, L=100.0)
    sol = solved(s, backend="nlp", starts=32)     # test_regression's 60/100 design
    b = bound_of(s)
    tol = 1e-6
    P = np.minimum(sol.power * (1 + 0.9 * tol), s.p_max * (1 + 0.9 * tol))
    assert check_feasible(s, sol.trajectory, P).ok
    assert aesr(s, sol.trajectory, P) <= b.value


def test_a_non_finite_slot_bound_counts_as_unbounded_in_the_pivot_search():
    s = _Slots.of(Scenario.paper(), 1e-6)
    row = np.ones(s.N)
    assert _row_value(s, 1.0, row, 1e-5) < math.inf
    for bad in (math.nan, math.inf):
        r = row.copy()
        r[3] = bad
        assert _row_value(s, 1.0, r, 1e-5) == math.inf
    r = row.copy()
    r[3] = -math.inf                      # a certified empty set: no trajectory there
    assert _row_value(s, 1.0, r, 1e-5) == -math.inf


# ---- the chain relaxation ----------------------------------------------------------

@settings(max_examples=5)
@given(scenario=scenarios(), seed=st.integers(0, 2**31))
def test_chain_bound_is_above_random_feasible_designs(scenario, seed):
    rng = np.random.default_rng(seed)
    designs = list(random_designs(scenario, rng, 20))
    best = max(aesr(scenario, q, p) for q, p in designs)
    lam = float(rng.uniform(0.0, 2.0)) * scenario.xi0 / scenario.H**2
    chain = ChainRelaxation(scenario, lam)
    state = chain.refine(best, target=0.0, time_limit=0.5, max_cells=10_000)
    assert state.value >= best
    # without pruning (incumbent 0) the bound covers every design too
    free = ChainRelaxation(scenario, lam).refine(0.0, target=0.0, time_limit=0.3, max_cells=10_000)
    assert free.value >= best


@pytest.mark.slow
def test_chain_tightens_the_turning_geometry():
    s = Scenario.paper(**TURN67)
    b = upper_bound(s)
    state = ChainRelaxation(s, b.lam).refine(0.408424, target=0.0, time_limit=4.0)
    assert 0.408424 <= state.value < b.value


def test_the_global_backend_runs_its_chain_at_the_lambda_of_the_fitted_trajectories():
    # the wiring of chain.design_lambda and the fitted trajectories into solve: at the
    # paper's T = 25 s, L = 400 the chain's λ comes out near 1.05 (the design's alone:
    # 1.107; the first bound's: 2.59), about 2 s into the run
    s = Scenario.paper(T=25.0, L=400.0)
    sol = solve(s, backend="global", tol=1e-2, time_limit=5.0, workers=1)
    assert_valid_solution(sol)
    assert sol.status in ("optimal", "time_limit") and sol.upper_bound >= sol.aesr
    assert 1.0 < sol.info["chain_lam"] < 1.08 and sol.info["lam"] > 2.0


# 43 s at this limit on a quiet 2-core machine (session 15); at time_limit=60 the same
# solve certified in 10 of 11 runs (35-55 s) and once stopped at 1.026 %, and took 53 s
# with another job on the second core (session 14): the limit leaves room for that
@pytest.mark.slow
def test_paper_short_flight_is_certified_within_one_percent():
    # the paper's T = 25 s, L = 400: at the design's own λ (1.107) the trajectory fitted to
    # 11 slots at P_max has a Lagrangian of 0.174702, above the 1 % line (0.174664), so
    # the chain could not certify 1 % there (it stopped at 1.12 %); at the λ chosen over
    # both trajectories it can
    s = Scenario.paper(T=25.0, L=400.0)
    sol = solve(s, backend="global", tol=1e-2, time_limit=120.0)
    assert_valid_solution(sol)
    assert sol.status == "optimal" and sol.certified_gap <= 1e-2
    assert sol.aesr >= 0.1729 and sol.info["chain_lam"] < 1.1


# ---- primal constructions --------------------------------------------------------------

def test_via_point_design_is_feasible_and_finds_the_hidden_positive_rate():
    s = Scenario.paper(**HIDDEN87)
    # the design: slot 41 at the reachable point nearest Bob, P_max there only
    q, P = via_point_design(s, 41, (-64.30, -2.14))
    assert check_feasible(s, q, P).ok and np.all(P >= 0)
    assert aesr(s, q, P) > 0.0
    assert np.mean(budget_power(s, q)) <= s.p_avg


def test_project_path_returns_the_nearest_feasible_trajectory():
    # the chain's best path moves a little over v_max dt; the projection must pass the
    # mobility check and stay close, where a blend with a full-speed design cannot
    from nlpsec.backends.globalopt import project_path

    s = Scenario.paper(T=40.0)
    line = trajectories.line_segment(s)
    rng = np.random.default_rng(3)
    for scale in (0.0, 1e-3, 1.0, 30.0):
        path = line + rng.normal(0.0, scale, line.shape)
        q = project_path(s, path)
        assert check_feasible(s, q, np.zeros(s.N)).ok
        assert np.all(np.linalg.norm(np.diff(q, axis=0), axis=1) <= s.v_max * s.dt)
        if scale == 0.0:      # feasible at full speed: moved by the 1e-7 margin per move and
            # by Clarabel's tolerance (measured: 2.5e-4 m on this 40-slot path)
            assert np.max(np.abs(q - line)) < 1e-4 * s.v_max * s.dt
    # q_start and q_end exactly N - 1 full moves apart (T = 21 s): only the straight
    # flight is feasible, and the cones' margin must not make the QP infeasible
    full = Scenario.paper(T=21.0)
    q = project_path(full, rng.normal(150.0, 5.0, (full.N, 2)))
    assert q is not None and check_feasible(full, q, np.zeros(full.N)).ok
    stretched = line * 1.001 - np.asarray(s.q_start) * 0.001   # every move 0.1 % too long
    q = project_path(s, stretched)
    assert check_feasible(s, q, np.zeros(s.N)).ok
    assert np.max(np.abs(q - stretched)) < 0.01 * s.v_max * s.dt * s.N


# ---- the backend ----------------------------------------------------------------------

def test_global_certifies_the_paper_case(shared_bounds):
    s = Scenario.paper(T=60.0)
    sol = solve(s, backend="global", workers=1)
    assert_valid_solution(sol)
    assert sol.backend == "global" and sol.status == "optimal"
    assert sol.upper_bound >= sol.aesr
    assert sol.certified_gap == pytest.approx((sol.upper_bound - sol.aesr) / sol.upper_bound)
    assert sol.certified_gap <= 1e-3


def test_global_never_returns_less_than_init_or_a_hidden_single_slot_design(shared_bounds):
    s = Scenario.paper(**HIDDEN87)
    q, P = via_point_design(s, 41, (-64.30, -2.14))
    P = np.zeros(s.N)
    P[41] = s.p_max                     # the single-slot design, AESR about 7e-4
    assert check_feasible(s, q, P).ok
    v = aesr(s, q, P)
    assert v > 5e-4
    sol = solve(s, backend="global", workers=1, starts=4, init=(q, P), time_limit=5.0)
    assert_valid_solution(sol)
    assert sol.aesr >= v
    assert sol.upper_bound >= sol.aesr
    assert sol.status in ("optimal", "time_limit")


def test_global_on_the_turning_geometry_keeps_the_nlp_value_and_a_valid_bound(shared_bounds):
    s = Scenario.paper(**TURN67)
    sol = solve(s, backend="global", workers=1, starts=32, time_limit=10.0, chain=False)
    assert_valid_solution(sol)
    assert sol.aesr >= 0.408424 * (1 - 1e-6)      # the NLP's best with 32 and 256 starts
    assert sol.aesr <= sol.upper_bound <= 0.4370216   # never looser than the first bound


def test_global_zero_geometry_is_optimal_with_aesr_zero(shared_bounds):
    s = Scenario.paper(L=math.inf, bob=(5000.0, 5000.0), eve=(200.0, 0.0))
    sol = solve(s, backend="global", workers=1)
    assert sol.status == "optimal" and sol.aesr == 0.0 and sol.upper_bound == 0.0
    assert sol.certified_gap == 0.0


@pytest.mark.parametrize("options, match", [
    ({"tol": -1.0}, "tol must be"), ({"atol": 2.0}, "atol must be"),
    ({"time_limit": 0.0}, "time_limit must be"), ({"seeds": -1}, "seeds must be"),
    ({"bogus": 1}, "unknown options"),
])
def test_global_bad_options_name_the_field(options, match):
    with pytest.raises(ValueError, match=match):
        solve(Scenario.paper(), backend="global", **options)


@pytest.mark.parametrize("scheme", ["poft", "ftp-inf"])
def test_global_supports_the_joint_scheme_only(scheme, monkeypatch):
    monkeypatch.setattr(nlpsec, "upper_bound", lambda *a, **k: pytest.fail("a bound ran"))
    with pytest.raises(ValueError, match="scheme must be 'jtpo'"):
        solve(Scenario.paper(), backend="global", scheme=scheme)


def test_global_reports_a_failed_bound_as_a_status_not_a_number(monkeypatch):
    import dataclasses as dc

    def broken(scenario, **kw):   # the real bound (the session's), then broken
        return dc.replace(bound_of(scenario, **kw), value=math.inf, status="solver_error", message="injected")

    monkeypatch.setattr(nlpsec, "upper_bound", broken)
    sol = solve(Scenario.paper(T=60.0), backend="global", workers=1, starts=2, chain=False)
    assert sol.status == "solver_error" and "injected" in sol.message
    assert sol.upper_bound is None and sol.certified_gap is None
    assert_valid_solution(sol)
    assert sol.aesr > 1.16            # the primal search still ran: not the zero-power design
