"""The SCA's two solvers of (15) and (18): the CVXPY problems (the definition) and the
same problems assembled directly for Clarabel (the default, ``formulation="clarabel"``).

Both solve each subproblem to Clarabel's 1e-8 (gap and feasibility), from different but
equivalent data (the direct form eliminates the slacks l of (12) in (15) and u of (8c)
in (18), see ``nlpsec.backends.sca``). So the subproblem values agree to a few 1e-8
(<= 5e-8 on these cases); the designs only to about the square root of the gap where
the subproblem is flat (q <= 2.2e-5 H, p <= 1.1e-4 P_max here), which is still far
below what one iteration moves them (>= 2.6e-3 H for q and 4.8e-2 P_max for p in the
first three iterations of these cases).

"""

import math

import numpy as np
import pytest

import nlpsec
from nlpsec import Scenario, solve
from nlpsec.backends.sca import SCAProblems, algorithm1
from nlpsec.starts import initial_guess

OBJ_ATOL = 1e-7
Q_ATOL = 1e-4  # [H]
P_ATOL = 5e-4  # [P_max]

CASES = {
    "paper T=42": Scenario.paper(T=42.0),
    "paper T=42, L=inf": Scenario.paper(T=42.0, L=math.inf),
    "geometry (Bob, Eve moved), T=30": Scenario.paper(T=30.0, bob=(120.0, -80.0), eve=(260.0, 60.0)),
}


def _two(scenario):
    return SCAProblems(scenario, formulation="clarabel"), SCAProblems(scenario, formulation="cvxpy")


def _close(a, b, atol):
    np.testing.assert_allclose(a, b, rtol=0, atol=atol)


@pytest.mark.parametrize("name", CASES)
def test_both_formulations_solve_each_subproblem_alike(name):
    s = CASES[name]
    direct, cvx = _two(s)
    _, q, P = initial_guess(s, 0, 0)
    p = P / s.p_max
    u, z = direct.tight_slacks(q, p)
    for _ in range(3):  # the start, then the next linearisation points
        a, b = direct.trajectory_step(q, p, u, z), cvx.trajectory_step(q, p, u, z)
        assert a["status"] == b["status"] == "optimal", (a["message"], b["message"])
        assert a["objective"] == pytest.approx(b["objective"], abs=OBJ_ATOL)
        # (15) is strictly convex in q[n] where slot n has power: one optimum there (a
        # slot without power has no term in q[n] but the speed limit)
        on = p > 1e-3
        _close(direct.sc.to_solver(a["q"])[on], direct.sc.to_solver(b["q"])[on], Q_ATOL)
        q_new = a["q"]
        u, z = direct.tight_slacks(q_new, p, a["u"], a["z"])
        a, b = direct.power_step(q_new, u, z), cvx.power_step(q_new, u, z)
        assert a["status"] == b["status"] == "optimal", (a["message"], b["message"])
        assert a["objective"] == pytest.approx(b["objective"], abs=OBJ_ATOL)
        _close(a["p"], b["p"], P_ATOL)  # (17) is strictly concave in p
        # u = g p / D at the optimum; for L = inf u_b enters nothing else (any u_b >= g p / D_b)
        for i in "be" if direct.finite else "e":
            _close(a["u"][i], b["u"][i], P_ATOL * direct.g)
        q, p = q_new, a["p"]
        u, z = direct.tight_slacks(q, p, a["u"], a["z"])


def test_algorithm1_is_the_same_with_either_formulation(paper42):
    _, q, P = initial_guess(paper42, 0, 0)
    a = algorithm1(paper42, q, P, formulation="clarabel")
    b = algorithm1(paper42, q, P, formulation="cvxpy")
    assert a["status"] == b["status"] == "local_optimum"
    assert a["iterations"] == b["iterations"]
    # per-subproblem differences of 1e-8 that the early iterations amplify to ~1e-6 (as
    # test_sca's rebuild test); the converged values agree to ~1e-9
    assert a["aesr"] == pytest.approx(b["aesr"], rel=1e-7)
    assert a["is_dpp"] is None and b["is_dpp"] is True


def test_direct_form_keeps_its_pattern_and_its_solver(paper42):
    probs = SCAProblems(paper42)
    _, q, P = initial_guess(paper42, 0, 0)
    p = P / paper42.p_max
    u, z = probs.tight_slacks(q, p)
    probs.power_step(q, u, z)
    cone = probs._cone["powr"]
    solver, pattern = cone._solver, cone.A.indices.copy()
    res = probs.power_step(q + [30.0, 0.0], u, z)
    assert res["status"] == "optimal"
    assert cone._solver is solver  # updated in place, not rebuilt
    np.testing.assert_array_equal(cone.A.indices, pattern)


