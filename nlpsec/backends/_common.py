"""Input checks shared by every backend (run before any solver)."""

from __future__ import annotations

import numpy as np

from ..model import check_feasible
from ..scenario import Scenario
from ..solution import Solution

__all__ = ["check_init", "merge_options"]


#: Option names that say what they count, by backend: an old or ambiguous name -> the fix.
RENAMED = {
    "nlp": {"max_iter": "ipopt={'max_iter': ...} (Ipopt iterations per solve)",
            "tol": "ipopt={'tol': ...}"},
    "sca": {"max_iter": "sca_max_iter=... (Algorithm 1 iterations); Clarabel's own: clarabel={'max_iter': ...}"},
}


def merge_options(backend: str, options: dict, defaults: dict, starts) -> dict:
    """``defaults`` updated by ``options``; unknown names and a bad ``starts`` are errors
    (a renamed option's error names the new spelling)."""
    unknown = set(options) - set(defaults)
    if unknown:
        hints = [f"for {k!r} use {RENAMED[backend][k]}" for k in sorted(unknown) if k in RENAMED.get(backend, {})]
        raise ValueError(f"unknown options for backend {backend!r}: {sorted(unknown)}; valid: {sorted(defaults)}"
                         + ("; " + "; ".join(hints) if hints else ""))
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise ValueError(f"starts must be an integer >= 1, got {starts!r}")
    return {**defaults, **options}


def check_init(scenario: Scenario, init):
    """(trajectory, power) of a user's initial point, checked feasible for (7), or None."""
    if init is None:
        return None
    if isinstance(init, Solution):
        q, P = init.trajectory, init.power
    else:
        try:
            q, P = init
        except (TypeError, ValueError):
            raise ValueError("init must be a Solution or a pair (trajectory [m], power [W])") from None
    if q is None or P is None:
        raise ValueError("init has no trajectory/power (the solution it came from found no feasible point)")
    q, P = np.asarray(q, dtype=float), np.asarray(P, dtype=float)
    report = check_feasible(scenario, q, P)
    if not report.ok:
        raise ValueError(f"init is not a feasible point of (7): {report}")
    return q, P
