"""``python -m compare.gap``: how far the paper's SCA lands from the direct NLP.

For every case (T, L) of the study, every scheme (jtpo, poft, ftp-inf) is solved by
every backend (nlp: multi-start Ipopt on (7); sca: the paper's Algorithm 1), and the
gap ``(AESR_nlp - AESR_sca) / AESR_nlp`` is reported in %. Every AESR is the exact
model's value, eq. (4) with [.]^+, times (1 - eps), on a design that passed
``check_feasible``. Each case also gets the certified upper bound on the optimal AESR
(:func:`nlpsec.upper_bound`) and, per row, ``certified_gap = (bound - AESR) / bound``
in %: no design can beat the bound, so that is a distance from the global optimum.

Writes ``gap.csv``, ``gap.json`` (with provenance) and ``gap.md`` as each case finishes
(atomically: temporary file, then rename), and the figures at the end, into ``--out``;
by default ``results/`` for the default study and ``results/quick/`` for ``--quick`` or
any other selection, so the committed default study is never overwritten by a smaller one.

Progress: a bar on stderr when stderr is a terminal, else one log line per finished case
on stderr; ``-v`` adds the package's DEBUG log. SIGINT (Ctrl-C) and SIGTERM stop the
workers, keep the cases already written, and exit 130 and 143.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import io
import json
import logging
import math
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import nlpsec
from nlpsec import SCHEMES, Scenario, solve
from nlpsec.backends import BACKENDS
from nlpsec.cli import (HelpFormatter, OneLineParser, configure_logging, nonneg_int, parse_blocklength,
                        positive_float, positive_int)
from nlpsec.parallel import TaskError, iter_tasks

log = logging.getLogger("compare.gap")

DEFAULT_T = (40.0, 42.0, 45.0, 50.0, 55.0, 60.0, 65.0, 70.0, 75.0, 80.0)
DEFAULT_L = (100.0, 400.0, 1000.0)
QUICK_T = (42.0, 60.0)
QUICK_L = (400.0,)
QUICK_STARTS = 8
DEFAULT_STARTS = 32
DEFAULT_BACKENDS = ("nlp", "sca")
#: [s] the global backend's time limit per case (its default)
DEFAULT_TIME_LIMIT = 60.0
DEFAULT_OUT = Path("results")
QUICK_OUT = DEFAULT_OUT / "quick"

CSV_COLUMNS = [
    "T", "L", "scheme", "backend", "aesr", "gap_pct", "upper_bound", "certified_gap", "status", "message", "iterations",
    "wall_time", "n_local_optima", "best_hits", "starts", "active_first", "active_last",
]

# Monte Carlo geometry study (random_geometries): Bob, Eve, q_start, q_end uniform in
# this rectangle [m]; T from the shortest flight to GEOMETRY_EXTRA_T s longer.
GEOMETRY_BOX = (-400.0, 600.0, -400.0, 400.0)
GEOMETRY_EXTRA_T = 60.0
GEOMETRY_MAX_N = 120


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m compare.gap", description=__doc__.split("\n\n")[0].replace("``", ""),
                      formatter_class=HelpFormatter)
    p.add_argument("--T", type=positive_float, nargs="+", default=None,
                   help=f"flight periods [s] (default: {' '.join(f'{t:g}' for t in DEFAULT_T)})")
    p.add_argument("--L", type=parse_blocklength, nargs="+", default=None,
                   help="blocklengths, 'inf' allowed (default: 100 400 1000)")
    p.add_argument("--schemes", nargs="+", choices=SCHEMES, default=list(SCHEMES),
                   help=f"schemes (default: {' '.join(SCHEMES)})")
    p.add_argument("--backends", nargs="+", choices=sorted(BACKENDS), default=list(DEFAULT_BACKENDS),
                   help=f"backends (default: {' '.join(DEFAULT_BACKENDS)})")
    p.add_argument("--starts", type=positive_int, default=DEFAULT_STARTS, help="NLP multi-start count per solve")
    p.add_argument("--time-limit", type=positive_float, default=DEFAULT_TIME_LIMIT, metavar="S",
                   help="time limit [s] per case of the certified bound and of the global backend's whole run")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed of the random starts and geometries")
    p.add_argument("--workers", type=positive_int, default=None, help="local worker processes (default: CPUs)")
    p.add_argument("--out", default=None,
                   help=f"output directory (default: {DEFAULT_OUT}/ for the default study, "
                        f"{QUICK_OUT}/ for --quick or any other selection)")
    p.add_argument("--quick", action="store_true",
                   help=f"small study: T 42 60, L 400, {QUICK_STARTS} starts (under a minute)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                   help="run the cases on this Dask cluster (needs: pip install .[dask])")
    p.add_argument("--geometries", type=nonneg_int, default=0, metavar="K",
                   help="add a study of K random whole scenarios (Bob, Eve, q_start, q_end, T, L; jtpo)")
    p.add_argument("--no-bound", action="store_true",
                   help="skip the certified upper bound (nlpsec.upper_bound) per case")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="log progress on stderr (DEBUG for the nlpsec and compare loggers)")
    p.add_argument("--replot", metavar="DIR", default=None,
                   help="solve nothing: redraw every figure and against_paper.md from DIR/gap.json, into DIR")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    return p


# ----------------------------------------------------------------------------------
# one case: every scheme x backend for one scenario (runs in a worker)
# ----------------------------------------------------------------------------------
def run_case(task: dict) -> dict:
    """Solve every (scheme, backend) of one scenario; never raises for a solver failure."""
    scenario = Scenario.from_dict(task["scenario"])
    rows = []
    # the bound first: the global backend starts from it instead of computing it again
    limit = task.get("time_limit", DEFAULT_TIME_LIMIT)
    bound = _bound(scenario, limit) if task.get("bound", True) else None
    for scheme in task["schemes"]:
        for backend in task["backends"]:
            if backend == "global" and scheme != "jtpo":
                continue   # the certificate is for the joint problem (7) only
            t0 = time.perf_counter()
            try:
                kw = {"starts": task["starts"], "workers": 1} if backend in ("nlp", "global") else {}
                if backend == "global":
                    kw["time_limit"] = limit
                    if isinstance(bound, nlpsec.Bound) and math.isfinite(bound.value):
                        kw["bound"] = bound
                sol = solve(scenario, backend=backend, scheme=scheme, seed=task["seed"], **kw)
                row = _row(scenario, sol)
            except Exception as exc:  # a crash in one solve is that row's status
                row = {"scheme": scheme, "backend": backend, "aesr": None, "status": "solver_error",
                       "message": f"{type(exc).__name__}: {exc}", "iterations": 0,
                       "wall_time": time.perf_counter() - t0, "n_local_optima": None, "best_hits": None,
                       "starts": [], "trajectory": None, "power": None, "active_first": None,
                       "active_last": None}
            rows.append(row)
    case = {"key": task["key"], "scenario": task["scenario"], "rows": rows, **task.get("extra", {})}
    if bound is not None:
        case["bound"] = bound_record(scenario, bound)
    return case


def _bound(scenario: Scenario, time_limit: float | None = None):
    """nlpsec.upper_bound(scenario) within ``time_limit`` [s] (a cut bound is valid and
    looser, status max_iter), or the record of its crash; never raises."""
    t0 = time.perf_counter()
    try:
        return nlpsec.upper_bound(scenario, time_limit=time_limit)
    except Exception as exc:  # a crash is that case's bound status, the solves stand
        return {"value": None, "status": "solver_error", "message": f"{type(exc).__name__}: {exc}",
                "lam": None, "boxes": 0, "wall_time": time.perf_counter() - t0,
                "dual_value": None, "pivot_slot": None}


def bound_record(scenario: Scenario, b=None) -> dict:
    """The certified upper bound of one scenario as a plain record (computed unless ``b``,
    a Bound or a crash record of :func:`_bound`, is given); never raises."""
    b = _bound(scenario) if b is None else b
    if isinstance(b, dict):
        return b
    return {"value": b.value if math.isfinite(b.value) else None, "status": b.status, "message": b.message,
            "lam": b.lam, "boxes": b.boxes, "wall_time": b.wall_time,
            "dual_value": b.params.get("dual_value"), "pivot_slot": b.params.get("pivot_slot")}


def _row(scenario: Scenario, sol) -> dict:
    act = sol.active_slots
    return {
        "scheme": sol.scheme, "backend": sol.backend, "aesr": sol.aesr, "status": sol.status,
        "message": sol.message, "iterations": sol.iterations, "wall_time": sol.wall_time,
        "n_local_optima": sol.n_local_optima, "best_hits": sol.best_hits,
        "starts": [r.aesr for r in sol.starts],
        "trajectory": None if sol.trajectory is None else sol.trajectory.tolist(),
        "power": None if sol.power is None else sol.power.tolist(),
        "active_first": int(act[0]) if act.size else None,
        "active_last": int(act[-1]) if act.size else None,
        "design_bound": sol.upper_bound,
    }


def case_bound(case: dict) -> float | None:
    """The case's tightest certified upper bound: nlpsec.upper_bound's, or the global
    backend's when it is lower (both are valid, so the smaller is)."""
    values = [(case.get("bound") or {}).get("value")]
    values += [r.get("design_bound") for r in case["rows"] if r.get("backend") == "global"]
    values = [v for v in values if v is not None and math.isfinite(v)]
    return min(values) if values else None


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
    by = {(r["scheme"], r["backend"]): r for r in case["rows"]}
    bound = case_bound(case)
    for r in case["rows"]:
        r["gap_pct"] = gap_pct(by.get((r["scheme"], "nlp"), {}).get("aesr"),
                               by.get((r["scheme"], "sca"), {}).get("aesr"))
        r["upper_bound"] = bound
        r["certified_gap"] = certified_gap(bound, r["aesr"])


