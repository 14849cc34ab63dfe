"""The exact system model of Section II, vectorised numpy (no solver involved).

Symbols, per slot n = 1..N (arrays are 0-based here):

==========  =================================================  ==================
symbol      meaning                                            equation
==========  =================================================  ==================
q[n]        UAV horizontal position [m], altitude H            eq. (1)
d_i[n]^2    squared distance from q[n] to w_i, plus H^2 [m^2]  eq. (2)
gamma_i[n]  xi0 P[n] / d_i[n]^2, SNR                           eq. (5)
V_i[n]      1 - (1 + gamma_i[n])^-2, channel dispersion        eq. (6)
R_s[n]      secrecy rate [bits/channel use]                    eq. (4)
AESR        (1 - eps_bob) * mean_n R_s[n]                      eq. (7), objective
==========  =================================================  ==================

Every AESR reported by nlpsec comes from :func:`aesr`, with the ``[.]^+`` of (4),
on a point that passed :func:`check_feasible`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from .scenario import Scenario

__all__ = [
    "dispersion_coefficients",
    "distances_sq",
    "snr",
    "dispersion",
    "sqrt_dispersion",
    "rate_bracket",
    "rate_bracket_expr",
    "LN2",
    "secrecy_rates",
    "aesr",
    "FeasibilityReport",
    "check_feasible",
    "FEAS_TOL",
]

LN2 = math.log(2.0)

#: The relative constraint tolerance of :func:`check_feasible`'s default: each constraint
#: of (7) may be exceeded by this fraction of its scale. The certified relaxation
#: (:mod:`nlpsec.relax`) widens its sets by the same amount, so its bound covers every
#: design this check accepts.
FEAS_TOL = 1e-6


def dispersion_coefficients(scenario: Scenario) -> tuple[float, float]:
    """(c_b, c_e) = Q^-1(eps) / (sqrt(L) ln 2) for Bob and Eve, the factors of sqrt(V) in (4).

    Both are 0 for ``L = inf`` (infinite blocklength: the dispersion terms vanish).
    """
    if math.isinf(scenario.L):
        return 0.0, 0.0
    scale = 1.0 / (math.sqrt(scenario.L) * LN2)
    return q_inverse(scenario.eps_bob) * scale, q_inverse(scenario.eps_eve) * scale


@functools.lru_cache(maxsize=64)
def q_inverse(eps: float) -> float:
    """Q^-1(eps): the x with P(Z > x) = eps for a standard normal Z.

    ``-scipy.special.ndtri(eps)``: the same number as ``scipy.stats.norm.isf(eps)``, bit
    for bit, without importing ``scipy.stats``, which is slow to import and would be paid
    by ``import nlpsec`` and by every worker process; ``scipy.special`` is imported on
    first use. The standard library's ``NormalDist().inv_cdf`` is not used: it differs in
    the last bit at eps = 1e-5, enough to move SCA results in their sixth digit.
    """
    from scipy.special import ndtri

    return -float(ndtri(eps))


def _as_arrays(scenario: Scenario, trajectory, power) -> tuple[np.ndarray, np.ndarray]:
    q = np.asarray(trajectory, dtype=float)
    p = np.asarray(power, dtype=float)
    n = scenario.N
    if q.shape != (n, 2):
        raise ValueError(f"trajectory must have shape (N, 2) = ({n}, 2) in m, got {q.shape}")
    if p.shape != (n,):
        raise ValueError(f"power must have shape (N,) = ({n},) in W, got {p.shape}")
    return q, p


def distances_sq(scenario: Scenario, trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Squared UAV-Bob and UAV-Eve distances d_b^2, d_e^2 [m^2] per slot, eq. (2)."""
    q = np.asarray(trajectory, dtype=float)
    h2 = scenario.H**2
    d_b2 = np.sum((q - np.asarray(scenario.bob)) ** 2, axis=-1) + h2
    d_e2 = np.sum((q - np.asarray(scenario.eve)) ** 2, axis=-1) + h2
    return d_b2, d_e2


def snr(scenario: Scenario, trajectory, power) -> tuple[np.ndarray, np.ndarray]:
    """SNRs gamma_b, gamma_e per slot, eq. (5): xi0 * P / d^2 (P in W, d in m)."""
    d_b2, d_e2 = distances_sq(scenario, trajectory)
    p = np.asarray(power, dtype=float)
    return scenario.xi0 * p / d_b2, scenario.xi0 * p / d_e2


def dispersion(gamma: np.ndarray) -> np.ndarray:
    """Channel dispersion V = 1 - (1 + gamma)^-2 of eq. (6), as gamma (2 + gamma) / (1 + gamma)^2
    (the same number; the difference form loses its digits at small gamma)."""
    gamma = np.asarray(gamma, dtype=float)
    return gamma * (2.0 + gamma) / (1.0 + gamma) ** 2


def sqrt_dispersion(gamma, root_gamma=None, xp=np):
    """sqrt(V) of eq. (6), written sqrt(gamma) sqrt(2 + gamma) / (1 + gamma).

    Stable at small gamma (no cancellation in 1 - (1 + gamma)^-2). ``root_gamma`` is
    sqrt(gamma) when the caller has it in a smooth form (the NLP's s sqrt(g) / d, whose
    derivative is finite at P = 0, where sqrt(gamma) has an infinite slope); ``xp`` is the
    namespace of ``sqrt`` (numpy, or the ``casadi`` module for a symbolic expression).
    """
    if root_gamma is None:
        root_gamma = xp.sqrt(gamma)
    return root_gamma * xp.sqrt(2.0 + gamma) / (1.0 + gamma)


