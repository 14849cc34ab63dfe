"""``python -m nlpsec``: solve one scenario, or bound its optimum, from the shell.

``python -m nlpsec solve [scenario options] [--backend ...]`` prints a one-screen
summary of the solution; ``python -m nlpsec bound [scenario options]`` prints the
certified upper bound (:func:`nlpsec.upper_bound`). The scenario is the paper's
(Section IV), or ``--scenario FILE.json`` (``Scenario.to_json`` format), with every
field overridable by its flag. ``--json FILE`` (or ``-`` for stdout) writes the result
as JSON.

Errors in the input exit with status 2 and one line
``<prog>: error: argument --OPTION: <what is wrong>``, the same wording as
``python -m compare.gap`` (both use the argument types and :class:`OneLineParser` of
this module).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import re
import sys

from . import SCHEMES, solve
from .backends import BACKENDS
from .scenario import EPS_MAX, L_MIN, P_MAX_DBM_RANGE, XI0_DB_RANGE, Scenario

__all__ = ["main", "build_parser", "OneLineParser", "HelpFormatter", "configure_logging",
           "parse_blocklength", "positive_int", "nonneg_int", "positive_float", "read_scenario_file",
           "scenario_error_option"]


class OneLineParser(argparse.ArgumentParser):
    """argparse with errors as one line and exit status 2 (no usage dump)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Adds ``(default: X)`` to an option's help once, and only when it says something:
    not for None/False defaults, nor when the help already gives the default."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or any(action.default is v for v in (None, False, True, argparse.SUPPRESS)):
            return text
        return super()._get_help_string(action)


# ---- argument types shared by both CLIs (one wording for one error) ----------------
def parse_blocklength(text: str) -> float:
    """A blocklength from the command line: a number >= :data:`~nlpsec.scenario.L_MIN`
    [channel uses] or ``inf``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number >= {L_MIN:g} or 'inf', got {text!r}") from None
    if not value >= L_MIN:
        raise argparse.ArgumentTypeError(f"must be a number >= {L_MIN:g} or 'inf', got {text!r}")
    return value


def _integer(text: str, low: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    return _integer(text, 1, "an integer >= 1")


def nonneg_int(text: str) -> int:
    """An integer >= 0."""
    return _integer(text, 0, "an integer >= 0")


def positive_float(text: str) -> float:
    """A finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """A finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


# ---- logging (the application's side: the package itself configures nothing) ------
_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is when a record arrives (not when the handler
    was made), so a replaced stderr (pytest's capture, a redirect) is followed."""

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stderr
        super().emit(record)


def configure_logging(verbose: bool, app: str | None = None) -> None:
    """One stderr handler on the root logger: WARNING and up, plus ``app`` (e.g.
    ``"compare"``) at INFO; ``verbose``: DEBUG for ``nlpsec`` and ``app``. Calling it
    again replaces the handler (``main`` may run more than once in a process), and
    without ``verbose`` the ``nlpsec`` logger is left to inherit the root's level."""
    root = logging.getLogger()
    for h in [h for h in root.handlers if getattr(h, "_nlpsec_cli", False)]:
        root.removeHandler(h)
    handler = _StderrHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(_FORMAT, datefmt="%H:%M:%S"))
    handler._nlpsec_cli = True
    root.addHandler(handler)
    if root.level == logging.NOTSET or root.level > logging.WARNING:
        root.setLevel(logging.WARNING)
    logging.getLogger("nlpsec").setLevel(logging.DEBUG if verbose else logging.NOTSET)
    if app:
        logging.getLogger(app).setLevel(logging.DEBUG if verbose else logging.INFO)


