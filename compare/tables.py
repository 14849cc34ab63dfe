"""The tables of a study, as markdown (``gap.md``) and for the terminal.

``gap.md`` opens with the answer (per L, each method's JTPO distance from the certified
optimum, median and worst), then one table of every JTPO case, one of the benchmarks
(POFT, FTP-Inf) and, with ``--geometries``, the random scenarios. Every gap column says
what it is measured against. No timing appears in a table: a rerun that reproduces the
numbers reproduces the file (timings go to the run file, see :mod:`compare.io`).
"""

from __future__ import annotations

from nlpsec import Scenario
from nlpsec.scenario import FIELD_UNITS

from .records import (BOUND_SOURCES, NO_DESIGN_GAP, ZERO_OPTIMUM, answer_stats, bound_source, case_bound,
                      certified_gap, fmt_L, gap_pct, geometry_stats, sorted_cases)
from .sampler import GEOMETRY_MAX_N, SAMPLER_RANGES

BACKEND_NAME = {"nlp": "NLP", "sca": "SCA", "global": "global"}
SCHEME_NAME = {"jtpo": "JTPO", "poft": "POFT", "ftp-inf": "FTP-Inf"}
#: What each status means (nlpsec.solution.STATUSES), for the note under the tables.
STATUS_MEANING = {
    "optimal": "certified within the global backend's tolerance of the global optimum",
    "local_optimum": "a local method converged (Ipopt's KKT point, Algorithm 1's stopping rule); "
                     "nothing is known about the global optimum",
    "inaccurate": "converged to a looser, acceptable tolerance",
    "max_iter": "an iteration or work limit ended the run",
    "time_limit": "the clock ended the run (may differ between machines)",
    "infeasible": "no feasible design returned",
    "solver_error": "the solver failed",
}


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _name(backend: str) -> str:
    return BACKEND_NAME.get(backend, backend)


def markdown_table(head, rows) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def aligned_table(head, rows) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    fmt = lambda r: "  ".join(c.rjust(w) for c, w in zip(r, widths))  # noqa: E731
    return "\n".join([fmt(head), fmt(["-" * w for w in widths])] + [fmt(r) for r in rows])


# ----------------------------------------------------------------------------------
# the answer
# ----------------------------------------------------------------------------------
def answer_rows(cases: list[dict], backends) -> tuple[list[str], list[list[str]]]:
    """Per L: each backend's JTPO certified gap (median, worst) [%]; without a bound,
    the SCA's gap below the NLP instead."""
    stats = answer_stats(cases)
    certified = [b for b in backends if any(b in s["certified"] for s in stats)]
    head = ["L", "cases"]
    for b in certified:
        head += [f"{_name(b)} median [%]", f"{_name(b)} worst [%]"]
    with_sca_gap = not certified and any(s["sca_below_nlp"] for s in stats)
    if with_sca_gap:
        head += ["SCA below NLP median [%]", "worst [%]"]
    rows = []
    for s in stats:
        line = [fmt_L(s["L"]), str(s["cases"])]
        for b in certified:
            st = s["certified"].get(b)
            line += [_fmt(st and st["median_pct"], ".3f"), _fmt(st and st["worst_pct"], ".3f")]
        if with_sca_gap:
            st = s["sca_below_nlp"]
            line += [_fmt(st and st["median_pct"], ".3f"), _fmt(st and st["worst_pct"], ".3f")]
        rows.append(line)
    return head, rows


