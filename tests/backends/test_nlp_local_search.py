"""The NLP's active-set local search (warm re-solves, the skipped re-solve, the coarse
grid for large N), the coarse-to-fine levels, and where ``solve`` runs its starts."""

import numpy as np
import pytest

import nlpsec
from nlpsec import Scenario, parallel, solve
from nlpsec.backends import nlp

from conftest import REFERENCE, assert_valid_solution

# Converged Ipopt points (tol 1e-9) reproduce their AESR to ~1e-8 whether the re-solve
# is warm or cold; distinct local optima differ by >= 1e-4 here.
ATOL = 2e-6


def test_warm_local_search_reaches_the_cold_searchs_value(paper42):
    """One start (the SCA's local optimum, 0.817981) and the warm local search reach
    0.822444, the value the cold search reached (the 32-start reference), with one move
    kept and no re-solve with the bound lifted (the forced slots stay at P = 0)."""
    sol = solve(paper42, starts=1, workers=1, guided=0)
    assert_valid_solution(sol)
    assert sol.info["best_before_refine"] == pytest.approx(0.817981, abs=1e-6)
    assert sol.aesr == pytest.approx(REFERENCE["nlp"]["jtpo"]["T42_L400"], abs=ATOL)
    assert sol.info["polish_moves"] == 1
    # the kept move, then three moves tried from its point: one solve each
    assert sol.info["polish_solves"] == 4


def test_skipped_resolve_is_a_kkt_point_without_the_bound(paper42):
    """The move's second solve (bound lifted) is skipped when the forced slots' bound
    multipliers are <= 0; then a cold solve of the unbounded problem from the kept point
    stays there."""
    settings = nlp.IpoptSettings.of()
    start = solve(paper42, starts=1, workers=1, polish=0)
    point = nlp._ipopt(paper42, start.trajectory, start.power, settings)
    best, moves, _ = nlp._active_set_moves(paper42, point, False, settings)
    assert moves >= 1 and best.aesr > point.aesr + 1e-3
    again = nlp._ipopt(paper42, best.trajectory, best.power, settings)
    assert again.converged
    assert again.aesr == pytest.approx(best.aesr, abs=ATOL)
    np.testing.assert_array_equal(again.power > 1e-6 * paper42.p_max, best.power > 1e-6 * paper42.p_max)


def test_large_n_moves_on_the_coarse_grid_and_refine_once():
    """N = 84 > 2 x coarse (20): the moves run on 20 slots, one refinement onto N, and
    the result beats the start by more than 1e-3 (a kept move switches off a whole
    coarse slot)."""
    s = Scenario.paper(T=42.0, dt=0.5)
    sol = solve(s, starts=1, workers=1, coarse=20)
    assert_valid_solution(sol)
    assert sol.info["polish_moves"] >= 1
    assert sol.aesr > sol.info["best_before_refine"] + 1e-3


def test_refinement_levels():
    assert nlp._levels(120, 60) == [120]
    assert nlp._levels(600, 60) == [600]
    assert nlp._levels(1000, 60) == [1000]
    assert nlp._levels(1201, 60) == [600, 1201]
    assert nlp._levels(6000, 60) == [600, 6000]
    assert nlp._levels(6000, 20) == [200, 2000, 6000]


def test_mapped_problem_is_the_sx_problem():
    """The two CasADi forms of (7) (one SX graph; one slot mapped over N with hand-written
    derivatives of (1a) and (3a)) give the same f, g, gradient, Jacobian and Hessian of
    the Lagrangian, to rounding, at a random point, multipliers and parameters."""
    import casadi as ca

    N = 7
    rng = np.random.default_rng(0)
    sx, _ = nlp._sx_problem(ca, N)
    mapped, derivs = nlp._mapped_problem(ca, N)
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", N)
    lag = lam_f * sx["f"] + ca.dot(lam_g, sx["g"])
    ref = ca.Function("ref", [sx["x"], sx["p"], lam_f, lam_g],
                      [sx["f"], sx["g"], ca.gradient(sx["f"], sx["x"]), ca.jacobian(sx["g"], sx["x"]),
                       ca.triu(ca.hessian(lag, sx["x"])[0])])
    s = Scenario.paper(T=42.0, L=100.0)
    x = np.concatenate([rng.normal(size=2 * N), rng.uniform(0.0, 1.0, N)])
    p = nlp.NLPParams.of(nlp.ScaledScenario(s)).vector()
    lf, lg = rng.uniform(0.5, 2.0), rng.normal(size=N)
    f, g, grad, jac, hess = (np.asarray(ca.DM(v).full()) for v in ref(x, p, lf, lg))
    close = lambda a, b: np.testing.assert_allclose(np.asarray(ca.DM(a).full()), b, rtol=1e-12, atol=1e-14)  # noqa: E731
    objective = ca.Function("f", [mapped["x"], mapped["p"]], [mapped["f"], mapped["g"]])
    close(objective(x, p)[0], f)
    close(objective(x, p)[1], g)
    close(derivs["grad_f"](x, p)[1], grad)
    close(derivs["jac_g"](x, p)[1], jac)
    close(derivs["hess_lag"](x, p, lf, lg), hess)


