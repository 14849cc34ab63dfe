"""Backend "global": a design with a certified upper bound (nlpsec.backends.globalopt).

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""

import math

import numpy as np
import pytest
from conftest import HIDDEN87, TURN67, assert_valid_solution, bound_of

from nlpsec import Scenario, aesr, check_feasible, solve, upper_bound
from nlpsec.backends import globalopt
from nlpsec.primal import via_point_design


def test_the_global_backend_runs_its_chain_at_the_lambda_of_the_fitted_trajectories():
    # the wiring of chain.design_lambda and the fitted trajectories into solve: at the
    # paper's T = 25 s, L = 400 the chain's λ comes out near 1.05 (the design's alone:
    # 1.107; the first bound's: 2.59) (a generous limit: the fitted solves must fit in it)
    s = Scenario.paper(T=25.0, L=400.0)
    sol = solve(s, backend="global", tol=1e-2, time_limit=30.0, workers=1)
    assert_valid_solution(sol)
    assert sol.status in ("optimal", "time_limit") and sol.upper_bound >= sol.aesr
    assert 1.0 < sol.certificate.chain_lam < 1.08 and sol.certificate.lam > 2.0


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
    assert sol.aesr >= 0.1729 and sol.certificate.chain_lam < 1.1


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


def test_global_within_a_short_limit_returns_a_covered_design(paper42):
    # the pivot search asked for (off by default with the chain on): the first bound gets
    # half of the 3 s, is cut, and says so
    sol = solve(paper42, backend="global", time_limit=3.0, bound_options={"pivot_evals": 384})
    assert_valid_solution(sol)
    assert sol.status == "time_limit"       # 0.1 % at T = 42 s is not certified in 3 s
    assert sol.upper_bound >= sol.aesr > 0.0
    assert sol.certified_gap == pytest.approx((sol.upper_bound - sol.aesr) / sol.upper_bound)
    assert sol.certificate.first_bound_status == "time_limit"


def test_global_passes_its_own_bound_limit_unless_given(monkeypatch):
    seen = {}
    real = globalopt.upper_bound

    def spy(scenario, **kw):
        seen.update(kw)
        return real(scenario, **kw)

    monkeypatch.setattr(globalopt, "upper_bound", spy)
    s = Scenario.paper(T=25.0)        # a short route: the bound and the search are quick
    solve(s, backend="global", time_limit=8.0, starts=2, sca=False, chain=False)
    assert seen["time_limit"] == pytest.approx(4.0)
    assert "pivot_evals" not in seen                 # the chain off: the pivot search on
    solve(s, backend="global", time_limit=2.0, starts=2, sca=False)
    assert seen["pivot_evals"] == 0                  # the chain on: its bound supersedes it
    solve(s, backend="global", time_limit=8.0, starts=2, sca=False, chain=False,
          bound_options={"time_limit": 1.0})
    assert seen["time_limit"] == 1.0


def test_global_starts_from_a_given_bound_and_rejects_one_of_another_scenario(monkeypatch):
    s = Scenario.paper(T=25.0)
    b = upper_bound(s, pivot_evals=0)
    monkeypatch.setattr(globalopt, "upper_bound", lambda *a, **k: pytest.fail("the bound was recomputed"))
    sol = solve(s, backend="global", bound=b, time_limit=5.0, starts=2, sca=False, chain=False)
    assert_valid_solution(sol)
    assert sol.certificate.first_bound == b.value and sol.upper_bound <= b.value
    with pytest.raises(ValueError, match="bound must be a nlpsec.Bound computed for this scenario"):
        solve(Scenario.paper(T=30.0), backend="global", bound=b)
    with pytest.raises(ValueError, match="bound must be"):
        solve(s, backend="global", bound=b.value)
