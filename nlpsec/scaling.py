"""The scenario in solver units, one object for every backend.

Lengths in units of the altitude H, centred between q_start and q_end (so squared
distances D_i = |q - w_i|^2 + 1 >= 1, eq. (2) over H^2); power in units of P_max, so the
SNR of eq. (5) is gamma_i = g p / D_i with g = xi0 P_max / H^2. Ipopt and Clarabel then
see numbers of order one (both scale their matrices, not the model).

========  ===========================================  ========
field     meaning                                      equation
========  ===========================================  ========
bob, eve  w_b, w_e in solver units                     eq. (2)
gain      g = xi0 P_max / H^2                          eq. (5)
c_b, c_e  Q^-1(eps_i) / (sqrt(L) ln 2), 0 for L = inf  eq. (4)
step      v_max dt / H, the longest move per slot      eq. (1a)
========  ===========================================  ========
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .model import dispersion_coefficients
from .scenario import Scenario

__all__ = ["ScaledScenario"]


@dataclass(frozen=True)
class ScaledScenario:
    """``scenario``'s numbers in solver units (module docstring); numpy only."""

    scenario: Scenario
    unit: float = field(init=False)  # [m] per solver length unit (H)
    centre: np.ndarray = field(init=False, repr=False)  # [m]
    bob: np.ndarray = field(init=False, repr=False)
    eve: np.ndarray = field(init=False, repr=False)
    gain: float = field(init=False)
    c_b: float = field(init=False)
    c_e: float = field(init=False)
    step: float = field(init=False)

    def __post_init__(self) -> None:
        s = self.scenario
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        put("unit", float(s.H))
        put("centre", 0.5 * (np.asarray(s.q_start, dtype=float) + np.asarray(s.q_end, dtype=float)))
        put("bob", self.to_solver(s.bob))
        put("eve", self.to_solver(s.eve))
        put("gain", s.xi0 * s.p_max / s.H**2)
        c_b, c_e = dispersion_coefficients(s)
        put("c_b", c_b)
        put("c_e", c_e)
        put("step", s.step / s.H)

    @property
    def finite(self) -> bool:
        """True when the dispersion terms of (4) are present (L < inf)."""
        return bool(self.c_b or self.c_e)

    @property
    def q_start(self) -> np.ndarray:
        return self.to_solver(self.scenario.q_start)

    @property
    def q_end(self) -> np.ndarray:
        return self.to_solver(self.scenario.q_end)

    def to_solver(self, q) -> np.ndarray:
        """Positions [m] -> solver units."""
        return (np.asarray(q, dtype=float) - self.centre) / self.unit

    def from_solver(self, q) -> np.ndarray:
        """Solver units -> positions [m]."""
        return np.asarray(q, dtype=float) * self.unit + self.centre

    def dist2(self, q_scaled) -> tuple[np.ndarray, np.ndarray]:
        """(D_b, D_e) = |q - w_i|^2 + 1 per slot, eq. (2) over H^2, from solver-unit q."""
        q = np.asarray(q_scaled, dtype=float)
        return np.sum((q - self.bob) ** 2, axis=-1) + 1.0, np.sum((q - self.eve) ** 2, axis=-1) + 1.0
