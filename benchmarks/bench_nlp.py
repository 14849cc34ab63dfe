"""Benchmark of the NLP backend (medians of repeated runs; a plain script, not a test).

    python benchmarks/bench_nlp.py [--repeat 5]
    python benchmarks/bench_nlp.py --issue13 OLD_TREE NEW_TREE [--repeat 3]
    python benchmarks/bench_nlp.py --pool [--repeat 3]

Default: a Markdown table: one Ipopt solve at N = 60 (solver already built), 64 starts
at N = 60 on 2 workers (active-set search off, pool warm), and one start from the
line-segment start at N = 60, 240, 600, 1200 (dt = T / N, T = 60 s) as ``solve`` runs
it (coarse-to-fine above N = 120), and as a single cold Ipopt solve for comparison.

``--issue13 OLD NEW``: the cases of issue 13, each run in a fresh process with
``PYTHONPATH`` set to one source tree, the trees interleaved (old, new, old, new, ...),
``--repeat`` times; the table gives the medians and new / old. The cases only use the
public ``nlpsec.solve``, so any version of the package runs them:

- ``solve(Scenario.paper(T=60, dt=0.1), backend="nlp", starts=1)`` (N = 600) and
  ``starts=32``; ``dt=0.01`` (N = 6000) with one start. Each process calls ``solve`` once
  untimed (Ipopt solvers built, worker pool started where ``solve`` uses one), then
  times the second call: what a user's repeated calls cost. N = 6000 runs only in the
  new tree unless ``--old-6000`` (the old local search re-solves it cold: minutes);
- ``python -c "import nlpsec; nlpsec.solve(nlpsec.Scenario.paper(T=60), backend='nlp',
  starts=64)"``, the whole process timed, import and pool start-up included.

``--pool``: the numbers behind :data:`nlpsec.parallel.IN_PROCESS_BELOW`: the cost of one
start per slot in this process (N = 60, 240, 600; polish off), and the start-up cost of
a new 2-worker pool (a fresh pool running 2 one-start jobs at N = 60, minus the same on
the pool once started).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

# the --issue13 cases: (name, code run in a fresh process that prints the timed seconds)
_TIMED = """
import json, sys, time
import nlpsec
s = nlpsec.Scenario.paper(T=60.0, dt={dt})
nlpsec.solve(s, backend="nlp", starts={starts})
t = time.perf_counter()
sol = nlpsec.solve(s, backend="nlp", starts={starts})
print(json.dumps([time.perf_counter() - t, sol.aesr]))
"""
_FRESH = ("import nlpsec; nlpsec.solve(nlpsec.Scenario.paper(T=60), backend='nlp', starts=64)")
CASES = [
    ("solve(nlp, starts=1), N = 600", _TIMED.format(dt=0.1, starts=1)),
    ("solve(nlp, starts=32), N = 600", _TIMED.format(dt=0.1, starts=32)),
    ("solve(nlp, starts=1), N = 6000", _TIMED.format(dt=0.01, starts=1)),
    ("64 starts, N = 60, fresh process (whole process)", None),
]


def _run_case(tree: str, code: str | None) -> tuple[float, float | None]:
    env = {**os.environ, "PYTHONPATH": os.path.abspath(tree)}
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code or _FRESH], env=env, cwd=tree, capture_output=True,
                         text=True, check=True)
    wall = time.perf_counter() - t
    if code is None:
        return wall, None
    seconds, aesr = json.loads(out.stdout.strip().splitlines()[-1])
    return seconds, aesr


def _fmt(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def issue13(old: str, new: str, repeat: int, old_6000: bool) -> None:
    print(f"load before: {_load()}")
    rows = []
    for name, code in CASES:
        times: dict[str, list] = {"old": [], "new": []}
        aesr: dict[str, float | None] = {}
        for _ in range(repeat):
            for side, tree in (("old", old), ("new", new)):
                if side == "old" and "6000" in name and not old_6000:
                    continue
                t, a = _run_case(tree, code)
                times[side].append(t)
                aesr[side] = a
                print(f"  {name} [{side}]: {t:.3f} s, AESR {a}, load {_load()}", file=sys.stderr, flush=True)
        med = {k: statistics.median(v) if v else None for k, v in times.items()}
        rows.append((name, med, aesr))
    print(f"load after: {_load()}")
    print("| case | old [s] | new [s] | new / old | AESR old | AESR new |")
    print("|---|---|---|---|---|---|")
    for name, med, aesr in rows:
        o, n = med["old"], med["new"]
        ratio = "-" if o is None else f"{n / o:.2f}"
        print(f"| {name} | {_fmt(o, 3)} | {_fmt(n, 3)} | {ratio} | {_fmt(aesr.get('old'), 6)} "
              f"| {_fmt(aesr.get('new'), 6)} |")
    n600 = rows[0][1]["new"]
    n6000 = rows[2][1]["new"]
    print(f"\nnew N = 6000 / new N = 600 (one start): {n6000 / n600:.1f}x")


def pool_costs(repeat: int) -> None:
    from nlpsec import Scenario, parallel, solve

    print(f"load before: {_load()}")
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
    print(f"load after: {_load()}")


def default_table(repeat: int) -> None:
    from nlpsec import Scenario, solve
    from nlpsec.backends import nlp
    from nlpsec.multistart import StartTask
    from nlpsec.starts import initial_guess

    settings = nlp.IpoptSettings.of()
    coarse_default = nlp._DEFAULTS["coarse"]

    def one_solve(scenario: Scenario, repeat: int, coarse: int = coarse_default):
        kind, q, P = initial_guess(scenario, 0, 0)
        task = StartTask(0, 0, kind, q, P)
        options = {**nlp._DEFAULTS, "coarse": coarse}
        for n, warm in ((scenario.N, False), (scenario.N, True), (coarse_default, False)):
            nlp._solver(n, settings, warm)  # build outside the timing
        times, res = [], None
        for _ in range(repeat):
            t = time.perf_counter()
            res = nlp.run_start(scenario, task, False, options)
            times.append(time.perf_counter() - t)
        return statistics.median(times), res

    rows = []
    base = Scenario.paper(T=60.0)
    t, res = one_solve(base, repeat * 4)
    rows.append(("one solve, N = 60", t, f"{res.iterations} it, AESR {res.aesr:.6f}"))
    solve(base, starts=4, workers=2, polish=0)  # warm the pool
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        sol = solve(base, starts=64, workers=2, polish=0)
        times.append(time.perf_counter() - t0)
    rows.append(("64 starts, N = 60, 2 workers", statistics.median(times),
                 f"best AESR {sol.aesr:.6f}, {sol.n_local_optima} local optima"))
    for coarse in (coarse_default, 0):
        for N in (60, 240, 600, 1200):
            if coarse == 0 and N == 60:
                continue
            s = Scenario.paper(T=60.0, dt=60.0 / N)
            t, res = one_solve(s, repeat, coarse)
            aesr = "-" if res.aesr is None else f"{res.aesr:.6f}"
            how = "cold single solve" if coarse == 0 else ("coarse-to-fine" if N > 2 * coarse_default else "single solve")
            rows.append((f"one start, N = {N} ({how})", t, f"{res.iterations} it, {res.status}, AESR {aesr}"))
    print("| case | median wall time [s] | notes |")
    print("|---|---|---|")
    for name, t, note in rows:
        print(f"| {name} | {t:.3f} | {note} |")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=None, help="repetitions (default 5; 3 with --issue13, --pool)")
    ap.add_argument("--issue13", nargs=2, metavar=("OLD_TREE", "NEW_TREE"),
                    help="time issue 13's cases in two source trees, interleaved")
    ap.add_argument("--old-6000", action="store_true", help="with --issue13: run N = 6000 in the old tree too")
    ap.add_argument("--pool", action="store_true", help="measure the pool's start-up and the per-start cost")
    args = ap.parse_args(argv)
    if args.issue13:
        issue13(*args.issue13, args.repeat or 3, args.old_6000)
    elif args.pool:
        pool_costs(args.repeat or 3)
    else:
        default_table(args.repeat or 5)


if __name__ == "__main__":
    main()