def rate_bracket_expr(g_b, g_e, c_b, c_e, root_b=None, root_e=None, xp=np):
    """The bracket of eq. (4) [bits/channel use], written once for any namespace ``xp``
    with ``log1p`` and ``sqrt`` (numpy, or the ``casadi`` module, so the NLP's objective is
    this very formula): (log(1 + gamma_b) - log(1 + gamma_e)) / ln 2 - c_b sqrt(V_b) -
    c_e sqrt(V_e), with sqrt(V) from :func:`sqrt_dispersion` (``root_b``, ``root_e``:
    sqrt(gamma) in a smooth form, optional)."""
    rate = (xp.log1p(g_b) - xp.log1p(g_e)) / LN2
    return rate - c_b * sqrt_dispersion(g_b, root_b, xp) - c_e * sqrt_dispersion(g_e, root_e, xp)


def rate_bracket(g_b, g_e, c_b: float, c_e: float) -> np.ndarray:
    """The bracket of eq. (4) [bits/channel use] from the SNRs gamma_b, gamma_e and the
    coefficients of :func:`dispersion_coefficients` (any array shapes that broadcast);
    :func:`rate_bracket_expr` in numpy."""
    return np.asarray(rate_bracket_expr(np.asarray(g_b, dtype=float), np.asarray(g_e, dtype=float), c_b, c_e))


def secrecy_rates(scenario: Scenario, trajectory, power, *, clip: bool = True) -> np.ndarray:
    """Secrecy rate R_s[n] [bits per channel use] per slot, eq. (4).

    ``clip=True`` applies the ``[.]^+`` of (4); ``clip=False`` gives the bracket itself
    (the objective (7a) without ``[.]^+``, which is what the solvers maximise).
    """
    q, p = _as_arrays(scenario, trajectory, power)
    rate = rate_bracket(*snr(scenario, q, p), *dispersion_coefficients(scenario))
    return np.maximum(rate, 0.0) if clip else rate


def aesr(scenario: Scenario, trajectory, power) -> float:
    """Average effective secrecy rate, (1 - eps_bob) * mean_n [R_s[n]]^+, objective of (7).

    Parameters
    ----------
    trajectory : array (N, 2)
        Horizontal UAV positions [m].
    power : array (N,)
        Transmit power per slot [W].
    """
    return float((1.0 - scenario.eps_bob) * np.mean(secrecy_rates(scenario, trajectory, power)))


@dataclass(frozen=True)
class FeasibilityReport:
    """Worst violation of every constraint of (7), each relative to its scale.

    ``violations`` maps a constraint to ``max(0, worst violation) / scale``:
    ``speed`` (1a) over v_max*dt, ``start`` and ``end`` (1b) over v_max*dt,
    ``average_power`` (3a) over P_bar, ``power_min`` and ``power_max`` (3b) over P_max,
    ``finite``: 1 if any entry is NaN or infinite.

    ``power_min`` has no tolerance: a design with any P[n] < 0 is not ``ok``. A negative
    power has no physical meaning, and with L = inf it gives a positive "rate" where Eve
    is closer than Bob (log2(1 - a|P|) - log2(1 - b|P|) > 0 for b > a), so it could beat
    the certified bound of :mod:`nlpsec.relax`, which covers P in [0, P_max (1 + tol)].
    """

    violations: dict[str, float]
    tol: float
    ok: bool = field(init=False)

    #: Constraints that must hold exactly (violation 0), whatever ``tol`` is.
    EXACT = ("power_min",)

    def __post_init__(self) -> None:
        ok = all(v <= self.tol for v in self.violations.values())
        ok = ok and all(self.violations.get(name, 0.0) == 0.0 for name in self.EXACT)
        object.__setattr__(self, "ok", ok)

    @property
    def worst(self) -> tuple[str, float]:
        name = max(self.violations, key=self.violations.get)
        return name, self.violations[name]

    def to_dict(self) -> dict:
        return {"ok": self.ok, "tol": self.tol, "violations": dict(self.violations)}

    def __str__(self) -> str:
        name, value = self.worst
        verdict = "feasible" if self.ok else "INFEASIBLE"
        if value == 0.0:
            return f"{verdict}: every constraint holds exactly (tol {self.tol:g})"
        return f"{verdict} (largest violation: {name} {value:.3g} of its scale, tol {self.tol:g})"


def check_feasible(scenario: Scenario, trajectory, power, tol: float = FEAS_TOL) -> FeasibilityReport:
    """Check a design against constraints (1a), (1b), (3a), (3b) of problem (7).

    Independent of any solver: the point is taken as given. Each violation is
    relative to the constraint's scale (see :class:`FeasibilityReport`), so the default
    ``tol=FEAS_TOL`` (1e-6) allows, e.g., 1e-5 m of excess travel per 10 m slot; P >= 0 in (3b)
    must hold exactly.
    """
    q, p = _as_arrays(scenario, trajectory, power)
    step = scenario.step
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p))):
        inf = math.inf
        return FeasibilityReport(
            {"finite": 1.0, "speed": inf, "start": inf, "end": inf,
             "average_power": inf, "power_min": inf, "power_max": inf},
            tol,
        )
    moves = np.linalg.norm(np.diff(q, axis=0), axis=1)
    violations = {
        "finite": 0.0,
        "speed": max(0.0, float(np.max(moves, initial=0.0)) - step) / step,
        "start": float(np.linalg.norm(q[0] - np.asarray(scenario.q_start))) / step,
        "end": float(np.linalg.norm(q[-1] - np.asarray(scenario.q_end))) / step,
        "average_power": max(0.0, float(np.mean(p)) - scenario.p_avg) / scenario.p_avg,
        "power_min": max(0.0, -float(np.min(p))) / scenario.p_max,
        "power_max": max(0.0, float(np.max(p)) - scenario.p_max) / scenario.p_max,
    }
    return FeasibilityReport(violations, tol)
