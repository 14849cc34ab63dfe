"""Benchmark of the certified upper bound (nlpsec.upper_bound) as N grows.

    python benchmarks/bench_bound.py [--repeat 3]

Paper scenario, L = 400, dt = T / N, at T = 60 s (the UAV hovers: steps 1-3 only) and
T = 40 s (it turns before Bob: the pivot search runs too). Medians over repeats, one
core. "boxes" counts every box the branch and bounds examined, over the whole λ search
and the pivot cells. Writes ``benchmarks/results/bound.json``.
"""

from __future__ import annotations

import argparse
import statistics
import time

from record import write

from nlpsec import Scenario, upper_bound


def run(T: float, N: int, repeat: int):
    s = Scenario.paper(T=T, dt=T / N)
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
    ap.add_argument("--T", type=float, nargs="+", default=[60.0, 40.0])
    args = ap.parse_args(argv)
    print("| T [s] | N | wall [s] | boxes | bound | lambda [1/W] | pivot slot | status |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for T in args.T:
        for N in args.N:
            wall, b = run(T, N, args.repeat)
            pivot = None if b.pivot is None else b.pivot.slot
            rows.append({"T": T, "N": N, "wall_time_s": wall, "boxes": b.boxes, "bound": b.value, "lam": b.lam,
                         "pivot_slot": pivot, "status": b.status, "repeats": args.repeat})
            print(f"| {T:g} | {N} | {wall:.2f} | {b.boxes:,} | {b.value:.6f} | {b.lam:.3f} | "
                  f"{'-' if pivot is None else pivot} | {b.status} |")
    print(f"written to {write('bound', {'rows': rows}, argv)}")


if __name__ == "__main__":
    main()
