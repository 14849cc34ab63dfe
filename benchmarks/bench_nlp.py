"""Benchmark of the NLP backend at fine time steps, old code against new in one run.

    python benchmarks/bench_nlp.py --old OLD_TREE [--repeat 3] [--dt 0.1 0.05 0.02 0.01]
                                   [--regression] [--geometries results/geometries/gap.json] [--out FILE]
    python benchmarks/bench_nlp.py --pool [--repeat 3]

Default (``--old``): ``solve(Scenario.paper(T=60, dt=dt), backend="nlp", starts=1)`` for
each ``dt`` (N = 60 / dt slots), each run in a fresh process with ``PYTHONPATH`` set to
one source tree: OLD_TREE (e.g. ``git worktree add /tmp/base <previous commit>``) or this
one. The process imports nlpsec, then calls ``solve`` twice: the first call includes
building the solvers (CasADi ``nlpsol``), the second is what a user's repeated calls
cost. Both calls are timed (wall clock and process CPU time). The trees are interleaved
(old, new, old, new, ...) ``--repeat`` times; the tables give medians and the AESR of
each tree. The targets: new N = 6000 within 10 times new N = 600 (one start, second
call; the first call is reported too), and an AESR at dt = 0.05, 0.02, 0.01 at least
the old one. ``--regression`` also solves the regression cases
(tests/regression_values.json: the paper scenario, every scheme, 32 starts, seed 0) in
both trees and compares the NLP's values to the last bit. ``--geometries FILE`` (a
harness study with the global backend, e.g. results/geometries/gap.json) solves each of
its random geometries whose certified upper bound is above 1e-4 with the NLP's defaults
(32 starts, seed 0, one process per tree) and counts where it is within 1 % of the
global backend's certified design and where it returns 0. Writes
``benchmarks/results/nlp.json`` (or ``--out``) with the machine, date, commit and command.

The cases only use the public ``nlpsec.solve``, so any version of the package runs them.
Shared machines are noisy: run under ``nice`` only when nothing else runs, and read the
CPU columns beside the wall ones.

``--pool``: the numbers behind :data:`nlpsec.parallel.IN_PROCESS_BELOW`: the cost of one
start per slot in this process (N = 60, 240, 600; polish off), and the start-up cost of
a new 2-worker pool (a fresh pool running 2 one-start jobs at N = 60, minus the same on
the pool once started). Prints only.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import time

from record import write

HERE = pathlib.Path(__file__).resolve().parent.parent

# run in a fresh process: two calls, each timed (wall, cpu), then the AESR
_TIMED = """
import json, time
import nlpsec
s = nlpsec.Scenario.paper(T=60.0, dt={dt!r})
calls = []
for _ in range(2):
    t, c = time.perf_counter(), time.process_time()
    sol = nlpsec.solve(s, backend="nlp", starts=1)
    calls.append([time.perf_counter() - t, time.process_time() - c])
print(json.dumps({{"calls": calls, "aesr": sol.aesr, "status": sol.status, "N": s.N}}))
"""

# the regression cases (tests/test_regression.py's NLP solves), values as repr strings
_REGRESSION = """
import json, pathlib
import nlpsec
doc = json.loads(pathlib.Path({path!r}).read_text())
out = {{}}
for key in sorted(doc["values"]):
    T, L, scheme, backend = key.split("/")
    if backend == "nlp":
        sol = nlpsec.solve(nlpsec.Scenario.paper(T=float(T), L=float(L)), backend="nlp", scheme=scheme,
                           starts=doc["starts"], seed=doc["seed"])
        out[key] = repr(sol.aesr)
print(json.dumps(out))
"""


# the positive-optimum geometries of a harness study, the NLP's defaults
_GEOMETRIES = """
import json, pathlib, time
import nlpsec
doc = json.loads(pathlib.Path({path!r}).read_text())
out = []
for g in doc["geometries"]:
    rows = {{r["backend"]: r for r in g["rows"]}}
    if "global" not in rows or not (rows["global"]["upper_bound"] or 0.0) > 1e-4:
        continue
    t = time.perf_counter()
    sol = nlpsec.solve(nlpsec.Scenario.from_dict(g["scenario"]), backend="nlp", seed=0, workers=1)
    out.append({{"key": g["key"], "aesr": sol.aesr, "seconds": time.perf_counter() - t,
                 "certified": rows["global"]["aesr"], "upper_bound": rows["global"]["upper_bound"]}})
