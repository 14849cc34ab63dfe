"""The study against the paper's Section IV: each claim, the number we measure, a verdict.

``python -m compare.report DIR [--readme README.md]`` reads ``DIR/gap.json`` (a study of
``python -m compare.gap``), writes ``DIR/against_paper.md`` and, with ``--readme``, replaces
the README's ``## Against the paper`` section by that text. ``compare.gap`` calls
:func:`write` at the end of every study and on ``--replot``.

Nothing here is a number typed in by hand: every measured value and every verdict is
computed from the study's case records (AESRs, trajectories, powers, the bound). The
thresholds that turn a measurement into a verdict are the named constants below, each
stated in the report next to the claim it decides.

Terms
-----
gain over a benchmark   100 (AESR_JTPO - AESR_bench) / AESR_bench [%], same backend
hover slot              a slot whose move to the next slot is shorter than
                        ``HOVER_FRAC`` v_max dt
design                  the JTPO design of a case is its NLP row when there is one
                        (the best found), else its SCA row (``design_row``)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

from .io import atomic_write
from .records import L_of, T_of, fmt_L

HOVER_FRAC = 0.05        # a move shorter than 5 % of v_max dt is hovering
FULL_SPEED_FRAC = 0.95   # a move at >= 95 % of v_max dt is "at the maximum speed"
SIMILAR_M = 20.0         # [m] two trajectories "similar": within 2 v_max dt everywhere (paper scale 200 m)
DIFFERENT_MW = 10.0      # [mW] two power profiles "quite different": 10 % of P_max apart somewhere
SYMMETRIC_MW = 1.0       # [mW] a power profile "symmetric": P[n] and P[N+1-n] within 1 % of P_max
SPARE_SLOTS = 2          # a flight is "long" (room to hover) from reach time + 2 slots
SIGNIFICANT_PCT = 1.0    # [%] a gain we call significant
PAPER_L = 400.0          # the paper's blocklength for Figs. 2 and 3
PAPER_T = (60.0, 42.0)   # the paper's flight periods in Figs. 2 and 3 [s]
BENCHMARKS = ("poft", "ftp-inf")
LABEL = {"jtpo": "JTPO", "poft": "POFT", "ftp-inf": "FTP-Inf"}
VERDICTS = ("holds", "partly", "does not hold", "not measured")


# ----------------------------------------------------------------------------------
# measurements on case records (shared with compare.figures)
# ----------------------------------------------------------------------------------
def row(case: dict, scheme: str, backend: str) -> dict | None:
    """The case's row of (scheme, backend) with a design, or None."""
    for r in case["rows"]:
        if r["scheme"] == scheme and r["backend"] == backend and r.get("aesr") is not None:
            return r
    return None


def design_row(case: dict, scheme: str) -> dict | None:
    """The scheme's design of the case: NLP (best found) if present, else SCA, else any."""
    for b in ("nlp", "sca"):
        r = row(case, scheme, b)
        if r is not None and r.get("trajectory") is not None:
            return r
    return next((r for r in case["rows"] if r["scheme"] == scheme and r.get("trajectory") is not None), None)


def nearest(cases: list[dict], T: float, L: float) -> dict | None:
    """The case nearest to (T, L): nearest L first (on a log scale), then nearest T."""
    if not cases:
        return None

    def dist_L(c):
        a, b = L_of(c), L
        if math.isinf(a) or math.isinf(b):
            return 0.0 if a == b else math.inf
        return abs(math.log(a / b))

    return min(cases, key=lambda c: (dist_L(c), abs(T_of(c) - T), T_of(c)))


def speeds(case: dict, r: dict) -> np.ndarray:
    """Speed of each move q[n] -> q[n+1] [m/s], N - 1 values."""
    q = np.asarray(r["trajectory"], dtype=float)
    return np.linalg.norm(np.diff(q, axis=0), axis=1) / case["scenario"]["dt"]


def hover_slots(case: dict, r: dict) -> np.ndarray:
    """0-based slots n whose move to slot n + 1 is shorter than HOVER_FRAC v_max dt."""
    return np.flatnonzero(speeds(case, r) < HOVER_FRAC * case["scenario"]["v_max"])


def reach_time(case: dict) -> float:
    """Shortest T [s] at which the UAV can fly q_I -> Bob -> q_F at v_max."""
    s = case["scenario"]
    return (math.dist(s["q_start"], s["bob"]) + math.dist(s["bob"], s["q_end"])) / s["v_max"]


