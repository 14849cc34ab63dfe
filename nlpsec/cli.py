"""``python -m nlpsec solve``: solve one scenario and print a one-screen summary."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys

from . import SCHEMES, solve
from .backends import BACKENDS
from .scenario import Scenario


class OneLineParser(argparse.ArgumentParser):
    """argparse with errors as one line and exit status 2 (no usage dump)."""

    def error(self, message: str):  # one line, exit status 2, no usage dump
        self.exit(2, f"{self.prog}: error: {message}\n")


def parse_blocklength(text: str) -> float:
    """A blocklength from the command line: a positive number or ``inf``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number or 'inf', got {text!r}") from None
    if math.isnan(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number or 'inf', got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m nlpsec", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    p = sub.add_parser("solve", help="solve one scenario (the paper's, with overrides)")
    p.add_argument("--backend", default="nlp", choices=sorted(BACKENDS), help="solver backend")
    p.add_argument("--scheme", default="jtpo", choices=SCHEMES, help="design scheme")
    p.add_argument("--T", type=float, default=60.0, help="flight period [s] (default 60)")
    p.add_argument("--dt", type=float, default=1.0, help="slot length [s] (default 1)")
    p.add_argument("--L", type=parse_blocklength, default=400.0, help="blocklength, or inf (default 400)")
    p.add_argument("--starts", type=int, default=None, help="multi-start count (backend default)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: CPUs)")
    p.add_argument("--json", metavar="FILE", help="write the solution as JSON to FILE")
    p.add_argument("--verbose", action="store_true", help="log progress")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    try:
        scenario = Scenario.paper(T=args.T, dt=args.dt, L=args.L)
        if args.starts is not None and args.starts < 1:
            raise ValueError(f"--starts must be >= 1, got {args.starts}")
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {args.workers}")
        out = open(args.json, "w") if args.json else None
    except (ValueError, OSError) as exc:
        if args.debug:
            raise
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    sol = solve(scenario, backend=args.backend, scheme=args.scheme,
                starts=args.starts, seed=args.seed, workers=args.workers)
    print(sol.summary())
    if out is not None:
        with out:
            json.dump(sol.to_dict(), out, indent=1)
        print(f"solution written to {args.json}")
    return 0 if sol.aesr is not None else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