# ----------------------------------------------------------------------------------
# writing results
# ----------------------------------------------------------------------------------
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


def _fmt_L(L: float) -> str:
    return "inf" if math.isinf(L) else f"{L:g}"


def _sorted_cases(cases: list[dict]) -> list[dict]:
    return sorted(cases, key=lambda c: (c["scenario"]["T"], float(c["scenario"]["L"])))


def csv_text(cases: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for case in _sorted_cases(cases):
        s = case["scenario"]
        for r in case["rows"]:
            w.writerow({
                "T": f"{s['T']:g}", "L": _fmt_L(float(s["L"])), "scheme": r["scheme"], "backend": r["backend"],
                "aesr": "" if r["aesr"] is None else f"{r['aesr']:.8f}",
                "gap_pct": "" if r.get("gap_pct") is None else f"{r['gap_pct']:.4f}",
                "upper_bound": "" if r.get("upper_bound") is None else f"{r['upper_bound']:.8f}",
                "certified_gap": "" if r.get("certified_gap") is None else f"{r['certified_gap']:.4f}",
                "status": r["status"], "message": r["message"], "iterations": r["iterations"],
                "wall_time": f"{r['wall_time']:.3f}",
                "n_local_optima": "" if r["n_local_optima"] is None else r["n_local_optima"],
                "best_hits": "" if r["best_hits"] is None else r["best_hits"],
                "starts": len(r["starts"]),
                "active_first": "" if r["active_first"] is None else r["active_first"],
                "active_last": "" if r["active_last"] is None else r["active_last"],
            })
    return buf.getvalue()


def summary_rows(cases: list[dict], schemes, backends) -> tuple[list[str], list[list[str]]]:
    """The summary table: one row per case and scheme."""
    head = ["T [s]", "L", "scheme"] + [f"AESR {b}" for b in backends]
    if {"nlp", "sca"} <= set(backends):
        head += ["gap [%]"]
    with_bound = any(c.get("bound") for c in cases)
    if with_bound:
        head += ["bound"] + [f"cert. gap {b} [%]" for b in backends]
    head += [f"time {b} [s]" for b in backends]
    if "nlp" in backends:
        head += ["NLP optima (best hits)"]
    if "sca" in backends:
        head += ["SCA it"]
    head += ["status"]
    rows = []
    for case in _sorted_cases(cases):
        s = case["scenario"]
        by = {(r["scheme"], r["backend"]): r for r in case["rows"]}
        for scheme in schemes:
            rs = [by.get((scheme, b)) for b in backends]
            if not any(rs):
                continue
            line = [f"{s['T']:g}", _fmt_L(float(s["L"])), scheme]
            line += ["-" if r is None or r["aesr"] is None else f"{r['aesr']:.5f}" for r in rs]
            if {"nlp", "sca"} <= set(backends):
                g = by.get((scheme, "nlp"), {}).get("gap_pct")
                line.append("-" if g is None else f"{g:.3f}")
            if with_bound:
                bound = case_bound(case)
                line.append("-" if bound is None else f"{bound:.5f}")
                cg = [None if r is None else certified_gap(bound, r["aesr"]) for r in rs]
                line += ["-" if g is None else f"{g:.3f}" for g in cg]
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
            rows.append(line)
    return head, rows


def markdown_table(head, rows) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def aligned_table(head, rows) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    fmt = lambda r: "  ".join(c.rjust(w) for c, w in zip(r, widths))  # noqa: E731
    return "\n".join([fmt(head), fmt(["-" * w for w in widths])] + [fmt(r) for r in rows])


#: A geometry whose certified bound is at most this [bits/channel use] has optimum 0
#: (to the global backend's default atol): reported as such, never as a 100 % gap.
ZERO_OPTIMUM = 1e-5


def geometry_stats(geo_cases: list[dict]) -> dict | None:
    """Statistics over the random geometries: the NLP-SCA gap and, per backend, the
    certified gap (bound - AESR) / bound over the geometries whose optimum is positive."""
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
             "no_bound": len(geo_cases) - len(zero) - len(positive), "box_m": list(GEOMETRY_BOX)}
    if gaps:
        a = np.asarray(gaps)
        stats.update({"mean_pct": float(a.mean()), "median_pct": float(np.median(a)),
                      "p95_pct": float(np.percentile(a, 95)), "worst_pct": float(a.max()),
                      "within_0.1pct": float(np.mean(a <= 0.1))})
    backends = sorted({r["backend"] for c in geo_cases for r in c["rows"]})
    for backend in backends:
        cg = [certified_gap(case_bound(c), r["aesr"]) for c in positive for r in c["rows"] if r["backend"] == backend]
        cg = np.asarray([g for g in cg if g is not None])
        if cg.size:
            stats[f"certified_gap_{backend}"] = {
                "median_pct": float(np.median(cg)), "p95_pct": float(np.percentile(cg, 95)),
                "worst_pct": float(cg.max()), "within_0.1pct": float(np.mean(cg <= 0.1)),
                "within_1pct": float(np.mean(cg <= 1.0)), "values_pct": [float(v) for v in cg]}
        times = [r["wall_time"] for c in geo_cases for r in c["rows"] if r["backend"] == backend]
        if times:
            stats[f"time_{backend}"] = {"median_s": float(np.median(times)), "max_s": float(np.max(times))}
        if backend == "global":
            st = [r["status"] for c in geo_cases for r in c["rows"] if r["backend"] == "global"]
            stats["global_optimal"] = float(np.mean([s == "optimal" for s in st])) if st else None
    return stats


