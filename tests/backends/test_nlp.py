"""The multi-start Ipopt backend on problem (7).

Reference values in reference_values.json come from
``nlpsec.solve(Scenario.paper(T=T), backend="nlp", starts=32, seed=0)``.
"""

import numpy as np
import pytest

import nlpsec
import nlpsec.starts
from nlpsec import Scenario, solve

from conftest import REFERENCE, assert_valid_solution, solved

# A converged Ipopt point (tol 1e-9) reproduces its AESR to ~1e-8; 2e-6 leaves room for
# another BLAS/MUMPS build. A different local optimum (they differ by >= 1e-4 here)
# fails the test, as it should: it would change the harness's numbers.
REF_ATOL = 2e-6


@pytest.mark.parametrize("T, floor", [(42.0, 0.8200), (60.0, 1.1640)])
def test_jtpo_regression(T, floor):
    sol = solved(Scenario.paper(T=T), backend="nlp", starts=32, seed=0)   # test_regression's solve
    assert sol.success, sol.message
    assert_valid_solution(sol)
    assert sol.aesr >= floor
    assert sol.aesr == pytest.approx(REFERENCE["nlp"]["jtpo"][f"T{T:.0f}_L400"], abs=REF_ATOL)
    assert len(sol.starts) == 32
    assert sol.n_local_optima >= 1 and 1 <= sol.best_hits <= 32
    assert all(r.status in nlpsec.STATUSES for r in sol.starts)


def test_single_start_lands_on_the_sca_local_optimum(paper60):
    """The line-segment start with P = P_bar converges to the same local optimum as the
    paper's SCA (slots 8..51 transmit); the active-set search then leaves it."""
    plain = solve(paper60, starts=1, workers=1, polish=0)
    assert_valid_solution(plain)
    assert plain.aesr == pytest.approx(1.162957, abs=1e-6)
    assert (plain.active_slots[0], plain.active_slots[-1]) == (8, 51)
    polished = solve(paper60, starts=1, workers=1, polish=1)
    assert_valid_solution(polished)
    assert polished.aesr > plain.aesr + 1e-3
    assert polished.info["best_before_refine"] == plain.aesr


@pytest.mark.parametrize("scheme", ["poft", "ftp-inf"])
def test_benchmark_schemes_are_feasible_and_below_jtpo(paper42, scheme):
    sol = solved(paper42, scheme=scheme, starts=32)     # test_regression's 42/400 solve
    assert_valid_solution(sol)
    assert sol.scheme == scheme and sol.backend == "nlp"
    assert sol.aesr < REFERENCE["nlp"]["jtpo"]["T42_L400"]
    if scheme == "poft":
        np.testing.assert_array_equal(sol.trajectory, nlpsec.trajectories.line_segment(paper42))
    else:  # designed for L = inf, evaluated at L = 400
        assert sol.scenario.L == 400.0
        assert sol.info["design_aesr_inf"] > sol.aesr


def test_same_seed_same_result_any_workers(paper42):
    a = solve(paper42, starts=6, seed=3, workers=1)
    b = solve(paper42, starts=6, seed=3, workers=2)
    c = solve(paper42, starts=6, seed=4, workers=2)
    assert a.aesr == b.aesr
    np.testing.assert_array_equal(a.power, b.power)
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    assert [r.aesr for r in a.starts] == [r.aesr for r in b.starts]
    assert [r.aesr for r in a.starts] != [r.aesr for r in c.starts]


def test_initial_guesses_are_feasible_and_seeded(paper60):
    kinds = set()
    for k in range(12):
        kind, q, P = nlpsec.starts.initial_guess(paper60, k, seed=0)
        kinds.add(kind)
        assert nlpsec.check_feasible(paper60, q, P).ok
        _, q2, P2 = nlpsec.starts.initial_guess(paper60, k, seed=0)
        np.testing.assert_array_equal(P, P2)
    assert kinds == set(nlpsec.starts.START_KINDS)


