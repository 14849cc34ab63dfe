"""The budget's knapsack (nlpsec.knapsack) against every assignment."""

import itertools

import numpy as np
import pytest

from nlpsec.knapsack import max_plus


@pytest.mark.parametrize("seed", range(5))
def test_max_plus_is_the_best_assignment_within_the_budget(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        n, k, budget = int(rng.integers(1, 5)), int(rng.integers(1, 5)), int(rng.integers(0, 10))
        values = rng.normal(size=(n, k + 1))
        best, choices = max_plus(values, budget, keep=True)
        brute = max(sum(values[i, c[i]] for i in range(n))
                    for c in itertools.product(range(k + 1), repeat=n) if sum(c) <= budget)
        assert best == pytest.approx(brute, abs=1e-12) and max_plus(values, budget) == best
        assert choices.sum() <= budget and sum(values[i, choices[i]] for i in range(n)) == pytest.approx(best)


def test_a_negative_budget_is_an_error():
    with pytest.raises(ValueError, match="budget must be >= 0"):
        max_plus(np.zeros((2, 3)), -1)
