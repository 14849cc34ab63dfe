"""Feasible designs from the relaxation (nlpsec.primal)."""

import numpy as np
from conftest import HIDDEN87, random_designs, scenarios
from hypothesis import given, settings
from hypothesis import strategies as st

import nlpsec
from nlpsec import Scenario, aesr, check_feasible, trajectories
from nlpsec.primal import best_power, budget_power, priced_power, project_path, via_point_design


def test_via_point_design_is_feasible_and_finds_the_hidden_positive_rate():
    s = Scenario.paper(**HIDDEN87)
    # slot 41 at the reachable point nearest Bob, P_max there only
    q, P = via_point_design(s, 41, (-64.30, -2.14))
    assert check_feasible(s, q, P).ok and np.all(P >= 0)
    assert aesr(s, q, P) > 0.0
    assert np.mean(budget_power(s, q)) <= s.p_avg


def test_project_path_returns_the_nearest_feasible_trajectory():
    # the chain's best path moves a little over v_max dt; the projection must pass the
    # mobility check and stay close, where a blend with a full-speed design cannot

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


@settings(max_examples=30)
@given(scenario=scenarios(), seed=st.integers(0, 2**31), price=st.floats(0.0, 3.0))
def test_priced_power_is_feasible_and_sends_only_where_the_price_pays(scenario, seed, price):
    rng = np.random.default_rng(seed)
    q, _ = next(random_designs(scenario, rng, 1))
    lam = price * scenario.xi0 / scenario.H**2
    P = priced_power(scenario, q, lam)
    assert check_feasible(scenario, q, P).ok and np.all(P >= 0.0)
    # without the budget's cut (P_bar = P_max), a slot that sends earns more than the
    # price of its power
    full = priced_power(scenario.replace(p_avg_dbm=scenario.p_max_dbm), q, lam)
    sends = full > 0
    assert np.all(nlpsec.secrecy_rates(scenario, q, full, clip=False)[sends] - lam * full[sends] > 0)


@settings(max_examples=25)
@given(scenario=scenarios(), seed=st.integers(0, 2**31))
def test_best_power_is_feasible_and_beats_every_allocation_on_its_grid(scenario, seed):
    rng = np.random.default_rng(seed)
    q, _ = next(random_designs(scenario, rng, 1))
    P = best_power(scenario, q, levels=20)
    assert check_feasible(scenario, q, P).ok and np.all(P >= 0.0)
    # random allocations on the same grid within the budget never do better
    for _ in range(20):
        j = rng.integers(0, 21, scenario.N) * (rng.random(scenario.N) < 0.3)
        other = j * scenario.p_max / 20
        if check_feasible(scenario, q, other).ok:
            assert aesr(scenario, q, other) <= aesr(scenario, q, P) + 1e-12
