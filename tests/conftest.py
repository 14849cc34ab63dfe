import copy
import json
import math
import pathlib

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

import nlpsec
from nlpsec import Scenario, aesr, check_feasible, solve
from nlpsec.relax import upper_bound as _upper_bound

REFERENCE = json.loads((pathlib.Path(__file__).parent / "reference_values.json").read_text())


def assert_valid_solution(sol, tol=1e-6):
    """The independent check every returned solution must pass: feasible for (7), P >= 0
    exactly, and its reported AESR equal to the exact model's value on its own point."""
    assert sol.aesr is not None, f"no feasible point: {sol.status}: {sol.message}"
    report = check_feasible(sol.scenario, sol.trajectory, sol.power, tol=tol)
    assert report.ok, str(report)
    assert sol.aesr == aesr(sol.scenario, sol.trajectory, sol.power)
    assert np.all(sol.power >= 0.0), "returned power must be >= 0 exactly"
    assert np.isfinite(sol.aesr)


# ---- scenarios several test modules use (Scenario.paper keyword arguments) --------
# Two random geometries (Bob, Eve, start and end) where the UAV turns far from Bob, and
# where a tiny positive optimum hides in one slot.
TURN67 = dict(T=67.0, L=1000.0, bob=(-276.2, 17.2), eve=(-40.7, -437.7), q_start=(113.1, 282.1),
              q_end=(74.4, -191.9))
HIDDEN87 = dict(T=87.0, L=100.0, bob=(-122.3, 256.3), eve=(284.6, -487.2), q_start=(-162.7, -392.2),
                q_end=(262.0, -311.7))
# a tiny optimum at the edge of reach (the geometry study's geometry 47, seed 0): the
# positive rate lies in a small region near slots 7-12, so most cells are zero cells
TINY50 = dict(T=50.0, L=400, bob=(-239.8, -320.6), eve=(351.5, -307.1), q_start=(38.5, -261.9),
              q_end=(68.0, 202.4))
# high SNR with Bob and Eve 64 m apart and 500 m from the route (the whole-scenario sample's
# geometry 60): the rate is a small difference of two large terms
CLOSE58 = dict(T=58.0, dt=1.0, H=100.0, v_max=10.0, p_max_dbm=30.0, p_avg_dbm=24.9, xi0_db=70.0, L=math.inf,
               eps_bob=5.395e-4, eps_eve=1.06e-3, bob=(481.2, 331.1), eve=(494.7, 268.1),
               q_start=(-108.8, -157.3), q_end=(-49.9, 243.5))
# a slow, weak link that must turn before it reaches Bob (whole-scenario parameters): 121
# slots at full speed, of which slots 47-85 transmit; the others' sets hold no rate worth
# more than about 1e-7
WEAK121 = dict(T=121, dt=1, L=math.inf, H=100, v_max=5, p_max_dbm=20, p_avg_dbm=14, xi0_db=50,
               eps_bob=1.1822e-4, eps_eve=6.7463e-3, bob=(215.7, 33.9), eve=(353.7, -396.6),
               q_start=(242.2, -344.4), q_end=(-119.4, -79.2))
# a weak link whose gap is partly the budget's own dual gap (the whole-scenario sample's
# geometry 27): slots 56-64 of 85 transmit, and the global backend runs the budget-exact
# bound beside the chain
DUAL85 = dict(T=170.0, dt=2.0, H=50.0, v_max=5.0, p_max_dbm=30.0, p_avg_dbm=20.1, xi0_db=50.0, L=400.0,
              eps_bob=1.449e-6, eps_eve=0.1148, bob=(9.2, -323.7), eve=(-342.2, 290.9),
              q_start=(418.7, 388.0), q_end=(534.1, -294.4))


# ---- results computed once per test run ---------------------------------------------
# (once per pytest-xdist worker process: the tests run in up to four, see pyproject.toml)
# The certified bound and the solves are deterministic functions of their arguments
# (tests/test_bound.py pins the bounds, tests/test_regression.py the solves, and
# test_sca_is_bit_reproducible / test_same_seed_same_result_any_workers check it), so
# each (scenario, options) is computed once and every test that asserts on it gets its
# own deep copy: no test can change what another one sees.
_BOUNDS: dict = {}
_SOLUTIONS: dict = {}