def provenance(args, scenarios: list[dict]) -> dict:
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
        "command": "python -m compare.gap " + " ".join(sys.argv[1:]),
        "seed": args.seed, "starts": args.starts, "schemes": args.schemes, "backends": args.backends,
        "bound": not args.no_bound,
        "git_commit": commit, "python": platform.python_version(), "platform": platform.platform(),
        "versions": {"nlpsec": nlpsec.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
                     "casadi": casadi.__version__, "cvxpy": cvxpy.__version__,
                     "clarabel": getattr(clarabel, "__version__", "unknown")},
        "scenarios": scenarios,
    }


def write_results(out: Path, args, cases: list[dict], geo_cases: list[dict], meta: dict) -> None:
    for c in cases + geo_cases:
        add_gaps(c)
    head, rows = summary_rows(cases, args.schemes, args.backends)
    atomic_write(out / "gap.csv", csv_text(cases))
    md = ["# NLP vs SCA: AESR and optimality gap", "",
          f"`{meta['command']}`, seed {args.seed}, {args.starts} NLP starts; "
          f"AESR in bits/channel use; gap = (AESR_nlp - AESR_sca) / AESR_nlp"
          + ("; bound = certified upper bound on the optimal AESR (nlpsec.upper_bound), "
             "cert. gap = (bound - AESR) / bound." if not args.no_bound else "."), "",
          markdown_table(head, rows)]
    stats = geometry_stats(geo_cases)
    if stats:
        md += ["", f"## Random geometries ({stats['count']} scenarios: Bob, Eve, q_start, q_end uniform in "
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
        md += ["| backend | certified gap median [%] | 95th pct [%] | worst [%] | within 0.1 % | within 1 % | time median [s] | time max [s] |",
               "|---|---|---|---|---|---|---|---|"]
        for backend in sorted(k[len("certified_gap_"):] for k in stats if k.startswith("certified_gap_")):
            cg, tm = stats[f"certified_gap_{backend}"], stats.get(f"time_{backend}", {})
            md.append(f"| {backend} | {cg['median_pct']:.3f} | {cg['p95_pct']:.3f} | {cg['worst_pct']:.3f} | "
                      f"{100 * cg['within_0.1pct']:.0f} % | {100 * cg['within_1pct']:.0f} % | "
                      f"{tm.get('median_s', float('nan')):.2f} | {tm.get('max_s', float('nan')):.2f} |")
        if stats.get("global_optimal") is not None:
            md += ["", f"Global backend certified (status optimal, tol 1e-3 / atol 1e-5) on "
                   f"{100 * stats['global_optimal']:.0f} % of the geometries."]
    atomic_write(out / "gap.md", "\n".join(md) + "\n")
    doc = {"provenance": meta, "cases": _sorted_cases(cases), "geometries": geo_cases, "geometry_stats": stats}
    atomic_write(out / "gap.json", json.dumps(doc, indent=1, default=_json_default) + "\n")


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# ----------------------------------------------------------------------------------
# executors
# ----------------------------------------------------------------------------------
def completed_cases(args, tasks: list[dict]):
    """Each case's record as it finishes: on local worker processes
    (:func:`nlpsec.parallel.iter_tasks`, which never re-imports ``__main__`` and kills its
    workers when the iteration is interrupted), or on a Dask cluster. A case whose
    worker failed is logged and skipped; the others go on."""
    if not args.scheduler:
        for i, res in iter_tasks(run_case, tasks, args.workers):
            if isinstance(res, TaskError):
                log.warning("case %s failed: %s", tasks[i]["key"], res.message)
            else:
                yield res
        return
    from distributed import Client  # main() checked that it is installed

    client = Client(args.scheduler, timeout="10s")
    executor = client.get_executor()
    futures = []
    try:
        futures = [executor.submit(run_case, t) for t in tasks]
        for fut in cf.as_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:  # a worker died: its case is lost, the rest go on
                log.warning("a case failed: %s", exc)
    finally:
        for f in futures:
            f.cancel()
        executor.shutdown(wait=False)  # Dask's executor has no cancel_futures
        client.close()


def random_geometries(k: int, seed: int) -> list[Scenario]:
    """``k`` seeded random whole scenarios: Bob, Eve, q_start and q_end uniform in
    :data:`GEOMETRY_BOX`, T uniform (whole seconds, dt = 1 s) from the shortest feasible
    flight to :data:`GEOMETRY_EXTRA_T` s longer, L uniform in {100, 400, 1000}; the
    paper's other parameters. A draw with Bob and Eve within 1 m, or more than
    :data:`GEOMETRY_MAX_N` slots, is redrawn."""
    rng = np.random.default_rng([seed, 7919])
    x0, x1, y0, y1 = GEOMETRY_BOX
    out = []
    pt = lambda: (round(float(rng.uniform(x0, x1)), 1), round(float(rng.uniform(y0, y1)), 1))  # noqa: E731
    base = Scenario.paper()
    while len(out) < k:
        bob, eve, qs, qe = pt(), pt(), pt(), pt()
        L = float(rng.choice([100.0, 400.0, 1000.0]))
        t_min = math.ceil(math.dist(qs, qe) / base.v_max) + 1.0   # N - 1 moves of v_max * 1 s
        T = max(2.0, float(t_min + rng.integers(0, int(GEOMETRY_EXTRA_T) + 1)))
        if math.dist(bob, eve) < 1.0 or T > GEOMETRY_MAX_N:
            continue
        out.append(Scenario.paper(T=T, L=L, bob=bob, eve=eve, q_start=qs, q_end=qe))
    return out


class Terminated(BaseException):
    """SIGTERM, raised in the main thread like ``KeyboardInterrupt`` for SIGINT."""


def _raise_terminated(signum, frame):
    raise Terminated()


def output_dir(args, Ts, Ls) -> Path:
    """``--out``, else ``results/`` for the default study and ``results/quick/`` otherwise."""
    if args.out is not None:
        return Path(args.out)
    default = (not args.quick and tuple(Ts) == DEFAULT_T and tuple(Ls) == DEFAULT_L
               and list(args.schemes) == list(SCHEMES) and list(args.backends) == list(DEFAULT_BACKENDS)
               and args.starts == DEFAULT_STARTS and args.seed == 0 and args.geometries == 0
               and not args.no_bound and args.time_limit == DEFAULT_TIME_LIMIT)
    return DEFAULT_OUT if default else QUICK_OUT


def render(out: Path, doc: dict, figures_too: bool = True) -> None:
    """Figures (``compare.figures``) and the report against the paper (``compare.report``)
    of one study, ``doc`` in the form of gap.json, written into ``out``."""
    from . import report

    cases, geo_cases = doc.get("cases", []), doc.get("geometries", [])
    for c in cases + geo_cases:
        add_gaps(c)
    if figures_too:
        from . import figures

        made, skipped = figures.make_all(out, cases, geo_cases)
        stats = geometry_stats(geo_cases)
        if stats:
            from .figures_geometry import fig_geometries_cdf

            made += fig_geometries_cdf(out, stats)
        print(f"figures: {', '.join(made)}")
        if skipped:
            print(f"figures not drawn: {'; '.join(skipped)}")
    print(f"report against the paper: {report.write(out, doc)}")


def replot(parser, directory: str) -> int:
    src = Path(directory) / "gap.json"
    try:
        doc = json.loads(src.read_text())
    except (OSError, ValueError) as exc:
        parser.error(f"--replot {directory}: cannot read {src} ({exc})")
    render(Path(directory), doc)
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.verbose, app="compare")
    if args.replot:
        return replot(parser, args.replot)
    if args.quick:
        Ts, Ls = args.T or QUICK_T, args.L or QUICK_L
        if "--starts" not in (argv if argv is not None else sys.argv[1:]):
            args.starts = QUICK_STARTS
    else:
        Ts, Ls = args.T or DEFAULT_T, args.L or DEFAULT_L
    if args.scheduler:
        try:
            import distributed  # noqa: F401
        except ImportError:
            parser.error("argument --scheduler: needs dask.distributed: pip install '.[dask]'")
    out = output_dir(args, Ts, Ls)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        parser.error(f"argument --out: cannot write to {out} ({exc.strerror or exc})")
    try:
        scenarios = [Scenario.paper(T=T, L=L) for T in Ts for L in Ls]
    except ValueError as exc:
        parser.error(f"argument --T: {exc}")
    geos = random_geometries(args.geometries, args.seed)

    tasks = [{"key": ("case", i), "scenario": s.to_dict(), "schemes": args.schemes, "backends": args.backends,
              "starts": args.starts, "seed": args.seed, "bound": not args.no_bound,
              "time_limit": args.time_limit} for i, s in enumerate(scenarios)]
    tasks += [{"key": ("geometry", j), "scenario": g.to_dict(), "schemes": ["jtpo"], "backends": args.backends,
               "starts": args.starts, "seed": args.seed, "bound": not args.no_bound,
               "time_limit": args.time_limit} for j, g in enumerate(geos)]
    meta = provenance(args, [s.to_dict() for s in scenarios])
    in_main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _raise_terminated) if in_main else None
    try:
        return run_study(args, out, tasks, len(scenarios), meta)
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, old_term)


