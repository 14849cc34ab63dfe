"""``python -m compare.gap``: how far the paper's SCA and the direct NLP land from the certified optimum.

For every case (T, L) of the study, every scheme (jtpo, poft, ftp-inf) is solved by
every backend (nlp: multi-start Ipopt on (7); sca: the paper's Algorithm 1; global: a
design with a certified upper bound, jtpo only). Each case gets the tightest certified
upper bound on the optimal AESR of the joint problem (7) that the run has: the smaller
of :func:`nlpsec.upper_bound` and the global backend's certificate. Every row reports
``certified_gap = (bound - AESR) / bound`` in %: no design can beat the bound, so that is
at most the row's distance from the global optimum (for POFT and FTP-Inf: from the
joint problem's optimum). Every AESR is the exact model's value, eq. (4) with [.]^+,
times (1 - eps), on a design that passed ``check_feasible``.

The study runs on the paper's scenario (Section IV), or on ``--scenario FILE.json``
(``Scenario.to_json`` format, as ``python -m nlpsec solve --scenario``), over the flight
periods ``--T`` and blocklengths ``--L`` (default: the paper's sweep, or the file's T and
L). ``--geometries K`` adds K random whole scenarios (:mod:`compare.sampler`).

Each finished case is appended at once to ``journal.jsonl`` in ``--out``; ``gap.csv``,
``gap.json``, ``gap.md`` and the run file ``run.json`` (provenance and timings) are
rewritten from it as the run goes, the figures and ``against_paper.md`` at the end. By
default ``--out`` is ``results/`` for the default study, ``results/scenarios/<file
stem>/`` for ``--scenario``, ``results/quick/`` for any other selection, so the committed
results are never overwritten by a smaller study (both folders are git-ignored). The
tables hold no timing, date or commit, so a rerun that reproduces the numbers leaves them
unchanged (``compare/README.md``).

A run that stops keeps what it finished: ``--resume`` runs only the cases its journal
lacks (a journal of another study is refused), ``--fresh`` starts over. Under Dask, a
case whose worker dies runs again on another worker, or is recorded as failed with the
reason, never as a solver status (:func:`compare.study.dask_cases`).

Progress: a bar on stderr when stderr is a terminal, else one log line per finished case
on stderr; ``-v`` adds the package's DEBUG log. SIGINT (Ctrl-C) and SIGTERM stop the
workers, keep the cases already journalled and written, and exit 130 and 143.

The pieces: :mod:`compare.records` (rows, cases, the gap arithmetic), :mod:`compare.tables`
and :mod:`compare.io` (the files), :mod:`compare.sampler` (random scenarios),
:mod:`compare.study` (the study and its cases), :mod:`compare.journal` and
:mod:`compare.runner` (the run and its record), :mod:`compare.figures` and
:mod:`compare.report` (drawn from the records).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
from pathlib import Path

from nlpsec import SCHEMES, Scenario
from nlpsec.backends import BACKENDS
from nlpsec.cli import (HelpFormatter, OneLineParser, configure_logging, nonneg_int, parse_blocklength,
                        positive_float, positive_int, read_scenario_file, scenario_error_option)

from . import figures, report
from .figures_geometry import fig_geometries_cdf
from .io import provenance
from .journal import JOURNAL, JournalError, read_journal
from .records import geometry_stats
from .runner import rebuild, run_study
from .study import (DEFAULT_BACKENDS, DEFAULT_L, DEFAULT_STARTS, DEFAULT_T, DEFAULT_TIME_LIMIT, DEFAULT_WORK_LIMIT,
                    Study, Terminated,
                    connect, raise_terminated)
from .tables import aligned_table, answer_rows

log = logging.getLogger("compare.gap")

QUICK_T = (42.0, 60.0)
QUICK_L = (400.0,)
QUICK_STARTS = 8
DEFAULT_OUT = Path("results")
QUICK_OUT = DEFAULT_OUT / "quick"
SCENARIOS_OUT = DEFAULT_OUT / "scenarios"


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m compare.gap", description=__doc__.split("\n\n")[0].replace("``", ""),
                      formatter_class=HelpFormatter)
    p.add_argument("--scenario", metavar="FILE.json", default=None,
                   help="run the study on this scenario (Scenario.to_json format, as python -m nlpsec solve "
                        "--scenario) instead of the paper's; --T and --L sweep it (default: the file's T and L)")
    p.add_argument("--T", type=positive_float, nargs="+", default=None,
                   help=f"flight periods [s] (default: {' '.join(f'{t:g}' for t in DEFAULT_T)}; "
                        "with --scenario: the file's)")
    p.add_argument("--L", type=parse_blocklength, nargs="+", default=None,
                   help="blocklengths [channel uses], 'inf' allowed (default: 100 400 1000; with --scenario: the file's)")
    p.add_argument("--schemes", nargs="+", choices=SCHEMES, default=list(SCHEMES),
                   help=f"schemes (default: {' '.join(SCHEMES)})")
    p.add_argument("--backends", nargs="+", choices=sorted(BACKENDS), default=list(DEFAULT_BACKENDS),
                   help=f"backends (default: {' '.join(DEFAULT_BACKENDS)}; global solves jtpo only)")
    p.add_argument("--starts", type=positive_int, default=DEFAULT_STARTS, help="NLP multi-start count per solve")
    p.add_argument("--work-limit", type=positive_int, default=DEFAULT_WORK_LIMIT, metavar="W",
                   help="work units per case of the global backend (boxes bounded and the chain's programme; "
                        "the first bound gets half): the same numbers on every machine")
    p.add_argument("--time-limit", type=positive_float, default=DEFAULT_TIME_LIMIT, metavar="S",
                   help="a time cap [s] per case of the certified bound and of the global backend (default: none); "
                        "where it binds, the results depend on the machine's speed")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed of the random starts and geometries")
    p.add_argument("--workers", type=positive_int, default=None, help="local worker processes (default: CPUs)")
    p.add_argument("--out", default=None,
                   help=f"output directory (default: {DEFAULT_OUT}/ for the default study, {SCENARIOS_OUT}/<file "
                        f"stem>/ for --scenario, {QUICK_OUT}/ for --quick or any other selection)")
    p.add_argument("--quick", action="store_true",
                   help=f"small study: T 42 60, L 400 (with --scenario: the file's), {QUICK_STARTS} starts")
    p.add_argument("--resume", action="store_true",
                   help=f"go on with the study in --out: skip the cases its {JOURNAL} holds (a journal of "
                        "another study is refused)")
    p.add_argument("--fresh", action="store_true",
                   help=f"start over in --out even if its {JOURNAL} holds an unfinished run")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                   help="run the cases on this Dask cluster (needs: pip install .[dask])")
    p.add_argument("--geometries", type=nonneg_int, default=0, metavar="K",
                   help="add K random whole scenarios (geometry and radio parameters, compare/sampler.py; jtpo)")
    p.add_argument("--no-bound", action="store_true",
                   help="skip nlpsec.upper_bound per case (the global backend, when it runs, still certifies)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="log progress on stderr (DEBUG for the nlpsec and compare loggers)")
    p.add_argument("--replot", metavar="DIR", default=None,
                   help=f"solve nothing: redraw every figure and against_paper.md into DIR, from DIR/{JOURNAL} "
                        "(rebuilding the tables) or else DIR/gap.json")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    return p


def study_from_args(parser, args, argv) -> Study:
    """The study the options describe; a bad scenario file, T or L is ``parser.error``."""
    if args.scenario:
        data = read_scenario_file(parser, args.scenario)
        try:
            base = Scenario.from_dict(data)
        except (ValueError, TypeError) as exc:
            parser.error(f"argument --scenario: {exc}")
        Ts, Ls = args.T or (base.T,), args.L or (base.L,)
    else:
        base = Scenario.paper()
        Ts, Ls = (args.T or QUICK_T, args.L or QUICK_L) if args.quick else (args.T or DEFAULT_T, args.L or DEFAULT_L)
    if args.quick and "--starts" not in (argv if argv is not None else sys.argv[1:]):
        args.starts = QUICK_STARTS
    study = Study(base=base.to_dict(), T=tuple(Ts), L=tuple(Ls), schemes=tuple(args.schemes),
                  backends=tuple(args.backends), starts=args.starts, seed=args.seed, bound=not args.no_bound,
                  time_limit=args.time_limit, work_limit=args.work_limit, geometries=args.geometries,
                  scenario_file=args.scenario)
    try:
        study.scenarios()
    except ValueError as exc:
        given = {name for name in ("T", "L") if getattr(args, name)}
        parser.error(f"argument {scenario_error_option(str(exc), given, bool(args.scenario))}: {exc}")
    return study


def output_dir(args, study: Study) -> Path:
    """``--out``; else ``results/scenarios/<file stem>/`` for ``--scenario``, ``results/``
    for the default study and ``results/quick/`` for any other."""
    if args.out is not None:
        return Path(args.out)
    if args.scenario:
        return SCENARIOS_OUT / Path(args.scenario).stem
    default = Study(base=Scenario.paper().to_dict(), T=DEFAULT_T, L=DEFAULT_L)
    return DEFAULT_OUT if study == default and not args.quick else QUICK_OUT


def check_writable(parser, out: Path) -> None:
    """``parser.error`` on ``--out`` unless ``out`` is, or can be made, a writable
    directory; creates nothing."""
    target = out.resolve()
    while not target.exists():
        target = target.parent
    if not target.is_dir():
        parser.error(f"argument --out: cannot write to {out} ({target} is not a directory)")
    if not os.access(target, os.W_OK | os.X_OK):
        parser.error(f"argument --out: cannot write to {out} ({target} is not writable)")


def render(out: Path, doc: dict, figures_too: bool = True) -> None:
    """Figures (``compare.figures``) and the report against the paper (``compare.report``)
    of one study, ``doc`` in the form of gap.json (gaps set), written into ``out``."""
    cases, geo_cases = doc.get("cases", []), doc.get("geometries", [])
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
    """Redraw a study's figures and report; when the folder holds a journal, first rebuild
    the tables from it (a run killed outright leaves them behind the journal)."""
    d = Path(directory)
    try:
        state = read_journal(d / JOURNAL)
    except JournalError as exc:
        parser.error(f"argument --replot: {exc}")
    if state is not None:
        doc = rebuild(d, state)
    else:
        src = d / "gap.json"
        try:
            doc = json.loads(src.read_text())
        except (OSError, ValueError) as exc:
            parser.error(f"argument --replot: cannot read {src} ({exc}) and {d} holds no {JOURNAL}")
    render(d, doc)
    return 0


def journal_state(parser, args, out: Path, study: Study):
    """The journal to go on from in ``out`` (None: start a new one), as ``--resume`` and
    ``--fresh`` say; ``parser.error`` when it would mix two studies or drop an unfinished
    run without being told to."""
    path = out / JOURNAL
    try:
        state = read_journal(path)
    except JournalError as exc:
        if args.fresh:
            return None
        parser.error(f"argument --out: {exc}; give another --out, or --fresh to replace it")
    if state is None or args.fresh:
        if state is None and args.resume:
            log.info("no journal in %s: the study starts from its first case", out)
        return None
    differs = state.differences(study.to_dict())
    if args.resume:
        if differs:
            parser.error(f"argument --resume: {path} is the journal of another study (it differs in "
                         f"{', '.join(differs)}); give another --out, or --fresh to start this study there")
        return state
    total = state.header.get("cases", 0)
    if len(state.cases) < total:
        what = "this study" if not differs else "another study"
        parser.error(f"argument --out: {out} holds an unfinished run of {what} ({len(state.cases)} of {total} cases "
                     f"in {JOURNAL}); --resume to finish it, or --fresh to start over")
    return None   # a finished run: this one replaces it


def connect_or_exit(parser, address: str):
    """The Dask client of the scheduler at ``address``; ``parser.error`` saying what to
    check when it cannot be reached."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        parser.error("argument --scheduler: needs dask.distributed: pip install '.[dask]'")
    try:
        return connect(address)
    except Exception as exc:  # distributed raises OSError or TimeoutError, with its own words
        parser.error(f"argument --scheduler: cannot reach a Dask scheduler at {address} "
                     f"({type(exc).__name__}: {exc}); check the address and port, that `dask scheduler` "
                     "runs there, and that this machine can reach it")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.verbose, app="compare")
    if args.replot:
        return replot(parser, args.replot)
    if args.resume and args.fresh:
        parser.error("argument --fresh: not allowed with --resume")
    study = study_from_args(parser, args, argv)
    out = output_dir(args, study)
    check_writable(parser, out)
    state = journal_state(parser, args, out, study)
    client = connect_or_exit(parser, args.scheduler) if args.scheduler else None
    in_main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, raise_terminated) if in_main else None
    try:
        out.mkdir(parents=True, exist_ok=True)
        executor = f"dask {args.scheduler}" if client is not None else f"local, {args.workers or 'default'} workers"
        res = run_study(out, study, provenance(executor), state, client=client, workers=args.workers)
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, old_term)
        if client is not None:
            client.close()
    if res.doc is None:   # interrupted, or the scheduler lost
        print(res.summary, file=sys.stderr)
        return res.code
    head, rows = answer_rows(res.doc["cases"], study.backends)
    if len(head) > 2:
        print(aligned_table(head, rows))
    if res.doc["geometry_stats"]:
        _print_geometry_line(res.doc["geometry_stats"])
    render(out, res.doc, figures_too=not args.no_figures)
    print(res.summary)
    return res.code


def _print_geometry_line(stats: dict) -> None:
    print(f"\nrandom scenarios: {stats['count']}, {stats['zero_optimum']} with optimum 0 (apart); "
          f"over the {stats['positive']} others, below the certified bound:")
    for backend in sorted(k[len("certified_gap_"):] for k in stats if k.startswith("certified_gap_")):
        cg = stats[f"certified_gap_{backend}"]
        print(f"  {backend}: median {cg['median_pct']:.3f} %, worst {cg['worst_pct']:.3f} %, "
              f"within 0.1 % on {100 * cg['within_0.1pct']:.1f} %, within 1 % on {100 * cg['within_1pct']:.1f} %")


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