def test_init_is_used_and_checked(paper42):
    sol = solve(paper42, starts=1, polish=0)
    again = solve(paper42, starts=1, polish=0, init=sol)
    assert again.starts[-1].kind == "init"
    assert again.aesr >= sol.aesr - 1e-12
    with pytest.raises(ValueError, match="init is not a feasible point"):
        solve(paper42, init=(sol.trajectory, sol.power * 3))


def test_unknown_backend_scheme_option(paper42):
    with pytest.raises(ValueError, match=r"unknown backend 'cplex'; valid backends are \["):
        solve(paper42, backend="cplex")
    with pytest.raises(ValueError, match=r"unknown scheme 'joint'; valid schemes are"):
        solve(paper42, scheme="joint")
    with pytest.raises(ValueError, match="unknown options for backend 'nlp'"):
        solve(paper42, max_iters=3)
    with pytest.raises(ValueError, match="starts must be an integer >= 1"):
        solve(paper42, starts=0)


def test_ipopt_failure_is_a_status_not_a_crash(paper60):
    sol = solve(paper60, starts=3, ipopt={"max_iter": 1}, polish=0)
    assert all(r.status == "max_iter" for r in sol.starts)
    assert sol.status in nlpsec.STATUSES
    if sol.aesr is not None:  # a feasible (not converged) point may be returned
        assert_valid_solution(sol)
        assert not sol.success


def test_cli(tmp_path, capsys):
    from nlpsec.cli import main

    out = tmp_path / "sol.json"
    assert main(["solve", "--T", "42", "--starts", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "AESR" in text and out.exists()
    with pytest.raises(SystemExit) as exc:
        main(["solve", "--T", "5"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["solve", "--L", "-3"])
    assert exc.value.code == 2


def test_resampled_trajectory_stays_feasible(paper60):
    from nlpsec.backends.nlp import _resample
    from nlpsec.trajectories import line_segment

    fine = paper60.replace(dt=paper60.T / 600)
    q = _resample(line_segment(paper60), fine.N)
    assert q.shape == (600, 2)
    assert np.allclose(q[0], paper60.q_start) and np.allclose(q[-1], paper60.q_end)
    P = np.full(fine.N, fine.p_avg)
    report = nlpsec.check_feasible(fine, q, P, tol=0.0)
    assert report.ok, str(report)


def test_large_n_goes_coarse_to_fine(paper60):
    fine = paper60.replace(dt=paper60.T / 240)
    two = solve(fine, starts=1, workers=1, polish=0)               # coarse 60, then 240
    cold = solve(fine, starts=1, workers=1, polish=0, coarse=0)    # one solve at 240
    assert_valid_solution(two)
    assert_valid_solution(cold)
    # the warm barrier keeps the coarse solution's transmitting slots, a better local
    # optimum than the cold solve's; tolerance as REF_ATOL

    assert two.aesr == pytest.approx(1.181173, abs=2e-6)
    assert cold.aesr == pytest.approx(1.180046, abs=2e-6)
    # the start is solved on 60 slots and reported on N, saying so; one point is lifted
    start = two.starts[0]
    assert start.info["grid_N"] == 60 and "on 60 slots" in start.message
    assert start.trajectory.shape == (240, 2) and start.aesr < two.aesr
    assert two.info["lifted"] == 1 and "grid_N" not in two.info
    assert "grid_N" not in cold.starts[0].info and "lifted" not in cold.info


def test_coarse_to_fine_falls_back_when_the_coarse_problem_is_infeasible():
    # q_start and q_end 590 m apart: 239 moves of 2.5 m reach 597.5 m, but 4 coarse
    # slots (3 moves of 150 m) reach only 450 m, so the coarse scenario is invalid and
    # the start is solved on N slots
    s = Scenario.paper(T=60.0, dt=0.25, q_start=(300.0, 0.0), q_end=(-290.0, 0.0))
    sol = solve(s, starts=1, workers=1, coarse=4, polish=0)
    assert_valid_solution(sol)
    assert "grid_N" not in sol.starts[0].info
    assert "lifted" not in sol.info


@pytest.mark.parametrize("value", [-1, 1, 2.5, True])
def test_bad_coarse_option(paper42, value):
    with pytest.raises(ValueError, match="coarse"):
        solve(paper42, starts=1, coarse=value)