def hover_time(case: dict) -> float:
    """T [s] from which the UAV reaches Bob with ``SPARE_SLOTS`` slots to spare (room to hover)."""
    return reach_time(case) + SPARE_SLOTS * case["scenario"]["dt"]


def max_distance(a: dict, b: dict) -> tuple[float, int]:
    """Largest ||q_a[n] - q_b[n]|| [m] over the slots, and its 0-based slot."""
    d = np.linalg.norm(np.asarray(a["trajectory"]) - np.asarray(b["trajectory"]), axis=1)
    return float(d.max()), int(d.argmax())


def max_power_diff(a: dict, b: dict) -> tuple[float, int]:
    """Largest |P_a[n] - P_b[n]| [mW] over the slots, and its 0-based slot."""
    d = np.abs(np.asarray(a["power"]) - np.asarray(b["power"])) * 1e3
    return float(d.max()), int(d.argmax())


def gain_pct(jtpo: float | None, other: float | None) -> float | None:
    """100 (jtpo - other) / other [%]; None when either is missing or other <= 0."""
    if jtpo is None or other is None or not other > 0:
        return None
    return 100.0 * (jtpo - other) / other


def spearman(x, y) -> float:
    """Spearman rank correlation (average ranks for ties); nan for a constant input."""
    def ranks(v):
        v = np.asarray(v, dtype=float)
        order = np.argsort(v, kind="mergesort")
        rk = np.empty(len(v))
        rk[order] = np.arange(len(v))
        for val in np.unique(v):  # average ranks of ties
            m = v == val
            rk[m] = rk[m].mean()
        return rk

    rx, ry = ranks(x), ranks(y)
    if rx.std() == 0 or ry.std() == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


# ----------------------------------------------------------------------------------
# claims
# ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Claim:
    """One claim of the paper, what we measure for it and whether it holds."""

    where: str      # the paper's figure or section
    claim: str      # the claim in our words
    measured: str   # the number(s) we measure, with the cases
    verdict: str    # one of VERDICTS

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, got {self.verdict!r}")


def _verdict(flags: list[bool]) -> str:
    if not flags:
        return "not measured"
    return "holds" if all(flags) else ("does not hold" if not any(flags) else "partly")


def _range(vals: list[float], unit: str = " %", fmt: str = ".2f") -> str:
    if not vals:
        return "-"
    lo, hi = min(vals), max(vals)
    return f"{lo:{fmt}}{unit}" if math.isclose(lo, hi) else f"{lo:{fmt}} to {hi:{fmt}}{unit}"


def _figure_cases(cases: list[dict]) -> list[dict]:
    """The cases standing in for the paper's Figs. 2-3: the paper's L (or the nearest), every T."""
    if not cases:
        return []
    L = L_of(nearest(cases, PAPER_T[0], PAPER_L))
    return sorted((c for c in cases if L_of(c) == L), key=T_of)


def _span(by_T: dict[float, float], fmt: str, unit: str) -> str:
    """'lo unit (T = a s) to hi unit (T = b s)' over a {T: value} map, or one value if all agree."""
    if not by_T:
        return "-"
    lo = min(by_T, key=lambda T: (by_T[T], T))
    hi = max(by_T, key=lambda T: (by_T[T], -T))
    if len(by_T) == 1 or f"{by_T[lo]:{fmt}}" == f"{by_T[hi]:{fmt}}":
        only = f" (T = {lo:g} s)" if len(by_T) == 1 else " (every T)"
        return f"{by_T[lo]:{fmt}}{unit}{only}"
    return f"{by_T[lo]:{fmt}}{unit} (T = {lo:g} s) to {by_T[hi]:{fmt}}{unit} (T = {hi:g} s)"


def claim_similar_trajectories(cases):
    cs = _figure_cases(cases)
    dist, flags = {}, []
    for c in cs:
        a, b = design_row(c, "jtpo"), design_row(c, "ftp-inf")
        if a and b:
            dist[T_of(c)] = max_distance(a, b)[0]
            flags.append(dist[T_of(c)] <= SIMILAR_M)
    L = fmt_L(L_of(cs[0])) if cs else "-"
    return Claim("Fig. 2", "The JTPO trajectories are similar to the FTP-Inf ones.",
                 f"largest distance between the two at the same slot, L = {L}: {_span(dist, '.1f', ' m')} "
                 f"(similar: <= {SIMILAR_M:g} m)", _verdict(flags))


