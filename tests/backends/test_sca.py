"""The paper's Algorithm 1 (backend "sca").

Reference values in reference_values.json come from
``nlpsec.solve(Scenario.paper(T=T), backend="sca", scheme=scheme)``.
"""

import numpy as np
import pytest

import nlpsec
from nlpsec import Scenario, solve
from nlpsec.backends.sca import SCAProblems, algorithm1
from nlpsec.starts import initial_guess

from conftest import REFERENCE, assert_valid_solution, solved

# Clarabel solves each subproblem to 1e-8 (gap and feasibility) and Algorithm 1 stops
# at a fractional increase of 1e-6; the converged AESR reproduces to ~1e-8 here, and
# 2e-6 leaves room for another BLAS. Distinct SCA fixed points differ by >= 1e-3.
REF_ATOL = 2e-6


@pytest.mark.parametrize("scheme", nlpsec.SCHEMES)
@pytest.mark.parametrize("T", [42.0, 60.0])
def test_regression(scheme, T):
    sol = solved(Scenario.paper(T=T), backend="sca", scheme=scheme)   # test_regression's solve
    assert sol.success, sol.message
    assert_valid_solution(sol)
    ref = REFERENCE["sca"][scheme]
    assert sol.aesr == pytest.approx(ref[f"T{T:.0f}_L400"], abs=REF_ATOL)
    assert abs(sol.iterations - ref[f"T{T:.0f}_L400_iterations"]) <= 2
    assert sol.info["decreases"] == []


@pytest.mark.parametrize("T", [42.0, 60.0])
def test_jtpo_beats_both_benchmarks_and_trails_the_nlp(T):
    ref = REFERENCE["sca"]
    key = f"T{T:.0f}_L400"
    assert ref["jtpo"][key] > ref["poft"][key]
    assert ref["jtpo"][key] > ref["ftp-inf"][key]
    # the paper's local optimum: 0.3 - 0.6 % below the best the NLP finds
    gap = 1 - ref["jtpo"][key] / REFERENCE["nlp"]["jtpo"][key]
    assert 0.002 < gap < 0.006


def test_history_is_monotone(paper60):
    sol = solved(paper60, backend="sca")
    values = [h["aesr"] for h in sol.history]
    assert len(values) == sol.iterations + 1
    assert all(b >= a - 1e-7 * a for a, b in zip(values[1:], values[2:]))
    assert values[-1] == sol.aesr
    assert all(h["trajectory_status"] in ("optimal", "optimal_inaccurate") for h in sol.history[1:])
    # the surrogate (14) and (17) lower-bound the exact AESR at their own solutions
    for h in sol.history[1:]:
        assert h["power_objective"] <= h["aesr"] + 1e-6


def test_subproblems_are_dpp_and_respond_to_parameters(paper42):
    probs = SCAProblems(paper42)
    assert probs.traj["problem"].is_dpp()
    assert probs.powr["problem"].is_dpp()
    _, q, P = initial_guess(paper42, 0, 0)
    p = P / paper42.p_max
    u, z = probs.tight_slacks(q, p)
    a = probs.power_step(q, u, z)
    closer_to_eve = q + [100.0, 0.0]  # only the distances enter (18)
    b = probs.power_step(closer_to_eve, u, z)
    assert a["status"] == b["status"] == "optimal"
    assert not np.allclose(a["p"], b["p"])


def test_all_zero_initial_power_stays_off(paper42):
    q = nlpsec.trajectories.line_segment(paper42)
    sol = solve(paper42, backend="sca", init=(q, np.zeros(paper42.N)))
    assert_valid_solution(sol)
    # the init is a start of its own, after the paper's start 0: that start stays off
    assert [r.kind for r in sol.starts] == ["line-segment", "init"]
    assert sol.starts[1].aesr == 0.0 and sol.starts[1].status in nlpsec.STATUSES
    assert sol.aesr == sol.starts[0].aesr


def test_clarabel_failure_is_a_status(paper42):
    sol = solve(paper42, backend="sca", clarabel={"max_iter": 2})
    assert sol.status == "max_iter"
    assert "subproblem" in sol.message
    assert_valid_solution(sol)  # the last feasible iterate: here the initial point
    assert sol.iterations == 0


def test_max_iter_of_algorithm1(paper42):
    sol = solve(paper42, backend="sca", sca_max_iter=2)
    assert sol.status == "max_iter" and sol.iterations == 2
    assert_valid_solution(sol)


def test_bad_options(paper42):
    with pytest.raises(ValueError, match="unknown options for backend 'sca'"):
        solve(paper42, backend="sca", polish=1)
    with pytest.raises(ValueError, match="tau must be > 0"):
        solve(paper42, backend="sca", tau=0.0)
    q = nlpsec.trajectories.line_segment(paper42)
    with pytest.raises(ValueError, match="init is not a feasible point"):
        solve(paper42, backend="sca", init=(q, np.full(paper42.N, 1.0)))


def test_rebuild_loop_gives_the_same_iterates(paper42):
    _, q, P = initial_guess(paper42, 0, 0)
    a = algorithm1(paper42, q, P)
    b = algorithm1(paper42, q, P, rebuild=True)
    # same problems, compiled anew: the iterates agree to Clarabel's 1e-8 per subproblem,
    # which the early iterations amplify to ~1e-6 (the surrogate moves fast there); the
    # converged points agree to ~1e-10
    assert a["iterations"] == b["iterations"]
    assert a["aesr"] == pytest.approx(b["aesr"], rel=1e-8)


def test_sca_from_the_nlp_solution_stays_there(paper42):
    best = solved(paper42, backend="nlp", starts=32)   # test_regression's 42/400 design
    sol = solve(paper42, backend="sca", init=best)
    assert_valid_solution(sol)
    assert sol.aesr >= best.aesr - 1e-6
