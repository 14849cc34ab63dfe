"""The budget-exact bound (nlpsec.relax.energy): above every design check_feasible accepts,
and tight where the Lagrangian of (3a) is loose.

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""

import math

import numpy as np
import pytest
from conftest import random_designs, scenarios
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from nlpsec import Scenario, aesr, check_feasible, solve
from nlpsec.primal import best_power
from nlpsec.relax.energy import (MAX_TABLE_BYTES, STALL_ROUNDS, EnergyRefinement, energy_bound,
                                 first_table_bytes)
from nlpsec.relax.slots import Slots

# a weak link where one slot at P_max spends most of the budget and the rest cannot make
# another slot's rate positive: the Lagrangian of (3a) lets 1.2 slots send at P_max
TWELVE = dict(T=24, dt=2, L=100, H=200, v_max=30, p_max_dbm=30, p_avg_dbm=20, xi0_db=50, eps_bob=4.1725e-7,
              eps_eve=1.799e-3, bob=(-75.0, 111.8), eve=(327.7, -398.3), q_start=(153.5, 54.3),
              q_end=(-198.4, 11.1))


@settings(max_examples=10)
@given(scenario=scenarios(), seed=st.integers(0, 2**31), bins=st.sampled_from([1, 3, 16, 64]))
def test_the_energy_bound_is_above_random_feasible_designs(scenario, seed, bins):
    rng = np.random.default_rng(seed)
    e = energy_bound(Slots.of(scenario), bins)
    for q, P in random_designs(scenario, rng, 10):
        assert aesr(scenario, q, P) <= e.value
        # the exact allocation on the same trajectory, and the design at every tolerance
        assert aesr(scenario, q, best_power(scenario, q, levels=64)) <= e.value
        wide = np.minimum(P * (1 + 0.999e-6), scenario.p_max * (1 + 0.999e-6))
        if check_feasible(scenario, q, wide).ok:
            assert aesr(scenario, q, wide) <= e.value


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(scenario=scenarios(), seed=st.integers(0, 2**31), calls=st.integers(1, 3),
       u=st.floats(0.0, 1.0), w=st.floats(0.0, 1.0))
def test_the_refined_energy_bound_is_above_random_feasible_designs(scenario, seed, calls, u, w):
    # the bins are pruned against an incumbent and a target; the bound keeps every design
    # whatever they are (a pruned bin's best assignment stays in the bound), so both are
    # drawn between a good design and the first bound, where a bin of that design can be
    # pruned (random designs, far below the optimum, would never see it)
    rng = np.random.default_rng(seed)
    designs = [(q, best_power(scenario, q, levels=64)) for q, _ in random_designs(scenario, rng, 4)]
    good = solve(scenario, backend="nlp", starts=2, seed=seed % 1000, workers=1)
    designs.append((good.trajectory, good.power))
    wide = [(q, np.minimum(P * (1 + 0.999e-6), scenario.p_max * (1 + 0.999e-6))) for q, P in designs]
    designs += [d for d in wide if check_feasible(scenario, *d).ok]
    best = max(aesr(scenario, q, P) for q, P in designs)
    assume(best > 0)    # (a design worth 0 is below any bound)
    e = EnergyRefinement(Slots.of(scenario), box_budget=200_000)
    first = e.refine(0.0, target=0.0, work_limit=0).value
    assert first >= best
    inc = best + u * (first - best)
    for _ in range(calls):
        assert e.refine(inc, target=inc + w * (first - inc), work_limit=50_000).value >= best


def test_the_refined_energy_bound_certifies_the_weak_link_in_few_bins():
    s = Scenario.paper(**TWELVE)
    design = solve(s, backend="nlp", starts=4, workers=1)
    a = EnergyRefinement(Slots.of(s))
    state = a.refine(design.aesr, target=design.aesr * (1 + 1e-4), work_limit=20_000_000)
    assert state.reason == "target" and design.aesr <= state.value <= design.aesr * (1 + 1e-4)
    # fewer bins than the uniform grid that certifies it (640 per slot)
    assert state.bins < 640 * s.N // 4
    # the same inputs, the same bound and work (nothing depends on the machine)
    b = EnergyRefinement(Slots.of(s))
    again = b.refine(design.aesr, target=design.aesr * (1 + 1e-4), work_limit=20_000_000)
    assert (again.value, again.work, again.bins) == (state.value, state.work, state.bins)
    # an incumbent above the optimum prunes the bins of every design; the bound keeps them
    c = EnergyRefinement(Slots.of(s))
    for _ in range(3):
        assert c.refine(1.2 * design.aesr, target=1.3 * design.aesr, work_limit=2_000_000).value >= design.aesr
    # a lower target after a higher one: the bins left cannot reach it, and the call says
    # so instead of pruning them all
    d = EnergyRefinement(Slots.of(s))
    assert d.refine(design.aesr, target=0.052, work_limit=3_000_000).value >= design.aesr
    late = d.refine(design.aesr, target=design.aesr / (1 - 1e-3), work_limit=3_000_000)
    assert late.reason == "empty" and late.value >= design.aesr and late.bins > 0


def test_a_target_within_the_rounding_of_the_first_bound_prunes_no_design():
    # a UAV that hovers over Bob: the first knapsack is within 1e-7 of the design, and a
    # target just below it must leave its bins (the pruning threshold is the exact inverse
    # of the bound's outward rounding, which matters where eps_bob is large)
    s = Scenario(T=2.0, dt=1.0, H=100.0, v_max=1e-3, p_max_dbm=30.0, p_avg_dbm=30.0, xi0_db=60.0, L=math.inf,
                 eps_bob=0.4, eps_eve=0.01, bob=(0, 0), eve=(300, 0), q_start=(0, 0), q_end=(0, 0))
    q, P = np.zeros((2, 2)), np.full(2, s.p_max)
    assert check_feasible(s, q, P).ok
    best = aesr(s, q, P)
    first = EnergyRefinement(Slots.of(s)).refine(0.0, target=0.0, work_limit=0).value
    state = EnergyRefinement(Slots.of(s)).refine(best, target=first - 1e-12, work_limit=10**6)
    assert state.reason == "target" and best <= state.value <= first - 1e-12
    assert isinstance(state.work, int)


def test_the_first_tables_of_a_long_fine_flight_are_too_large_to_start():
    s = Scenario.paper(T=60.0, dt=0.01)     # N = 6000
    assert first_table_bytes(Slots.of(s)) > MAX_TABLE_BYTES >= first_table_bytes(Slots.of(Scenario.paper()))


def test_the_energy_bound_certifies_the_weak_link_that_the_lagrangian_cannot():
    s = Scenario.paper(**TWELVE)
    design = solve(s, backend="nlp", starts=4, workers=1)
    e = energy_bound(Slots.of(s), 640)
    assert e.closed and design.aesr <= e.value <= design.aesr * (1 + 1e-4)
    coarse = energy_bound(Slots.of(s), 80)
    assert coarse.value >= e.value            # each slot's free energy shrinks with the bins
    with pytest.raises(ValueError, match="bins must be"):
        energy_bound(Slots.of(s), 0)


def test_the_global_backend_closes_the_budget_gap_of_a_weak_link():
    s = Scenario.paper(**TWELVE)
    sol = solve(s, backend="global", starts=4, workers=1)
    assert sol.status == "optimal" and sol.certificate.energy_bound is not None
    assert sol.certificate.energy_bound == sol.upper_bound and sol.certified_gap <= 1e-3


# a weak link of a slow UAV (5 m/s, 22 slots, a few of them transmitting): with bins of
# P_max / 640 each transmitting slot's free energy keeps the bound 0.2 % above the design
SLOW_WEAK = dict(T=44.0, dt=2.0, H=50.0, v_max=5.0, p_max_dbm=30.0, p_avg_dbm=24.1, xi0_db=50.0, L=400.0,
                 eps_bob=1.179e-06, eps_eve=0.1285, bob=(366.2, -143.1), eve=(389.5, -334.3),
                 q_start=(183.8, 154.6), q_end=(88.2, 257.4))


def test_the_global_backend_certifies_a_slow_weak_link_with_refined_bins():
    s = Scenario.paper(**SLOW_WEAK)
    sol = solve(s, backend="global", workers=1)
    assert sol.status == "optimal" and sol.certified_gap <= 1e-3
    assert sol.certificate.energy_bound == sol.upper_bound < sol.certificate.first_bound


def test_the_refinement_stops_where_its_rate_per_work_cannot_reach_the_known_bound():
    # a known bound at half the optimum, which no bound of this scenario gets below: at its
    # rate per work unit the call cannot get there within the work left, and it stops
    # before the rounds alone could tell (its rounds grow costlier as the bins get finer)
    s = Scenario.paper(**TWELVE)
    design = solve(s, backend="nlp", starts=4, workers=1)
    free = EnergyRefinement(Slots.of(s)).refine(design.aesr, target=0.0, work_limit=2_000_000)
    state = EnergyRefinement(Slots.of(s)).refine(design.aesr, target=0.0, work_limit=2_000_000,
                                                 useful_below=0.5 * design.aesr)
    assert state.reason == "stalled" and state.rounds <= STALL_ROUNDS < free.rounds
    assert design.aesr <= free.value <= state.value and state.work < free.work


def test_the_refinement_keeps_to_its_work_limit_and_deadline():
    s = Scenario.paper(**TWELVE)
    e = EnergyRefinement(Slots.of(s))
    w0 = e.work
    state = e.refine(0.0, target=0.0, work_limit=300_000)   # a target no bound reaches
    assert state.reason in ("work", "no split", "stalled") and state.work - w0 <= 300_000
    late = EnergyRefinement(Slots.of(s)).refine(0.0, target=0.0, work_limit=10**9, deadline=0.0)
    assert late.reason == "time" and late.rounds == 1


def test_the_global_backend_skips_the_budget_exact_bound_whose_tables_do_not_fit(monkeypatch):
    from nlpsec.backends import globalopt

    monkeypatch.setattr(globalopt, "MAX_TABLE_BYTES", 0)
    sol = solve(Scenario.paper(**TWELVE), backend="global", starts=4, workers=1, work_limit=5_000_000)
    assert sol.certificate.energy_bound is None and sol.upper_bound >= sol.aesr > 0
