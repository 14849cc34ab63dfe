"""Benchmark of the harness itself: scenarios per minute, locally and on a two-worker Dask
cluster, and what a kill costs (a killed client resumed, a killed Dask worker).

    python benchmarks/bench_study.py [--repeat 1] [--workers 2] [--skip-faults] [--out benchmarks/results/study.json]

The study is ``python -m compare.gap`` on :data:`STUDY` (40 cases on the paper's geometry:
10 flight periods x 4 blocklengths, JTPO by the NLP and the SCA, 2 starts, no bound), run
as a user runs it: a fresh process, imports and worker start-up included.

- ``local``: ``--workers 2`` (local processes).
- ``dask``: a ``distributed.LocalCluster`` of 2 worker processes, 1 thread each, started
  before the clock; the study connects with ``--scheduler``. The workers import the
  package on their first case, inside the time.
- ``kill_client`` (unless ``--skip-faults``): the local run killed with SIGKILL once
  about half its cases are in the journal, then ``--resume``; records whether the final
  gap.json is the uninterrupted run's, byte for byte (the tables hold no timing).
- ``kill_worker``: the Dask run with one worker killed (SIGKILL) once about half the
  cases are done; the scheduler reruns its case elsewhere and the nanny restarts it;
  records whether gap.json is the uninterrupted local run's.

Scenarios per minute = cases / wall time x 60, wall time from the process start to its
exit (median over ``--repeat``). Writes ``--out`` (default
``benchmarks/results/study.json``, :func:`record.write`): ``machine``, ``date``,
``commit``, ``command``, then the study and the runs, with the machine's load average
before and after (the machines are shared: read the numbers with it).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from record import RESULTS, write   # a sibling module: run this file as a script

ROOT = Path(__file__).resolve().parent.parent
#: The benchmark's study: 40 cases of about a second each
STUDY = ["--T", "40", "45", "50", "55", "60", "65", "70", "75", "80", "85", "--L", "100", "400", "1000", "inf",
         "--schemes", "jtpo", "--backends", "nlp", "sca", "--starts", "2", "--no-bound", "--no-figures"]
N_CASES = 40
JOURNAL = "journal.jsonl"


def _cases_done(out: Path) -> int:
    try:
        return (out / JOURNAL).read_text().count('{"case"')
    except FileNotFoundError:
        return 0


def run_gap(out: Path, extra: list[str], kill_at: int | None = None, on_half=None) -> dict:
    """``python -m compare.gap STUDY extra --out out`` in a fresh process: its wall time
    [s] and exit status; with ``kill_at``, SIGKILL it once that many cases are journalled;
    with ``on_half``, call it once half the cases are."""
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "compare.gap", *STUDY, *extra, "--out", str(out)], cwd=ROOT,
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    called = False
    try:
        while proc.poll() is None:
            done = _cases_done(out)
            if kill_at is not None and done >= kill_at:
                proc.send_signal(signal.SIGKILL)
                proc.wait()
                break
            if on_half is not None and not called and done >= N_CASES // 2:
                on_half()
                called = True
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    wall = time.perf_counter() - t0
    err = proc.stderr.read()
    return {"wall_s": wall, "returncode": proc.returncode, "cases_in_journal": _cases_done(out),
            "stderr_tail": err.strip().splitlines()[-1:] if proc.returncode not in (0, -signal.SIGKILL) else []}


def _same(a: Path, b: Path) -> bool:
    return (a / "gap.json").read_bytes() == (b / "gap.json").read_bytes()


def bench_local(tmp: Path, repeat: int, workers: int) -> tuple[dict, Path]:
    walls, out = [], None
    for i in range(repeat):
        out = tmp / f"local{i}"
        r = run_gap(out, ["--workers", str(workers)])
        assert r["returncode"] == 0, r
        walls.append(r["wall_s"])
    med = statistics.median(walls)
    return {"executor": f"local, {workers} worker processes", "cases": N_CASES, "wall_s": walls,
            "median_wall_s": med, "scenarios_per_minute": 60.0 * N_CASES / med}, out


def _cluster(workers: int):
    import distributed

    return distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                    dashboard_address=None)


def bench_dask(tmp: Path, repeat: int, workers: int) -> dict:
    walls = []
    for i in range(repeat):
        with _cluster(workers) as cluster:   # a fresh cluster each time: workers import on first use
            r = run_gap(tmp / f"dask{i}", ["--scheduler", cluster.scheduler_address])
        assert r["returncode"] == 0, r
        walls.append(r["wall_s"])
    med = statistics.median(walls)
    return {"executor": f"dask LocalCluster, {workers} worker processes x 1 thread", "cases": N_CASES,
            "wall_s": walls, "median_wall_s": med, "scenarios_per_minute": 60.0 * N_CASES / med}


def fault_kill_client(tmp: Path, reference: Path, workers: int) -> dict:
    out = tmp / "killed_client"
    first = run_gap(out, ["--workers", str(workers)], kill_at=N_CASES // 2)
    resumed = run_gap(out, ["--workers", str(workers), "--resume"])
    return {"what": f"SIGKILL of the client once {N_CASES // 2} of {N_CASES} cases were journalled, then --resume",
            "killed_with_cases": first["cases_in_journal"], "killed_returncode": first["returncode"],
            "resume_returncode": resumed["returncode"], "resume_wall_s": resumed["wall_s"],
            "gap_json_equals_uninterrupted": resumed["returncode"] == 0 and _same(out, reference)}


def fault_kill_worker(tmp: Path, reference: Path, workers: int) -> dict:
    import distributed

    out = tmp / "killed_worker"
    killed = []
    with _cluster(workers) as cluster, distributed.Client(cluster) as client:
        pids = client.run(os.getpid)

        def kill_one():
            pid = next(iter(pids.values()))
            os.kill(pid, signal.SIGKILL)
            killed.append({"pid": pid, "after_cases": _cases_done(out)})

        r = run_gap(out, ["--scheduler", cluster.scheduler_address], on_half=kill_one)
    doc = json.loads((out / "run.json").read_text()) if (out / "run.json").exists() else {}
    return {"what": f"SIGKILL of one of {workers} Dask workers once half the cases were done", "killed": killed,
            "returncode": r["returncode"], "wall_s": r["wall_s"], "failed_cases": doc.get("failed"),
            "gap_json_equals_uninterrupted": r["returncode"] == 0 and _same(out, reference)}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=1, help="runs per executor (the median is reported)")
    p.add_argument("--workers", type=int, default=2, help="local worker processes, and Dask workers")
    p.add_argument("--skip-faults", action="store_true", help="only the two timings, no kill experiments")
    p.add_argument("--out", default=str(RESULTS / "study.json"))
    args = p.parse_args(argv)
    doc = {"study": {"command": " ".join(["python -m compare.gap", *STUDY]), "cases": N_CASES},
           "load_before": list(os.getloadavg())}
    tmp = Path(tempfile.mkdtemp(prefix="bench_study."))
    try:
        local, reference = bench_local(tmp, args.repeat, args.workers)
        runs = [local, bench_dask(tmp, args.repeat, args.workers)]
        doc["runs"] = runs
        for r in runs:
            print(f"{r['executor']}: {r['cases']} cases, median {r['median_wall_s']:.1f} s, "
                  f"{r['scenarios_per_minute']:.1f} scenarios/min")
        if not args.skip_faults:
            doc["faults"] = [fault_kill_client(tmp, reference, args.workers),
                             fault_kill_worker(tmp, reference, args.workers)]
            for f in doc["faults"]:
                print(f"{f['what']}: gap.json equals the uninterrupted run's: {f['gap_json_equals_uninterrupted']}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    doc["load_after"] = list(os.getloadavg())
    print(f"written to {write('study', doc, argv, out=Path(args.out))}")


if __name__ == "__main__":
    main()
