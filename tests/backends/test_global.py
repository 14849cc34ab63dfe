"""Backend "global": a design with a certified upper bound (nlpsec.backends.globalopt).

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""

import dataclasses
import math

import numpy as np
import pytest
from conftest import DUAL85, HIDDEN87, TURN67, WEAK121, assert_valid_solution, bound_of

from nlpsec import Scenario, aesr, check_feasible, solve, upper_bound
from nlpsec.backends import globalopt
from nlpsec.primal import via_point_design
from nlpsec.relax.energy import EnergyRefinement


def test_the_global_backend_runs_its_chain_at_the_lambda_of_the_fitted_trajectories():
    # the wiring of design_lambda and the fitted trajectories into solve: at the paper's
    # T = 25 s, L = 400 the chain's λ comes out near 1.05 (the design's alone: 1.107; the
    # first bound's: 2.59); a small work budget, so the chain itself runs a few rounds only
    s = Scenario.paper(T=25.0, L=400.0)
    sol = solve(s, backend="global", tol=1e-2, work_limit=3_000_000, workers=1)
    assert_valid_solution(sol)
    assert sol.status == "max_iter" and sol.certificate.stopped_by == "work_limit"
    # the work spent, up to the round that would not fit in what was left
    assert sol.upper_bound >= sol.aesr and sol.certificate.work >= 2_700_000
    assert 1.0 < sol.certificate.chain_lam < 1.08 and sol.certificate.lam > 2.0


def test_a_chain_that_stops_lowering_its_bound_hands_the_work_left_on(monkeypatch):
    # the chain's second call lowers its bound by far less than CHAIN_PROGRESS of the gap
    # (its values raised here to a plateau, still valid bounds): the run ends the chain
    # there, with work left (the budget's dual is not what is open here, so the
    # budget-exact bound does not take it)
    calls = []
    real = globalopt.ChainRelaxation.refine

    def plateau(self, incumbent, **kw):
        state = real(self, incumbent, **kw)
        calls.append(state.reason)
        value = 1.05 * incumbent - 1e-9 * len(calls)
        return dataclasses.replace(state, value=max(value, state.value))

    monkeypatch.setattr(globalopt.ChainRelaxation, "refine", plateau)
    s = Scenario.paper(T=25.0, L=400.0)
    sol = solve(s, backend="global", work_limit=8_000_000, workers=1, starts=2)
    assert_valid_solution(sol)
    assert calls == ["work", "work"]
    assert sol.status == "max_iter" and sol.certificate.stopped_by == "chain_done"
    assert sol.certificate.work < 8_000_000 and sol.certificate.energy_bound is None


def test_the_same_call_gives_the_same_certificate_bit_for_bit():
    # a work budget, not the clock, ends the run: the same design, bound and status
    # whether the NLP's starts run in this process or on a pool and whether the chain
    # uses one thread or two
    s = Scenario.paper(T=25.0, L=400.0)
    one = solve(s, backend="global", work_limit=600_000, workers=1, starts=2)
    two = solve(s, backend="global", work_limit=600_000, workers=2, starts=2)
    assert one.status == two.status == "max_iter"
    assert one.upper_bound == two.upper_bound and one.aesr == two.aesr
    assert np.array_equal(one.trajectory, two.trajectory) and np.array_equal(one.power, two.power)
    assert one.certificate == two.certificate


@pytest.mark.slow
def test_paper_short_flight_is_certified_within_one_percent():
    # the paper's T = 25 s, L = 400: at the design's own λ (1.107) the trajectory fitted to
    # 11 slots at P_max has a Lagrangian of 0.174702, above the 1 % line (0.174664), so
    # the chain could not certify 1 % there (it stopped at 1.12 %); at the λ chosen over
    # both trajectories it can
    s = Scenario.paper(T=25.0, L=400.0)
    sol = solve(s, backend="global", tol=1e-2)
    assert_valid_solution(sol)
    assert sol.status == "optimal" and sol.certified_gap <= 1e-2
    assert sol.aesr >= 0.1729 and sol.certificate.chain_lam < 1.1


@pytest.mark.slow
def test_a_slow_weak_link_that_must_turn_is_certified():
    # 121 slots at full speed, slots 47-85 transmitting: the chain's slots far from the
    # turn, worth about 1e-7 each, leave its programme, and it certifies 0.1 % within the
    # default work limit (it stopped at 1.06 % while they held half its cells)
    s = Scenario.paper(**WEAK121)
    sol = solve(s, backend="global")
    assert_valid_solution(sol)
    assert sol.status == "optimal" and sol.certified_gap <= 1e-3
    assert sol.aesr >= 0.108464 and sol.certificate.work <= globalopt.WORK_LIMIT


def test_global_certifies_the_paper_case(shared_bounds):
    s = Scenario.paper(T=60.0)
    sol = solve(s, backend="global", workers=1)
    assert_valid_solution(sol)
    assert sol.backend == "global" and sol.status == "optimal"
    assert sol.upper_bound >= sol.aesr
    assert sol.certified_gap == pytest.approx((sol.upper_bound - sol.aesr) / sol.upper_bound)
    assert sol.certified_gap <= 1e-3
    assert sol.message.endswith("stopped by tol (the first bound: optimal)")   # the first bound certifies it


def test_global_never_returns_less_than_init_or_a_hidden_single_slot_design(shared_bounds):
    s = Scenario.paper(**HIDDEN87)
    q, P = via_point_design(s, 41, (-64.30, -2.14))
    P = np.zeros(s.N)
    P[41] = s.p_max                     # a single-slot design, AESR about 7e-4
    assert check_feasible(s, q, P).ok
    v = aesr(s, q, P)
    assert v > 5e-4
    sol = solve(s, backend="global", workers=1, starts=4, init=(q, P), work_limit=2_000_000)
    assert_valid_solution(sol)
    assert sol.aesr >= v
    assert sol.upper_bound >= sol.aesr
    assert sol.status in ("optimal", "max_iter")


def test_global_on_the_turning_geometry_keeps_the_nlp_value_and_a_valid_bound(shared_bounds):
    s = Scenario.paper(**TURN67)
    sol = solve(s, backend="global", workers=1, starts=32, chain=False)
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
    ({"work_limit": 0}, "work_limit must be"), ({"work_limit": 1.5}, "work_limit must be"),
    ({"memory_limit": -1}, "memory_limit must be"),
    ({"bogus": 1}, "unknown options"),
])
def test_global_bad_options_name_the_field(options, match):
    with pytest.raises(ValueError, match=match):
        solve(Scenario.paper(), backend="global", **options)


@pytest.mark.parametrize("scheme", ["poft", "ftp-inf"])
def test_global_supports_the_joint_scheme_only(scheme, monkeypatch):
    monkeypatch.setattr(globalopt, "upper_bound", lambda *a, **k: pytest.fail("a bound ran"))
    with pytest.raises(ValueError, match="scheme must be 'jtpo'"):
        solve(Scenario.paper(), backend="global", scheme=scheme)


def test_global_reports_a_failed_bound_as_a_status_not_a_number():
    import dataclasses as dc

    s = Scenario.paper(T=60.0)
    broken = dc.replace(bound_of(s), value=math.inf, status="solver_error", message="injected")
    sol = solve(s, backend="global", workers=1, starts=2, chain=False, bound=broken)
    assert sol.status == "solver_error" and "injected" in sol.message
    assert sol.upper_bound is None and sol.certified_gap is None
    assert_valid_solution(sol)
    assert sol.aesr > 1.16            # the primal search still ran: not the zero-power design


def test_global_within_a_time_cap_returns_a_covered_design_and_says_the_clock_ended_it(paper42):
    # the pivot search asked for (off by default with the chain on): the first bound gets
    # half of a 10 ms cap, is cut, and says so; no machine certifies T = 42 s in 10 ms
    sol = solve(paper42, backend="global", time_limit=0.01, starts=2, bound_options={"pivot_evals": 384})
    assert_valid_solution(sol)
    assert sol.status == "time_limit" and sol.certificate.stopped_by == "time_limit"
    assert sol.upper_bound >= sol.aesr > 0.0
    assert sol.certified_gap == pytest.approx((sol.upper_bound - sol.aesr) / sol.upper_bound)
    assert sol.certificate.first_bound_status == "time_limit"


def test_a_spent_work_budget_is_max_iter_with_a_valid_bound(paper42):
    sol = solve(paper42, backend="global", work_limit=1000, starts=2, sca=False, seeds=0)
    assert_valid_solution(sol)
    assert sol.status == "max_iter" and sol.certificate.stopped_by == "work_limit"
    assert sol.certificate.first_bound_status == "max_iter"
    assert sol.upper_bound >= sol.aesr > 0.0
    # the message says why the run stopped, and which status is the first bound's
    assert "stopped by work_limit (the first bound: max_iter" in sol.message


def test_global_passes_its_own_bound_limit_unless_given(monkeypatch):
    seen = {}
    real = globalopt.upper_bound

    def spy(scenario, **kw):
        seen.update(kw)
        return real(scenario, **kw)

    monkeypatch.setattr(globalopt, "upper_bound", spy)
    s = Scenario.paper(T=25.0)        # a short route: the bound and the search are quick
    solve(s, backend="global", work_limit=10_000_000, starts=2, sca=False, chain=False)
    assert seen["work_limit"] == 5_000_000 and "time_limit" not in seen   # no cap: no clock
    assert "pivot_evals" not in seen                 # the chain off: the pivot search on
    seen.clear()
    solve(s, backend="global", work_limit=10_000, starts=2, sca=False, time_limit=600.0)
    assert seen["pivot_evals"] == 0                  # the chain on: its bound supersedes it
    assert seen["time_limit"] == pytest.approx(300.0)
    solve(s, backend="global", work_limit=10_000, starts=2, sca=False, chain=False,
          bound_options={"work_limit": 2000})
    assert seen["work_limit"] == 2000


def test_global_starts_from_a_given_bound_and_rejects_one_of_another_scenario(monkeypatch):
    s = Scenario.paper(T=25.0)
    b = upper_bound(s, pivot_evals=0)
    monkeypatch.setattr(globalopt, "upper_bound", lambda *a, **k: pytest.fail("the bound was recomputed"))
    sol = solve(s, backend="global", bound=b, starts=2, sca=False, chain=False)
    assert_valid_solution(sol)
    assert sol.certificate.first_bound == b.value and sol.upper_bound <= b.value
    with pytest.raises(ValueError, match="bound must be a nlpsec.Bound computed for this scenario"):
        solve(Scenario.paper(T=30.0), backend="global", bound=b)
    with pytest.raises(ValueError, match="bound must be"):
        solve(s, backend="global", bound=b.value)


def test_the_certificate_counts_the_boxes_of_every_branch_and_bound(monkeypatch):
    # a weak link where the first bound, the chain and the budget-exact bound all run
    # within a small work budget: the certificate's count is the sum of the three
    made = {"chain": [], "energy": []}

    class Chain(globalopt.ChainRelaxation):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            made["chain"].append(self)

    class Energy(EnergyRefinement):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            made["energy"].append(self)

    monkeypatch.setattr(globalopt, "ChainRelaxation", Chain)
    monkeypatch.setattr(globalopt, "EnergyRefinement", Energy)
    s = Scenario.paper(**DUAL85)
    first = upper_bound(s, pivot_evals=0, work_limit=2_000_000)
    sol = solve(s, backend="global", workers=1, starts=4, bound=first, work_limit=4_000_000)
    assert_valid_solution(sol)
    chain, energy = (sum(x.boxes for x in made[k]) for k in ("chain", "energy"))
    assert chain > 0 and energy > 0 and sol.certificate.energy_bound is not None
    assert sol.certificate.boxes == first.boxes + chain + energy
    assert sol.certificate.work >= sol.certificate.boxes
