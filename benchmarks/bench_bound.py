"""Benchmark of the certified upper bound (nlpsec.upper_bound) as N grows.

    python benchmarks/bench_bound.py [--repeat 3]

Paper scenario, T = 60 s, L = 400, dt = T / N. Medians over repeats, one core (the
bound is numpy only). "boxes" counts every box the branch and bounds examined, over
the whole λ search.
"""

from __future__ import annotations

import argparse
import statistics
import time

from nlpsec import Scenario, upper_bound


def run(N: int, repeat: int):
    s = Scenario.paper(T=60.0, dt=60.0 / N)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        b = upper_bound(s)
        times.append(time.perf_counter() - t)
    return statistics.median(times), b


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--N", type=int, nargs="+", default=[60, 120, 240])
    args = ap.parse_args(argv)
    print("| N | wall [s] | boxes | bound | lambda [1/W] | status |")
    print("|---|---|---|---|---|---|")
    for N in args.N:
        wall, b = run(N, args.repeat)
        print(f"| {N} | {wall:.2f} | {b.boxes:,} | {b.value:.6f} | {b.lam:.3f} | {b.status} |")


if __name__ == "__main__":
    main()
