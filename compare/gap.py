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

The pieces: :mod:`compare.records` (rows, cases, the gap arithmetic), :mod:`compare.io`
(the files), :mod:`compare.sampler` (random scenarios), :mod:`compare.study` (running
the cases), :mod:`compare.figures` and :mod:`compare.report` (drawn from the records).
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from nlpsec import SCHEMES, Scenario
from nlpsec.backends import BACKENDS
from nlpsec.cli import (HelpFormatter, OneLineParser, configure_logging, nonneg_int, parse_blocklength,
                        positive_float, positive_int)

from . import figures, report
from .figures_geometry import fig_geometries_cdf
from .io import aligned_table, command_line, provenance, summary_rows, write_results
from .records import add_gaps, geometry_stats, sorted_cases
from .sampler import random_geometries
from .study import DEFAULT_TIME_LIMIT, Terminated, case_line, completed_cases, progress, raise_terminated

log = logging.getLogger("compare.gap")

DEFAULT_T = (40.0, 42.0, 45.0, 50.0, 55.0, 60.0, 65.0, 70.0, 75.0, 80.0)
DEFAULT_L = (100.0, 400.0, 1000.0)
QUICK_T = (42.0, 60.0)
QUICK_L = (400.0,)
QUICK_STARTS = 8
DEFAULT_STARTS = 32
DEFAULT_BACKENDS = ("nlp", "sca")
DEFAULT_OUT = Path("results")
QUICK_OUT = DEFAULT_OUT / "quick"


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
    cases, geo_cases = doc.get("cases", []), doc.get("geometries", [])
    for c in cases + geo_cases:
        add_gaps(c)
    if figures_too:
        made, skipped = figures.make_all(out, cases, geo_cases)
        stats = geometry_stats(geo_cases)
        if stats:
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
    settings = {"seed": args.seed, "starts": args.starts, "schemes": args.schemes, "backends": args.backends,
                "bound": not args.no_bound}
    meta = provenance(command_line(), settings, [s.to_dict() for s in scenarios])
    in_main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, raise_terminated) if in_main else None
    try:
        return run_study(args, out, tasks, len(scenarios), meta)
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, old_term)


def _print_geometry_line(stats: dict) -> None:
    line = f"\nrandom geometries ({stats['count']}, {stats['zero_optimum']} with optimum 0):"
    for backend in sorted(k[len("certified_gap_"):] for k in stats if k.startswith("certified_gap_")):
        cg = stats[f"certified_gap_{backend}"]
        line += (f" {backend} certified gap median {cg['median_pct']:.3f} %, worst {cg['worst_pct']:.3f} %, "
                 f"within 1 % on {100 * cg['within_1pct']:.0f} %;")
    print(line)


def run_study(args, out: Path, tasks: list[dict], n_cases: int, meta: dict) -> int:
    """Run the cases, writing the results as each finishes; the exit status."""
    cases: list[dict] = []
    geo_cases: list[dict] = []
    t0 = time.perf_counter()
    try:
        with progress(len(tasks)) as bar:
            for case in completed_cases(tasks, args.workers, args.scheduler):
                (geo_cases if case["key"][0] == "geometry" else cases).append(case)
                write_results(out, cases, geo_cases, meta)
                bar.update(1)
                if not bar.shown:
                    log.info("%s (%d/%d)", case_line(case), len(cases) + len(geo_cases), len(tasks))
    except (KeyboardInterrupt, Terminated) as exc:
        what, code = ("terminated", 143) if isinstance(exc, Terminated) else ("interrupted", 130)
        print(f"{what}: {len(cases)} of {n_cases} cases finished and written to {out}/", file=sys.stderr)
        return code
    write_results(out, cases, geo_cases, meta)
    head, rows = summary_rows(cases, args.schemes, args.backends)
    print(aligned_table(head, rows))
    stats = geometry_stats(geo_cases)
    if stats:
        _print_geometry_line(stats)
    render(out, {"provenance": meta, "cases": sorted_cases(cases), "geometries": geo_cases},
           figures_too=not args.no_figures)
    print(f"{len(cases)} cases in {time.perf_counter() - t0:.1f} s; results in {out}/")
    return 0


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
    sys.exit(_entry())