def claim_long_flight_hovers(cases):
    cs = [c for c in _figure_cases(cases) if T_of(c) >= hover_time(c)]
    n_hover, full_pct, flags = {}, {}, []
    for c in cs:
        r = design_row(c, "jtpo")
        if not r:
            continue
        v = speeds(c, r)
        vmax = c["scenario"]["v_max"]
        h = hover_slots(c, r)
        moving = v >= HOVER_FRAC * vmax
        full = float(np.mean(v[moving] >= FULL_SPEED_FRAC * vmax)) if moving.any() else 0.0
        n_hover[T_of(c)] = h.size
        full_pct[T_of(c)] = 100 * full
        flags.append(h.size > 0 and full >= 0.9)
    t_hover = f"{hover_time(cases[0]):.1f}" if cases else "-"
    meas = (f"JTPO, every T >= {t_hover} s (time to fly q_I -> Bob -> q_F at v_max, plus {SPARE_SLOTS} slots): "
            f"hover slots {_span(n_hover, 'd', '')}; of the other moves, {_span(full_pct, '.0f', ' %')} at >= "
            f"{100 * FULL_SPEED_FRAC:.0f} % of v_max (the rest: the slowing moves into and out of the hover point)"
            if n_hover else "no such T in the run")
    return Claim("Fig. 2, 3(b)", "When T is long enough to reach Bob (T = 60 s in the paper), the UAV flies at "
                 "v_max to a point near Bob, hovers there, and flies on at v_max.", meas, _verdict(flags))


def claim_hover_beyond_bob(cases):
    cs = [c for c in _figure_cases(cases) if T_of(c) >= hover_time(c)]
    beyond, off_axis, flags = {}, {}, []
    for c in cs:
        r = design_row(c, "jtpo")
        h = hover_slots(c, r) if r else np.array([])
        if not h.size:
            continue
        s = c["scenario"]
        at = np.asarray(r["trajectory"])[h].mean(axis=0)
        bob, eve = np.asarray(s["bob"]), np.asarray(s["eve"])
        u = (eve - bob) / np.linalg.norm(eve - bob)
        side = float(np.dot(at - bob, u))
        beyond[T_of(c)] = -side
        d = at - bob
        off_axis[T_of(c)] = float(abs(u[0] * d[1] - u[1] * d[0]))
        flags.append(side < 0)
    meas = (f"JTPO hover point {_span(beyond, '.1f', ' m')} beyond Bob on the far side from Eve, "
            f"{max(off_axis.values()):.1f} m at most off the Eve-Bob line"
            if beyond else "no hovering design in the run")
    return Claim("Fig. 2", "The hover point is near Bob, on the side away from Eve (a trade-off between Bob's "
                 "rate and Eve's).", meas, _verdict(flags))


def claim_farther_from_eve(cases):
    more, flags = {"jtpo": {}, "ftp-inf": {}}, []
    for c in _figure_cases(cases):
        eve = np.asarray(c["scenario"]["eve"])
        mean_d = {}
        for s in ("jtpo", "ftp-inf", "poft"):
            r = design_row(c, s)
            if r:
                mean_d[s] = float(np.linalg.norm(np.asarray(r["trajectory"]) - eve, axis=1).mean())
        if "poft" in mean_d:
            for s in ("jtpo", "ftp-inf"):
                if s in mean_d:
                    more[s][T_of(c)] = mean_d[s] - mean_d["poft"]
                    flags.append(mean_d[s] > mean_d["poft"])
    meas = "; ".join(f"{LABEL[s]} {_span(v, '+.1f', ' m')}" for s, v in more.items() if v)
    return Claim("Fig. 2", "The JTPO and FTP-Inf trajectories stay farther from Eve than POFT's line-segment "
                 "trajectory.", "mean distance to Eve over the slots, minus POFT's: " + (meas or "-"),
                 _verdict(flags))