def test_resampled_duals_scale_as_the_objective():
    """s's bound multipliers scale as 1 / N (the objective is a mean), those of (1a) and
    (3a) do not; x and y start at 0."""
    n_old, n = 10, 40
    lam_x = np.concatenate([np.full(2 * n_old, 5.0), np.full(n_old, -0.3)])
    lam_g = np.concatenate([np.full(n_old - 1, 0.2), [0.9]])
    lx, lg = nlp._resampled_duals((lam_x, lam_g), n_old, n)
    assert lx.shape == (3 * n,) and lg.shape == (n,)
    np.testing.assert_array_equal(lx[:2 * n], 0.0)
    np.testing.assert_allclose(lx[2 * n:], -0.3 * n_old / n)
    np.testing.assert_allclose(lg[:-1], 0.2)
    assert lg[-1] == 0.9


def test_lift_falls_back_when_the_multipliers_fail(monkeypatch):
    """A level that fails from the previous level's multipliers is solved again with the
    warm barrier: N = 250 from 10 slots through 100."""
    s = Scenario.paper(T=50.0, dt=0.2)
    assert nlp._levels(s.N, 10) == [100, 250]
    real, modes = nlp._ipopt_duals, []

    def failing(*args, **kwargs):
        modes.append(kwargs.get("warm"))
        if kwargs.get("warm") == "lift":
            return nlp.StartResult(index=-1, seed=0, kind="", status="solver_error", message="injected",
                                   aesr=None, wall_time=0.0), None
        return real(*args, **kwargs)

    monkeypatch.setattr(nlp, "_ipopt_duals", failing)
    sol = solve(s, starts=1, workers=1, coarse=10, polish=0, guided=0)
    assert_valid_solution(sol)
    assert sol.success and sol.info["lifted"] == 1
    assert modes.count("lift") == 1  # the level on N slots, from the multipliers on 100
    assert sol.aesr > sol.info["best_before_refine"]


def test_coarse_to_fine_through_levels_is_feasible():
    """N = 420 from 20 slots through 200: a feasible, converged start on N slots."""
    s = Scenario.paper(T=42.0, dt=0.1)
    sol = solve(s, starts=1, workers=1, coarse=20, polish=0)
    assert_valid_solution(sol)
    assert sol.success, sol.message
    assert sol.aesr > 0.85  # finer than the 42-slot optimum, 0.822


def test_auto_workers_in_process_below_the_measured_thresholds(monkeypatch):
    n = parallel.IN_PROCESS_BELOW // 60  # the most starts at N = 60 that run here
    monkeypatch.setattr(parallel, "pool_running", lambda: False)
    assert parallel.auto_workers(64, 60) == 1  # 64 starts at the default N: this process

    assert parallel.auto_workers(n, 60) == 1
    assert parallel.auto_workers(n + 1, 60) == parallel.default_workers()
    assert parallel.auto_workers(32, 600) == parallel.default_workers()
    assert parallel.auto_workers(1, 10**6) == 1
    monkeypatch.setattr(parallel, "pool_running", lambda: True)  # started earlier: reused
    m = parallel.IN_PROCESS_BELOW_STARTED // 60
    assert parallel.auto_workers(m, 60) == 1
    assert parallel.auto_workers(m + 1, 60) == parallel.default_workers()
    assert parallel.auto_workers(64, 60) == parallel.default_workers()


def test_pool_running_reflects_this_process_pool():
    parallel.shutdown()
    assert not parallel.pool_running()
    assert parallel.run_tasks(abs, [-1, -2], workers=2) == [1, 2]
    assert parallel.pool_running()  # two workers, kept for the next call
    parallel.shutdown()
    assert not parallel.pool_running()


# Random geometries with the paper's radio parameters, T = 50-90 s (labelled by their
# draw): 45 and 46 have a weak positive optimum (the global backend's certified designs:
# 0.0061015139 and 0.0046240807) that the multi-start alone misses; 0 has none (Eve is
# closer than Bob wherever the UAV can be).
WEAK = {
    45: Scenario(T=81.0, L=1000.0, bob=(-281.6, 298.0), eve=(88.9, -233.2), q_start=(518.8, 5.9), q_end=(268.6, 93.1)),
    46: Scenario(T=50.0, L=400.0, bob=(-239.8, -320.6), eve=(351.5, -307.1), q_start=(38.5, -261.9),
                 q_end=(68.0, 202.4)),
    0: Scenario(T=90.0, L=100.0, bob=(525.5, 396.4), eve=(-309.1, -68.5), q_start=(-280.2, -390.4),
                q_end=(-80.8, -9.9)),
}


def test_guided_starts_find_a_weak_link():
    s = WEAK[45]
    assert solve(s, starts=4, workers=1, guided=0).aesr == 0.0
    designs = nlp._guided_designs(s, 3)
    assert 1 <= len(designs) <= 3
    for kind, q, P in designs:
        assert kind.startswith("guided:") and nlpsec.check_feasible(s, q, P).ok and nlpsec.aesr(s, q, P) > 0.0
    sol = solve(s, starts=4, workers=1)
    assert_valid_solution(sol)
    assert sol.success and sol.info["guided"] == len(designs)
    assert sol.aesr >= 0.99 * 0.0061015139


