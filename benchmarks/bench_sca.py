"""Benchmark of Algorithm 1 (backend "sca"): the parametrised (DPP, compiled once)
problems against the same loop rebuilding the CVXPY problems every iteration.

    python benchmarks/bench_sca.py [--repeat 3]

Medians over repeats; "total" includes building and compiling the problems (CVXPY
and Clarabel already imported).
"""

from __future__ import annotations

import argparse
import statistics
import time

import cvxpy  # noqa: F401  (import cost outside the timings)

from nlpsec import Scenario
from nlpsec.backends.sca import algorithm1
from nlpsec.starts import initial_guess


def run(N: int, rebuild: bool, repeat: int) -> tuple[float, float, int, float]:
    s = Scenario.paper(T=60.0, dt=60.0 / N)
    _, q, P = initial_guess(s, 0, 0)
    totals, per_it = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        res = algorithm1(s, q, P, rebuild=rebuild)
        totals.append(time.perf_counter() - t)
        per_it.append(totals[-1] / max(1, res["iterations"]))
    return statistics.median(totals), statistics.median(per_it), res["iterations"], res["aesr"]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    run(60, False, 1)  # warm imports
    print("| N | loop | total [s] | per iteration [s] | iterations | AESR |")
    print("|---|---|---|---|---|---|")
    rows = {}
    for N in (60, 600):
        for rebuild in (False, True):
            total, it, n, value = run(N, rebuild, args.repeat if N == 60 else 1)
            rows[N, rebuild] = it
            name = "rebuild every iteration" if rebuild else "parametrised (DPP)"
            print(f"| {N} | {name} | {total:.3f} | {it:.4f} | {n} | {value:.6f} |")
    for N in (60, 600):
        print(f"\nN = {N}: parametrised loop is {rows[N, True] / rows[N, False]:.1f}x faster per iteration")


if __name__ == "__main__":
    main()