def claim_short_flight_no_hover(cases):
    cs = [c for c in _figure_cases(cases) if T_of(c) < reach_time(c)]
    meas, flags = [], []
    for c in cs:
        r = design_row(c, "jtpo")
        if not r:
            continue
        v = speeds(c, r)
        vmax = c["scenario"]["v_max"]
        db = float(np.linalg.norm(np.asarray(r["trajectory"]) - np.asarray(c["scenario"]["bob"]), axis=1).min())
        meas.append(f"T = {T_of(c):g} s: slowest move {v.min():.2f} m/s (v_max {vmax:g}), closest to Bob {db:.1f} m")
        flags.append(v.min() >= FULL_SPEED_FRAC * vmax and db > 1.0)
    t_reach = f"{reach_time(cases[0]):.1f}" if cases else "-"
    return Claim("Fig. 2, 3(d)", "When T is too short to reach Bob (T = 42 s in the paper), the UAV flies at v_max "
                 "all the way, on a curve towards Bob, without hovering.",
                 f"JTPO, every T < {t_reach} s: " + ("; ".join(meas) or "no such T in the run"), _verdict(flags))


def claim_power_symmetric(cases):
    worst, flags, asym = {}, [], {}
    for c in _figure_cases(cases):
        for s in ("jtpo", "poft", "ftp-inf"):
            r = design_row(c, s)
            if r and r.get("power") is not None:
                P = np.asarray(r["power"]) * 1e3
                d = float(np.abs(P - P[::-1]).max())
                worst[s] = max(worst.get(s, 0.0), d)
                flags.append(d <= SYMMETRIC_MW)
                if d > SYMMETRIC_MW:
                    asym.setdefault(s, []).append(f"{T_of(c):g}")
    tail = ("; not symmetric: " + "; ".join(f"{k} at T = {', '.join(v)} s" for k, v in asym.items())) if asym else ""
    return Claim("Fig. 3(a), (c)", "The power profiles are symmetric in time (slot n and slot N + 1 - n).",
                 "largest |P[n] - P[N+1-n]| over the T of the run: "
                 + ", ".join(f"{k} {v:.2f} mW" for k, v in worst.items()) + f" (symmetric: <= {SYMMETRIC_MW:g} mW)"
                 + tail, _verdict(flags))


def claim_power_differs(cases):
    dp, dq, flags = {}, {}, []
    for c in _figure_cases(cases):
        a, b = design_row(c, "jtpo"), design_row(c, "ftp-inf")
        if a and b:
            dp[T_of(c)] = max_power_diff(a, b)[0]
            dq[T_of(c)] = max_distance(a, b)[0]
            flags.append(dp[T_of(c)] >= DIFFERENT_MW)
    meas = (f"largest |P_JTPO[n] - P_FTP-Inf[n]|: {_span(dp, '.0f', ' mW')}, while the trajectories stay within "
            f"{max(dq.values()):.1f} m (quite different: >= {DIFFERENT_MW:g} mW)" if dp else "-")
    return Claim("Fig. 3(a), (c)", "JTPO's power is quite different from FTP-Inf's although their trajectories "
                 "are similar.", meas, _verdict(flags))


def claim_start_later(cases):
    first, flags = {}, []
    for c in _figure_cases(cases):
        f = {}
        for s in ("jtpo", "poft", "ftp-inf"):
            r = design_row(c, s)
            if r and r.get("active_first") is not None:
                f[s] = r["active_first"] + 1
                first.setdefault(s, {})[T_of(c)] = f[s]
        if "ftp-inf" in f and len(f) > 1:
            flags.append(all(v > f["ftp-inf"] for k, v in f.items() if k != "ftp-inf"))
    meas = "first transmitting slot (1-based): " + "; ".join(
        f"{LABEL[s]} {_span(v, 'd', '')}" for s, v in first.items())
    return Claim("Fig. 3(a), (c)", "JTPO and POFT start transmitting later than FTP-Inf (the finite-blocklength "
                 "penalty makes a positive rate harder to reach).", meas, _verdict(flags))


def claim_power_follows_bob(cases):
    rho, flags = {}, []
    for c in _figure_cases(cases):
        bob = np.asarray(c["scenario"]["bob"])
        for s in ("jtpo", "poft", "ftp-inf"):
            r = design_row(c, s)
            if r and r.get("power") is not None:
                d = np.linalg.norm(np.asarray(r["trajectory"]) - bob, axis=1)
                x = spearman(r["power"], d)
                if math.isfinite(x):
                    rho.setdefault(s, []).append(x)
                    flags.append(x < 0)
    return Claim("Fig. 3(a), (c)", "Every scheme transmits more power when the UAV is closer to Bob.",
                 "Spearman correlation of P[n] with the distance to Bob, over the T of the run: "
                 + ", ".join(f"{k} {_range(v, '', '.2f')}" for k, v in rho.items()) + " (negative: the claim)",
                 _verdict(flags))


