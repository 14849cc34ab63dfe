"""``python -m compare.gap``: how far the paper's SCA lands from the direct NLP.

For every case (T, L) of the study, every scheme (jtpo, poft, ftp-inf) is solved by
every backend (nlp: multi-start Ipopt on (7); sca: the paper's Algorithm 1), and the
gap ``(AESR_nlp - AESR_sca) / AESR_nlp`` is reported in %. Every AESR is the exact
model's value, eq. (4) with [.]^+, times (1 - eps), on a design that passed
``check_feasible``. Each case also gets the certified upper bound on the optimal AESR
(:func:`nlpsec.upper_bound`) and, per row, ``certified_gap = (bound - AESR) / bound``
in %: no design can beat the bound, so that is a distance from the global optimum.

Writes ``gap.csv``, ``gap.json`` (with provenance) and ``gap.md`` into ``--out`` as each
case finishes (atomically: temporary file, then rename), and the figures at the end.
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
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import nlpsec
from nlpsec import SCHEMES, Scenario, solve
from nlpsec.backends import BACKENDS
from nlpsec.cli import OneLineParser, parse_blocklength
from nlpsec.parallel import _context, default_workers

log = logging.getLogger("compare.gap")

DEFAULT_T = (40.0, 42.0, 45.0, 50.0, 55.0, 60.0, 65.0, 70.0, 75.0, 80.0)
DEFAULT_L = (100.0, 400.0, 1000.0)
QUICK_T = (42.0, 60.0)
QUICK_L = (400.0,)
QUICK_STARTS = 8

CSV_COLUMNS = [
    "T", "L", "scheme", "backend", "aesr", "gap_pct", "upper_bound", "certified_gap", "status", "message", "iterations",
    "wall_time", "n_local_optima", "best_hits", "starts", "active_first", "active_last",
]

# Monte Carlo geometry study: Bob and Eve uniform in this square [m]; the UAV flies
# between the paper's q_start and q_end.
GEOMETRY_BOX = (-400.0, 600.0, -400.0, 400.0)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m compare.gap", description=__doc__.split("\n\n")[0],
                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--T", type=_positive_float, nargs="+", default=None,
                   help=f"flight periods [s] (default {' '.join(f'{t:g}' for t in DEFAULT_T)})")
    p.add_argument("--L", type=parse_blocklength, nargs="+", default=None,
                   help="blocklengths, 'inf' allowed (default 100 400 1000)")
    p.add_argument("--schemes", nargs="+", choices=SCHEMES, default=list(SCHEMES), help="schemes")
    p.add_argument("--backends", nargs="+", choices=sorted(BACKENDS), default=["nlp", "sca"], help="backends")
    p.add_argument("--starts", type=_positive_int, default=32, help="NLP multi-start count per solve")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts and geometries")
    p.add_argument("--workers", type=_positive_int, default=None, help="local worker processes (default: CPUs)")
    p.add_argument("--out", default="results", help="output directory")
    p.add_argument("--quick", action="store_true",
                   help=f"small study: T 42 60, L 400, {QUICK_STARTS} starts (under a minute)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                   help="run the cases on this Dask cluster (needs: pip install .[dask])")
    p.add_argument("--geometries", type=int, default=0, metavar="K",
                   help="add a Monte Carlo study of K random Bob/Eve placements (jtpo, T 60, L 400)")
    p.add_argument("--no-bound", action="store_true",
                   help="skip the certified upper bound (nlpsec.upper_bound) per case")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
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
    for scheme in task["schemes"]:
        for backend in task["backends"]:
            t0 = time.perf_counter()
            try:
                kw = {"starts": task["starts"], "workers": 1} if backend == "nlp" else {}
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
    if task.get("bound", True):
        case["bound"] = bound_record(scenario)
    return case


def bound_record(scenario: Scenario) -> dict:
    """The certified upper bound of one scenario as a plain record; never raises."""
    t0 = time.perf_counter()
    try:
        b = nlpsec.upper_bound(scenario)
    except Exception as exc:  # a crash is that case's bound status, the solves stand
        return {"value": None, "status": "solver_error", "message": f"{type(exc).__name__}: {exc}",
                "lam": None, "boxes": 0, "wall_time": time.perf_counter() - t0,
                "dual_value": None, "pivot_slot": None}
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
    }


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
    bound = (case.get("bound") or {}).get("value")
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
                bound = (case.get("bound") or {}).get("value")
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


def geometry_stats(geo_cases: list[dict]) -> dict | None:
    gaps = []
    for c in geo_cases:
        by = {r["backend"]: r for r in c["rows"]}
        if "nlp" in by and "sca" in by:
            g = gap_pct(by["nlp"]["aesr"], by["sca"]["aesr"])
            if g is not None:
                gaps.append(g)
    if not gaps:
        return None
    a = np.asarray(gaps)
    stats = {"count": int(a.size), "mean_pct": float(a.mean()), "median_pct": float(np.median(a)),
             "p95_pct": float(np.percentile(a, 95)), "worst_pct": float(a.max()),
             "within_0.1pct": float(np.mean(a <= 0.1)), "box_m": list(GEOMETRY_BOX)}
    for backend in ("nlp", "sca"):
        cg = [certified_gap((c.get("bound") or {}).get("value"), r["aesr"])
              for c in geo_cases for r in c["rows"] if r["backend"] == backend]
        cg = np.asarray([g for g in cg if g is not None])
        if cg.size:
            stats[f"certified_gap_{backend}"] = {"median_pct": float(np.median(cg)), "worst_pct": float(cg.max())}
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
        md += ["", f"## Random geometries ({stats['count']} placements of Bob and Eve in "
               f"x in [{GEOMETRY_BOX[0]:g}, {GEOMETRY_BOX[1]:g}] m, y in [{GEOMETRY_BOX[2]:g}, {GEOMETRY_BOX[3]:g}] m; jtpo, T = 60 s, L = 400)", "",
               "| mean gap [%] | median [%] | 95th pct [%] | worst [%] | SCA within 0.1 % |", "|---|---|---|---|---|",
               f"| {stats['mean_pct']:.3f} | {stats['median_pct']:.3f} | {stats['p95_pct']:.3f} | "
               f"{stats['worst_pct']:.3f} | {100 * stats['within_0.1pct']:.0f} % |"]
        for backend in ("nlp", "sca"):
            cg = stats.get(f"certified_gap_{backend}")
            if cg:
                md += ["", f"Certified gap of {backend}: median {cg['median_pct']:.3f} %, worst {cg['worst_pct']:.3f} %."]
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
def make_executor(args):
    """A ``concurrent.futures`` executor: local processes, or a Dask cluster's."""
    if args.scheduler:
        from distributed import Client  # main() checked that it is installed

        client = Client(args.scheduler, timeout="10s")
        return client.get_executor(), client
    workers = args.workers or default_workers()
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=_context()), None


