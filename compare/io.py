"""Writing a study: ``gap.csv``, ``gap.json``, ``gap.md`` and the provenance record.

Every file is written atomically (:func:`atomic_write`: a temporary file, then a rename),
so a reader, or a run killed mid-write, never sees half a file.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import nlpsec

from .records import (ZERO_OPTIMUM, add_gaps, case_bound, certified_gap, fmt_L, geometry_stats,
                      sorted_cases)
from .sampler import GEOMETRY_BOX, GEOMETRY_EXTRA_T, GEOMETRY_MAX_N

CSV_COLUMNS = [
    "T", "L", "scheme", "backend", "aesr", "gap_pct", "upper_bound", "certified_gap", "status", "message", "iterations",
    "wall_time", "n_local_optima", "best_hits", "starts", "active_first", "active_last",
]


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; results are for reading
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def json_default(obj):
    """``json.dumps``'s ``default``: numpy scalars as Python numbers."""
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _cell(value, fmt: str) -> str:
    return "" if value is None else format(value, fmt)


def csv_text(cases: list[dict]) -> str:
    """``gap.csv``: one line per row of every case, cases by (T, L)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for case in sorted_cases(cases):
        s = case["scenario"]
        for r in case["rows"]:
            w.writerow({
                "T": f"{s['T']:g}", "L": fmt_L(float(s["L"])), "scheme": r["scheme"], "backend": r["backend"],
                "aesr": _cell(r["aesr"], ".8f"), "gap_pct": _cell(r.get("gap_pct"), ".4f"),
                "upper_bound": _cell(r.get("upper_bound"), ".8f"),
                "certified_gap": _cell(r.get("certified_gap"), ".4f"),
                "status": r["status"], "message": r["message"], "iterations": r["iterations"],
                "wall_time": f"{r['wall_time']:.3f}",
                "n_local_optima": _cell(r["n_local_optima"], ""), "best_hits": _cell(r["best_hits"], ""),
                "starts": len(r["starts"]),
                "active_first": _cell(r["active_first"], ""), "active_last": _cell(r["active_last"], ""),
            })
    return buf.getvalue()


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def summary_head(cases: list[dict], backends) -> list[str]:
    """The summary table's column heads (see :func:`summary_rows`)."""
    head = ["T [s]", "L", "scheme"] + [f"AESR {b}" for b in backends]
    if {"nlp", "sca"} <= set(backends):
        head += ["gap [%]"]
    if any(c.get("bound") for c in cases):
        head += ["bound"] + [f"cert. gap {b} [%]" for b in backends]
    head += [f"time {b} [s]" for b in backends]
    if "nlp" in backends:
        head += ["NLP optima (best hits)"]
    if "sca" in backends:
        head += ["SCA it"]
    return head + ["status"]


def summary_line(case: dict, scheme: str, backends, with_bound: bool) -> list[str] | None:
    """One line of the summary table: a case's scheme over the backends (None if no row)."""
    s = case["scenario"]
    by = {(r["scheme"], r["backend"]): r for r in case["rows"]}
    rs = [by.get((scheme, b)) for b in backends]
    if not any(rs):
        return None
    line = [f"{s['T']:g}", fmt_L(float(s["L"])), scheme]
    line += ["-" if r is None or r["aesr"] is None else f"{r['aesr']:.5f}" for r in rs]
    if {"nlp", "sca"} <= set(backends):
        line.append(_fmt(by.get((scheme, "nlp"), {}).get("gap_pct"), ".3f"))
    if with_bound:
        bound = case_bound(case)
        line.append(_fmt(bound, ".5f"))
        line += [_fmt(None if r is None else certified_gap(bound, r["aesr"]), ".3f") for r in rs]
    line += ["-" if r is None else f"{r['wall_time']:.2f}" for r in rs]
    if "nlp" in backends:
        r = by.get((scheme, "nlp"))
        line.append("-" if r is None or r["n_local_optima"] is None
                    else f"{r['n_local_optima']} ({r['best_hits']}/{len(r['starts'])})")
    if "sca" in backends:
        r = by.get((scheme, "sca"))
        line.append("-" if r is None else str(r["iterations"]))
    statuses = {r["status"] for r in rs if r is not None}
    if with_bound and (case.get("bound") or {}).get("status", "optimal") != "optimal":
        statuses.add(f"bound:{case['bound']['status']}")
    line.append(" ".join(sorted(statuses)))
    return line


def summary_rows(cases: list[dict], schemes, backends) -> tuple[list[str], list[list[str]]]:
    """The summary table: one row per case and scheme."""
    with_bound = any(c.get("bound") for c in cases)
    rows = [line for case in sorted_cases(cases) for scheme in schemes
            for line in [summary_line(case, scheme, backends, with_bound)] if line is not None]
    return summary_head(cases, backends), rows


