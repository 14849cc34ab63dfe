"""Random whole scenarios for the Monte Carlo study of ``python -m compare.gap --geometries K``."""

from __future__ import annotations

import math

import numpy as np

from nlpsec import Scenario

#: [m] Bob, Eve, q_start, q_end are drawn uniform in x in [x0, x1], y in [y0, y1]
GEOMETRY_BOX = (-400.0, 600.0, -400.0, 400.0)
#: [s] T is drawn from the shortest feasible flight to this much longer
GEOMETRY_EXTRA_T = 60.0
#: a draw with more slots than this is redrawn (keeps each case cheap)
GEOMETRY_MAX_N = 120


def random_geometries(k: int, seed: int) -> list[Scenario]:
    """``k`` seeded random whole scenarios: Bob, Eve, q_start and q_end uniform in
    :data:`GEOMETRY_BOX`, T uniform (whole seconds, dt = 1 s) from the shortest feasible
    flight to :data:`GEOMETRY_EXTRA_T` s longer, L uniform in {100, 400, 1000}; the
    paper's other parameters. A draw with Bob and Eve within 1 m, or more than
    :data:`GEOMETRY_MAX_N` slots, is redrawn."""
    rng = np.random.default_rng([seed, 7919])
    x0, x1, y0, y1 = GEOMETRY_BOX
    out = []
    pt = lambda: (round(float(rng.uniform(x0, x1)), 1), round(float(rng.uniform(y0, y1)), 1))  # noqa: E731
    base = Scenario.paper()
    while len(out) < k:
        bob, eve, qs, qe = pt(), pt(), pt(), pt()
        L = float(rng.choice([100.0, 400.0, 1000.0]))
        t_min = math.ceil(math.dist(qs, qe) / base.v_max) + 1.0   # N - 1 moves of v_max * 1 s
        T = max(2.0, float(t_min + rng.integers(0, int(GEOMETRY_EXTRA_T) + 1)))
        if math.dist(bob, eve) < 1.0 or T > GEOMETRY_MAX_N:
            continue
        out.append(Scenario.paper(T=T, L=L, bob=bob, eve=eve, q_start=qs, q_end=qe))
    return out
