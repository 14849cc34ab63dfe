"""Benchmark of backend "global" against the targets of issue 10.

    python benchmarks/bench_global.py [--repeat 1] [--time-limit 60] [--cases short fine] [--tol 1e-3]

``short``: the paper's geometry at T = 25, 30, 35 s, L = 100 and 400 (the UAV turns long
before Bob; target: certified within 1 %). ``fine``: T = 60 s, dt = 0.25 s (N = 240;
target: within 0.1 % in <= 60 s). ``issue10``: the turning (T = 67 s) and hidden-optimum
(T = 87 s) geometries of issue 10. Each row: the design's AESR, the certified upper
bound, the certified gap (bound - AESR) / bound, the status (``optimal`` iff the gap is
within tol / atol = 1e-5; ``--tol``, default 1e-3) and the wall time (median over repeats; 2 workers for
the multi-start). The default study and the random geometries are measured with the
harness: ``python -m compare.gap --backends nlp sca global`` and
``python -m compare.gap --T 60 --L 400 --schemes jtpo --backends nlp sca global --geometries 50``.
"""

from __future__ import annotations

import argparse
import statistics
import time

from nlpsec import Scenario, solve

CASES = {
    "short": [dict(T=T, L=L) for T in (25.0, 30.0, 35.0) for L in (100.0, 400.0)],
    "fine": [dict(T=60.0, dt=0.25, L=400.0)],
    # the two geometries of issue 10: the UAV turns far from Bob; a tiny optimum hidden
    "issue10": [dict(T=67.0, L=1000.0, bob=(-276.2, 17.2), eve=(-40.7, -437.7), q_start=(113.1, 282.1),
                     q_end=(74.4, -191.9)),
                dict(T=87.0, L=100.0, bob=(-122.3, 256.3), eve=(284.6, -487.2), q_start=(-162.7, -392.2),
                     q_end=(262.0, -311.7))],
}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--time-limit", type=float, default=60.0)
    p.add_argument("--cases", nargs="+", choices=sorted(CASES), default=sorted(CASES))
    p.add_argument("--tol", type=float, default=1e-3,
                   help="the relative gap asked for (the short flights' target is 1e-2: certified within 1 %%)")
    args = p.parse_args(argv)
    print("| case | N | AESR | bound | cert. gap [%] | status | wall [s] | best from |")
    print("|---|---|---|---|---|---|---|---|")
    for group in args.cases:
        for kw in CASES[group]:
            s = Scenario.paper(**kw)
            times = []
            for _ in range(args.repeat):
                t = time.perf_counter()
                sol = solve(s, backend="global", time_limit=args.time_limit, tol=args.tol)
                times.append(time.perf_counter() - t)
            name = ", ".join(f"{k}={v:g}" for k, v in kw.items() if k in ("T", "dt", "L"))
            print(f"| {name} | {s.N} | {sol.aesr:.6f} | {sol.upper_bound:.6f} | {100 * sol.certified_gap:.3f} | "
                  f"{sol.status} | {statistics.median(times):.1f} | {sol.info.get('best_from')} |", flush=True)


if __name__ == "__main__":
    main()