def markdown_table(head, rows) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def aligned_table(head, rows) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    fmt = lambda r: "  ".join(c.rjust(w) for c, w in zip(r, widths))  # noqa: E731
    return "\n".join([fmt(head), fmt(["-" * w for w in widths])] + [fmt(r) for r in rows])


def provenance(command: str, settings: dict, scenarios: list[dict]) -> dict:
    """What produced a study: the command, its ``settings`` (seed, starts, schemes,
    backends, bound), the git commit, Python, the platform, the solvers' versions."""
    import casadi
    import clarabel
    import cvxpy
    import scipy

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).resolve().parent, timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {
        "command": command, **settings,
        "git_commit": commit, "python": platform.python_version(), "platform": platform.platform(),
        "versions": {"nlpsec": nlpsec.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
                     "casadi": casadi.__version__, "cvxpy": cvxpy.__version__,
                     "clarabel": getattr(clarabel, "__version__", "unknown")},
        "scenarios": scenarios,
    }


def command_line() -> str:
    """This process's command line as ``python -m compare.gap ...``."""
    return "python -m compare.gap " + " ".join(sys.argv[1:])


def geometry_markdown(stats: dict) -> list[str]:
    """The random-geometry section of ``gap.md``."""
    md = ["", f"## Random geometries ({stats['count']} scenarios: Bob, Eve, q_start, q_end uniform in "
          f"x in [{GEOMETRY_BOX[0]:g}, {GEOMETRY_BOX[1]:g}] m, y in [{GEOMETRY_BOX[2]:g}, {GEOMETRY_BOX[3]:g}] m, "
          f"T from the shortest flight to {GEOMETRY_EXTRA_T:g} s longer (N <= {GEOMETRY_MAX_N}), "
          f"L in {{100, 400, 1000}}; jtpo)", "",
          f"{stats['zero_optimum']} of {stats['count']} have optimum 0 (certified bound <= {ZERO_OPTIMUM:g}); "
          f"the statistics below are over the {stats['positive']} others.", ""]
    if "median_pct" in stats:
        md += ["| NLP-SCA gap: mean [%] | median [%] | 95th pct [%] | worst [%] | SCA within 0.1 % of NLP |",
               "|---|---|---|---|---|",
               f"| {stats['mean_pct']:.3f} | {stats['median_pct']:.3f} | {stats['p95_pct']:.3f} | "
               f"{stats['worst_pct']:.3f} | {100 * stats['within_0.1pct']:.0f} % |", ""]
    md += ["| backend | certified gap median [%] | 95th pct [%] | worst [%] | within 0.1 % | within 1 % "
           "| time median [s] | time max [s] |",
           "|---|---|---|---|---|---|---|---|"]
    for backend in sorted(k[len("certified_gap_"):] for k in stats if k.startswith("certified_gap_")):
        cg, tm = stats[f"certified_gap_{backend}"], stats.get(f"time_{backend}", {})
        md.append(f"| {backend} | {cg['median_pct']:.3f} | {cg['p95_pct']:.3f} | {cg['worst_pct']:.3f} | "
                  f"{100 * cg['within_0.1pct']:.0f} % | {100 * cg['within_1pct']:.0f} % | "
                  f"{tm.get('median_s', float('nan')):.2f} | {tm.get('max_s', float('nan')):.2f} |")
    if stats.get("global_optimal") is not None:
        md += ["", f"Global backend certified (status optimal, tol 1e-3 / atol 1e-5) on "
               f"{100 * stats['global_optimal']:.0f} % of the geometries."]
    return md


def write_results(out: Path, cases: list[dict], geo_cases: list[dict], meta: dict) -> None:
    """Write ``gap.csv``, ``gap.md`` and ``gap.json`` of a study into ``out``; ``meta`` is
    its :func:`provenance`."""
    for c in cases + geo_cases:
        add_gaps(c)
    head, rows = summary_rows(cases, meta["schemes"], meta["backends"])
    atomic_write(out / "gap.csv", csv_text(cases))
    md = ["# NLP vs SCA: AESR and optimality gap", "",
          f"`{meta['command']}`, seed {meta['seed']}, {meta['starts']} NLP starts; "
          f"AESR in bits/channel use; gap = (AESR_nlp - AESR_sca) / AESR_nlp"
          + ("; bound = certified upper bound on the optimal AESR (nlpsec.upper_bound), "
             "cert. gap = (bound - AESR) / bound." if meta["bound"] else "."), "",
          markdown_table(head, rows)]
    stats = geometry_stats(geo_cases)
    if stats:
        md += geometry_markdown(stats)
    atomic_write(out / "gap.md", "\n".join(md) + "\n")
    doc = {"provenance": meta, "cases": sorted_cases(cases), "geometries": geo_cases, "geometry_stats": stats}
    atomic_write(out / "gap.json", json.dumps(doc, indent=1, default=json_default) + "\n")
