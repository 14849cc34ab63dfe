"""Behaviour every backend shares through nlpsec.multistart: the init is never lost, a
single start is recorded, the best feasible point is chosen by one rule, a Solution
round-trips through JSON, returned powers are >= 0 exactly, and a callback can stop
the run. Each test runs against every multi-start backend in BACKENDS, and against
"global" where its own contract is the same (it wraps them: the rest of its guarantees
are in tests/backends/test_global.py)."""

import copy
import dataclasses
import functools

import numpy as np
import pytest
from conftest import assert_valid_solution, solved

import nlpsec
from nlpsec import BACKENDS, Scenario, Solution, StartResult, multistart, solve
from nlpsec.backends import get_backend
from nlpsec.starts import initial_guess

# The multi-start backends; "global" wraps them.
MULTISTART = [b for b in BACKENDS if b != "global"]
EVERY = list(BACKENDS)

# Small runs: the behaviour, not the optimum, is under test.
FAST = {"nlp": {"polish": 0}, "sca": {"sca_max_iter": 30},
        "global": {"work_limit": 200_000, "sca": False, "seeds": 0}}

# Both backends once found AESR 0 here, yet flying to the reachable point
# nearest Bob (0-based slot 41) and sending P_max there alone is feasible with 0.000715.
FAR_BOB = Scenario.paper(T=87, L=100, bob=(-122.3, 256.3), eve=(284.6, -487.2),
                         q_start=(-162.7, -392.2), q_end=(262.0, -311.7))
# The SCA's design powers 10 slots of which 6 have a positive
# rate; the NLP from it (maximising the bracket without [.]^+) switched every slot off.
GEOMETRY_9 = Scenario.paper(T=60, L=400, bob=(464.24, -242.89), eve=(379.54, -55.63))


def _single_slot_design(s: Scenario, k: int = 41, hover=(-64.30, -2.14)):
    """Straight to ``hover`` [m] by slot ``k``, straight on to q_end; P_max in slot k only."""
    qs, qe, p = np.array(s.q_start), np.array(s.q_end), np.array(hover)
    n = np.arange(s.N)[:, None]
    q = np.where(n <= k, qs + (p - qs) * n / k, p + (qe - p) * (n - k) / (s.N - 1 - k))
    P = np.zeros(s.N)
    P[k] = s.p_max
    return q, P


def _assert_power_nonnegative(sol):
    assert sol.power is not None
    assert np.all(sol.power >= 0.0), sol.power.min()


@pytest.mark.parametrize("backend", EVERY)
def test_a_single_slot_init_is_never_lost(backend):
    q, P = _single_slot_design(FAR_BOB)
    assert nlpsec.check_feasible(FAR_BOB, q, P).ok
    value = nlpsec.aesr(FAR_BOB, q, P)
    assert value == pytest.approx(0.000715, abs=1e-6)
    sol = solve(FAR_BOB, backend=backend, init=(q, P), starts=1, workers=1,
                **(FAST["global"] if backend == "global" else {}))
    assert_valid_solution(sol)
    _assert_power_nonnegative(sol)
    assert sol.aesr >= value
    assert [r.kind for r in sol.starts] == ["line-segment", "init"]
    # and not only by returning the init: the init's own start converges above it (the
    # NLP warm-starts it; from Ipopt's default barrier it went to 0)
    assert sol.starts[1].converged and sol.starts[1].aesr > value


@functools.lru_cache(maxsize=None)
def _geometry9_sca_point() -> dict:
    """Algorithm 1 from the paper's start on GEOMETRY_9, the SCA's own point before any
    repair; deterministic (test_sca_is_bit_reproducible), so run once for both backends."""
    from nlpsec.backends.sca import algorithm1

    _, q0, P0 = initial_guess(GEOMETRY_9, 0, 0)
    return algorithm1(GEOMETRY_9, q0, P0)