def test_direct_form_reports_non_finite_data_as_a_status(paper42):
    probs = SCAProblems(paper42)
    _, q, P = initial_guess(paper42, 0, 0)
    u, z = probs.tight_slacks(q, P / paper42.p_max)
    u["e"] = u["e"].copy()
    u["e"][3] = np.nan
    res = probs.power_step(q, u, z)
    assert res["status"] == "solver_error" and "non-finite" in res["message"]
    assert "p" not in res


def test_clarabel_iteration_limit_is_a_status_in_both_formulations(paper42):
    for formulation in SCAProblems.FORMULATIONS:
        sol = solve(paper42, backend="sca", clarabel={"max_iter": 2}, formulation=formulation)
        assert sol.status == "max_iter" and "subproblem" in sol.message
        assert sol.iterations == 0


def test_bad_formulation_is_a_value_error(paper42):
    with pytest.raises(ValueError, match="formulation must be one of"):
        solve(paper42, backend="sca", formulation="ecos")
    with pytest.raises(ValueError, match="formulation must be one of"):
        SCAProblems(paper42, formulation="ecos")


def test_default_is_the_direct_form(paper42):
    assert SCAProblems(paper42).formulation == "clarabel"
    sol = solve(paper42, backend="sca")
    assert sol.success and sol.starts[0].info["is_dpp"] is None
    assert nlpsec.check_feasible(paper42, sol.trajectory, sol.power).ok


def _with_slots_off(scenario, off):
    """The paper's start 0 with the slots ``off`` at zero power, and its slacks."""
    probs = SCAProblems(scenario)
    _, q, P = initial_guess(scenario, 0, 0)
    p = P / scenario.p_max
    p[off] = 0.0
    u, z = probs.tight_slacks(q, p)
    return probs, q, p, u, z


@pytest.mark.parametrize("formulation", SCAProblems.FORMULATIONS)
def test_off_slots_have_the_paper_forms_solution(paper42, formulation):
    """Where p = 0 (û = ẑ = 0), (13) as the paper writes it (z coefficient 2 ẑ = 0, Bob's
    rate in (18)) and the form with an interior give the same subproblem solutions."""
    off = np.r_[0:6, 36:42]
    probs, q, p, u, z = _with_slots_off(paper42, off)
    assert all(np.all(u[i][off] == 0.0) and np.all(z[i][off] == 0.0) for i in "be")
    paper = SCAProblems(paper42, formulation=formulation)
    for key, values, design in (("traj", probs._trajectory_values(q, p, u, z), "Q"),
                                ("powr", probs._power_values(q, u, z), "p")):
        assert np.all(values["zh_b"][off] == 1.0)
        as_written = dict(values, zh_b=2.0 * z["b"], zh_e=2.0 * z["e"])
        if key == "powr":
            assert np.all(values["gd_b"][off] == 0.0)
            as_written["gd_b"] = paper.g / paper._dist2(paper.sc.to_solver(q))["b"]
        ours = (probs if formulation == "clarabel" else paper)._solve(key, values, design)
        theirs = paper._solve(key, as_written, design)
        assert ours["status"] == "optimal" and theirs["status"] in ("optimal", "optimal_inaccurate")
        assert ours["objective"] == pytest.approx(theirs["objective"], abs=OBJ_ATOL)
        if key == "powr":
            _close(ours["p"], theirs["p"], P_ATOL)
            assert np.all(np.abs(ours["p"][off]) < 1e-6)
        else:
            on = np.setdiff1d(np.arange(paper42.N), off)
            _close(ours["Q"][on], theirs["Q"][on], Q_ATOL)


def test_a_power_step_switches_slots_off_exactly(paper42):
    """No power step leaves a slot between 0 and SCAProblems.OFF, and the slots that were
    off stay at exactly 0."""
    off = np.r_[0:6, 36:42]
    probs, q, p, u, z = _with_slots_off(paper42, off)
    res = probs.power_step(q, u, z)
    assert res["status"] == "optimal"
    assert not np.any((res["p"] > 0.0) & (res["p"] < SCAProblems.OFF))
    assert np.all(res["p"][off] == 0.0)


def test_a_failed_update_is_solved_again_by_a_new_solver(paper42, monkeypatch):
    """Clarabel's update keeps the first data's equilibration; a failure after an update
    is retried with a solver built for the new data, which later steps update."""
    probs = SCAProblems(paper42)
    _, q, P = initial_guess(paper42, 0, 0)
    p = P / paper42.p_max
    u, z = probs.tight_slacks(q, p)
    first = probs.power_step(q, u, z)
    cone = probs._cone["powr"]
    old = cone._solver

    class Failing:
        def update(self, **kw):
            pass

        def solve(self):
            return type("Sol", (), {"status": "NumericalError"})()

    cone._solver = Failing()
    again = probs.power_step(q, u, z)
    assert again["status"] == "optimal" and cone._solver is not old and not isinstance(cone._solver, Failing)
    np.testing.assert_array_equal(again["p"], first["p"])  # a new solver for the same data
