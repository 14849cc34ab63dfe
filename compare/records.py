"""The harness's records: one row per (scheme, backend) solve, one case per scenario,
and the gap arithmetic on them.

A *row* is what one solve gave (:class:`Row`, from a :class:`nlpsec.Solution` or from a
crash of the solve); a *bound record* is what :func:`nlpsec.upper_bound` gave
(:class:`BoundRecord`); a *case* is a scenario with its rows and bound (:func:`case_record`).
Records travel and are stored as plain JSON dicts (``to_dict``), the form in which
``gap.json`` holds them and in which :mod:`compare.figures` and :mod:`compare.report`
read them; this module is the one place that builds them.

Gaps, in % (every AESR is the exact model's value, eq. (4) with [.]^+, times (1 - eps),
of a design that passed ``check_feasible``):

- ``gap_pct = (AESR_nlp - AESR_sca) / AESR_nlp``: how far the SCA lands below the NLP;
- ``certified_gap = (bound - AESR) / bound``: how far a design is from the global optimum
  at most, ``bound`` being the case's tightest certified upper bound (:func:`case_bound`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .sampler import SAMPLER_RANGES

#: A scenario whose certified bound is at most this [bits/channel use] counts as one of
#: optimum 0 in the statistics (no design can send a meaningful secret rate there), never
#: as a 100 % gap; the global backend certifies to a finer absolute tolerance.
ZERO_OPTIMUM = 1e-5


# ----------------------------------------------------------------------------------
# small readers of case records (shared by the writers, figures and report)
# ----------------------------------------------------------------------------------
def fmt_L(L: float) -> str:
    """A blocklength for a table or a title: ``inf`` or ``%g``."""
    return "inf" if math.isinf(L) else f"{L:g}"


def L_of(case: dict) -> float:
    """The case's blocklength L [channel uses] (``inf`` allowed)."""
    return float(case["scenario"]["L"])


def T_of(case: dict) -> float:
    """The case's flight period T [s]."""
    return float(case["scenario"]["T"])


def sorted_cases(cases: list[dict]) -> list[dict]:
    """The cases by (T, L)."""
    return sorted(cases, key=lambda c: (T_of(c), L_of(c)))


def study_order(cases: list[dict]) -> list[dict]:
    """The cases in the order of the study (by their key's index), whatever order they
    finished in."""
    return sorted(cases, key=lambda c: (c["key"][0] != "case", int(c["key"][1])))


#: The fields of a record that are timings [s]: they differ from run to run, so the
#: tables leave them out (they go to the run file, see :mod:`compare.io`).
TIMING_FIELDS = ("wall_time",)


def without_timings(case: dict) -> dict:
    """A copy of ``case`` without :data:`TIMING_FIELDS` in its rows and bound."""
    out = {k: v for k, v in case.items() if k not in ("rows", "bound")}
    out["rows"] = [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in case["rows"]]
    if case.get("bound") is not None:
        out["bound"] = {k: v for k, v in case["bound"].items() if k not in TIMING_FIELDS}
    return out