@pytest.mark.parametrize("backend", MULTISTART)
def test_an_sca_design_with_negative_slots_is_never_lost(backend):
    raw = copy.deepcopy(_geometry9_sca_point())  # the SCA's own point, before any repair
    rates = nlpsec.secrecy_rates(GEOMETRY_9, raw["q"], raw["P"], clip=False)
    powered = raw["P"] > 1e-6 * GEOMETRY_9.p_max
    assert powered.sum() > (powered & (rates > 0)).sum() > 0  # some powered slots are negative
    sol = solve(GEOMETRY_9, backend=backend, init=(raw["q"], raw["P"]), starts=1, workers=1)
    assert_valid_solution(sol)
    _assert_power_nonnegative(sol)
    assert sol.aesr >= raw["aesr"] > 0.02
    # the start from the init converges near it, not to 0 (Ipopt once switched every
    # slot off); it may end a few 1e-8 below the init (the SCA point is 0.02050539, Ipopt
    # from it 0.02050536), and then the init itself is what solve returns (asserted above)
    assert sol.starts[1].converged and sol.starts[1].aesr >= raw["aesr"] * (1 - 1e-5)


def test_repair_switches_off_negative_slots_and_keeps_the_aesr():
    q, P = _single_slot_design(FAR_BOB)
    P = np.full(FAR_BOB.N, FAR_BOB.p_avg)
    P[0] = -1e-9  # within check_feasible's tolerance, not >= 0
    bracket = nlpsec.secrecy_rates(FAR_BOB, q, np.maximum(P, 0.0), clip=False)
    fixed = multistart.repair(FAR_BOB, q, P)
    assert np.all(fixed >= 0.0)
    assert np.all(fixed[bracket < 0] == 0.0) and np.array_equal(fixed[bracket > 0], P[bracket > 0])
    assert nlpsec.aesr(FAR_BOB, q, fixed) == pytest.approx(nlpsec.aesr(FAR_BOB, q, np.maximum(P, 0)), abs=1e-15)
    assert nlpsec.check_feasible(FAR_BOB, q, fixed).ok


@pytest.mark.parametrize("backend", MULTISTART)
@pytest.mark.parametrize("T", [42.0, 60.0])
def test_init_never_lost_on_the_paper_geometry(backend, T):
    # at T = 60 s the SCA from the NLP's best design once ended 7e-10 below it (Clarabel's
    # tolerance): the init itself must then be returned, not the slightly worse point
    s = Scenario.paper(T=T)
    other = "sca" if backend == "nlp" else "nlp"
    # the other backend's design of test_regression (the NLP's: 32 starts)
    init = solved(s, backend=other, **({"starts": 32} if other == "nlp" else {}))
    sol = solve(s, backend=backend, init=init, starts=1, workers=1, **FAST[backend])
    assert_valid_solution(sol)
    assert sol.aesr >= init.aesr
    assert sol.starts[-1].kind == "init"


@pytest.mark.parametrize("backend", MULTISTART)
def test_a_single_start_is_recorded(backend, paper42):
    sol = solve(paper42, backend=backend, starts=1, workers=1, **FAST[backend])
    assert len(sol.starts) == 1
    rec = sol.starts[0]
    assert isinstance(rec, StartResult) and rec.index == 0 and rec.kind == "line-segment"
    assert rec.aesr == sol.aesr and rec.status == sol.status
    assert (sol.n_local_optima, sol.best_hits) == (1, 1)


# ---- the choice of the best point, on injected start results ---------------------------
def _fake_run_start(plan):
    """A backend's run_start that returns, for start k, the task's own trajectory with
    ``plan[k] = (status, power scale or None for no point)``."""

    def run_start(scenario, task, fixed, options):
        status, scale = plan[task.index]
        point = {} if scale is None else {"trajectory": task.trajectory,
                                          "power": np.full(scenario.N, scale * scenario.p_avg)}
        return StartResult(index=task.index, seed=task.seed, kind=task.kind, status=status,
                           message=f"fake {status}", aesr=None, wall_time=0.0, **point)

    return run_start