# ---- the scenario options -----------------------------------------------------------
#: Scenario field -> its option (also used to name the option in a Scenario error)
SCENARIO_OPTIONS = {
    "T": "--T", "dt": "--dt", "L": "--L", "H": "--H", "v_max": "--v-max",
    "p_max_dbm": "--p-max-dbm", "p_avg_dbm": "--p-avg-dbm", "xi0_db": "--xi0-db",
    "eps_bob": "--eps-bob", "eps_eve": "--eps-eve",
    "bob": "--bob", "eve": "--eve", "q_start": "--q-start", "q_end": "--q-end",
}
_HELP = {
    "T": "flight period T [s]", "dt": "slot length [s]; T / dt must be an integer >= 2",
    "L": f"blocklength [channel uses], >= {L_MIN:g}, or inf", "H": "flight altitude H [m]",
    "v_max": "maximum speed [m/s]",
    "p_max_dbm": "peak power P_max [dBm], in [{:g}, {:g}]".format(*P_MAX_DBM_RANGE),
    "p_avg_dbm": f"average power P_bar [dBm], in [{P_MAX_DBM_RANGE[0]:g}, P_max] (default: P_max / 2)",
    "xi0_db": "reference SNR xi0 [dB re 1/W], in [{:g}, {:g}]".format(*XI0_DB_RANGE),
    "eps_bob": f"decoding error probability at Bob, in (0, {EPS_MAX:g})",
    "eps_eve": f"information leakage at Eve, in (0, {EPS_MAX:g})", "bob": "Bob's position [m]",
    "eve": "Eve's position [m]", "q_start": "UAV start position [m]", "q_end": "UAV end position [m]",
}


def _fmt_default(value) -> str:
    if isinstance(value, tuple):
        return " ".join(f"{v:g}" for v in value)
    return f"{value:g}"


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("scenario (the paper's Section IV unless given)")
    g.add_argument("--scenario", metavar="FILE.json",
                   help="start from this scenario (Scenario.to_json format); the flags below override it")
    for f in dataclasses.fields(Scenario):
        opt, text = SCENARIO_OPTIONS[f.name], _HELP[f.name]
        if f.default is not None and "default" not in text:
            text += f" (default: {_fmt_default(f.default)})"
        if f.name in ("bob", "eve", "q_start", "q_end"):
            g.add_argument(opt, dest=f.name, type=finite_float, nargs=2, metavar=("X", "Y"), help=text)
        elif f.name == "L":
            g.add_argument(opt, dest=f.name, type=parse_blocklength, help=text)
        else:
            kind = positive_float if f.name in ("T", "dt", "H", "v_max") else finite_float
            g.add_argument(opt, dest=f.name, type=kind, help=text)


def read_scenario_file(parser: argparse.ArgumentParser, path: str) -> dict:
    """The Scenario fields in the JSON file ``path`` (``Scenario.to_json`` format, any
    subset of the fields); an unreadable file, bad JSON or an unknown field is
    ``parser.error`` on ``--scenario``. The values are checked by ``Scenario`` itself."""
    try:
        with open(path) as fh:
            text = fh.read()
    except OSError as exc:
        parser.error(f"argument --scenario: cannot read {path}: {exc.strerror or exc}")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        parser.error(f"argument --scenario: {path} is not valid JSON ({exc})")
    if not isinstance(data, dict):
        parser.error(f"argument --scenario: {path} must hold a JSON object of Scenario fields")
    unknown = sorted(set(data) - set(SCENARIO_OPTIONS))
    if unknown:
        parser.error(f"argument --scenario: {path}: unknown Scenario fields {unknown}; "
                     f"valid fields are {sorted(SCENARIO_OPTIONS)}")
    return data


def scenario_from_args(parser: argparse.ArgumentParser, args) -> Scenario:
    """The scenario the options describe; a bad value is ``parser.error`` naming its option."""
    data = read_scenario_file(parser, args.scenario) if args.scenario else {}
    flags = {name: getattr(args, name) for name in SCENARIO_OPTIONS if getattr(args, name) is not None}
    try:
        return Scenario.from_dict({**data, **flags})
    except (ValueError, TypeError) as exc:
        if getattr(args, "debug", False):
            raise
        parser.error(f"argument {scenario_error_option(str(exc), flags, bool(args.scenario))}: {exc}")


def scenario_error_option(message: str, flags, from_file: bool) -> str:
    """The option to blame for a Scenario error ``message``: the first field it names
    that is in ``flags`` (the fields given as options); else ``--scenario`` when a file
    was read; else the first field it names."""
    named = sorted((m.start(), name) for name in SCENARIO_OPTIONS
                   for m in [re.search(rf"(?<![\w]){re.escape(name)}(?![\w])", message)] if m)
    for _, name in named:
        if name in flags:
            return SCENARIO_OPTIONS[name]
    if from_file:
        return "--scenario"
    return SCENARIO_OPTIONS[named[0][1]] if named else "--scenario"


