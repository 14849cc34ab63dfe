"""Benchmark of the NLP backend (medians of repeated runs; a plain script, not a test).

    python benchmarks/bench_nlp.py [--repeat 5]

Prints a Markdown table: one Ipopt solve at N = 60 (solver already built), 64 starts
at N = 60 on 2 workers (active-set search off, pool warm), and one start from the
line-segment start at N = 60, 240, 600, 1200 (dt = T / N, T = 60 s) as ``solve`` runs
it (coarse-to-fine above N = 120), and as a single cold Ipopt solve for comparison.
"""

from __future__ import annotations

import argparse
import statistics
import time

from nlpsec import Scenario, solve
from nlpsec.backends import nlp
from nlpsec.multistart import StartTask
from nlpsec.starts import initial_guess

SETTINGS = nlp.IpoptSettings.of()
COARSE = nlp._DEFAULTS["coarse"]


def one_solve(scenario: Scenario, repeat: int, coarse: int = COARSE):
    kind, q, P = initial_guess(scenario, 0, 0)
    task = StartTask(0, 0, kind, q, P)
    options = {**nlp._DEFAULTS, "coarse": coarse}
    for n, warm in ((scenario.N, False), (scenario.N, True), (COARSE, False)):
        nlp._solver(n, SETTINGS, warm)  # build outside the timing
    times, res = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        res = nlp.run_start(scenario, task, False, options)
        times.append(time.perf_counter() - t)
    return statistics.median(times), res


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    rows = []
    base = Scenario.paper(T=60.0)
    t, res = one_solve(base, args.repeat * 4)
    rows.append(("one solve, N = 60", t, f"{res.iterations} it, AESR {res.aesr:.6f}"))
    solve(base, starts=4, workers=2, polish=0)  # warm the pool
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        sol = solve(base, starts=64, workers=2, polish=0)
        times.append(time.perf_counter() - t0)
    rows.append(("64 starts, N = 60, 2 workers", statistics.median(times),
                 f"best AESR {sol.aesr:.6f}, {sol.n_local_optima} local optima"))
    for coarse in (COARSE, 0):
        for N in (60, 240, 600, 1200):
            if coarse == 0 and N == 60:
                continue
            s = Scenario.paper(T=60.0, dt=60.0 / N)
            t, res = one_solve(s, args.repeat, coarse)
            aesr = "-" if res.aesr is None else f"{res.aesr:.6f}"
            how = "cold single solve" if coarse == 0 else ("coarse-to-fine" if N > 2 * COARSE else "single solve")
            rows.append((f"one start, N = {N} ({how})", t, f"{res.iterations} it, {res.status}, AESR {aesr}"))
    print("| case | median wall time [s] | notes |")
    print("|---|---|---|")
    for name, t, note in rows:
        print(f"| {name} | {t:.3f} | {note} |")


if __name__ == "__main__":
    main()