def test_grow_moves_switch_slots_on_where_the_budget_has_room():
    """Ipopt from the guided hover design keeps 5 transmitting slots at P_max (the budget
    allows 25); switching on the slots beside them reaches the certified design's 6."""
    s = WEAK[46]
    settings = nlp.IpoptSettings.of()
    kind, q, P = nlp._guided_designs(s, 1)[0]
    point = nlp._ipopt(s, q, P, settings, warm=True)
    assert point.converged and np.sum(point.power > 1e-6 * s.p_max) == 5
    grown, moves, solves = nlp._grow_moves(s, point, False, settings)
    assert moves >= 1 and solves >= 2 and grown.aesr > point.aesr
    sol = solve(s, starts=1, workers=1)
    assert_valid_solution(sol)
    assert sol.aesr >= 0.99 * 0.0046240807 and sol.active_slots.size == 6


def test_grow_moves_stay_out_where_the_budget_binds(paper42):
    """The paper's scenario spends its whole budget: no slot is switched on, and no
    solve is spent trying."""
    start = solve(paper42, starts=1, workers=1, polish=0, guided=0)
    point = nlp._ipopt(paper42, start.trajectory, start.power, nlp.IpoptSettings.of())
    grown, moves, solves = nlp._grow_moves(paper42, point, False, nlp.IpoptSettings.of())
    assert (moves, solves) == (0, 0) and grown is point


def test_no_guided_design_where_no_slot_has_a_positive_rate():
    s = WEAK[0]
    pts, best, slot_rate, slot_point = nlp._reachable_scan(s)
    assert best[-1] > 0.0  # above Bob, which the UAV cannot reach
    assert np.all(slot_rate == -np.inf) and np.all(slot_point == -1)
    assert nlp._guided_designs(s, 3) == []
    sol = solve(s, starts=2, workers=1)
    assert sol.aesr == 0.0 and sol.info["guided"] == 0


def test_no_guided_start_with_a_fixed_trajectory(paper42):
    """POFT: the trajectory is given, so there is no reachable set to scan."""
    sol = solve(paper42, scheme="poft", starts=1, workers=1)
    assert_valid_solution(sol)
    assert "guided" not in sol.info


@pytest.mark.parametrize("value", [-1, 2.5, True])
def test_bad_guided_option(paper42, value):
    with pytest.raises(ValueError, match="guided"):
        solve(paper42, starts=1, guided=value)


def test_grow_moves_fill_a_hole_where_the_budget_binds():
    """A weak link whose budget pays 8 slots at P_max (p_avg 8.7 dB below p_max): Ipopt
    from the best design with its last slot moved one slot on keeps the hole (slot 35
    off, 36 on, 0.0052727); switching the hole on, its power taken from the others,
    returns to the best design (0.0054855, the global backend's certified one)."""
    s = Scenario(T=60.0, H=50.0, p_max_dbm=10.0, p_avg_dbm=1.28, L=1000.0, eps_bob=4.031e-05, eps_eve=0.001222,
                 bob=(472.4, 198.9), eve=(66.0, 103.9), q_start=(109.1, -41.9), q_end=(450.6, -255.4))
    sol = solve(s, starts=1, workers=1)
    assert_valid_solution(sol)
    assert sol.aesr >= 0.99 * 0.0054855 and list(sol.active_slots) == list(range(28, 36))
    P = sol.power.copy()
    P[35], P[36] = 0.0, s.p_max
    settings = nlp.IpoptSettings.of()
    holed = nlp._ipopt(s, sol.trajectory, P, settings, warm=True)
    assert holed.converged and holed.power[35] < 1e-6 * s.p_max and holed.aesr < 0.99 * sol.aesr
    filled, moves, _ = nlp._grow_moves(s, holed, False, settings)
    assert moves >= 1 and filled.aesr == pytest.approx(sol.aesr, rel=1e-6)


def test_a_guided_solve_that_fails_without_a_point_is_a_status(monkeypatch):
    """A guided start whose Ipopt call raised (a solver error, no point) on the coarse grid
    is a status among the starts, not an error of the whole solve."""
    s = WEAK[45].replace(dt=0.5)
    assert nlp._coarse_scenario(s, nlp._DEFAULTS["coarse"], False) is not None   # the guided starts run there
    failed = nlpsec.solution.StartResult(index=-1, seed=0, kind="guided:hover", status="solver_error",
                                         message="raised inside CasADi", aesr=None, wall_time=0.0)
    monkeypatch.setattr(nlp, "_guided_task", lambda task: failed)
    sol = solve(s, starts=2, workers=1)
    assert sol.status in nlpsec.SOLUTION_PRESENT or sol.status == "solver_error"
    if sol.aesr is not None:
        assert_valid_solution(sol)