def random_geometries(k: int, seed: int) -> list[Scenario]:
    """``k`` seeded random placements of Bob and Eve (redrawn when they coincide
    within 1 m); the UAV route and the rest are the paper's, T = 60 s, L = 400."""
    rng = np.random.default_rng([seed, 7919])
    x0, x1, y0, y1 = GEOMETRY_BOX
    out = []
    while len(out) < k:
        bob = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
        eve = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
        if math.dist(bob, eve) < 1.0:
            continue
        out.append(Scenario.paper(T=60.0, L=400.0, bob=bob, eve=eve))
    return out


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
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    if args.replot:
        return replot(parser, args.replot)
    if args.quick:
        Ts, Ls = args.T or QUICK_T, args.L or QUICK_L
        if "--starts" not in (argv if argv is not None else sys.argv[1:]):
            args.starts = QUICK_STARTS
    else:
        Ts, Ls = args.T or DEFAULT_T, args.L or DEFAULT_L
    if args.geometries < 0:
        parser.error(f"--geometries must be >= 0, got {args.geometries}")
    if args.scheduler:
        try:
            import distributed  # noqa: F401
        except ImportError:
            parser.error("--scheduler needs dask.distributed: pip install '.[dask]'")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        parser.error(f"--out {out}: cannot write there ({exc.strerror or exc})")
    try:
        scenarios = [Scenario.paper(T=T, L=L) for T in Ts for L in Ls]
    except ValueError as exc:
        parser.error(str(exc))
    geos = random_geometries(args.geometries, args.seed)

    tasks = [{"key": ("case", i), "scenario": s.to_dict(), "schemes": args.schemes, "backends": args.backends,
              "starts": args.starts, "seed": args.seed, "bound": not args.no_bound} for i, s in enumerate(scenarios)]
    tasks += [{"key": ("geometry", j), "scenario": g.to_dict(), "schemes": ["jtpo"], "backends": args.backends,
               "starts": args.starts, "seed": args.seed, "bound": not args.no_bound} for j, g in enumerate(geos)]
    meta = provenance(args, [s.to_dict() for s in scenarios])
    cases: list[dict] = []
    geo_cases: list[dict] = []
    interrupted = False
    t0 = time.perf_counter()
    executor, client = make_executor(args)
    bar = _progress(len(tasks))
    try:
        futures = [executor.submit(run_case, t) for t in tasks]
        for fut in cf.as_completed(futures):
            try:
                case = fut.result()
            except Exception as exc:  # a worker died: its case is lost, the rest go on
                log.warning("a case failed: %s", exc)
                bar.update(1)
                continue
            (geo_cases if case["key"][0] == "geometry" else cases).append(case)
            write_results(out, args, cases, geo_cases, meta)
            bar.update(1)
    except KeyboardInterrupt:
        interrupted = True
        for f in futures:
            f.cancel()
    finally:
        bar.close()
        if client is not None:  # Dask's executor has no cancel_futures
            executor.shutdown(wait=not interrupted)
            client.close()
        else:
            executor.shutdown(wait=not interrupted, cancel_futures=True)
    if interrupted:
        print(f"interrupted: {len(cases)} of {len(scenarios)} cases finished and written to {out}/", file=sys.stderr)
        return 130
    write_results(out, args, cases, geo_cases, meta)
    head, rows = summary_rows(cases, args.schemes, args.backends)
    print(aligned_table(head, rows))
    stats = geometry_stats(geo_cases)
    if stats:
        print(f"\nrandom geometries ({stats['count']}): gap mean {stats['mean_pct']:.3f} %, median "
              f"{stats['median_pct']:.3f} %, 95th pct {stats['p95_pct']:.3f} %, worst {stats['worst_pct']:.3f} %, "
              f"SCA within 0.1 %: {100 * stats['within_0.1pct']:.0f} %")
    render(out, {"provenance": meta, "cases": _sorted_cases(cases), "geometries": geo_cases},
           figures_too=not args.no_figures)
    print(f"{len(cases)} cases in {time.perf_counter() - t0:.1f} s; results in {out}/")
    return 0


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress(total: int):
    if not sys.stdout.isatty():
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="case", desc="cases")


def _entry() -> int:
    debug = "--debug" in sys.argv[1:]
    try:
        return main()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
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
