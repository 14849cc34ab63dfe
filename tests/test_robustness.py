"""Bad input, degenerate geometry, solver faults and reproducibility (property-based
where it helps). Every returned Solution must pass the independent check in conftest."""

import csv
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import nlpsec
from nlpsec import SCHEMES, STATUSES, Scenario, solve
from nlpsec.backends import nlp

from conftest import assert_valid_solution, scenarios, solved

def _options(backend):
    return {"starts": 2, "workers": 1, "polish": 1} if backend == "nlp" else {"sca_max_iter": 40}


@pytest.mark.parametrize("backend", ["nlp", "sca"])
@pytest.mark.parametrize("scheme", SCHEMES)
@settings(max_examples=8)
@given(scenario=scenarios())
def test_random_scenarios_give_valid_solutions(backend, scheme, scenario):
    sol = solve(scenario, backend=backend, scheme=scheme, **_options(backend))
    assert sol.status in STATUSES
    assert_valid_solution(sol)
    assert sol.aesr >= 0.0


DEGENERATE = {
    "eve_at_bob": dict(eve=(0.0, 0.0)),
    "eve_below_start": dict(eve=(200.0, 100.0)),
    "start_equals_end": dict(q_end=(200.0, 100.0)),
    "two_slots": dict(T=2.0, q_end=(205.0, 100.0)),
    "at_the_feasibility_limit": dict(T=21.0),
}


@pytest.mark.parametrize("backend", ["nlp", "sca"])
@pytest.mark.parametrize("name", DEGENERATE)
def test_degenerate_geometries(backend, name):
    s = Scenario.paper(**DEGENERATE[name])
    for scheme in SCHEMES:
        sol = solve(s, backend=backend, scheme=scheme, **_options(backend))
        assert_valid_solution(sol)
        if name == "eve_at_bob":  # Eve hears exactly what Bob hears: nothing is secret
            assert sol.aesr == 0.0
            assert sol.status == "local_optimum"


INVALID = {
    "T": [0.0, -3.0, math.nan, math.inf, "60", None],
    "dt": [0.0, -1.0, math.nan],
    "H": [0.0, -100.0, math.inf],
    "v_max": [0.0, -1.0, math.nan],
    "p_max_dbm": [math.nan, math.inf, "20", 200.0, -31.0],
    "p_avg_dbm": [25.0, math.nan],
    "xi0_db": [math.inf, math.nan, [60], -500.0, 151.0],
    "L": [0.0, -1.0, math.nan, -math.inf, "400", 0.5],
    "eps_bob": [0.0, 1.0, -0.1, math.nan, 0.5, 0.999],
    "eps_eve": [0.0, 1.5, math.inf, 0.5, 0.75],
    "bob": [(0.0,), (0.0, math.nan), "ab", None, (1.0, 2.0, 3.0)],
    "eve": [(math.inf, 0.0), 5.0],
    "q_start": [(None, 1.0), ()],
    "q_end": [(1.0, "x")],
}


@given(data=st.data())
@settings(max_examples=60)
def test_invalid_scenarios_name_the_field(data):
    field = data.draw(st.sampled_from(sorted(INVALID)))
    value = data.draw(st.sampled_from(INVALID[field]))
    with pytest.raises(ValueError, match=field):
        Scenario.paper(**{field: value})


def test_invalid_scenario_fails_before_any_solver(monkeypatch):
    calls = []
    monkeypatch.setattr(nlp, "_ipopt", lambda *a, **k: calls.append(1))
    with pytest.raises(ValueError):
        solve(Scenario.paper(T=-1.0))
    with pytest.raises(ValueError, match="unknown scheme"):
        solve(Scenario.paper(), scheme="xyz")
    assert calls == []


# ---- solver faults -------------------------------------------------------------------
def test_nan_start_is_a_start_status(paper42):
    q = nlpsec.trajectories.line_segment(paper42)
    P = np.full(paper42.N, paper42.p_avg)
    P[3] = np.nan
    res = nlp._ipopt(paper42, q, P, nlp.IpoptSettings.of({"max_iter": 100}))
    assert res.status in STATUSES
    q = q.copy()
    q[5, 0] = np.nan
    res = nlp._ipopt(paper42, q, P, nlp.IpoptSettings.of({"max_iter": 100}))
    assert res.status == "solver_error" and res.aesr is None


