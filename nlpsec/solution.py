"""The one result type of every backend and scheme, and the closed set of statuses."""

from __future__ import annotations

import math
import json
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from .certificate import Certificate
from .model import FEAS_TOL, FeasibilityReport, aesr, check_feasible, secrecy_rates
from .scenario import Scenario

__all__ = [
    "STATUSES",
    "SOLUTION_PRESENT",
    "LIMIT_REACHED",
    "StartResult",
    "StartRecord",
    "SolverStats",
    "Solution",
    "count_local_optima",
]

#: Every ``Solution.status`` is one of these; the solver's own words go in ``message``.
#:
#: ``optimal``: the design is certified within the requested tolerance of the global
#: optimum (only a backend that computes a certified bound, ``"global"``, says this);
#: ``local_optimum``: a local method converged (Ipopt's KKT point, Algorithm 1's
#: fractional increase below tau): nothing is known about the global optimum;
#: ``inaccurate``: converged to a looser, acceptable tolerance; ``max_iter``: an
#: iteration or work limit ended the run first (the same on every machine);
#: ``time_limit``: the wall clock ended the run first (the result may differ between
#: machines and runs); ``infeasible``: no feasible point was returned;
#: ``solver_error``: the solver failed.
STATUSES = ("optimal", "local_optimum", "inaccurate", "max_iter", "time_limit", "infeasible", "solver_error")
#: Statuses whose point converged (to the solver's tolerance or an acceptable one).
SOLUTION_PRESENT = frozenset({"optimal", "local_optimum", "inaccurate"})
#: Statuses of a run that a limit ended before it converged or was certified.
LIMIT_REACHED = frozenset({"max_iter", "time_limit"})

#: Two local optima are "the same" when their AESRs agree to this relative tolerance.
LOCAL_OPTIMUM_RTOL = 1e-6


@dataclass(frozen=True)
class SolverStats:
    """Time and iterations of a solve (CVXPY's ``solver_stats`` split).

    ``setup_time`` [s]: building solvers (CasADi ``nlpsol``, CVXPY problems), summed over
    the starts and refinements; ``solve_time`` [s]: their solving time, summed (worker
    time: on a pool the sums may exceed ``Solution.wall_time``); ``iterations``: of the
    start whose point is returned (Ipopt iterations for ``nlp``, Algorithm 1 iterations for
    ``sca``).
    """

    setup_time: float = 0.0
    solve_time: float = 0.0
    iterations: int = 0

    def to_dict(self) -> dict:
        return {"setup_time": self.setup_time, "solve_time": self.solve_time, "iterations": self.iterations}


@dataclass(frozen=True)
class StartResult:
    """What one start of a multi-start did (the record :func:`nlpsec.solve`'s
    ``callback`` receives).

    ``aesr`` is the exact model's value of the start's final point when that point is
    feasible (after the repair of :func:`nlpsec.multistart.repair`), else ``None``;
    ``wall_time`` and ``setup_time`` in s. ``trajectory`` [m] and ``power`` [W] are the
    final point (``None`` when the solver returned none, and in records read back from
    JSON); ``history`` and ``info`` hold what the backend reports per start (Algorithm 1's
    iterations, the local search's counts).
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
    setup_time: float = 0.0
    trajectory: np.ndarray | None = field(default=None, compare=False, repr=False)
    power: np.ndarray | None = field(default=None, compare=False, repr=False)
    history: tuple = field(default=(), compare=False, repr=False)
    info: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def converged(self) -> bool:
        """A feasible point that the solver reports converged."""
        return self.aesr is not None and self.status in SOLUTION_PRESENT

    def to_dict(self) -> dict:
        """The record without its point and per-start details (JSON-ready)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.compare}


_START_FIELDS = frozenset(f.name for f in fields(StartResult))

#: The earlier name of :class:`StartResult`.
StartRecord = StartResult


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