# ----------------------------------------------------------------------------------
# the records
# ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Row:
    """One (scheme, backend) solve of a case.

    ``aesr`` [bits/channel use] is None when no feasible design came back; ``wall_time``
    [s]; ``starts`` the AESR of each start (None where a start found no feasible point);
    ``trajectory`` [m] (N x 2) and ``power`` [W] (N) as lists; ``active_first`` and
    ``active_last`` the first and last slot (0-based) that transmits; ``design_bound`` the
    certified upper bound the backend itself returned (the global backend's), else None.
    """

    scheme: str
    backend: str
    aesr: float | None
    status: str
    message: str
    iterations: int
    wall_time: float
    n_local_optima: int | None
    best_hits: int | None
    starts: list
    trajectory: list | None
    power: list | None
    active_first: int | None
    active_last: int | None
    design_bound: float | None = None

    @classmethod
    def from_solution(cls, sol) -> "Row":
        """The row of a :class:`nlpsec.Solution`."""
        act = sol.active_slots
        return cls(scheme=sol.scheme, backend=sol.backend, aesr=sol.aesr, status=sol.status, message=sol.message,
                   iterations=sol.iterations, wall_time=sol.wall_time, n_local_optima=sol.n_local_optima,
                   best_hits=sol.best_hits, starts=[r.aesr for r in sol.starts],
                   trajectory=None if sol.trajectory is None else sol.trajectory.tolist(),
                   power=None if sol.power is None else sol.power.tolist(),
                   active_first=int(act[0]) if act.size else None,
                   active_last=int(act[-1]) if act.size else None,
                   design_bound=sol.upper_bound)

    @classmethod
    def crashed(cls, scheme: str, backend: str, exc: BaseException, wall_time: float) -> "Row":
        """The row of a solve that raised: status ``solver_error``, the exception in ``message``."""
        return cls(scheme=scheme, backend=backend, aesr=None, status="solver_error",
                   message=f"{type(exc).__name__}: {exc}", iterations=0, wall_time=wall_time,
                   n_local_optima=None, best_hits=None, starts=[], trajectory=None, power=None,
                   active_first=None, active_last=None)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class BoundRecord:
    """What :func:`nlpsec.upper_bound` gave for a case: ``value`` [bits/channel use]
    (None when it crashed or is not finite), its status and message, ``lam`` [1/W],
    ``boxes`` examined, ``wall_time`` [s], ``dual_value`` and ``pivot_slot``."""

    value: float | None
    status: str
    message: str
    lam: float | None
    boxes: int
    wall_time: float
    dual_value: float | None
    pivot_slot: int | None

    @classmethod
    def from_bound(cls, b) -> "BoundRecord":
        """The record of a :class:`nlpsec.Bound`."""
        return cls(value=b.value if math.isfinite(b.value) else None, status=b.status, message=b.message,
                   lam=b.lam, boxes=b.boxes, wall_time=b.wall_time,
                   dual_value=b.dual_value, pivot_slot=None if b.pivot is None else b.pivot.slot)

    @classmethod
    def crashed(cls, exc: BaseException, wall_time: float) -> "BoundRecord":
        """The record of a bound computation that raised: status ``solver_error``."""
        return cls(value=None, status="solver_error", message=f"{type(exc).__name__}: {exc}", lam=None, boxes=0,
                   wall_time=wall_time, dual_value=None, pivot_slot=None)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def case_record(key, scenario: dict, rows: list[Row], bound: BoundRecord | None = None, extra: dict | None = None) -> dict:
    """One case as a dict: its ``key`` (``("case", i)`` or ``("geometry", j)``), the
    scenario (``Scenario.to_dict``), its rows, ``extra`` fields, and its bound if any."""
    case = {"key": key, "scenario": scenario, "rows": [r.to_dict() for r in rows], **(extra or {})}
    if bound is not None:
        case["bound"] = bound.to_dict()
    return case


# ----------------------------------------------------------------------------------
# gap arithmetic
# ----------------------------------------------------------------------------------
#: Where a case's bound comes from (:func:`bound_source`): nlpsec.upper_bound (the
#: relaxation per slot with the dual of (3a)), or the global backend's certificate
#: (``Solution.upper_bound``, which also runs the chain relaxation over the whole flight).
BOUND_SOURCES = {"upper_bound": "nlpsec.upper_bound", "global": "the global backend's certificate"}


def _bound_candidates(case: dict) -> list[tuple[float, str]]:
    values = [((case.get("bound") or {}).get("value"), "upper_bound")]
    values += [(r.get("design_bound"), "global") for r in case["rows"] if r.get("backend") == "global"]
    return [(v, src) for v, src in values if v is not None and math.isfinite(v)]


def case_bound(case: dict) -> float | None:
    """The case's tightest certified upper bound on the optimal AESR of (7)
    [bits/channel use]: nlpsec.upper_bound's, or the global backend's when it is lower
    (both are valid, so the smaller is); None when the run has neither."""
    values = _bound_candidates(case)
    return min(values)[0] if values else None


def bound_source(case: dict) -> str | None:
    """Which bound :func:`case_bound` is: a key of :data:`BOUND_SOURCES` (nlpsec.upper_bound
    on a tie, since the global backend starts from it), or None."""
    values = _bound_candidates(case)
    if not values:
        return None
    best = min(v for v, _ in values)
    return "upper_bound" if (best, "upper_bound") in values else "global"


def gap_pct(nlp: float | None, sca: float | None) -> float | None:
    """(AESR_nlp - AESR_sca) / AESR_nlp in %; None when either is missing or nlp is 0."""
    if nlp is None or sca is None or nlp <= 0:
        return None
    return 100.0 * (nlp - sca) / nlp


def certified_gap(bound: float | None, value: float | None) -> float | None:
    """(bound - AESR) / bound in %: how far the design can be from the global optimum."""
    if bound is None or value is None or not bound > 0:
        return None
    return 100.0 * (bound - value) / bound


def add_gaps(case: dict) -> None:
    """Set every row's ``gap_pct``, ``upper_bound`` (the case's :func:`case_bound`) and
    ``certified_gap``, in place."""
    by = {(r["scheme"], r["backend"]): r for r in case["rows"]}
    bound = case_bound(case)
    for r in case["rows"]:
        r["gap_pct"] = gap_pct(by.get((r["scheme"], "nlp"), {}).get("aesr"),
                               by.get((r["scheme"], "sca"), {}).get("aesr"))
        r["upper_bound"] = bound
        r["certified_gap"] = certified_gap(bound, r["aesr"])


#: The certified gap [%] counted for a positive-optimum scenario on which a backend
#: returned no feasible design: as far from the optimum as AESR 0.
NO_DESIGN_GAP = 100.0