def run_study(args, out: Path, tasks: list[dict], n_cases: int, meta: dict) -> int:
    """Run the cases, writing the results as each finishes; the exit status."""
    cases: list[dict] = []
    geo_cases: list[dict] = []
    t0 = time.perf_counter()
    try:
        with _progress(len(tasks)) as bar:
            for case in completed_cases(args, tasks):
                (geo_cases if case["key"][0] == "geometry" else cases).append(case)
                write_results(out, args, cases, geo_cases, meta)
                bar.update(1)
                if not bar.shown:
                    log.info("%s (%d/%d)", case_line(case), len(cases) + len(geo_cases), len(tasks))
    except (KeyboardInterrupt, Terminated) as exc:
        what, code = ("terminated", 143) if isinstance(exc, Terminated) else ("interrupted", 130)
        print(f"{what}: {len(cases)} of {n_cases} cases finished and written to {out}/", file=sys.stderr)
        return code
    write_results(out, args, cases, geo_cases, meta)
    head, rows = summary_rows(cases, args.schemes, args.backends)
    print(aligned_table(head, rows))
    stats = geometry_stats(geo_cases)
    if stats:
        line = f"\nrandom geometries ({stats['count']}, {stats['zero_optimum']} with optimum 0):"
        for backend in sorted(k[len("certified_gap_"):] for k in stats if k.startswith("certified_gap_")):
            cg = stats[f"certified_gap_{backend}"]
            line += (f" {backend} certified gap median {cg['median_pct']:.3f} %, worst {cg['worst_pct']:.3f} %, "
                     f"within 1 % on {100 * cg['within_1pct']:.0f} %;")
        print(line)
    render(out, {"provenance": meta, "cases": _sorted_cases(cases), "geometries": geo_cases},
           figures_too=not args.no_figures)
    print(f"{len(cases)} cases in {time.perf_counter() - t0:.1f} s; results in {out}/")
    return 0


