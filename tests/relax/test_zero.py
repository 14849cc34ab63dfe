"""The zero certificates (nlpsec.relax.zero): exactly 0 only where no design has a positive rate.

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""

import math

import numpy as np
import pytest
from conftest import random_designs, scenarios
from hypothesis import given, settings
from hypothesis import strategies as st

from nlpsec import Scenario, aesr, check_feasible, solve, trajectories, upper_bound
from nlpsec.relax.slots import Slots
from nlpsec.relax.zero import rate_ceiling


def _rates_on_the_sets(s, rng, k=4000):
    """R(q, P) - the bracket of (4) - at random points of every slot's reachable set, at
    powers spread over [0, P_max] and log-spaced near 0, where the rate turns."""
    sl = Slots.of(s, 1e-6)
    (c1, r1), (c2, r2) = sl.discs
    out = []
    for n in range(s.N):
        ang, rad = rng.uniform(0, 2 * np.pi, k), r1[n] * np.sqrt(rng.random(k))
        x, y = c1[0] + rad * np.cos(ang), c1[1] + rad * np.sin(ang)
        ok = (x - c2[0]) ** 2 + (y - c2[1]) ** 2 <= r2[n] ** 2
        if not ok.any():
            continue
        x, y = x[ok], y[ok]
        p = np.where(rng.random(x.size) < 0.5, sl.p_max * rng.random(x.size),
                     sl.p_max * 10.0 ** rng.uniform(-12, 0, x.size))
        out.append(sl.rate(x, y, p))
    return np.concatenate(out)


# geometry 14 of the harness's study (seed 0): Bob is closer than Eve along most of the
# route, but at L = 100 the dispersion terms keep every slot's rate below 0
ZERO14 = dict(T=44.0, L=100.0, bob=(158.7, -5.6), eve=(-71.3, 250.1), q_start=(485.1, 270.3),
              q_end=(582.8, -146.3))


def test_negative_power_is_never_feasible_and_bound_is_zero_where_eve_is_closer():
    # P = -1e-7 W must not pass the check: with L = inf it would beat the bound
    s = Scenario.paper(L=math.inf, bob=(5000.0, 5000.0), eve=(200.0, 0.0), p_avg_dbm=0.0)
    q = trajectories.line_segment(s)
    P = np.zeros(s.N)
    P[10:20] = -1e-7
    assert not check_feasible(s, q, P).ok
    b = upper_bound(s)
    assert b.value == 0.0 and b.status == "optimal"
    assert aesr(s, q, np.zeros(s.N)) == 0.0


def test_bound_is_exactly_zero_where_no_reachable_point_has_a_positive_rate():
    s = Scenario.paper(**ZERO14)
    b = upper_bound(s)
    assert b.value == 0.0 and b.status == "optimal" and b.params["zero_certificate"]
    assert np.max(_rates_on_the_sets(s, np.random.default_rng(0))) <= 0.0
    sol = solve(s, backend="global")
    assert sol.upper_bound == 0.0 and sol.aesr == 0.0 and sol.status == "optimal"


@pytest.mark.parametrize("seed", range(6))
def test_a_zero_bound_is_never_given_where_some_point_has_a_positive_rate(seed):
    # Bob moved toward the route and the altitude varied: some of these have a positive
    # rate somewhere, some do not; a zero certificate must agree with the sampled rates
    rng = np.random.default_rng(seed)
    s = Scenario.paper(**{**ZERO14, "bob": (158.7 + rng.uniform(0, 250), -5.6 + rng.uniform(-100, 100)),
                          "H": float(rng.uniform(60, 140))})
    b = upper_bound(s, pivot_evals=0)
    rates = _rates_on_the_sets(s, rng)
    if b.value == 0.0:
        assert np.max(rates) <= 0.0
    else:
        assert b.value > 0.0 and not b.params.get("zero_certificate")
    if np.max(rates) > 0.0:
        assert b.value > 0.0


def test_error_probabilities_of_one_half_and_above_are_rejected():
    # the normal approximation of (4) is for small error probabilities: at eps_eve = 0.999,
    # L = 1 a feasible design would beat the bound (0.6081 > 0.1275)
    with pytest.raises(ValueError, match=r"eps_eve must be in the open interval \(0, 0.5\)"):
        Scenario.paper(eps_eve=0.999, L=1, eve=(200.0, 0.0))


@settings(max_examples=40)
@given(scenario=scenarios(), seed=st.integers(0, 2**31))
def test_the_rate_ceiling_is_above_the_rate_everywhere(scenario, seed):
    rng = np.random.default_rng(seed)
    s = Slots.of(scenario)
    x = rng.uniform(-2000.0, 2000.0, 2000)
    y = rng.uniform(-2000.0, 2000.0, 2000)
    p = rng.uniform(0.0, 1.0, 2000) ** 3 * 10 * s.p_max
    assert np.all(np.nan_to_num(s.rate(x, y, p), nan=-np.inf) <= rate_ceiling(s))


def test_bob_and_eve_nearly_at_one_point_is_settled_at_once():
    # the rate is (nearly) 0 everywhere; boxes would have to become tiny to show it
    s = Scenario.paper(T=6.0, H=40.0, v_max=500.0, L=math.inf, bob=(0.0, -8e-287), eve=(-9e-292, 5e-324),
                       q_start=(-895.8, -869.7), q_end=(-571.5, 359.4))
    b = upper_bound(s)
    assert b.status == "optimal" and b.boxes == 0 and 0.0 < b.value < 1e-280
    for q, P in random_designs(s, np.random.default_rng(1), 10):
        assert aesr(s, q, P) <= b.value
