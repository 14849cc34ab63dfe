"""The one result type of every backend and scheme, and the closed set of statuses."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .model import FeasibilityReport, aesr, check_feasible, secrecy_rates
from .scenario import Scenario

__all__ = [
    "STATUSES",
    "SOLUTION_PRESENT",
    "StartRecord",
    "Solution",
    "count_local_optima",
]

#: Every ``Solution.status`` is one of these; the solver's own words go in ``message``.
STATUSES = ("optimal", "inaccurate", "max_iter", "infeasible", "solver_error")
#: Statuses whose point converged (to the solver's tolerance or an acceptable one).
SOLUTION_PRESENT = frozenset({"optimal", "inaccurate"})

#: Two local optima are "the same" when their AESRs agree to this relative tolerance.
LOCAL_OPTIMUM_RTOL = 1e-6


@dataclass(frozen=True)
class StartRecord:
    """What one start of a multi-start did.

    ``aesr`` is the exact model's value of the start's final point when that point is
    feasible, else ``None``; ``wall_time`` in s.
    """

    index: int
    seed: int
    kind: str
    status: str
    message: str
    aesr: float | None
    wall_time: float
    iterations: int = 0
    feasible: bool = False

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def count_local_optima(values, rtol: float = LOCAL_OPTIMUM_RTOL) -> tuple[int, int]:
    """(number of distinct values, how many values hit the best one), clustering values
    that agree within ``rtol`` relative (of the larger) as one local optimum."""
    vals = sorted((v for v in values if v is not None and math.isfinite(v)), reverse=True)
    if not vals:
        return 0, 0
    clusters: list[list[float]] = [[vals[0]]]
    for v in vals[1:]:
        ref = clusters[-1][0]
        if abs(ref - v) <= rtol * max(abs(ref), 1e-12):
            clusters[-1].append(v)
        else:
            clusters.append([v])
    return len(clusters), len(clusters[0])


@dataclass
class Solution:
    """A design (trajectory, power) with its exact AESR and how it was found.

    Attributes
    ----------
    aesr : float or None
        (1 - eps_bob) * mean [R_s]^+ of eq. (4), re-evaluated with :mod:`nlpsec.model`
        on the returned point; ``None`` when no feasible point was found.
    trajectory : ndarray (N, 2) or None
        Horizontal positions [m].
    power : ndarray (N,) or None
        Transmit power per slot [W].
    rates : ndarray (N,) or None
        [R_s[n]]^+ per slot [bits per channel use].
    status : str
        One of :data:`STATUSES`; ``message`` holds the solver's own text.
    feasibility : FeasibilityReport or None
        :func:`nlpsec.model.check_feasible` of the returned point.
    starts : list of StartRecord
        For a multi-start: every start, in order.
    history : list of dict
        For iterative methods: one entry per iteration.
    upper_bound : float or None
        A certified upper bound on the optimal AESR [bits/channel use] (backend
        ``"global"``): no design that passes ``check_feasible`` does better.
    certified_gap : float or None
        (upper_bound - aesr) / upper_bound, or 0.0 when upper_bound <= the run's atol.
    wall_time : float
        Seconds for the whole solve.
    """

    scenario: Scenario
    backend: str
    scheme: str
    status: str
    message: str = ""
    trajectory: np.ndarray | None = None
    power: np.ndarray | None = None
    aesr: float | None = None
    rates: np.ndarray | None = None
    feasibility: FeasibilityReport | None = None
    wall_time: float = 0.0
    iterations: int = 0
    starts: list[StartRecord] = field(default_factory=list)
    history: list[dict] = field(default_factory=list)
    n_local_optima: int | None = None
    best_hits: int | None = None
    info: dict[str, Any] = field(default_factory=dict)
    upper_bound: float | None = None
    certified_gap: float | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    @classmethod
    def from_design(
        cls, scenario: Scenario, trajectory, power, *, status: str, tol: float = 1e-6, **fields
    ) -> "Solution":
        """Wrap a design: check feasibility, then evaluate the exact AESR on it.

        A point that fails :func:`check_feasible` is not reported: the solution carries
        no AESR and the status becomes ``infeasible`` (the violation goes in ``message``).
        """
        q = np.array(trajectory, dtype=float)
        p = np.array(power, dtype=float)
        report = check_feasible(scenario, q, p, tol=tol)
        if not report.ok:
            msg = fields.pop("message", "")
            return cls(
                scenario=scenario, status="infeasible",
                message=f"returned point failed the feasibility check: {report}; solver said: {msg}",
                feasibility=report, **fields,
            )
        return cls(
            scenario=scenario, status=status, trajectory=q, power=p,
            aesr=aesr(scenario, q, p), rates=secrecy_rates(scenario, q, p),
            feasibility=report, **fields,
        )

    @property
    def success(self) -> bool:
        """True when a feasible point is present and the solver converged."""
        return self.aesr is not None and self.status in SOLUTION_PRESENT

    @property
    def active_slots(self) -> np.ndarray:
        """0-based indices of slots whose power exceeds 1e-6 P_max."""
        if self.power is None:
            return np.array([], dtype=int)
        return np.flatnonzero(self.power > 1e-6 * self.scenario.p_max)

    def to_dict(self) -> dict:
        """JSON-ready dict (arrays as lists, ``L = inf`` as ``"inf"``)."""
        arr = lambda a: None if a is None else np.asarray(a).tolist()  # noqa: E731
        return {
            "backend": self.backend,
            "scheme": self.scheme,
            "status": self.status,
            "message": self.message,
            "aesr": self.aesr,
            "scenario": self.scenario.to_dict(),
            "trajectory": arr(self.trajectory),
            "power": arr(self.power),
            "rates": arr(self.rates),
            "feasibility": None if self.feasibility is None else self.feasibility.to_dict(),
            "wall_time": self.wall_time,
            "iterations": self.iterations,
            "n_local_optima": self.n_local_optima,
            "best_hits": self.best_hits,
            "starts": [s.to_dict() for s in self.starts],
            "history": self.history,
            "info": self.info,
            "upper_bound": self.upper_bound,
            "certified_gap": self.certified_gap,
        }

    def summary(self) -> str:
        """A few lines for a terminal."""
        s = self.scenario
        L = "inf" if math.isinf(s.L) else f"{s.L:g}"
        lines = [
            f"backend={self.backend} scheme={self.scheme} T={s.T:g} s N={s.N} L={L}",
            f"status: {self.status}" + (f" ({self.message})" if self.message else ""),
        ]
        if self.aesr is not None:
            act = self.active_slots
            span = f"{act[0]}..{act[-1]}" if act.size else "none"
            lines.append(f"AESR: {self.aesr:.6f} bits/channel use   active slots (0-based): {span}")
            lines.append(f"feasibility: {self.feasibility}")
        else:
            lines.append("AESR: none (no feasible point)")
        if self.starts:
            failed = sum(1 for r in self.starts if r.status not in SOLUTION_PRESENT)
            lines.append(
                f"starts: {len(self.starts)} ({failed} not converged); distinct local optima: "
                f"{self.n_local_optima}; best hit by {self.best_hits}"
            )
        if self.iterations:
            lines.append(f"iterations: {self.iterations}")
        lines.append(f"wall time: {self.wall_time:.3f} s")
        return "\n".join(lines)