@dataclass(frozen=True, eq=False)  # arrays inside: compare fields (see tests), not objects
class Solution:
    """A design (trajectory, power) with its exact AESR and how it was found.

    Frozen: a backend returns it complete and nobody changes it afterwards (derive a new
    one with :func:`dataclasses.replace`).

    Attributes
    ----------
    aesr : float or None
        (1 - eps_bob) * mean [R_s]^+ of eq. (4), re-evaluated with :mod:`nlpsec.model`
        on the returned point [bits/channel use]; ``None`` when no feasible point was found.
    trajectory : ndarray (N, 2) or None
        Horizontal positions [m].
    power : ndarray (N,) or None
        Transmit power per slot [W], every entry >= 0 exactly.
    rates : ndarray (N,) or None
        [R_s[n]]^+ per slot [bits per channel use].
    status : str
        One of :data:`STATUSES`; ``message`` holds the solver's own text.
    feasibility : FeasibilityReport or None
        :func:`nlpsec.model.check_feasible` of the returned point.
    starts : tuple of StartResult
        Every start, in order (one for a single start).
    history : tuple of dict
        For iterative methods: one entry per iteration of the returned start.
    wall_time : float
        Seconds for the whole solve.
    stats : SolverStats
        Setup vs solve time [s] and iterations.
    upper_bound : float or None
        A certified upper bound on the optimum of (7) [bits/channel use], when the
        backend computes one.
    certified_gap : float or None
        (upper_bound - aesr) / upper_bound, or 0.0 when upper_bound <= the run's atol.
    certificate : Certificate or None
        What a backend that computes a certified bound (``"global"``) established: the
        bound, the gap, what ended the run and its counts.
    info : dict
        Backend-specific diagnostics (JSON-ready values).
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
    starts: tuple[StartResult, ...] = ()
    history: tuple[dict, ...] = ()
    n_local_optima: int | None = None
    best_hits: int | None = None
    stats: SolverStats = field(default_factory=SolverStats)
    upper_bound: float | None = None
    certified_gap: float | None = None
    certificate: Certificate | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        object.__setattr__(self, "starts", tuple(self.starts))
        object.__setattr__(self, "history", tuple(self.history))

    @classmethod
    def from_design(
        cls, scenario: Scenario, trajectory, power, *, status: str, tol: float = FEAS_TOL, **fields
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

    def evaluated_at(self, scenario: Scenario, **changes) -> "Solution":
        """This design re-evaluated (feasibility, AESR, rates) for ``scenario``, e.g. a
        design for L = inf at the finite L (the ftp-inf scheme); other fields kept."""
        if self.trajectory is None:
            return replace(self, scenario=scenario, **changes)
        report = check_feasible(scenario, self.trajectory, self.power, tol=self.feasibility.tol)
        if not report.ok:
            return replace(self, scenario=scenario, status="infeasible", trajectory=None, power=None,
                           aesr=None, rates=None, feasibility=report,
                           message=f"the design failed the feasibility check at the new scenario: {report}",
                           **changes)
        return replace(self, scenario=scenario, aesr=aesr(scenario, self.trajectory, self.power),
                       rates=secrecy_rates(scenario, self.trajectory, self.power), feasibility=report,
                       **changes)

    @property
    def success(self) -> bool:
        """True when a feasible point is present and the solver converged."""
        return self.aesr is not None and self.status in SOLUTION_PRESENT

    @property
    def starts_failed(self) -> int:
        """How many starts did not converge to a feasible point."""
        return sum(1 for r in self.starts if not r.converged)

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
            "upper_bound": self.upper_bound,
            "certified_gap": self.certified_gap,
            "certificate": None if self.certificate is None else self.certificate.to_dict(),
            "scenario": self.scenario.to_dict(),
            "trajectory": arr(self.trajectory),
            "power": arr(self.power),
            "rates": arr(self.rates),
            "feasibility": None if self.feasibility is None else self.feasibility.to_dict(),
            "wall_time": self.wall_time,
            "iterations": self.iterations,
            "stats": self.stats.to_dict(),
            "n_local_optima": self.n_local_optima,
            "best_hits": self.best_hits,
            "starts": [s.to_dict() for s in self.starts],
            "history": list(self.history),
            "info": self.info,
        }

    def to_json(self, **kwargs) -> str:
        """:meth:`to_dict` as JSON text; floats are written by ``repr``, so
        :meth:`from_json` gives back the same design to the last bit."""
        return json.dumps(self.to_dict(), **kwargs)

    @classmethod
    def from_json(cls, text: str) -> "Solution":
        """The Solution saved by :meth:`to_json`, re-checked: feasibility, rates and AESR
        are evaluated again with :mod:`nlpsec.model` on the stored design; a stored AESR
        that differs from the model's value is a ``ValueError``."""
        d = json.loads(text)
        scenario = Scenario.from_dict(d["scenario"])
        # fields added after the first files were written default to "not recorded"
        common = dict(
            backend=d["backend"], scheme=d["scheme"], message=d.get("message", ""),
            wall_time=d.get("wall_time", 0.0), iterations=d.get("iterations", 0),
            stats=SolverStats(**d.get("stats", {})),
            n_local_optima=d.get("n_local_optima"), best_hits=d.get("best_hits"),
            starts=tuple(StartResult(**{k: v for k, v in r.items() if k in _START_FIELDS}) for r in d.get("starts", [])),
            history=tuple(d.get("history", [])), upper_bound=d.get("upper_bound"),
            certified_gap=d.get("certified_gap"), info=d.get("info", {}),
            certificate=None if d.get("certificate") is None else Certificate.from_dict(d["certificate"]),
        )
        if d["trajectory"] is None:
            feas = d["feasibility"]
            report = None if feas is None else FeasibilityReport(feas["violations"], feas["tol"])
            return cls(scenario=scenario, status=d["status"], feasibility=report, **common)
        tol = d["feasibility"]["tol"]
        sol = cls.from_design(scenario, d["trajectory"], d["power"], status=d["status"], tol=tol, **common)
        if sol.aesr != d["aesr"]:
            raise ValueError(f"aesr in the file ({d['aesr']!r}) is not the model's value on its design ({sol.aesr!r})")
        return sol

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
        if self.upper_bound is not None:
            gap = "" if self.certified_gap is None else f" (certified gap {100 * self.certified_gap:.3f} %)"
            lines.append(f"certified upper bound: {self.upper_bound:.6f}{gap}")
        if self.iterations:
            lines.append(f"iterations: {self.iterations}")
        lines.append(f"wall time: {self.wall_time:.3f} s")
        return "\n".join(lines)
