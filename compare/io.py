"""Writing a study: the tables (``gap.csv``, ``gap.json``, ``gap.md``) and the run file
(``run.json``).

The tables hold the study's numbers and nothing that changes from run to run: no
timing, no date, no commit, no machine. A rerun that reproduces the numbers rewrites the
tables byte for byte, so a fresh clone's default run leaves ``git status`` clean. What
does change goes to ``run.json`` beside them (ignored by git, ``results/.gitignore``):
the command as typed, the git commit, the date, the machine, the solvers' versions and
every solve's wall time. See ``compare/README.md``.

Every file is written atomically (:func:`atomic_write`: a temporary file, then a rename),
so a reader, or a run killed mid-write, never sees half a file.
"""

from __future__ import annotations

import csv
import datetime
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import nlpsec

from .records import (add_gaps, bound_source, fmt_L, geometry_stats, sorted_cases, study_order, timing_stats,
                      without_timings)
from .tables import gap_markdown

CSV_COLUMNS = [
    "T", "L", "scheme", "backend", "aesr", "gap_pct", "upper_bound", "bound_from", "certified_gap", "status",
    "message", "iterations", "n_local_optima", "best_hits", "starts", "active_first", "active_last",
]
#: The run file beside the tables: provenance and timings (not tracked by git).
RUN_FILE = "run.json"


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; results are for reading
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def json_default(obj):
    """``json.dumps``'s ``default``: numpy scalars as Python numbers."""
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def json_text(doc) -> str:
    return json.dumps(doc, indent=1, default=json_default) + "\n"


def _cell(value, fmt: str) -> str:
    return "" if value is None else format(value, fmt)


def csv_text(cases: list[dict]) -> str:
    """``gap.csv``: one line per row of every case, cases by (T, L). ``gap_pct``: the SCA
    below the NLP [%]; ``upper_bound``: the case's tightest certified bound, from
    ``bound_from``; ``certified_gap``: the row's AESR below it [%] (for POFT and FTP-Inf:
    below the joint problem's bound)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for case in sorted_cases(cases):
        s = case["scenario"]
        for r in case["rows"]:
            w.writerow({
                "T": f"{s['T']:g}", "L": fmt_L(float(s["L"])), "scheme": r["scheme"], "backend": r["backend"],
                "aesr": _cell(r["aesr"], ".8f"), "gap_pct": _cell(r.get("gap_pct"), ".4f"),
                "upper_bound": _cell(r.get("upper_bound"), ".8f"), "bound_from": bound_source(case) or "",
                "certified_gap": _cell(r.get("certified_gap"), ".4f"),
                "status": r["status"], "message": r["message"], "iterations": r["iterations"],
                "n_local_optima": _cell(r["n_local_optima"], ""), "best_hits": _cell(r["best_hits"], ""),
                "starts": len(r["starts"]),
                "active_first": _cell(r["active_first"], ""), "active_last": _cell(r["active_last"], ""),
            })
    return buf.getvalue()


def _git(*args: str) -> str | None:
    try:
        res = subprocess.run(["git", *args], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def provenance(executor: str) -> dict:
    """What ran a study: the command as typed, the git commit (and whether the work tree
    had changes), the date (UTC), the machine, Python, the solvers' versions, and the
    ``executor`` (local processes or a Dask scheduler)."""
    import casadi
    import clarabel
    import cvxpy
    import scipy

    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "command": "python -m compare.gap " + " ".join(sys.argv[1:]),
        "commit": _git("rev-parse", "HEAD"), "dirty": None if status is None else bool(status),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count()},
        "python": platform.python_version(),
        "versions": {"nlpsec": nlpsec.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
                     "casadi": casadi.__version__, "cvxpy": cvxpy.__version__,
                     "clarabel": getattr(clarabel, "__version__", "unknown")},
        "executor": executor,
    }


def study_doc(study: dict, cases: list[dict], geo_cases: list[dict]) -> dict:
    """``gap.json``: the study's definition and its cases in study order, timings left
    out, with the gaps set (see :func:`compare.records.add_gaps`)."""
    cases = [without_timings(c) for c in study_order(cases)]
    geo_cases = [without_timings(c) for c in study_order(geo_cases)]
    for c in cases + geo_cases:
        add_gaps(c)
    return {"study": study, "cases": cases, "geometries": geo_cases, "geometry_stats": geometry_stats(geo_cases)}


def write_results(out: Path, study: dict, cases: list[dict], geo_cases: list[dict]) -> dict:
    """Write ``gap.csv``, ``gap.md`` and ``gap.json`` of a study into ``out``; ``study`` is
    :meth:`compare.study.Study.to_dict`. Returns the gap.json document."""
    doc = study_doc(study, cases, geo_cases)
    atomic_write(out / "gap.csv", csv_text(doc["cases"]))
    atomic_write(out / "gap.md", gap_markdown(study, doc["cases"], doc["geometries"]))
    atomic_write(out / "gap.json", json_text(doc))
    return doc


def case_timings(case: dict) -> dict:
    """One case's wall times [s]: the bound's and each (scheme, backend) solve's."""
    return {"key": case["key"], "T": case["scenario"]["T"], "L": case["scenario"]["L"],
            "bound_s": (case.get("bound") or {}).get("wall_time"),
            "rows_s": {f"{r['scheme']} {r['backend']}": r.get("wall_time") for r in case["rows"]}}


def write_run(out: Path, prov: dict, study: dict, cases: list[dict], geo_cases: list[dict],
              wall_time: float, failed: list[dict] = ()) -> None:
    """Write ``run.json``: ``prov`` (:func:`provenance`), the study, the run's wall time
    [s], the time statistics per backend (of the (T, L) cases, and of the random
    scenarios apart), every case's timings, and the cases that failed (worker faults: a
    key and a reason)."""
    everything = study_order(cases) + study_order(geo_cases)
    doc = {**prov, "study": study, "wall_time_s": wall_time, "timings": timing_stats(cases),
           "geometry_timings": timing_stats(geo_cases),
           "cases": [case_timings(c) for c in everything], "failed": list(failed)}
    atomic_write(out / RUN_FILE, json_text(doc))