def gains(cases: list[dict], bench: str, backend: str) -> dict[tuple[float, float], float]:
    """{(T, L): gain of JTPO over ``bench`` [%]} for one backend."""
    out = {}
    for c in cases:
        a, b = row(c, "jtpo", backend), row(c, bench, backend)
        g = gain_pct(a and a["aesr"], b and b["aesr"])
        if g is not None:
            out[T_of(c), L_of(c)] = g
    return out


def backends_in(cases) -> list[str]:
    """The backends with a design in ``cases``: nlp, sca, then any other (e.g. a global one) by name."""
    found = {r["backend"] for c in cases for r in c["rows"] if r.get("aesr") is not None}
    return [b for b in ("nlp", "sca") if b in found] + sorted(found - {"nlp", "sca"})


def claim_outperforms(cases, bench):
    meas, flags = [], []
    for b in backends_in(cases):
        g = gains(cases, bench, b)
        for L in sorted({k[1] for k in g}):
            vals = [v for k, v in g.items() if k[1] == L]
            meas.append(f"{b.upper()} L = {fmt_L(L)}: {_range(vals)}")
        flags += [v > 0 for v in g.values()]
    why = "the blocklength in the design" if bench == "ftp-inf" else "the trajectory optimisation"
    n_bad = sum(not f for f in flags)
    return Claim("Fig. 4", f"JTPO achieves a higher AESR than {LABEL[bench]} at every T and L "
                 f"(thanks to {why}).", "gain over T: " + "; ".join(meas)
                 + (f"; {n_bad} of {len(flags)} cases not above" if n_bad else ""), _verdict(flags))


def claim_significant(cases):
    meas, flags = [], []
    for bench in BENCHMARKS:
        for b in backends_in(cases):
            g = gains(cases, bench, b)
            if g:
                big = sorted(k for k, v in g.items() if v >= SIGNIFICANT_PCT)
                Ts = sorted({T for T, _ in big})
                where = f" (T = {', '.join(f'{T:g}' for T in Ts)} s)" if big and len(Ts) <= 4 else ""
                meas.append(f"over {LABEL[bench]} ({b.upper()}): {len(big)} of {len(g)} cases{where}")
                flags += [v >= SIGNIFICANT_PCT for v in g.values()]
    # which gains a solver's shortfall could explain: JTPO's certified gap is the most it can be below optimum
    cg = [r["certified_gap"] for c in cases for r in c["rows"]
          if r["scheme"] == "jtpo" and r["backend"] == "nlp" and r.get("certified_gap") is not None]
    tail = f"; JTPO (NLP) is within {max(cg):.2f} % of the certified bound in every case" if cg else ""
    return Claim("Sec. V (Conclusions)", "JTPO is *significantly* better than both benchmarks.",
                 f"cases with a gain >= {SIGNIFICANT_PCT:g} %: " + "; ".join(meas) + tail, _verdict(flags))


def claim_rises_with(cases, axis):
    """AESR of every scheme rises with T (axis 'T', at each L) or with L (axis 'L', at each T)."""
    n_ok = n = 0
    bad = []
    for b in backends_in(cases):
        for s in ("jtpo", "poft", "ftp-inf"):
            pts = {}
            for c in cases:
                r = row(c, s, b)
                if r is not None:
                    pts[T_of(c), L_of(c)] = r["aesr"]
            fixed_vals = sorted({k[1 if axis == "T" else 0] for k in pts})
            for f in fixed_vals:
                seq = sorted((k[0 if axis == "T" else 1], v) for k, v in pts.items() if k[1 if axis == "T" else 0] == f)
                for (x0, v0), (x1, v1) in zip(seq, seq[1:]):
                    n += 1
                    if v1 > v0:
                        n_ok += 1
                    else:
                        bad.append(f"{s} {b.upper()} {'L' if axis == 'T' else 'T'} = {f:g}: {x0:g} -> {x1:g}")
    if axis == "T":
        text = "The AESR of every scheme rises with T (longer hovering)."
    else:
        text = "The AESR of every scheme rises with L (smaller finite-blocklength penalty, eq. (4))."
    meas = f"{n_ok} of {n} consecutive pairs of {axis} rise" + (f"; not: {', '.join(bad[:5])}" if bad else "")
    verdict = "not measured" if n == 0 else ("holds" if n_ok == n else ("does not hold" if n_ok == 0 else "partly"))
    return Claim("Fig. 4", text, meas, verdict)


