"""Initial guesses for the multi-starts, shared by every backend.

Start ``k`` with seed ``s`` is a pure function of ``(scenario, k, s)``: it does not
depend on how many starts are drawn or on which worker runs them.
"""

from __future__ import annotations

import math

import numpy as np

from . import trajectories
from .scenario import Scenario

__all__ = ["START_KINDS", "initial_guess"]

#: The kinds of initial guess the multi-start draws from, in rotation.
START_KINDS = ("line-segment", "fly-hover-fly", "random-smooth")


def _random_power(scenario: Scenario, rng: np.random.Generator) -> np.ndarray:
    """A random feasible power profile [W]: uniform P_bar, or a random window of slots
    that spends the budget (the set of transmitting slots is what separates the
    local optima)."""
    N, p_avg, p_max = scenario.N, scenario.p_avg, scenario.p_max
    if rng.uniform() < 0.25 or N < 3:
        return np.full(N, p_avg)
    # narrowest window that can spend the budget at P <= P_max; the min() keeps it <= N
    # when P_bar = P_max and N * P_bar / P_max rounds up to N + 1
    narrowest = min(N, max(1, math.ceil(N * p_avg / p_max)))
    width = int(rng.integers(narrowest, N + 1))
    first = int(rng.integers(0, N - width + 1))
    P = np.full(N, 1e-3 * p_avg)
    P[first:first + width] = p_avg * N / width * rng.uniform(0.8, 1.2, width)
    P = np.clip(P, 0.0, p_max)
    if P.mean() > p_avg:
        P *= p_avg / P.mean()
    return P


def initial_guess(scenario: Scenario, index: int, seed: int) -> tuple[str, np.ndarray, np.ndarray]:
    """Start ``index`` of the multi-start with ``seed``: (kind, trajectory [m], power [W]).

    Start 0 is the line-segment trajectory with P = P_bar (the paper's start for the
    SCA); later starts rotate through :data:`START_KINDS` with random power. Each start
    has its own generator, seeded by ``(seed, index)``, so a start does not depend on
    how many starts or workers there are.
    """
    if index == 0:
        return "line-segment", trajectories.line_segment(scenario), np.full(scenario.N, scenario.p_avg)
    rng = np.random.default_rng([seed, index])
    kind = START_KINDS[index % len(START_KINDS)]
    if kind == "line-segment":
        q = trajectories.line_segment(scenario)
    elif kind == "fly-hover-fly":
        q = trajectories.fly_hover_fly(scenario, trajectories.hover_point_sample(scenario, rng))
    else:
        q = trajectories.random_smooth(scenario, rng, n_waypoints=int(rng.integers(1, 4)))
    return kind, q, _random_power(scenario, rng)
