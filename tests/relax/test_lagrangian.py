"""The Lagrangian of the budget (3a) and the chain's multiplier (nlpsec.relax.lagrangian).

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""


import numpy as np
import pytest

from nlpsec import Scenario, check_feasible, solve
from nlpsec.backends.globalopt import fitted_design
from nlpsec.model import dispersion_coefficients, distances_sq, rate_bracket
from nlpsec.relax import (
    design_lambda,
    lagrangian_bound,
    lambda_ceiling,
    split_allocations,
)
from nlpsec.relax.slots import Slots


@pytest.fixture(scope="module")
def design25():
    s = Scenario.paper(T=25, L=400)
    return s, solve(s, backend="nlp", starts=4, workers=1)


def _lagrangian_at(s, q):
    """The Lagrangian bound of (3a) at trajectory q as a function of λ (4001 powers)."""
    P = np.linspace(0, s.p_max, 4001)
    d_b2, d_e2 = distances_sq(s, q)
    R = rate_bracket(s.xi0 * P / d_b2[:, None], s.xi0 * P / d_e2[:, None], *dispersion_coefficients(s))
    return lambda l: (1 - s.eps_bob) * (l * s.p_avg + np.mean(np.maximum(np.max(R - l * P, axis=1), 0)))


def test_design_lambda_minimises_the_lagrangian_at_the_trajectory(design25):
    # the chain's multiplier: at the best design's trajectory of the paper's T = 25 s,
    # L = 400, the Lagrangian bound is smallest there, well below its value at the first
    # bound's multiplier (2.60), and still above the design's AESR (weak duality)

    s, sol = design25
    hi = lambda_ceiling(Slots.of(s, 1e-6))
    lam = design_lambda(s, sol.trajectory, lam_hi=hi)
    assert 0 < lam < hi
    lagrangian = _lagrangian_at(s, sol.trajectory)
    at = lagrangian(lam)
    assert at >= sol.aesr - 1e-9

    assert lagrangian_bound(s, sol.trajectory, lam, points=4001) == pytest.approx(at, rel=1e-12)
    for other in np.linspace(0, 3 * lam, 31):
        assert at <= lagrangian(other) + 1e-6
    assert lagrangian(2.6) > at + 0.01


def test_the_chain_lambda_sees_the_trajectories_fitted_to_the_split_allocations(design25):
    # at the design's λ the Lagrangian at its trajectory has a kink between two
    # allocations, one below the budget and one above it; the NLP at the lower one's
    # budget flies a trajectory whose Lagrangian at that λ is larger than the design's,
    # and design_lambda over both trajectories moves λ to where the larger of the two is
    # smallest (lower than either at the design's λ)

    s, sol = design25
    q = sol.trajectory
    hi = lambda_ceiling(Slots.of(s, 1e-6))
    lam = design_lambda(s, q, lam_hi=hi)
    assert split_allocations(s, q, 0.0) == []
    allocs = split_allocations(s, q, lam)
    means = sorted(float(np.mean(a)) for a in allocs)
    assert len(allocs) == 2 and means[0] < s.p_avg < means[1]
    assert all(np.all((a >= 0) & (a <= s.p_max)) for a in allocs)
    low = min(allocs, key=np.mean)
    d = fitted_design(s, q, low, seed=0)
    assert d is not None
    fitted = d[0]
    assert check_feasible(s, fitted, np.zeros(s.N)).ok and np.mean(d[1]) <= np.mean(low) * (1 + 1e-5)
    at_design, at_fitted = _lagrangian_at(s, q), _lagrangian_at(s, fitted)
    assert at_fitted(lam) > at_design(lam) + 1e-4

    def both(l):
        return max(at_design(l), at_fitted(l))

    lam2 = design_lambda(s, q, lam_hi=hi, others=[fitted])
    assert both(lam2) < both(lam) - 5e-5
    for other in np.linspace(0, 3 * lam, 61):
        assert both(lam2) <= both(other) + 1e-6