def geometry_stats(geo_cases: list[dict]) -> dict | None:
    """Statistics over the random scenarios, the zero-optimum ones (certified bound <=
    :data:`ZERO_OPTIMUM`) apart: over the others, the SCA's gap below the NLP and, per
    backend, the certified gap (bound - AESR) / bound (a backend that returned no design
    counts :data:`NO_DESIGN_GAP`): median, 95th percentile, worst and the shares within
    0.1 % and 1 % of the certified optimum."""
    if not geo_cases:
        return None
    zero = [c for c in geo_cases if (case_bound(c) is not None and case_bound(c) <= ZERO_OPTIMUM)]
    positive = [c for c in geo_cases if case_bound(c) is not None and c not in zero]
    gaps = []
    for c in positive:
        by = {r["backend"]: r for r in c["rows"]}
        if "nlp" in by and "sca" in by:
            g = gap_pct(by["nlp"]["aesr"], by["sca"]["aesr"])
            if g is not None:
                gaps.append(g)
    stats = {"count": len(geo_cases), "zero_optimum": len(zero), "positive": len(positive),
             "no_bound": len(geo_cases) - len(zero) - len(positive), "sampler": dict(SAMPLER_RANGES)}
    if gaps:
        a = np.asarray(gaps)
        stats.update({"mean_pct": float(a.mean()), "median_pct": float(np.median(a)),
                      "p95_pct": float(np.percentile(a, 95)), "worst_pct": float(a.max()),
                      "within_0.1pct": float(np.mean(a <= 0.1))})
    backends = sorted({r["backend"] for c in geo_cases for r in c["rows"]})
    for backend in backends:
        cg = np.asarray([NO_DESIGN_GAP if r["aesr"] is None else certified_gap(case_bound(c), r["aesr"])
                         for c in positive for r in c["rows"] if r["backend"] == backend])
        if cg.size:
            stats[f"certified_gap_{backend}"] = {
                "median_pct": float(np.median(cg)), "p95_pct": float(np.percentile(cg, 95)),
                "worst_pct": float(cg.max()), "within_0.1pct": float(np.mean(cg <= 0.1)),
                "within_1pct": float(np.mean(cg <= 1.0)), "values_pct": [float(v) for v in cg]}
        if backend == "global":
            st = [r["status"] for c in geo_cases for r in c["rows"] if r["backend"] == "global"]
            stats["global_optimal"] = float(np.mean([s == "optimal" for s in st])) if st else None
    return stats


def _median_worst(values: list[float]) -> dict:
    a = np.asarray(values, dtype=float)
    return {"median_pct": float(np.median(a)), "worst_pct": float(a.max()), "count": int(a.size)}


def answer_stats(cases: list[dict]) -> list[dict]:
    """The answer, per L: each backend's JTPO certified gap (median and worst over the
    cases of that L, in %) and, where both ran, the SCA's gap below the NLP. One dict
    per L, in increasing L: ``{"L", "cases", "certified": {backend: {median_pct,
    worst_pct, count}}, "sca_below_nlp": {...} or None, "bound_from": {source: count}}``."""
    out = []
    for L in sorted({L_of(c) for c in cases}):
        group = [c for c in cases if L_of(c) == L]
        cert: dict[str, list[float]] = {}
        below: list[float] = []
        sources: dict[str, int] = {}
        for c in group:
            bound = case_bound(c)
            src = bound_source(c)
            if src is not None:
                sources[src] = sources.get(src, 0) + 1
            by = {r["backend"]: r for r in c["rows"] if r["scheme"] == "jtpo"}
            for backend, r in by.items():
                g = certified_gap(bound, r["aesr"])
                if g is not None:
                    cert.setdefault(backend, []).append(g)
            g = gap_pct((by.get("nlp") or {}).get("aesr"), (by.get("sca") or {}).get("aesr"))
            if g is not None:
                below.append(g)
        out.append({"L": L, "cases": len(group), "certified": {b: _median_worst(v) for b, v in cert.items()},
                    "sca_below_nlp": _median_worst(below) if below else None, "bound_from": sources})
    return out


def timing_stats(cases: list[dict]) -> dict:
    """Per backend, the wall time of its solves [s]: median, max and total, and the
    bound's; the run file holds these (the tables leave timings out)."""
    by: dict[str, list[float]] = {}
    for c in cases:
        for r in c["rows"]:
            if r.get("wall_time") is not None:
                by.setdefault(r["backend"], []).append(r["wall_time"])
        if (c.get("bound") or {}).get("wall_time") is not None:
            by.setdefault("bound", []).append(c["bound"]["wall_time"])
    return {k: {"median_s": float(np.median(v)), "max_s": float(np.max(v)), "total_s": float(np.sum(v)),
                "count": len(v)} for k, v in sorted(by.items())}