print(json.dumps(out))
"""


def _child(tree: pathlib.Path, code: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _commit(tree: pathlib.Path) -> str | None:
    out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=tree, capture_output=True, text=True)
    return out.stdout.strip() if out.returncode == 0 else None


def _summary(runs: list[dict]) -> dict:
    med = lambda k, j: statistics.median(r["calls"][k][j] for r in runs)  # noqa: E731
    return {"first_wall": med(0, 0), "first_cpu": med(0, 1), "second_wall": med(1, 0), "second_cpu": med(1, 1),
            "aesr": runs[-1]["aesr"], "status": runs[-1]["status"], "runs": [r["calls"] for r in runs]}


def fine_steps(old: pathlib.Path, dts: list[float], repeat: int) -> dict:
    trees = {"old": old, "new": HERE}
    runs: dict = {(dt, side): [] for dt in dts for side in trees}
    print(f"load average before: {os.getloadavg()}", flush=True)
    for k in range(repeat):
        for dt in dts:
            for side, tree in trees.items():  # interleaved: old, new, old, new, ...
                r = _child(tree, _TIMED.format(dt=dt))
                runs[(dt, side)].append(r)
                print(f"  [{k + 1}/{repeat}] dt = {dt:g} ({side}): " + ", ".join(
                    f"{w:.2f} s wall / {c:.2f} s cpu" for w, c in r["calls"]) + f", AESR {r['aesr']!r}",
                    file=sys.stderr, flush=True)
    print(f"load average after: {os.getloadavg()}\n")
    cases = []
    for dt in dts:
        N = runs[(dt, "new")][0]["N"]
        cases.append({"dt": dt, "N": N, **{side: _summary(runs[(dt, side)]) for side in trees}})
    print(f"solve(Scenario.paper(T=60, dt=dt), backend='nlp', starts=1), medians of {repeat} fresh processes\n")
    print("| dt [s] | N | call | old wall [s] | new wall [s] | new / old | old cpu [s] | new cpu [s] "
          "| AESR old | AESR new |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for c in cases:
        for call in ("first", "second"):
            o, n = c["old"], c["new"]
            print(f"| {c['dt']:g} | {c['N']} | {call} | {o[call + '_wall']:.3f} | {n[call + '_wall']:.3f} "
                  f"| {n[call + '_wall'] / o[call + '_wall']:.2f} | {o[call + '_cpu']:.3f} | {n[call + '_cpu']:.3f} "
                  f"| {o['aesr']:.9f} | {n['aesr']:.9f} |")
    by_n = {c["N"]: c for c in cases}
    ratios = {}
    if 600 in by_n and 6000 in by_n:
        for side in trees:
            for key in ("first_wall", "first_cpu", "second_wall", "second_cpu"):
                ratios[f"{side}_{key}_6000_over_600"] = by_n[6000][side][key] / by_n[600][side][key]
        print("\nN = 6000 / N = 600: " + ", ".join(f"{k} {v:.1f}x" for k, v in ratios.items()))
    not_below = {f"{c['dt']:g}": c["new"]["aesr"] >= c["old"]["aesr"] for c in cases if c["N"] > 600}
    print(f"new AESR >= old at {sorted(not_below)}: {not_below}")
    targets = {}
    if "new_second_wall_6000_over_600" in ratios:
        value = ratios["new_second_wall_6000_over_600"]
        targets["nlp_starts1_6000_over_600"] = {"value": value, "limit": 10.0, "met": value <= 10.0,
                                                "measure": "median wall time of the second call in a fresh process"}
    targets["aesr_not_below_old"] = {"value": not_below, "met": all(not_below.values())}
    return {"old": {"tree": str(old), "commit": _commit(old)}, "repeat": repeat, "cases": cases, "ratios": ratios,
            "targets": targets}


def regression(old: pathlib.Path) -> dict:
    path = HERE / "tests" / "regression_values.json"
    values = {side: _child(tree, _REGRESSION.format(path=str(path))) for side, tree in (("old", old), ("new", HERE))}
    moved = {k: (values["old"][k], values["new"][k]) for k in values["old"] if values["old"][k] != values["new"][k]}
    print(f"\nregression cases (NLP, 32 starts): {len(values['new'])} solved, "
          f"{len(values['new']) - len(moved)} identical to the last bit" + (f"; moved: {moved}" if moved else ""))
    return {"cases": len(values["new"]), "identical": len(values["new"]) - len(moved), "moved": moved,
            "values": values["new"]}


def geometries(old: pathlib.Path, path: pathlib.Path) -> dict:
    rows = {side: _child(tree, _GEOMETRIES.format(path=str(path.resolve())))
            for side, tree in (("old", old), ("new", HERE))}
    summary = {}
    for side, rs in rows.items():
        summary[side] = {"cases": len(rs), "within_1pct": sum(r["aesr"] >= 0.99 * r["certified"] for r in rs),
                         "zero": sum(r["aesr"] <= 0.0 for r in rs), "seconds": sum(r["seconds"] for r in rs)}
    print(f"\n{path}: the NLP (defaults: 32 starts, seed 0) on the {summary['new']['cases']} geometries with a "
          "certified bound above 1e-4")
    print("| code | within 1 % of the certified design | returns 0 | total time [s] |")
    print("|---|---|---|---|")
    for side, m in summary.items():
        print(f"| {side} | {m['within_1pct']} / {m['cases']} | {m['zero']} | {m['seconds']:.1f} |")
    return {"file": str(path), "summary": summary, "rows": rows}


def pool_costs(repeat: int) -> None:
    from nlpsec import Scenario, parallel, solve

    print(f"load before: {os.getloadavg()}")
    print("| quantity | median [s] | per start and slot [ms] |")
    print("|---|---|---|")
    for N in (60, 240, 600):
        s = Scenario.paper(T=60.0, dt=60.0 / N)
        solve(s, starts=2, workers=1, polish=0)  # build the solvers
        times = []
        for _ in range(repeat):
            t = time.perf_counter()
            solve(s, starts=8, workers=1, polish=0)
            times.append((time.perf_counter() - t) / 8)
        c = statistics.median(times)
        print(f"| one start in this process, N = {N} | {c:.4f} | {1e3 * c / N:.3f} |")
    s = Scenario.paper(T=60.0)
    fresh, warm = [], []
    for _ in range(repeat):
        parallel.shutdown()
        t = time.perf_counter()
        solve(s, starts=2, workers=2, polish=0)
        fresh.append(time.perf_counter() - t)
        t = time.perf_counter()
        solve(s, starts=2, workers=2, polish=0)
        warm.append(time.perf_counter() - t)
    print(f"| 2 starts, N = 60, new 2-worker pool | {statistics.median(fresh):.3f} | |")
    print(f"| 2 starts, N = 60, pool already started | {statistics.median(warm):.3f} | |")
    print(f"| pool start-up (difference) | {statistics.median(fresh) - statistics.median(warm):.3f} | |")
    print(f"load after: {os.getloadavg()}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--old", type=pathlib.Path, help="source tree of the old code (a worktree of an older commit)")
    ap.add_argument("--repeat", type=int, default=3, help="fresh processes per case and tree (default 3)")
    ap.add_argument("--dt", type=float, nargs="+", default=[0.1, 0.05, 0.02, 0.01], help="slot lengths [s], T = 60 s")
    ap.add_argument("--regression", action="store_true", help="also compare the regression cases' NLP values")
    ap.add_argument("--geometries", type=pathlib.Path, default=None,
                    help="a harness study with the global backend: the NLP on its positive geometries")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="result file (default benchmarks/results/nlp.json)")
    ap.add_argument("--pool", action="store_true", help="measure the pool's start-up and the per-start cost")
    args = ap.parse_args(argv)
    if args.pool:
        pool_costs(args.repeat)
        return
    if args.old is None:
        ap.error("--old OLD_TREE is required (or --pool)")
    data = {"fine_steps": fine_steps(args.old.resolve(), args.dt, args.repeat)}
    if args.regression:
        data["regression"] = regression(args.old.resolve())
    if args.geometries is not None:
        data["geometries"] = geometries(args.old.resolve(), args.geometries)
    print(f"\nwritten: {write('nlp', data, argv, out=args.out)}")


if __name__ == "__main__":
    main()
