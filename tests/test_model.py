import math

import numpy as np
import pytest

from nlpsec import Scenario, aesr, check_feasible, secrecy_rates
from nlpsec import trajectories

# Q^{-1}(1e-5) and Q^{-1}(1e-2), from tables (independent of scipy)
QINV_1E5 = 4.264890793922825
QINV_1E2 = 2.326347874040841


def test_one_slot_rate_by_hand():
    s = Scenario.paper(T=2.0, q_start=(0.0, 0.0), q_end=(0.0, 0.0))
    q = np.zeros((2, 2))  # above Bob
    P = np.full(2, 0.05)  # 0.05 W
    g_b = 1e6 * 0.05 / 100.0**2  # 5
    g_e = 1e6 * 0.05 / (400.0**2 + 100.0**2)
    rate = (
        math.log2(1 + g_b) - math.log2(1 + g_e)
        - math.sqrt(1 - (1 + g_b) ** -2) * QINV_1E5 / (math.sqrt(400) * math.log(2))
        - math.sqrt(1 - (1 + g_e) ** -2) * QINV_1E2 / (math.sqrt(400) * math.log(2))
    )
    assert rate == pytest.approx(1.80314, abs=1e-5)
    np.testing.assert_allclose(secrecy_rates(s, q, P), [rate, rate], rtol=1e-12)
    assert aesr(s, q, P) == pytest.approx((1 - 1e-5) * rate, rel=1e-12)


def test_infinite_blocklength_drops_dispersion():
    s = Scenario.paper(T=2.0, L=math.inf, q_start=(0.0, 0.0), q_end=(0.0, 0.0))
    q, P = np.zeros((2, 2)), np.full(2, 0.05)
    expected = math.log2(6.0) - math.log2(1 + 5e4 / 17e4)
    np.testing.assert_allclose(secrecy_rates(s, q, P), expected, rtol=1e-12)
    finite = secrecy_rates(s.replace(L=400.0), q, P)
    assert np.all(finite < expected)


def test_plus_clips_negative_rates():
    s = Scenario.paper(T=2.0, q_start=(400.0, 0.0), q_end=(400.0, 0.0))  # above Eve
    q, P = np.tile([400.0, 0.0], (2, 1)), np.full(2, 0.05)
    raw = secrecy_rates(s, q, P, clip=False)
    assert np.all(raw < 0)
    assert np.all(secrecy_rates(s, q, P) == 0.0)
    assert aesr(s, q, P) == 0.0


def test_zero_power_gives_zero_rate():
    s = Scenario.paper()
    q = trajectories.line_segment(s)
    assert aesr(s, q, np.zeros(s.N)) == 0.0


def test_mirror_symmetry():
    """Reflecting the geometry about the x axis leaves the AESR unchanged."""
    s = Scenario.paper(bob=(10.0, 30.0), eve=(300.0, -50.0))
    m = Scenario.paper(bob=(10.0, -30.0), eve=(300.0, 50.0), q_start=(200.0, -100.0), q_end=(200.0, 100.0))
    rng = np.random.default_rng(1)
    q = trajectories.random_smooth(s, rng)
    P = rng.uniform(0, s.p_max, s.N)
    assert aesr(m, q * [1, -1], P) == pytest.approx(aesr(s, q, P), rel=1e-13)


def test_check_feasible_reports_each_constraint():
    s = Scenario.paper()
    q = trajectories.line_segment(s)
    P = np.full(s.N, s.p_avg)
    assert check_feasible(s, q, P).ok
    bad = q.copy()
    bad[5] += [3.0, 0.0]
    assert check_feasible(s, bad, P).violations["speed"] > 0.1
    moved = q.copy()
    moved[0] += [1.0, 0.0]
    rep = check_feasible(s, moved, P)
    assert not rep.ok and rep.violations["start"] == pytest.approx(0.1)
    assert not check_feasible(s, q, P * 1.01).ok  # (3a)
    over = P.copy()
    over[3] = 0.11
    over[4] = 0.0
    assert check_feasible(s, q, over).violations["power_max"] == pytest.approx(0.1)
    neg = P.copy()
    neg[3] = -1e-3
    assert check_feasible(s, q, neg).violations["power_min"] == pytest.approx(1e-2)
    # P >= 0 has no tolerance: a power at -1e-12 P_max is already infeasible
    tiny = P.copy()
    tiny[3] = -1e-12 * s.p_max
    assert not check_feasible(s, q, tiny).ok
    assert not check_feasible(s, q, tiny, tol=1e-3).ok
    nan = P.copy()
    nan[0] = np.nan
    assert not check_feasible(s, q, nan).ok
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        check_feasible(s, q[:-1], P)


def test_feasibility_tolerance_is_relative():
    s = Scenario.paper()
    q = trajectories.line_segment(s)
    P = np.full(s.N, s.p_avg) * (1 + 5e-7)
    assert check_feasible(s, q, P).ok
    assert not check_feasible(s, q, P, tol=1e-7).ok