def case_line(case: dict) -> str:
    """One line for a finished case: its scenario, each row's AESR, the bound."""
    s = case["scenario"]
    where = f"T = {s['T']:g} s, L = {_fmt_L(float(s['L']))}"
    if case["key"][0] == "geometry":
        where = f"geometry {case['key'][1]}: bob ({s['bob'][0]:.1f}, {s['bob'][1]:.1f}), " + where
    rows = ", ".join(f"{r['scheme']} {r['backend']} " + ("-" if r["aesr"] is None else f"{r['aesr']:.5f}")
                     for r in case["rows"])
    bound = (case.get("bound") or {}).get("value")
    return f"{where}: {rows}" + ("" if bound is None else f"; bound {bound:.5f}")


class _NoBar:
    shown = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, n):
        pass


class _Bar:
    """tqdm on stderr, with log records written above it instead of through it."""

    shown = True

    def __init__(self, total: int) -> None:
        self.total = total

    def __enter__(self):
        from tqdm import tqdm
        from tqdm.contrib.logging import logging_redirect_tqdm

        self._redirect = logging_redirect_tqdm()
        self._redirect.__enter__()
        self._bar = tqdm(total=self.total, unit="case", desc="cases", file=sys.stderr)
        return self

    def __exit__(self, *exc):
        self._bar.close()
        self._redirect.__exit__(*exc)
        return False

    def update(self, n):
        self._bar.update(n)


def _progress(total: int):
    return _Bar(total) if sys.stderr.isatty() else _NoBar()


def _entry() -> int:
    debug = "--debug" in sys.argv[1:]
    try:
        return main()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("terminated", file=sys.stderr)
        return 143
    except Exception as exc:
        if debug:
            raise
        print(f"python -m compare.gap: error: {type(exc).__name__}: {exc} (rerun with --debug for a traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    # run through the importable module, so worker processes unpickle compare.gap.run_case
    from compare.gap import _entry as entry

    sys.exit(entry())