@pytest.mark.parametrize("backend", MULTISTART)
@pytest.mark.parametrize("plan, expected", [
    # a converged point wins over failures without a point
    ([("max_iter", None), ("optimal", 0.5), ("solver_error", None)], 1),
    # nothing converged: the best feasible point
    ([("max_iter", 0.5), ("max_iter", 1.0), ("solver_error", None)], 1),
    # of two converged points the better; a worse non-converged one does not count
    ([("optimal", 0.5), ("inaccurate", 1.0), ("max_iter", 0.25)], 1),
    # a better point that did not converge is still a feasible point seen: kept
    ([("optimal", 0.5), ("max_iter", 1.0)], 1),
])
def test_best_feasible_choice(backend, plan, expected, paper42, monkeypatch):
    module = get_backend(backend)
    monkeypatch.setattr(module, "run_start", _fake_run_start(plan))
    low = nlpsec.aesr(paper42, initial_guess(paper42, 0, 0)[1], np.full(paper42.N, 0.5 * paper42.p_avg))
    high = nlpsec.aesr(paper42, initial_guess(paper42, 0, 0)[1], np.full(paper42.N, paper42.p_avg))
    assert high > low > 0  # the plan's power scales order the points
    sol = solve(paper42, backend=backend, scheme="poft", starts=len(plan), workers=1, **FAST[backend])
    assert_valid_solution(sol)
    assert sol.status == plan[expected][0]
    assert sol.aesr == nlpsec.aesr(paper42, sol.trajectory, multistart.repair(
        paper42, sol.trajectory, np.full(paper42.N, plan[expected][1] * paper42.p_avg)))
    assert [r.status for r in sol.starts] == [p[0] for p in plan]


def test_best_result_rule():
    def rec(status, value):
        return StartResult(index=0, seed=0, kind="x", status=status, message="", aesr=value, wall_time=0.0)

    assert multistart.best_result([rec("max_iter", 0.9), rec("optimal", 0.5)]).aesr == 0.5
    assert multistart.best_result([rec("max_iter", 0.9), rec("max_iter", 0.5)]).aesr == 0.9
    assert multistart.best_result([rec("solver_error", None)]) is None


def test_all_starts_failing_without_a_point_is_a_status(paper42, monkeypatch):
    module = get_backend("sca")
    monkeypatch.setattr(module, "run_start", _fake_run_start([("solver_error", None)] * 2))
    sol = solve(paper42, backend="sca", starts=2, workers=1)
    assert sol.aesr is None and sol.status == "solver_error" and "no start" in sol.message
    assert len(sol.starts) == 2


# ---- results: immutable, JSON, P >= 0 ------------------------------------------------------
@pytest.mark.parametrize("backend", EVERY)
@pytest.mark.parametrize("L", [400.0, float("inf")])
def test_json_round_trip(backend, L, paper42):
    s = paper42.replace(L=L)
    sol = solve(s, backend=backend, starts=2, workers=1, **FAST[backend])
    back = Solution.from_json(sol.to_json())
    np.testing.assert_array_equal(back.trajectory, sol.trajectory)
    np.testing.assert_array_equal(back.power, sol.power)
    np.testing.assert_array_equal(back.rates, sol.rates)
    assert back.aesr == sol.aesr and back.scenario == sol.scenario
    assert (back.status, back.backend, back.scheme, back.stats) == (sol.status, sol.backend, sol.scheme, sol.stats)
    assert back.starts == sol.starts
    assert (back.upper_bound, back.certified_gap, back.certificate) == (sol.upper_bound, sol.certified_gap,
                                                                        sol.certificate)
    assert (sol.certificate is not None) == (backend == "global")
    assert_valid_solution(back)
    _assert_power_nonnegative(sol)


def test_json_with_a_wrong_aesr_is_rejected(paper42):
    sol = solve(paper42, backend="nlp", starts=1, workers=1, polish=0)
    bad = sol.to_json().replace(repr(sol.aesr), repr(sol.aesr + 0.1), 1)
    with pytest.raises(ValueError, match="aesr in the file"):
        Solution.from_json(bad)


