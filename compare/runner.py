"""A study's run: the cases left to do (those not in the journal), each result journalled
as it arrives, the tables rewritten as the run goes and at its end, built from the journal.

The journal (:mod:`compare.journal`) is the record of the run; ``gap.*`` and ``run.json``
are rewritten from what it holds at most every :data:`TABLES_EVERY_S` seconds, when the
run is interrupted (SIGINT, SIGTERM) and at its end. A run killed outright (SIGKILL, a
lost machine) keeps every case the journal holds; ``--resume`` finishes it, and
``--replot`` rebuilds the tables from it.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

from .io import RUN_FILE, write_results, write_run
from .journal import JOURNAL, Journal, JournalState, read_journal
from .records import study_order
from .study import CaseFailure, SchedulerLost, Study, Terminated, case_line, dask_cases, local_cases, progress

log = logging.getLogger("compare.gap")

#: [s] the tables are rewritten at most this often while cases finish (and always at the
#: end): a study of thousands of cases would otherwise spend its time rewriting gap.json.
TABLES_EVERY_S = 5.0


def split(cases: dict) -> tuple[list[dict], list[dict]]:
    """The (T, L) cases and the random scenarios of a journal's ``cases``, in study order."""
    ordered = study_order(list(cases.values()))
    return [c for c in ordered if c["key"][0] == "case"], [c for c in ordered if c["key"][0] != "case"]


def rebuild(out: Path, state: JournalState, prov: dict | None = None, wall_time: float = 0.0) -> dict:
    """Write the tables (and, with ``prov``, ``run.json``) of what ``state`` holds into
    ``out``; returns the gap.json document."""
    study = state.header["study"]
    cases, geo = split(state.cases)
    doc = write_results(out, study, cases, geo)
    if prov is not None:
        write_run(out, prov, study, cases, geo, wall_time, [state.failed[k] for k in sorted(state.failed)])
    return doc


class _Tables:
    """Rewrites the tables from the run's records, at most every TABLES_EVERY_S seconds
    unless forced."""

    def __init__(self, out: Path, header: dict, prov: dict, t0: float):
        self.out, self.header, self.prov, self.t0 = out, header, prov, t0
        self.last = -float("inf")

    def write(self, cases: dict, failed: dict, force: bool = False) -> dict | None:
        now = time.perf_counter()
        if not force and now - self.last < TABLES_EVERY_S:
            return None
        self.last = now
        state = JournalState(header=self.header, cases=cases, failed=failed, valid_bytes=0)
        return rebuild(self.out, state, self.prov, now - self.t0)


def progress_words(n_cases: int, n_geo: int, cases: dict, failed: dict) -> str:
    """'3 of 5 cases' or, with random scenarios, '3 of 5 cases (2 of 3 (T, L), 1 of 2
    random scenarios)', and the failed ones if any."""
    n_tl = sum(k[0] == "case" for k in cases)
    text = f"{len(cases)} of {n_cases + n_geo} cases"
    if n_geo:
        text += f" ({n_tl} of {n_cases} (T, L), {len(cases) - n_tl} of {n_geo} random scenarios)"
    if failed:
        text += f"; {len(failed)} failed (a worker fault, see {RUN_FILE})"
    return text


def open_journal(out: Path, study: Study, state: JournalState | None, prov: dict, n_tasks: int) -> Journal:
    """Go on with the journal ``state`` read in ``out``, or start a new one."""
    path = out / JOURNAL
    if state is None:
        return Journal(path, header={"study": study.to_dict(), "cases": n_tasks, "provenance": prov})
    old = state.header.get("provenance", {}).get("commit")
    if old and prov.get("commit") and old != prov["commit"]:
        log.warning("the journal was started at commit %s, this is %s: the tables will mix both", old[:12],
                    prov["commit"][:12])
    log.info("resuming: %d of %d cases in %s, %d to run", len(state.cases), n_tasks, path,
             n_tasks - len(state.cases))
    return Journal(path, state=state)


@dataclasses.dataclass(frozen=True)
class RunResult:
    """How a run ended: ``code``, the exit status (0; 1 when a case failed or the
    scheduler was lost; 130 and 143 for SIGINT and SIGTERM); ``doc``, the gap.json
    document of a run that went to its end (else None); ``summary``, its closing line."""

    code: int
    doc: dict | None
    summary: str


def run_study(out: Path, study: Study, prov: dict, state: JournalState | None = None, *, client=None,
              workers: int | None = None) -> RunResult:
    """Run the cases of ``study`` not already in the journal ``state`` (locally on
    ``workers`` processes, or on the Dask ``client``), journal each result as it
    arrives, and write the tables, at the end from the journal."""
    tasks = study.tasks()
    n_geo = sum(t.key[0] == "geometry" for t in tasks)
    cases = dict(state.cases) if state else {}
    failed: dict = {}
    todo = [t for t in tasks if t.key not in cases]
    t0 = time.perf_counter()
    with open_journal(out, study, state, prov, len(tasks)) as journal:
        tables = _Tables(out, journal.header, prov, t0)
        results = dask_cases(client, todo) if client is not None else local_cases(todo, workers)
        try:
            with progress(len(todo)) as bar:
                for res in results:
                    if isinstance(res, CaseFailure):
                        journal.failure(res.to_dict())
                        failed[tuple(res.key)] = res.to_dict()
                    else:
                        journal.case(res)
                        cases[(res["key"][0], res["key"][1])] = res
                        failed.pop((res["key"][0], res["key"][1]), None)
                        if not bar.shown:
                            log.info("%s (%d/%d)", case_line(res), len(cases), len(tasks))
                    tables.write(cases, failed)
                    bar.update(1)
        except (KeyboardInterrupt, Terminated) as exc:
            what, code = ("terminated", 143) if isinstance(exc, Terminated) else ("interrupted", 130)
            tables.write(cases, failed, force=True)
            return RunResult(code, None, f"{what}: {progress_words(len(tasks) - n_geo, n_geo, cases, failed)} "
                                         f"finished, in {out / JOURNAL}; rerun with --resume to finish")
        except SchedulerLost as exc:
            tables.write(cases, failed, force=True)
            return RunResult(1, None, f"python -m compare.gap: error: {exc}; "
                                      f"{progress_words(len(tasks) - n_geo, n_geo, cases, failed)} finished, in "
                                      f"{out / JOURNAL}: rerun with --resume when the cluster is back")
    final = read_journal(out / JOURNAL)   # the tables are built from the journal
    doc = rebuild(out, final, prov, time.perf_counter() - t0)
    words = progress_words(len(tasks) - n_geo, n_geo, final.cases, final.failed)
    return RunResult(1 if final.failed else 0, doc,
                     f"{words} in {time.perf_counter() - t0:.1f} s; results in {out}/ (timings in {out / RUN_FILE})"
                     + ("; rerun with --resume to retry the failed ones" if final.failed else ""))