def claim_ftpinf_gap_shrinks_with_L(cases):
    meas, flags = [], []
    for b in backends_in(cases):
        g = gains(cases, "ftp-inf", b)
        Ls = sorted({k[1] for k in g})
        if len(Ls) < 2:
            continue
        med = {L: float(np.median([v for k, v in g.items() if k[1] == L])) for L in Ls}
        meas.append(f"{b.upper()} median gain " + ", ".join(f"L = {fmt_L(L)}: {v:.2f} %" for L, v in med.items()))
        flags.append(all(med[x] > med[y] for x, y in zip(Ls, Ls[1:])))
    return Claim("Fig. 4 (our reading)", "Designing for the finite blocklength matters more the shorter the block: "
                 "JTPO's gain over FTP-Inf shrinks as L grows.", "; ".join(meas) or "needs two L values in the run",
                 _verdict(flags))


def claim_blocklength_effect(cases):
    Ls = sorted({L_of(c) for c in cases})
    dq, dp, flags = {}, {}, []
    if len(Ls) >= 2:
        for T in sorted({T_of(c) for c in cases}):
            des = {L_of(c): design_row(c, "jtpo") for c in cases if T_of(c) == T}
            des = {L: r for L, r in des.items() if r is not None}
            if len(des) < 2:
                continue
            pairs = [(a, b) for a in des for b in des if a < b]
            dq[T] = max(max_distance(des[a], des[b])[0] for a, b in pairs)
            dp[T] = max(max_power_diff(des[a], des[b])[0] for a, b in pairs)
            flags.append(dq[T] <= SIMILAR_M and dp[T] >= DIFFERENT_MW)
    text = (f"JTPO designs for L = {', '.join(fmt_L(L) for L in Ls)} at the same T: trajectories at most "
            f"{_span(dq, '.1f', ' m')} apart, powers up to {_span(dp, '.0f', ' mW')} apart (fig5)"
            if dq else "needs two L values in the run")
    return Claim("Fig. 3 (our reading)", "The blocklength changes the power much more than the trajectory "
                 "(JTPO vs FTP-Inf: similar paths, different powers; the same between finite L).",
                 text, _verdict(flags))


def claims(cases: list[dict]) -> list[Claim]:
    """Every claim of Section IV measured on ``cases`` (the harness's case records)."""
    cases = [c for c in cases if c.get("rows")]
    if not cases:
        return []
    return [claim_similar_trajectories(cases), claim_long_flight_hovers(cases), claim_hover_beyond_bob(cases),
            claim_farther_from_eve(cases), claim_short_flight_no_hover(cases), claim_power_symmetric(cases),
            claim_power_differs(cases), claim_start_later(cases), claim_power_follows_bob(cases),
            claim_outperforms(cases, "ftp-inf"), claim_outperforms(cases, "poft"), claim_significant(cases),
            claim_rises_with(cases, "T"), claim_rises_with(cases, "L"), claim_ftpinf_gap_shrinks_with_L(cases),
            claim_blocklength_effect(cases)]