def bound_of(scenario, **options):
    """``nlpsec.upper_bound(scenario, **options)``, computed once per test run."""
    key = (scenario, tuple(sorted(options.items())))
    if key not in _BOUNDS:
        _BOUNDS[key] = _upper_bound(scenario, **options)
    return copy.deepcopy(_BOUNDS[key])


def solved(scenario, backend="nlp", scheme="jtpo", seed=0, **options):
    """``nlpsec.solve(scenario, backend, scheme, seed=seed, **options)``, computed once per
    test run (the regression cases and the backend tests assert on the same solve)."""
    key = (scenario, backend, scheme, seed, tuple(sorted(options.items())))
    if key not in _SOLUTIONS:
        _SOLUTIONS[key] = solve(scenario, backend=backend, scheme=scheme, seed=seed, **options)
    return copy.deepcopy(_SOLUTIONS[key])


@pytest.fixture
def shared_bounds(monkeypatch):
    """Code under test that calls ``nlpsec.upper_bound`` in this process (the harness run
    in-process, backend "global") gets the test run's bounds: the same values, computed once."""
    from nlpsec.backends import globalopt

    monkeypatch.setattr(nlpsec, "upper_bound", bound_of)
    monkeypatch.setattr(globalopt, "upper_bound", bound_of)


@pytest.fixture(scope="session")
def paper60():
    return Scenario.paper(T=60.0)


@pytest.fixture(scope="session")
def paper42():
    return Scenario.paper(T=42.0)


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pyproject.toml): one test worker per CPU this process may run on, as
    :func:`nlpsec.parallel.default_workers` counts them (pytest-xdist would count the
    host's physical cores, which in a container limited to 2 CPUs can be many more), at
    most 4 (each worker recomputes the shared results)."""
    from nlpsec.parallel import default_workers

    return min(default_workers(), 4)


settings.register_profile("ci", deadline=None, derandomize=True, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci")


def _import_the_project():
    """Import every module of nlpsec and compare now.

    Hypothesis also draws constants it finds in the project's loaded modules, so the
    examples of a derandomized test would depend on which modules the tests before it
    (on its worker) imported; with all of them loaded first, every test sees the same
    examples in any order, on any worker."""
    import importlib
    import pkgutil

    import compare

    for pkg in (nlpsec, compare):
        for mod in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if not mod.name.endswith("__main__"):
                importlib.import_module(mod.name)


_import_the_project()

coord = st.floats(-1000.0, 1000.0, allow_nan=False)
point = st.tuples(coord, coord)


@st.composite
def scenarios(draw):
    """Random valid scenarios in a 2 km square, kept small (N <= 16) for CI, over (and
    beyond) the ranges of the harness's whole-scenario sampler: every radio parameter
    varies (H, v_max, dt, P_max and P_bar below it, xi0, L including inf, both error
    probabilities)."""
    q_start, q_end = draw(point), draw(point)
    n = draw(st.integers(2, 16))
    dt = draw(st.sampled_from([0.5, 1.0, 2.0]))
    gap = math.dist(q_start, q_end)
    # speed so that the route fits, with 0 to 200 % slack (at least 1 m/s)
    v_max = max(1.0, gap / ((n - 1) * dt) * draw(st.floats(1.0, 3.0)))
    p_max = draw(st.floats(0.0, 40.0))
    L = draw(st.one_of(st.just(math.inf), st.floats(50.0, 5000.0)))
    return Scenario(
        T=n * dt, dt=dt, H=draw(st.floats(40.0, 300.0)), v_max=v_max, p_max_dbm=p_max,
        p_avg_dbm=p_max - draw(st.floats(0.0, 12.0)), xi0_db=draw(st.floats(45.0, 75.0)), L=L,
        eps_bob=draw(st.floats(1e-7, 1e-2)), eps_eve=draw(st.floats(1e-4, 0.35)),
        bob=draw(point), eve=draw(point), q_start=q_start, q_end=q_end,
    )


def random_designs(scenario, rng, k):
    """k feasible designs: random smooth trajectories with random feasible power."""
    from nlpsec import trajectories
    from nlpsec.starts import _random_power

    for _ in range(k):
        q = trajectories.random_smooth(scenario, rng)
        p = _random_power(scenario, rng)
        assert check_feasible(scenario, q, p).ok
        yield q, p
