"""What the global backend certifies about its design: :class:`Certificate`.

numpy only, so that a Solution read back from JSON needs neither a solver nor numba.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

__all__ = ["Certificate", "STOPPED_BY"]

#: Why a certified run ended (``Certificate.stopped_by``):
#: ``tol``: the gap closed to the tolerance; ``work_limit``: the work budget was spent
#: (the same on every machine); ``time_limit``: the clock ended the run first (the result
#: may differ between machines and runs); ``memory_limit``: the chain relaxation reached
#: its cell budget; ``chain_done``: the chain relaxation could not lower its bound any
#: further (no cell worth splitting, or no progress at its current rate) and the
#: budget-exact bound that got its work left stopped too; ``no_chain``:
#: the chain relaxation was off; ``bound_failed``: the certified bound failed (no
#: certificate).
STOPPED_BY = ("tol", "work_limit", "time_limit", "memory_limit", "chain_done", "no_chain", "bound_failed")


@dataclass(frozen=True)
class Certificate:
    """A certified upper bound on the optimum of (7) and what it says of a design.

    Attributes
    ----------
    upper_bound : float or None
        Every feasible design's AESR is at most this [bits/channel use] (None: the bound
        failed and nothing is certified).
    gap : float or None
        (upper_bound - aesr) / upper_bound for the design it certifies, or 0.0 when
        upper_bound <= ``atol``.
    certified : bool
        upper_bound - aesr <= max(tol * upper_bound, atol).
    tol, atol : float
        The relative and absolute [bits/channel use] tolerances asked for.
    stopped_by : str
        Why the run ended: one of :data:`STOPPED_BY`.
    first_bound : float
        The per-slot relaxation's bound (:func:`nlpsec.upper_bound`) [bits/channel use].
    first_bound_status : str
        Its status (:data:`nlpsec.relax.dual.BOUND_STATUSES`).
    lam : float
        The first bound's multiplier λ of (3a) [1/W].
    chain_lam : float or None
        The chain relaxation's λ [1/W] (None when it did not run).
    energy_bound : float or None
        The budget-exact bound (:mod:`nlpsec.relax.energy`) [bits/channel use], or None
        when it did not run (the budget's dual gap is not what is open, its tables do
        not fit in memory, or the gap closed first) or stayed infinite.
    chain_rounds, chain_cells : int
        Rounds of the chain's DP and cells alive at the end.
    boxes : int
        Boxes examined by all the run's branch and bounds: the first bound's, the
        chain's and the budget-exact bound's.
    work : int
        Work units spent (:mod:`nlpsec.backends.globalopt`).
    candidates : int
        Feasible designs compared.
    best_from : str
        Which primal heuristic found the design.
    """

    upper_bound: float | None
    gap: float | None
    certified: bool
    tol: float
    atol: float
    stopped_by: str
    first_bound: float
    first_bound_status: str
    lam: float
    chain_lam: float | None = None
    energy_bound: float | None = None
    chain_rounds: int = 0
    chain_cells: int = 0
    boxes: int = 0
    work: int = 0
    candidates: int = 0
    best_from: str = ""

    def __post_init__(self) -> None:
        if self.stopped_by not in STOPPED_BY:
            raise ValueError(f"stopped_by must be one of {STOPPED_BY}, got {self.stopped_by!r}")

    def to_dict(self) -> dict:
        """JSON-ready dict (an infinite bound as the string ``"inf"``)."""
        out = asdict(self)
        for key in ("upper_bound", "first_bound"):
            if isinstance(out[key], float) and math.isinf(out[key]):
                out[key] = "inf"
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "Certificate":
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown Certificate fields {unknown}; valid fields are {sorted(names)}")
        data = {k: (math.inf if v == "inf" else v) for k, v in data.items()}
        return cls(**data)