def gains_table(cases: list[dict]) -> str:
    """Markdown table: JTPO's gain over each benchmark per T and L, one column per backend."""
    bks = backends_in(cases)
    g = {(bench, b): gains(cases, bench, b) for bench in BENCHMARKS for b in bks}
    cols = [col for col, values in g.items() if values]   # the global backend solves JTPO only
    keys = sorted({k for d in g.values() for k in d}, key=lambda k: (k[1], k[0]))
    head = ["T [s]", "L"] + [f"vs {bench} {b.upper()} [%]" for bench, b in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k in keys:
        cells = [f"{k[0]:g}", fmt_L(k[1])] + ["-" if k not in g[col] else f"{g[col][k]:.2f}" for col in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown(doc: dict, source: str = "results/gap.json", heading: str = "## Against the paper") -> str:
    """README-ready markdown for one study (``doc`` = the parsed gap.json, read from ``source``)."""
    cases = doc.get("cases", [])
    study = doc.get("study") or doc.get("provenance") or {}   # "provenance": a gap.json of an older harness
    cl = claims(cases)
    Ts = sorted({T_of(c) for c in cases})
    Ls = sorted({L_of(c) for c in cases})
    out = [heading, "",
           f"Generated by `compare/report.py` from `{source}` "
           f"(`{study.get('command', '?').strip()}`, "
           f"{study.get('starts', '?')} NLP starts; T = {', '.join(f'{t:g}' for t in Ts)} s, "
           f"L = {', '.join(fmt_L(L) for L in Ls)}). Each claim of the paper's Section IV in our words, what we "
           "measure for it and whether it holds. The trajectory and power claims (Figs. 2, 3) use each scheme's "
           "NLP design (the best found; SCA where there is none) at "
           f"L = {fmt_L(L_of(nearest(cases, PAPER_T[0], PAPER_L))) if cases else '-'} and every T; a hover slot "
           f"moves less than {100 * HOVER_FRAC:g} % of v_max dt. The AESR claims (Fig. 4) compare schemes within "
           "one backend. The paper gives no numbers, only figures, so a verdict says whether the shape of the "
           "claim holds in our data; the thresholds that decide it are named in each row.", "",
           _tally(cl), "",
           "| where | claim | measured | verdict |", "|---|---|---|---|"]
    cell = lambda t: t.replace("|", "\\|")  # noqa: E731  (a bar inside a cell would end it)
    out += [f"| {cell(c.where)} | {cell(c.claim)} | {cell(c.measured)} | **{c.verdict}** |" for c in cl]
    out += ["", "JTPO's AESR gain over each benchmark, 100 (AESR_JTPO - AESR_bench) / AESR_bench, same backend:", "",
            gains_table(cases).rstrip("\n"), ""]
    return "\n".join(out) + "\n"


def _tally(cl: list[Claim]) -> str:
    """One sentence: how many claims hold, and which do not fully."""
    n = {v: sum(c.verdict == v for c in cl) for v in VERDICTS}
    plural = {"holds": "hold", "partly": "hold partly", "does not hold": "do not hold", "not measured": "not measured"}
    head = f"Of {len(cl)} claims, " + ", ".join(f"{n[v]} {plural[v]}" for v in VERDICTS if n[v]) + "."
    other = [f"{c.claim.rstrip('.')} ({c.verdict})" for c in cl if c.verdict != "holds"]
    return head + (" Not fully: " + "; ".join(other) + "." if other else "")


def write(out: Path, doc: dict) -> Path:
    """Write ``out/against_paper.md`` for the study ``doc``; returns its path."""
    path = Path(out) / "against_paper.md"
    atomic_write(path, markdown(doc, source=_shown(Path(out) / "gap.json")))
    return path


def _shown(path: Path) -> str:
    """``path`` relative to the working directory when it is inside it (README-ready), else as is."""
    try:
        return path.resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return path.as_posix()


def replace_section(readme: str, section: str, heading: str = "## Against the paper") -> str:
    """``readme`` with the section under ``heading`` replaced by ``section`` (appended if absent)."""
    pat = re.compile(rf"^{re.escape(heading)}\s*$.*?(?=^## |\Z)", re.M | re.S)
    if pat.search(readme):
        return pat.sub(lambda m: section.rstrip("\n") + "\n\n", readme, count=1)
    return readme.rstrip("\n") + "\n\n" + section


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m compare.report", description=__doc__.split("\n\n")[0])
    p.add_argument("dir", help="a study's output directory (holds gap.json)")
    p.add_argument("--readme", default=None, help="also replace this README's '## Against the paper' section")
    args = p.parse_args(argv)
    src = Path(args.dir) / "gap.json"
    if not src.is_file():
        p.error(f"{src}: no such file; run python -m compare.gap --out {args.dir} first")
    doc = json.loads(src.read_text())
    path = write(Path(args.dir), doc)
    print(f"wrote {path}")
    if args.readme:
        readme = Path(args.readme)
        readme.write_text(replace_section(readme.read_text(), markdown(doc, source=_shown(src))))
        print(f"replaced '## Against the paper' in {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
