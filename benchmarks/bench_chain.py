"""Benchmark of the chain relaxation alone on the paper's turning cases.

    python benchmarks/bench_chain.py [--threads 1 2] [--repeat 1]

The paper's geometry at T = 40 and 42 s, L = 100, 400, 1000: the UAV must turn before it
reaches Bob, and the chain (:class:`nlpsec.relax.ChainRelaxation`) is what certifies
these cases. For each case the design is the 16-start NLP's (seed 0, ``workers=1``); the
chain runs at :func:`nlpsec.relax.design_lambda` of it, in frames along it, with cell
tolerance 2.5e-4 (the global backend's at tol = 1e-3), and refines until its bound is
within 0.1 % of the design (or 100M work units). Each row: the bound, why the chain
stopped, its rounds, boxes and work, and the chain's wall time (median over repeats; the
NLP not counted). Writes ``benchmarks/results/chain.json``.
"""

from __future__ import annotations

import argparse
import statistics
import time

from record import write

import nlpsec
from nlpsec.relax import ChainRelaxation, Slots, design_lambda, lambda_ceiling

CASES = [(T, L) for T in (40.0, 42.0) for L in (100.0, 400.0, 1000.0)]


def run(threads: int, repeat: int) -> list[dict]:
    print(f"| T [s] | L | design AESR | chain bound | stop | rounds | boxes | wall [s] (threads {threads}) |")
    print("|---|---|---|---|---|---|---|---|")
    total, rows = 0.0, []
    for T, L in CASES:
        s = nlpsec.Scenario.paper(T=T, L=L)
        sol = nlpsec.solve(s, backend="nlp", starts=16, workers=1)
        lam = design_lambda(s, sol.trajectory, lam_hi=lambda_ceiling(Slots.of(s, 1e-6)))
        times = []
        for _ in range(repeat):
            t = time.perf_counter()
            chain = ChainRelaxation(s, lam, along=sol.trajectory, cell_rtol=2.5e-4, threads=threads)
            st = chain.refine(sol.aesr, target=sol.aesr / (1 - 1e-3) * (1 - 1e-9), work_limit=100_000_000)
            times.append(time.perf_counter() - t)
        wall = statistics.median(times)
        total += wall
        rows.append({"T": T, "L": L, "threads": threads, "design_aesr": sol.aesr, "bound": st.value,
                     "reason": st.reason, "rounds": st.rounds, "boxes": st.boxes, "work": st.work,
                     "wall_time_s": wall, "repeats": repeat})
        print(f"| {T:g} | {L:g} | {sol.aesr:.6f} | {st.value:.6f} | {st.reason} | {st.rounds} | {st.boxes} | "
              f"{wall:.2f} |", flush=True)
    print(f"\nall six: {total:.1f} s")
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, nargs="+", default=[1])
    p.add_argument("--repeat", type=int, default=1)
    args = p.parse_args(argv)
    rows = [r for threads in args.threads for r in run(threads, args.repeat)]
    print(f"written to {write('chain', {'rows': rows}, argv)}")


if __name__ == "__main__":
    main()
