"""Benchmark of Algorithm 1 (backend "sca") with the split of its wall time.

    python benchmarks/bench_sca.py [--repeat 3] [--N 60,600] [--n6000] [--old /work/base]
                                   [--formulations clarabel,cvxpy]

Each run is one ``algorithm1`` from the paper's start 0 (T = 60 s, dt = T / N) in a fresh
process (imports outside the timing, building and compiling inside), repeated
``--repeat`` times, variants interleaved (old, new, old, new, ...); the table gives
medians. ``--old DIR`` adds the same run with the package tree at DIR (e.g. a worktree of
an older commit), so old and new are measured on the same machine in one run.

The split, measured around the solver calls (the package code is not changed for it):

- ``clarabel``: the wall time inside Clarabel's Python calls (building the solver or
  ``update`` with new data, and ``solve``), summed over the subproblems;
- ``clarabel solve_time``: Clarabel's own ``solve_time``, summed (``solver_stats.solve_time``
  in CVXPY; it includes Clarabel's setup timer, equilibration and KKT initialisation,
  which after an ``update`` still holds the first build's, so it can exceed the column
  before);
- ``cvxpy compile``: CVXPY's first ``get_problem_data`` of each problem (the reduction
  chain, the DPP parameter tensors);
- ``cvxpy per-iteration``: the rest of ``Problem.solve`` outside Clarabel (applying the
  parameters to the cached tensors, ``unpack_results``);
- ``ours``: the rest of the wall time (parameter values of (15) and (18) in numpy, exact
  AESR, feasibility checks, slacks).

``--n6000`` adds N = 6000 (dt = 0.01 s) for the formulations whose cost is linear in N;
CVXPY's DPP compilation needs memory proportional to N^2 (its parameter tensor is
reshaped to (variables + 1) x (parameters + 1) columns), measured below at N = 600 as
peak memory, so it is not run there.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent.parent


# ---- one run, in a child process -----------------------------------------------------
def _child(N: int, formulation: str | None) -> dict:
    import inspect
    import resource
    import time
    from collections import defaultdict

    import clarabel
    import cvxpy  # noqa: F401  (import cost outside the timings)
    from cvxpy.problems.problem import Problem

    from nlpsec import Scenario
    from nlpsec.backends.sca import algorithm1
    from nlpsec.starts import initial_guess

    t = defaultdict(float)
    compiled = set()

    class Timed:
        """clarabel.DefaultSolver with timers (CVXPY and nlpsec look it up at call time)."""

        _cls = clarabel.DefaultSolver

        def __init__(self, *args):
            t0 = time.perf_counter()
            self._s = self._cls(*args)
            t["clarabel_call"] += time.perf_counter() - t0

        def update(self, **kw):
            t0 = time.perf_counter()
            try:
                return self._s.update(**kw)
            finally:
                t["clarabel_call"] += time.perf_counter() - t0

        def solve(self):
            t0 = time.perf_counter()
            sol = self._s.solve()
            t["clarabel_call"] += time.perf_counter() - t0
            t["clarabel_solve"] += sol.solve_time
            t["clarabel_iterations"] += sol.iterations
            return sol

        def __getattr__(self, name):
            return getattr(self._s, name)

    clarabel.DefaultSolver = Timed
    solve0, gpd0 = Problem.solve, Problem.get_problem_data

    def solve(self, *a, **k):
        t0, c0 = time.perf_counter(), t["clarabel_call"]
        try:
            return solve0(self, *a, **k)
        finally:
            t["cvxpy_total"] += time.perf_counter() - t0 - (t["clarabel_call"] - c0)

    def get_problem_data(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return gpd0(self, *a, **k)
        finally:
            if id(self) not in compiled:
                compiled.add(id(self))
                t["cvxpy_compile"] += time.perf_counter() - t0

    Problem.solve, Problem.get_problem_data = solve, get_problem_data

    s = Scenario.paper(T=60.0, dt=60.0 / N)
    _, q, P = initial_guess(s, 0, 0)
    kw = {}
    if formulation is not None and "formulation" in inspect.signature(algorithm1).parameters:
        kw["formulation"] = formulation
    t0 = time.perf_counter()
    res = algorithm1(s, q, P, **kw)
    wall = time.perf_counter() - t0
    clar = t["clarabel_call"]
    return {
        "wall": wall, "iterations": res["iterations"], "aesr": res["aesr"], "status": res["status"],
        "clarabel": clar, "clarabel_solve": t["clarabel_solve"],
        "clarabel_iterations": int(t["clarabel_iterations"]),
        "cvxpy_compile": t["cvxpy_compile"], "cvxpy_per_iteration": t["cvxpy_total"] - t["cvxpy_compile"],
        "ours": wall - clar - t["cvxpy_total"],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def run(tree: pathlib.Path, N: int, formulation: str | None) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    args = [sys.executable, str(pathlib.Path(__file__).resolve()), "--child", str(N)]
    if formulation:
        args += ["--formulation", formulation]
    out = subprocess.run(args, env=env, cwd=tree, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


COLUMNS = ("wall", "clarabel", "clarabel_solve", "cvxpy_compile", "cvxpy_per_iteration", "ours")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--N", default="60,600", help="comma-separated slot counts (T = 60 s)")
    ap.add_argument("--n6000", action="store_true", help="add N = 6000 (dt = 0.01 s; long)")
    ap.add_argument("--old", type=pathlib.Path, default=None, help="package tree of the old side")
    ap.add_argument("--formulations", default="clarabel,cvxpy")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--formulation", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        print(json.dumps(_child(args.child, args.formulation)))
        return
    sizes = [int(n) for n in args.N.split(",")] + ([6000] if args.n6000 else [])
    forms = args.formulations.split(",")
    variants = []  # (label, tree, N, formulation)
    for N in sizes:
        if args.old is not None and N < 6000:
            variants.append(("old", args.old, N, None))
        for f in forms:
            if N < 6000 or f != "cvxpy":
                variants.append((f"new {f}", HERE, N, f))
    runs = {v: [] for v in variants}
    print(f"load average before: {os.getloadavg()}", flush=True)
    for _ in range(args.repeat):
        for v in variants:  # interleaved: old, new, old, new, ...
            runs[v].append(run(v[1], v[2], v[3]))
    print(f"load average after: {os.getloadavg()}\n")
    print("Algorithm 1, T = 60 s, paper start 0; medians of", args.repeat, "runs [s]\n")
    print("| N | code | wall | clarabel | clarabel solve_time | cvxpy compile | cvxpy per-iteration | ours "
          "| (cvxpy per-it + ours) / clarabel solve_time | iterations | clarabel iterations | AESR | peak RSS [MB] |")
    print("|---" * 13 + "|")
    med = {}
    for v, rs in runs.items():
        label, _, N, _ = v
        m = {c: statistics.median(r[c] for r in rs) for c in COLUMNS + ("peak_rss_mb",)}
        med[v] = m
        share = (m["cvxpy_per_iteration"] + m["ours"]) / m["clarabel_solve"]
        print(f"| {N} | {label} | " + " | ".join(f"{m[c]:.3f}" for c in COLUMNS)
              + f" | {share:.3f} | {rs[0]['iterations']} | {rs[0]['clarabel_iterations']} | {rs[0]['aesr']:.9f} "
              f"| {m['peak_rss_mb']:.0f} |")
    if args.old is not None:
        print()
        for v, m in med.items():
            if v[0] != "old":
                old = [mo for w, mo in med.items() if w[0] == "old" and w[2] == v[2]]
                if old:
                    print(f"N = {v[2]}, {v[0]}: {m['wall'] / old[0]['wall']:.3f}x the old wall time")
    if args.n6000:
        print("\nN = 6000: CVXPY's DPP path (old code, formulation='cvxpy') not run: its compilation "
              "needs memory ~ N^2 (see peak RSS at N = 600, x100).")


if __name__ == "__main__":
    main()
