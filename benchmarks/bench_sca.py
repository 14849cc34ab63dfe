"""Benchmark of Algorithm 1 (backend "sca") with the split of its wall time, old code
against new in one run.

    python benchmarks/bench_sca.py --old OLD_TREE [--repeat 3] [--N 60,600,6000]
                                   [--formulations clarabel,cvxpy] [--out FILE]

Each run is one ``algorithm1`` from the paper's start 0 (T = 60 s, dt = T / N) in a fresh
process (imports outside the timing, building and compiling inside), repeated
``--repeat`` times, variants interleaved (old, new, old, new, ...); the table gives
medians. ``--old DIR`` runs the same with the package tree at DIR (e.g. ``git worktree
add /tmp/base <previous commit>``), so old and new are measured on the same machine in
one run; the old tree runs its default formulation. Writes
``benchmarks/results/sca.json`` (or ``--out``) with the machine, date, commit and
command; the target: the new code at N = 6000 within 60 s (wall).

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
  AESR, feasibility checks, slacks, the direct form's assembly).

Also: the process CPU time, Algorithm 1's and Clarabel's iteration counts, the AESR and
the peak memory. ``formulation="cvxpy"`` is run only up to N = 600: CVXPY's DPP
compilation needs memory proportional to N^2 (its parameter tensor is reshaped to
(variables + 1) x (parameters + 1) columns; see the peak memory at N = 600).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys

from record import write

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
    t0, c0 = time.perf_counter(), time.process_time()
    res = algorithm1(s, q, P, **kw)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    clar = t["clarabel_call"]
    return {
        "wall": wall, "cpu": cpu, "iterations": res["iterations"], "aesr": res["aesr"], "status": res["status"],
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


COLUMNS = ("wall", "cpu", "clarabel", "clarabel_solve", "cvxpy_compile", "cvxpy_per_iteration", "ours")
TARGET_6000 = 60.0  # [s] wall, the new code at N = 6000


def _commit(tree: pathlib.Path) -> str | None:
    out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=tree, capture_output=True, text=True)
    return out.stdout.strip() if out.returncode == 0 else None


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--N", default="60,600,6000", help="comma-separated slot counts (T = 60 s)")
    ap.add_argument("--old", type=pathlib.Path, default=None, help="package tree of the old side")
    ap.add_argument("--formulations", default="clarabel,cvxpy")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="result file (default benchmarks/results/sca.json)")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--formulation", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        print(json.dumps(_child(args.child, args.formulation)))
        return
    sizes = [int(n) for n in args.N.split(",")]
    forms = args.formulations.split(",")
    variants = []  # (label, tree, N, formulation)
    for N in sizes:
        if args.old is not None:
            variants.append(("old", args.old.resolve(), N, None))
        for f in forms:
            if N <= 600 or f != "cvxpy":
                variants.append((f"new {f}", HERE, N, f))
    runs = {v: [] for v in variants}
    print(f"load average before: {os.getloadavg()}", flush=True)
    for k in range(args.repeat):
        for v in variants:  # interleaved: old, new, old, new, ...
            r = run(v[1], v[2], v[3])
            runs[v].append(r)
            print(f"  [{k + 1}/{args.repeat}] N = {v[2]} {v[0]}: {r['wall']:.2f} s wall, {r['cpu']:.2f} s cpu, "
                  f"{r['iterations']} iterations, AESR {r['aesr']!r}", file=sys.stderr, flush=True)
    print(f"load average after: {os.getloadavg()}\n")
    print("Algorithm 1, T = 60 s, paper start 0; medians of", args.repeat, "runs [s]\n")
    print("| N | code | wall | cpu | clarabel | clarabel solve_time | cvxpy compile | cvxpy per-iteration | ours "
          "| not Clarabel [%] | iterations | clarabel iterations | AESR | peak RSS [MB] |")
    print("|---" * 14 + "|")
    rows = []
    for v, rs in runs.items():
        label, tree, N, form = v
        m = {c: statistics.median(r[c] for r in rs) for c in COLUMNS + ("peak_rss_mb",)}
        outside = 100.0 * (m["wall"] - m["clarabel"]) / m["wall"]
        print(f"| {N} | {label} | " + " | ".join(f"{m[c]:.3f}" for c in COLUMNS)
              + f" | {outside:.1f} | {rs[0]['iterations']} | {rs[0]['clarabel_iterations']} | {rs[0]['aesr']:.10f} "
              f"| {m['peak_rss_mb']:.0f} |")
        rows.append({"N": N, "code": label, "formulation": form, "median": m, "not_clarabel_percent": outside,
                     "iterations": rs[0]["iterations"], "clarabel_iterations": rs[0]["clarabel_iterations"],
                     "aesr": rs[0]["aesr"], "status": rs[0]["status"], "runs": rs})
    data = {"repeat": args.repeat, "rows": rows, "targets": {}}
    if args.old is not None:
        data["old"] = {"tree": str(args.old.resolve()), "commit": _commit(args.old.resolve())}
        print()
        for row in rows:
            old = [o for o in rows if o["code"] == "old" and o["N"] == row["N"]]
            if row["code"] != "old" and old:
                ratio = row["median"]["wall"] / old[0]["median"]["wall"]
                row["wall_over_old"] = ratio
                print(f"N = {row['N']}, {row['code']}: {ratio:.3f}x the old wall time, AESR "
                      f"{row['aesr'] - old[0]['aesr']:+.2e} against the old")
    new_6000 = [r for r in rows if r["N"] == 6000 and r["code"] == "new clarabel"]
    if new_6000:
        wall = new_6000[0]["median"]["wall"]
        data["targets"]["sca_6000_wall"] = {"value": wall, "limit": TARGET_6000, "met": wall <= TARGET_6000}
        print(f"\nN = 6000, new: {wall:.1f} s wall (target <= {TARGET_6000:g} s: "
              f"{'met' if wall <= TARGET_6000 else 'not met'})")
    print(f"written: {write('sca', data, argv, out=args.out)}")


if __name__ == "__main__":
    main()
