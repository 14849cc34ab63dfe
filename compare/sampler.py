"""Random whole scenarios for the Monte Carlo study of ``python -m compare.gap --geometries K``.

Each scenario draws its geometry and its radio parameters, independently:

=====================  ============================================================
field                  drawn from
=====================  ============================================================
bob, eve,              uniform in x in [-400, 600] m, y in [-400, 400] m
q_start, q_end         (:data:`GEOMETRY_BOX`); Bob and Eve at least 1 m apart
H                      one of 50, 100, 200 m
v_max                  one of 5, 10, 20 m/s
dt                     one of 0.5, 1, 2 s
p_max_dbm              one of 10, 20, 30 dBm
p_avg_dbm              p_max_dbm minus uniform [0, 10] dB (0.1 dB steps)
xi0_db                 one of 50, 60, 70 dB
eps_bob                log-uniform in [1e-6, 1e-3] (4 significant digits)
eps_eve                log-uniform in [1e-3, 0.3] (4 significant digits)
L                      one of 50, 100, 400, 1000, inf
T                      N dt, N uniform from the shortest feasible flight (N - 1 moves
                       of v_max dt from q_start to q_end) to :data:`GEOMETRY_EXTRA_T`
                       s longer; a draw with N > :data:`GEOMETRY_MAX_N` is redrawn
=====================  ============================================================

:data:`SAMPLER_RANGES` holds the same table as data (field -> text), for the docs and
for ``gap.md``. The draws depend on the seed only: the same seed gives the same scenarios
on every machine.
"""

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
#: The radio parameters' choices (units as in :class:`nlpsec.Scenario`).
H_M = (50.0, 100.0, 200.0)
V_MAX_M_S = (5.0, 10.0, 20.0)
DT_S = (0.5, 1.0, 2.0)
P_MAX_DBM = (10.0, 20.0, 30.0)
P_AVG_BELOW_DB = (0.0, 10.0)
XI0_DB = (50.0, 60.0, 70.0)
EPS_BOB = (1e-6, 1e-3)
EPS_EVE = (1e-3, 0.3)
BLOCKLENGTHS = (50.0, 100.0, 400.0, 1000.0, math.inf)


def _num(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:g}".replace("e-0", "e-")


def _choices(values, unit: str) -> str:
    return "one of " + ", ".join(_num(v) for v in values) + (f" {unit}" if unit else "")


#: What each field of a random scenario is drawn from, in words (the module's table).
SAMPLER_RANGES = {
    "bob, eve, q_start, q_end": f"uniform in x in [{GEOMETRY_BOX[0]:g}, {GEOMETRY_BOX[1]:g}] m, "
                                f"y in [{GEOMETRY_BOX[2]:g}, {GEOMETRY_BOX[3]:g}] m; Bob and Eve at least 1 m apart",
    "H": _choices(H_M, "m"),
    "v_max": _choices(V_MAX_M_S, "m/s"),
    "dt": _choices(DT_S, "s"),
    "p_max_dbm": _choices(P_MAX_DBM, "dBm"),
    "p_avg_dbm": f"p_max_dbm minus uniform [{P_AVG_BELOW_DB[0]:g}, {P_AVG_BELOW_DB[1]:g}] dB",
    "xi0_db": _choices(XI0_DB, "dB"),
    "eps_bob": f"log-uniform in [{_num(EPS_BOB[0])}, {_num(EPS_BOB[1])}]",
    "eps_eve": f"log-uniform in [{_num(EPS_EVE[0])}, {_num(EPS_EVE[1])}]",
    "L": _choices(BLOCKLENGTHS, ""),
    "T": f"N dt, N uniform from the shortest feasible flight to {GEOMETRY_EXTRA_T:g} s longer, "
         f"N <= {GEOMETRY_MAX_N}",
}


def _sig(x: float, digits: int = 4) -> float:
    return float(f"{x:.{digits}g}")


def _draw(rng: np.random.Generator) -> Scenario | None:
    """One draw of every field, or None when it must be redrawn (Bob on Eve, N too large)."""
    x0, x1, y0, y1 = GEOMETRY_BOX

    def pt():
        return (round(float(rng.uniform(x0, x1)), 1), round(float(rng.uniform(y0, y1)), 1))

    bob, eve, qs, qe = pt(), pt(), pt(), pt()
    H, v_max, dt = float(rng.choice(H_M)), float(rng.choice(V_MAX_M_S)), float(rng.choice(DT_S))
    p_max = float(rng.choice(P_MAX_DBM))
    p_avg = round(p_max - float(rng.uniform(*P_AVG_BELOW_DB)), 1)
    xi0 = float(rng.choice(XI0_DB))
    eps_bob = _sig(math.exp(rng.uniform(math.log(EPS_BOB[0]), math.log(EPS_BOB[1]))))
    eps_eve = _sig(math.exp(rng.uniform(math.log(EPS_EVE[0]), math.log(EPS_EVE[1]))))
    L = float(rng.choice(BLOCKLENGTHS))
    n_min = max(2, math.ceil(math.dist(qs, qe) / (v_max * dt) * (1 + 1e-9)) + 1)   # N - 1 moves of v_max dt
    N = n_min + int(rng.integers(0, int(GEOMETRY_EXTRA_T / dt) + 1))
    if math.dist(bob, eve) < 1.0 or N > GEOMETRY_MAX_N:
        return None
    return Scenario(T=N * dt, dt=dt, H=H, v_max=v_max, p_max_dbm=p_max, p_avg_dbm=p_avg, xi0_db=xi0, L=L,
                    eps_bob=eps_bob, eps_eve=eps_eve, bob=bob, eve=eve, q_start=qs, q_end=qe)


def random_geometries(k: int, seed: int) -> list[Scenario]:
    """``k`` seeded random whole scenarios, each field drawn as in the module's table
    (:data:`SAMPLER_RANGES`); the same ``seed`` gives the same scenarios."""
    rng = np.random.default_rng([seed, 7919])
    out: list[Scenario] = []
    while len(out) < k:
        s = _draw(rng)
        if s is not None:
            out.append(s)
    return out