def _failing_solver(monkeypatch, fails):
    """Make the CasADi solver call raise (as CasADi does on internal failures) on the
    calls for which ``fails(call number)`` is true."""
    real = nlp._solver
    seen = []

    def flaky(*args, **kwargs):
        solver, setup = real(*args, **kwargs)

        def call(**kw):
            seen.append(1)
            if fails(len(seen)):
                raise RuntimeError("injected CasADi failure")
            return solver(**kw)

        return type("Flaky", (), {"__call__": staticmethod(call), "stats": staticmethod(solver.stats)})(), setup

    monkeypatch.setattr(nlp, "_solver", flaky)


def test_failed_starts_are_counted_and_the_best_feasible_wins(paper42, monkeypatch):
    _failing_solver(monkeypatch, lambda k: k % 2 == 0)
    sol = solve(paper42, starts=6, workers=1, polish=0)
    assert_valid_solution(sol)
    failed = [r for r in sol.starts if r.status == "solver_error"]
    assert len(failed) == 3 and all("injected" in r.message for r in failed)
    assert sol.starts_failed == 3


def test_every_start_failing_is_a_status(paper42, monkeypatch):
    _failing_solver(monkeypatch, lambda k: True)
    sol = solve(paper42, starts=3, workers=1, polish=0)
    assert sol.aesr is None and sol.trajectory is None
    assert sol.status == "solver_error" and "no start" in sol.message


def test_sca_subproblem_exception_is_a_status(paper42, monkeypatch):
    from nlpsec.backends import sca

    monkeypatch.setattr(sca.SCAProblems, "power_step",
                        lambda self, *a, **k: {"status": "solver_error", "message": "injected", "objective": None})
    sol = solve(paper42, backend="sca")
    assert sol.status == "solver_error" and "injected" in sol.message
    assert_valid_solution(sol)  # the last feasible iterate (here the start)


# ---- reproducibility -------------------------------------------------------------------
def test_sca_is_bit_reproducible(paper60):
    # the shared solve (earlier in this process) and a new one
    a, b = solved(paper60, backend="sca"), solve(paper60, backend="sca")
    assert a.aesr == b.aesr
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    np.testing.assert_array_equal(a.power, b.power)


def test_harness_outputs_are_reproducible(tmp_path):
    from compare import gap

    # the bound is plain numpy in this process; what can differ with workers is the solves
    argv = ["--T", "42", "--L", "400", "--starts", "3", "--no-figures", "--no-bound", "--backends", "nlp", "sca"]
    assert gap.main(argv + ["--workers", "1", "--out", str(tmp_path / "a")]) == 0
    assert gap.main(argv + ["--workers", "2", "--out", str(tmp_path / "b")]) == 0

    def rows(p):
        return [{k: v for k, v in r.items() if k != "wall_time"}
                for r in csv.DictReader((p / "gap.csv").open())]

    assert rows(tmp_path / "a") == rows(tmp_path / "b")

    def strip(obj):
        if isinstance(obj, dict):
            return {k: strip(v) for k, v in obj.items() if k not in ("wall_time", "time", "command",
                                                                        "trajectory_time", "power_time")}
        if isinstance(obj, list):
            return [strip(v) for v in obj]
        return obj

    ja = json.loads((tmp_path / "a" / "gap.json").read_text())
    jb = json.loads((tmp_path / "b" / "gap.json").read_text())
    assert strip(ja["cases"]) == strip(jb["cases"])


def test_cli_errors_are_one_line_without_traceback(capsys):
    from nlpsec.cli import main

    for argv in (["solve", "--T", "x"], ["solve", "--frob"], ["solve", "--T", "7"], ["solve", "--workers", "0"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err
    with pytest.raises(ValueError):
        main(["solve", "--T", "7", "--debug"])


def test_random_power_when_the_budget_equals_the_peak():
    # P_bar = P_max with N * P_bar / P_max = 13.000000000000002 once made the window
    # draw fail (low >= high); found by the bound's property test
    from nlpsec.starts import _random_power

    s = Scenario(T=6.5, dt=0.5, H=50.0, v_max=1.0, p_max_dbm=16.78560921969986,
                 p_avg_dbm=16.78560921969986, q_start=(0.0, 0.0), q_end=(0.0, 0.0))
    rng = np.random.default_rng(0)
    for _ in range(50):
        P = _random_power(s, rng)
        assert nlpsec.check_feasible(s, np.zeros((s.N, 2)), P).ok
    sol = solve(s, backend="nlp", starts=8, workers=1)
    assert_valid_solution(sol)