def _bound_from_sentence(cases: list[dict]) -> str:
    counts: dict[str, int] = {}
    for c in cases:
        src = bound_source(c)
        if src is not None:
            counts[src] = counts.get(src, 0) + 1
    if not counts:
        return ""
    parts = [f"{BOUND_SOURCES[k]} on {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])]
    return f"The tightest bound is {' and '.join(parts)} of the {len(cases)} cases."


def answer_markdown(cases: list[dict], backends) -> list[str]:
    head, rows = answer_rows(cases, backends)
    if len(head) <= 2:
        return []
    if any("median" in h and "SCA below NLP" not in h for h in head):
        intro = ("How far each method's JTPO design is from the global optimum of (7), at most: "
                 "(bound - AESR) / bound in %, median and worst over the flight periods T of each L.")
    else:
        intro = ("No certified bound in this run (--no-bound, no global backend): the SCA's gap below the NLP, "
                 "(AESR_nlp - AESR_sca) / AESR_nlp in %, median and worst over the T of each L.")
    return ["## The answer", "", intro, "", markdown_table(head, rows).rstrip("\n"), "",
            _bound_from_sentence(cases)]


# ----------------------------------------------------------------------------------
# every case
# ----------------------------------------------------------------------------------
def _bound_cell(case: dict) -> str:
    src = bound_source(case)
    if src is None:
        return "-"
    status = (case.get("bound") or {}).get("status")
    note = f" ({status})" if src == "upper_bound" and status not in (None, "optimal") else ""
    return ("global" if src == "global" else "upper_bound") + note


def case_table(cases: list[dict], schemes, backends, *, benchmarks: bool) -> tuple[list[str], list[list[str]]]:
    """One row per case and scheme: the AESRs, the bound and where it is from, each
    backend's gap below the bound, the SCA's gap below the NLP, the NLP's local optima,
    the SCA's iterations, and each backend's status. ``benchmarks``: the POFT and
    FTP-Inf rows (their gap is to the joint problem's optimum), else the JTPO rows."""
    schemes = [s for s in schemes if (s != "jtpo") == benchmarks]
    backends = [b for b in backends if not (benchmarks and b == "global")]
    with_bound = any(case_bound(c) is not None for c in cases)
    ref = "JTPO bound" if benchmarks else "bound"
    head = ["T [s]", "L"] + (["scheme"] if benchmarks else []) + [f"AESR {_name(b)}" for b in backends]
    if with_bound:
        head += ["bound", "bound from"] + [f"{_name(b)} below {ref} [%]" for b in backends]
    both = {"nlp", "sca"} <= set(backends)
    if both:
        head += ["SCA below NLP [%]"]
    if "nlp" in backends:
        head += ["NLP local optima (starts at best)"]
    if "sca" in backends:
        head += ["SCA iterations"]
    head += [f"status {_name(b)}" for b in backends]
    rows = []
    for case in sorted_cases(cases):
        s = case["scenario"]
        bound = case_bound(case)
        for scheme in schemes:
            by = {r["backend"]: r for r in case["rows"] if r["scheme"] == scheme}
            rs = [by.get(b) for b in backends]
            if not any(rs):
                continue
            line = [f"{s['T']:g}", fmt_L(float(s["L"]))] + ([SCHEME_NAME.get(scheme, scheme)] if benchmarks else [])
            line += ["-" if r is None or r["aesr"] is None else f"{r['aesr']:.5f}" for r in rs]
            if with_bound:
                line += [_fmt(bound, ".5f"), _bound_cell(case)]
                line += [_fmt(None if r is None else certified_gap(bound, r["aesr"]), ".3f") for r in rs]
            if both:
                line.append(_fmt(gap_pct((by.get("nlp") or {}).get("aesr"), (by.get("sca") or {}).get("aesr")),
                                 ".3f"))
            if "nlp" in backends:
                r = by.get("nlp")
                line.append("-" if r is None or r["n_local_optima"] is None
                            else f"{r['n_local_optima']} ({r['best_hits']}/{len(r['starts'])})")
            if "sca" in backends:
                r = by.get("sca")
                line.append("-" if r is None else str(r["iterations"]))
            line += ["-" if r is None else r["status"] for r in rs]
            rows.append(line)
    return head, rows


def _status_note(cases: list[dict]) -> str:
    seen = sorted({r["status"] for c in cases for r in c["rows"]}, key=list(STATUS_MEANING).index)
    return "Statuses: " + "; ".join(f"`{s}`: {STATUS_MEANING[s]}" for s in seen if s in STATUS_MEANING) + "."


# ----------------------------------------------------------------------------------
# gap.md
# ----------------------------------------------------------------------------------
def _study_line(study: dict) -> str:
    Ts = ", ".join(f"{t:g}" for t in study["T"])
    Ls = ", ".join(str(v) if isinstance(v, str) else f"{v:g}" for v in study["L"])
    line = (f"`{study['command']}`: T = {Ts} s; L = {Ls}; schemes {' '.join(study['schemes'])}; backends "
            f"{' '.join(study['backends'])}; {study['starts']} NLP starts, seed {study['seed']}. "
            "AESR in bits/channel use.")
    changed = _changed_fields(study.get("base"))
    return line + (f" The scenario is the paper's with {changed}." if changed else "")


def _changed_fields(base: dict | None) -> str:
    """The fields of the study's scenario (``Scenario.to_dict`` form) other than T and L
    that differ from the paper's, with their units, as text ('' where none does)."""
    if not base:
        return ""
    mine, paper = Scenario.from_dict(base).to_dict(), Scenario.paper().to_dict()
    words = []
    for name, value in mine.items():
        if name in ("T", "L") or value == paper[name]:
            continue
        text = ("P_max / 2" if value is None else f"({value[0]:.10g}, {value[1]:.10g})" if isinstance(value, list)
                else f"{value:.10g}")
        unit = FIELD_UNITS[name] if value is not None else ""
        words.append(f"{name} = {text}" + (f" {unit}" if unit else ""))
    return ", ".join(words)


def _definitions(with_bound: bool) -> list[str]:
    lines = ["**SCA below NLP** = (AESR_nlp - AESR_sca) / AESR_nlp in %, same scheme."]
    if with_bound:
        lines.insert(0, "**bound**: the tightest certified upper bound on the optimal AESR of the joint problem (7) "
                        "that this run has for the case: the smaller of nlpsec.upper_bound and the global backend's "
                        "certificate (`Solution.upper_bound`); **bound from** says which. No feasible design beats "
                        "it, so **below bound** = (bound - AESR) / bound in % is at most how far a design is from "
                        "the global optimum.")
    return [" ".join(lines)]


def gap_markdown(study: dict, cases: list[dict], geo_cases: list[dict]) -> str:
    """The whole of ``gap.md``: the study's (T, L) ``cases`` and its random ``geo_cases``."""
    schemes, backends = study["schemes"], study["backends"]
    with_bound = any(case_bound(c) is not None for c in cases)
    md = ["# SCA and NLP against the certified optimum", "", _study_line(study), ""]
    md += _definitions(with_bound) + [""]
    answer = answer_markdown(cases, backends)
    if answer:
        md += answer + [""]
    if "jtpo" in schemes and cases:
        head, rows = case_table(cases, schemes, backends, benchmarks=False)
        md += ["## JTPO, every case", "", markdown_table(head, rows).rstrip("\n"), ""]
    if set(schemes) - {"jtpo"} and cases:
        head, rows = case_table(cases, schemes, backends, benchmarks=True)
        md += ["## POFT and FTP-Inf: their gap is to the joint problem's optimum", "",
               "POFT (power only, on the line-segment trajectory) and FTP-Inf (JTPO designed for L = inf) are the "
               "paper's benchmarks. **below JTPO bound** is measured against the joint problem's bound, the same as "
               "the JTPO rows', so it counts what the scheme gives up by design as well as what its solver misses.",
               "", markdown_table(head, rows).rstrip("\n"), ""]
    stats = geometry_stats(geo_cases)
    if stats:
        md += geometry_markdown(stats)
    if cases or geo_cases:
        md += [_status_note(cases + geo_cases), ""]
    return "\n".join(md).rstrip("\n") + "\n"


def geometry_markdown(stats: dict) -> list[str]:
    """The random-scenario section of ``gap.md``: how they are drawn, the zero-optimum
    ones apart, each backend's distance from the certified optimum over the others."""
    md = [f"## Random scenarios ({stats['count']}, jtpo)", "",
          "Each draws its geometry and radio parameters (`compare/sampler.py`; draws with more than "
          f"{GEOMETRY_MAX_N} slots are redrawn, so the sample leans to short flights, fast UAVs and long slots):", "",
          "| field | drawn from |", "|---|---|"]
    md += [f"| {field} | {text} |" for field, text in (stats.get("sampler") or SAMPLER_RANGES).items()]
    md += ["", f"{stats['zero_optimum']} of {stats['count']} have optimum 0 (certified bound <= {ZERO_OPTIMUM:g}): "
           f"no design has a positive rate, and they are left out below; the statistics are over the "
           f"{stats['positive']} others" + (f" ({stats['no_bound']} had no bound)" if stats.get("no_bound") else "")
           + ".", ""]
    md += ["| backend | below bound: median [%] | 95th pct [%] | worst [%] | within 0.1 % | within 1 % |",
           "|---|---|---|---|---|---|"]
    for backend in sorted(k[len("certified_gap_"):] for k in stats if k.startswith("certified_gap_")):
        cg = stats[f"certified_gap_{backend}"]
        md.append(f"| {_name(backend)} | {cg['median_pct']:.3f} | {cg['p95_pct']:.3f} | {cg['worst_pct']:.3f} | "
                  f"{100 * cg['within_0.1pct']:.1f} % | {100 * cg['within_1pct']:.1f} % |")
    md += ["", f"A backend that returned no design counts {NO_DESIGN_GAP:g} %."]
    if "median_pct" in stats:
        md += ["", "| SCA below NLP: mean [%] | median [%] | 95th pct [%] | worst [%] | SCA within 0.1 % of NLP |",
               "|---|---|---|---|---|",
               f"| {stats['mean_pct']:.3f} | {stats['median_pct']:.3f} | {stats['p95_pct']:.3f} | "
               f"{stats['worst_pct']:.3f} | {100 * stats['within_0.1pct']:.1f} % |"]
    if stats.get("global_optimal") is not None:
        md += ["", f"The global backend certified its design (status optimal) on "
               f"{100 * stats['global_optimal']:.1f} % of the {stats['count']} scenarios."]
    return md + [""]