# ---- the parser -----------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m nlpsec", description=__doc__.split("\n\n")[0].replace("``", ""),
                           formatter_class=HelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser,
                                metavar="{solve,bound}")
    p = sub.add_parser("solve", help="solve one scenario", formatter_class=HelpFormatter,
                       description="Solve one scenario and print a summary of the solution.")
    p.add_argument("--backend", default="nlp", choices=sorted(BACKENDS), help="solver backend")
    p.add_argument("--scheme", default="jtpo", choices=SCHEMES, help="design scheme")
    p.add_argument("--starts", type=positive_int, default=None,
                   help="multi-start count (default: the backend's, nlp 32, sca 1)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed of the random starts")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes (default: this process for small jobs, starts x N < 4096; "
                        "else one per CPU)")
    _common(p, "write the solution as JSON to FILE ('-': stdout, the summary then goes to stderr)")
    add_scenario_arguments(p)
    p.set_defaults(run=_solve, parser=p)

    b = sub.add_parser("bound", help="certified upper bound on the optimal AESR", formatter_class=HelpFormatter,
                       description="Print the certified upper bound on the optimal AESR (nlpsec.upper_bound): "
                                   "value [bits/channel use], status, lam [1/W], wall time [s].")
    _common(b, "write the bound as JSON to FILE ('-': stdout, the summary then goes to stderr)")
    add_scenario_arguments(b)
    b.set_defaults(run=_bound, parser=b)
    return parser


def _common(p: argparse.ArgumentParser, json_help: str) -> None:
    p.add_argument("--json", metavar="FILE", help=json_help)
    p.add_argument("-v", "--verbose", action="store_true", help="log progress (DEBUG for the nlpsec logger) on stderr")
    p.add_argument("--debug", action="store_true", help="show tracebacks")


def _open_json(parser, path):
    if path is None:
        return None
    if path == "-":
        return sys.stdout
    try:
        return open(path, "w")
    except OSError as exc:
        parser.error(f"argument --json: cannot write {path}: {exc.strerror or exc}")


def _write_json(out, doc: dict, path: str) -> None:
    json.dump(doc, out, indent=1)
    out.write("\n")
    if out is not sys.stdout:
        out.close()


def _solve(parser, args, scenario, out) -> int:
    sol = solve(scenario, backend=args.backend, scheme=args.scheme,
                starts=args.starts, seed=args.seed, workers=args.workers)
    text = sys.stderr if out is sys.stdout else sys.stdout
    print(sol.summary(), file=text)
    if out is not None:
        _write_json(out, sol.to_dict(), args.json)
        if out is not sys.stdout:
            print(f"solution written to {args.json}", file=text)
    return 0 if sol.aesr is not None else 1


def _bound(parser, args, scenario, out) -> int:
    from . import upper_bound

    b = upper_bound(scenario)
    text = sys.stderr if out is sys.stdout else sys.stdout
    s = scenario
    L = "inf" if math.isinf(s.L) else f"{s.L:g}"
    print(f"T={s.T:g} s N={s.N} L={L}\n"
          f"bound: {b.value:.6f} bits/channel use (no feasible design has a larger AESR)\n"
          f"status: {b.status}" + (f" ({b.message})" if b.message else "") + "\n"
          f"lam: {b.lam:.6g} 1/W\nwall time: {b.wall_time:.3f} s", file=text)
    if out is not None:
        _write_json(out, {**b.to_dict(), "scenario": s.to_dict()}, args.json)
        if out is not sys.stdout:
            print(f"bound written to {args.json}", file=text)
    return 0 if b.status == "optimal" else 1


def main(argv=None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    sub = args.parser
    if extra:  # reported by the subcommand, so that every error of a command has its prefix
        sub.error(f"unrecognized arguments: {' '.join(extra)}")
    configure_logging(args.verbose)
    try:
        scenario = scenario_from_args(sub, args)
        if getattr(args, "backend", None) == "global" and getattr(args, "scheme", "jtpo") != "jtpo":
            sub.error(f"argument --scheme: backend 'global' certifies the joint problem only, "
                      f"use 'jtpo' (got {args.scheme!r})")
        out = _open_json(sub, args.json)
        return args.run(sub, args, scenario, out)
    except SystemExit:
        raise
    except Exception as exc:
        if args.debug:
            raise
        sub.exit(1, f"{sub.prog}: error: {type(exc).__name__}: {exc} (rerun with --debug for a traceback)\n")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
