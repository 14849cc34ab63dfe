"""Benchmark of backend "global": certified gap, status and time on hard cases.

    python benchmarks/bench_global.py [--repeat 1] [--cases short fine turning weak] [--tol 1e-3]
                                      [--work-limit W] [--time-limit S]

``short``: the paper's geometry at T = 25, 30, 35 s, L = 100 and 400 (the UAV turns long
before Bob). ``fine``: T = 60 s at dt = 0.25 s and 0.01 s (N = 240 and 6000).
``turning``: a random geometry where the UAV turns far from Bob (T = 67 s) and one with a
tiny optimum hidden in one slot (T = 87 s). ``weak``: a slow UAV on a weak link
(T = 121 s, v_max 5 m/s, xi0 50 dB, L = inf). Each row: the design's AESR, the certified
upper bound, the certified gap (bound - AESR) / bound, the status (``optimal`` iff the
gap is within the backend's tol / atol), what ended the run, the work spent and the wall time
(median over repeats). The global backend's default work limit unless ``--work-limit``;
no time cap unless ``--time-limit``. Writes ``benchmarks/results/global.json``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from record import write

from nlpsec import Scenario, solve

CASES = {
    "short": [dict(T=T, L=L) for T in (25.0, 30.0, 35.0) for L in (100.0, 400.0)],
    "fine": [dict(T=60.0, dt=0.25, L=400.0), dict(T=60.0, dt=0.01, L=400.0)],
    "turning": [dict(T=67.0, L=1000.0, bob=(-276.2, 17.2), eve=(-40.7, -437.7), q_start=(113.1, 282.1),
                     q_end=(74.4, -191.9)),
                dict(T=87.0, L=100.0, bob=(-122.3, 256.3), eve=(284.6, -487.2), q_start=(-162.7, -392.2),
                     q_end=(262.0, -311.7))],
    "weak": [dict(T=121, dt=1, L=math.inf, H=100, v_max=5, p_max_dbm=20, p_avg_dbm=14, xi0_db=50,
                  eps_bob=1.1822e-4, eps_eve=6.7463e-3, bob=(215.7, 33.9), eve=(353.7, -396.6),
                  q_start=(242.2, -344.4), q_end=(-119.4, -79.2))],
}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--cases", nargs="+", choices=sorted(CASES), default=sorted(CASES))
    p.add_argument("--tol", type=float, default=1e-3)
    p.add_argument("--work-limit", type=int, default=None)
    p.add_argument("--time-limit", type=float, default=None)
    args = p.parse_args(argv)
    opts = {"tol": args.tol}
    if args.work_limit is not None:
        opts["work_limit"] = args.work_limit
    if args.time_limit is not None:
        opts["time_limit"] = args.time_limit
    print("| case | N | AESR | bound | cert. gap [%] | status | stopped by | work | wall [s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for group in args.cases:
        for kw in CASES[group]:
            s = Scenario.paper(**kw)
            times = []
            for _ in range(args.repeat):
                t = time.perf_counter()
                sol = solve(s, backend="global", **opts)
                times.append(time.perf_counter() - t)
            c = sol.certificate
            row = {"group": group, "scenario": s.to_dict(), "N": s.N, "aesr": sol.aesr, "upper_bound": sol.upper_bound,
                   "certified_gap": sol.certified_gap, "status": sol.status, "stopped_by": c.stopped_by,
                   "work": c.work, "wall_time_s": statistics.median(times), "repeats": len(times)}
            rows.append(row)
            name = ", ".join(f"{k}={v:g}" for k, v in kw.items() if k in ("T", "dt", "L"))
            gap = "-" if sol.certified_gap is None else f"{100 * sol.certified_gap:.3f}"
            print(f"| {name} | {s.N} | {sol.aesr:.6f} | {sol.upper_bound:.6f} | {gap} | {sol.status} | "
                  f"{c.stopped_by} | {c.work:,} | {row['wall_time_s']:.1f} |", flush=True)
    print(f"written to {write('global', {'options': opts, 'rows': rows}, argv)}")


if __name__ == "__main__":
    main()