@pytest.mark.parametrize("backend", MULTISTART)
def test_solution_is_frozen_and_complete(backend, paper42):
    sol = solve(paper42, backend=backend, scheme="ftp-inf", starts=1, workers=1, **FAST[backend])
    assert (sol.backend, sol.scheme) == (backend, "ftp-inf")
    assert sol.scenario == paper42 and sol.info["design_aesr_inf"] > sol.aesr
    with pytest.raises(dataclasses.FrozenInstanceError):
        sol.aesr = 1.0
    assert sol.stats.iterations == sol.iterations and sol.stats.setup_time >= 0.0
    _assert_power_nonnegative(sol)


# ---- callback --------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", EVERY)
def test_callback_sees_every_start(backend, paper42):
    seen = []
    sol = solve(paper42, backend=backend, starts=3, workers=1, callback=seen.append, **FAST[backend])
    assert [r.index for r in seen] == [0, 1, 2]
    assert all(isinstance(r, StartResult) and r.trajectory is not None for r in seen)
    assert tuple(seen) == sol.starts


@pytest.mark.parametrize("backend", MULTISTART)
@pytest.mark.parametrize("workers", [1, 2])
def test_callback_stops_the_run(backend, workers, paper42):
    seen = []

    def stop_after_first(result):
        seen.append(result.index)
        return True

    sol = solve(paper42, backend=backend, starts=4, workers=workers, callback=stop_after_first,
                **FAST[backend])
    assert seen == [0]
    assert len(sol.starts) == 1
    assert "stopped by the callback" in sol.message
    assert_valid_solution(sol)
    assert sol.aesr == sol.starts[0].aesr


@pytest.mark.parametrize("backend, old, fix", [("nlp", "max_iter", "ipopt="), ("sca", "max_iter", "sca_max_iter=")])
def test_renamed_options_name_the_fix(backend, old, fix, paper42):
    with pytest.raises(ValueError, match=f"unknown options for backend '{backend}'.*use {fix}"):
        solve(paper42, backend=backend, **{old: 5})


def test_ipopt_options_reach_ipopt(paper42):
    sol = solve(paper42, starts=1, workers=1, polish=0, ipopt={"max_iter": 2})
    assert sol.starts[0].status == "max_iter" and sol.starts[0].iterations == 2
    with pytest.raises(ValueError, match="ipopt must be a dict"):
        solve(paper42, ipopt=5)


@pytest.mark.parametrize("backend", EVERY)
@pytest.mark.parametrize("name, value", [("seed", -1), ("seed", 1.5), ("workers", 0), ("workers", True),
                                         ("callback", 3)])
def test_shared_arguments_are_checked_before_any_solve(backend, name, value, paper42, monkeypatch):
    module = get_backend(backend)
    if backend == "global":
        monkeypatch.setattr(module, "upper_bound", lambda *a, **k: pytest.fail("a bound ran"))
    else:
        monkeypatch.setattr(module, "run_start", lambda *a: pytest.fail("a solver ran"))
    with pytest.raises(ValueError, match=f"^{name} must be"):
        solve(paper42, backend=backend, **{name: value})


def _only_in_the_parent(task):
    import os

    x, parent = task
    if os.getpid() != parent:
        raise RuntimeError("injected worker failure")
    return 10 * x


def test_a_task_the_pool_cannot_run_is_run_in_process(caplog):
    # a failure of the pool is our machinery's, never a solver status: the task runs again here
    import os

    tasks = [(x, os.getpid()) for x in (1, 2, 3)]   # each task fails anywhere but here
    with caplog.at_level("WARNING", logger="nlpsec.multistart"):
        assert multistart.run_all(_only_in_the_parent, tasks, workers=2) == [10, 20, 30]
    assert "did not run on the worker pool" in caplog.text and "injected" in caplog.text


def test_json_written_before_the_new_fields_still_loads(paper42):
    import json

    sol = solve(paper42, backend="nlp", starts=1, workers=1, polish=0)
    old = sol.to_dict()
    for key in ("stats", "upper_bound", "certified_gap"):
        del old[key]
    for rec in old["starts"]:
        del rec["setup_time"]
    back = Solution.from_json(json.dumps(old))
    assert back.aesr == sol.aesr and back.upper_bound is None and back.stats.iterations == 0
