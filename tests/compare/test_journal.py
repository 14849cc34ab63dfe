"""Resumable studies: the journal, --resume / --fresh, and faults of the machinery (a lost
case is a failure with its reason, never a solver status; a run killed outright resumes
to the same tables)."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from compare import gap, study
from compare.journal import JOURNAL, Journal, JournalError, read_journal
from compare_fixtures import tiny_file  # noqa: F401  (a fixture)
from nlpsec.parallel import TaskError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ENV = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
TABLES = ("gap.csv", "gap.json", "gap.md")


def _args(tiny_file, out, *extra):
    """Eight tiny cases (N = 12 to 26), jtpo, NLP and SCA: about a second in all."""
    return ["--scenario", str(tiny_file), "--T", "12", "14", "16", "18", "20", "22", "24", "26", "--schemes", "jtpo",
            "--backends", "nlp", "sca", "--starts", "1", "--no-bound", "--no-figures", "--workers", "1",
            "--out", str(out), *extra]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, tiny_file):
    out = tmp_path_factory.mktemp("whole")
    assert gap.main(_args(tiny_file, out)) == 0
    return out


def test_journal_counts_whole_lines_only(tmp_path):
    path = tmp_path / JOURNAL
    with Journal(path, header={"study": {"T": [1.0]}, "cases": 3}) as j:
        j.case({"key": ["case", 0], "rows": []})
        j.failure({"key": ["case", 1], "reason": "KilledWorker: died"})
    with open(path, "a") as fh:   # a kill in the middle of the next line
        fh.write('{"case": {"key": ["case", 2], "ro')
    state = read_journal(path)
    assert set(state.cases) == {("case", 0)} and set(state.failed) == {("case", 1)}
    with Journal(path, state=state) as j:   # resuming cuts the half line off first
        j.case({"key": ["case", 1], "rows": []})
    state = read_journal(path)
    assert set(state.cases) == {("case", 0), ("case", 1)} and not state.failed   # a later finish counts
    assert all(line.startswith("{") for line in path.read_text().splitlines())


def test_a_file_that_is_not_a_journal_is_refused(tmp_path):
    path = tmp_path / JOURNAL
    path.write_text('{"journal": 1, "study": {}}\nnot json\n')
    with pytest.raises(JournalError, match="not a journal"):
        read_journal(path)
    path.write_text('{"some": "thing"}\n')
    with pytest.raises(JournalError, match="no header"):
        read_journal(path)
    path.write_text('{"journal": 1, "stu')   # killed while writing its header: nothing recorded
    assert read_journal(path) is None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SIGKILL")
def test_kill_9_then_resume_gives_the_same_tables(tmp_path, tiny_file, uninterrupted):
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "compare.gap", *_args(tiny_file, out)], env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (out / JOURNAL).exists() or (out / JOURNAL).read_text().count('{"case"') < 3:
            assert proc.poll() is None and time.monotonic() < deadline, "the run ended before the kill"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    done = len(read_journal(out / JOURNAL).cases)
    assert 3 <= done < 8
    # --replot rebuilds the tables from the journal, whatever the last write left
    assert gap.main(["--replot", str(out)]) == 0
    assert len(json.loads((out / "gap.json").read_text())["cases"]) == done
    with pytest.raises(SystemExit):   # an unfinished run is not dropped without being told
        gap.main(_args(tiny_file, out))
    assert gap.main(_args(tiny_file, out, "--resume")) == 0
    for name in TABLES:
        assert (out / name).read_bytes() == (uninterrupted / name).read_bytes(), name


def test_resume_refuses_another_studys_journal(tmp_path, tiny_file, uninterrupted, capsys):
    import shutil

    out = tmp_path / "other"
    shutil.copytree(uninterrupted, out)
    with pytest.raises(SystemExit) as exc:
        gap.main(_args(tiny_file, out, "--resume", "--starts", "2"))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "journal of another study (it differs in starts)" in err
    assert gap.main(_args(tiny_file, out, "--resume")) == 0   # the same study: nothing left to run
    assert "8 of 8 cases in" in capsys.readouterr().out
    assert gap.main(_args(tiny_file, out, "--starts", "2")) == 0   # a finished run is replaced
    assert read_journal(out / JOURNAL).header["study"]["starts"] == 2


def test_fresh_starts_an_unfinished_run_over(tmp_path, tiny_file, capsys):
    args = _args(tiny_file, tmp_path, "--T", "12")
    with Journal(tmp_path / JOURNAL, header={"study": {"starts": 9}, "cases": 5}):
        pass
    with pytest.raises(SystemExit) as exc:
        gap.main(args)
    assert exc.value.code == 2 and "unfinished run of another study (0 of 5 cases" in capsys.readouterr().err
    assert gap.main(args + ["--fresh"]) == 0
    assert len(read_journal(tmp_path / JOURNAL).cases) == 1


def test_a_lost_case_is_a_failure_with_its_reason_not_a_status(tmp_path, tiny_file, monkeypatch, capsys):
    real = study.iter_tasks

    def losing_the_first(fn, tasks, workers=None):   # as nlpsec.parallel reports a worker that died
        yield 0, TaskError("worker process died (signal 9) running the task")
        for i, res in real(fn, tasks[1:], workers):
            yield i + 1, res

    monkeypatch.setattr(study, "iter_tasks", losing_the_first)
    args = _args(tiny_file, tmp_path, "--T", "12", "14")
    assert gap.main(args) == 1
    printed = capsys.readouterr().out
    assert "1 of 2 cases; 1 failed (a worker fault" in printed and "--resume to retry" in printed
    state = read_journal(tmp_path / JOURNAL)
    assert list(state.failed) == [("case", 0)] and "signal 9" in state.failed[("case", 0)]["reason"]
    doc = json.loads((tmp_path / "gap.json").read_text())
    assert [c["scenario"]["T"] for c in doc["cases"]] == [14.0]   # no row stands in for the lost case
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["failed"] == [{"key": ["case", 0], "reason": "worker process died (signal 9) running the task"}]
    monkeypatch.setattr(study, "iter_tasks", real)
    assert gap.main(args + ["--resume"]) == 0   # --resume runs the failed case again
    assert [c["scenario"]["T"] for c in json.loads((tmp_path / "gap.json").read_text())["cases"]] == [12.0, 14.0]


def test_a_cluster_without_workers_fails_the_cases_instead_of_hanging(tmp_path, tiny_file, monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(study, "NO_WORKER_GRACE_S", 1.0)
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        rc = gap.main(_args(tiny_file, tmp_path, "--T", "12", "14", "--scheduler", cluster.scheduler_address))
    assert rc == 1
    state = read_journal(tmp_path / JOURNAL)
    assert not state.cases and len(state.failed) == 2
    assert all("no Dask worker" in f["reason"] for f in state.failed.values())


@pytest.mark.slow  # a two-worker cluster and a study of seconds per case: about a minute
def test_a_killed_dask_worker_loses_no_case(tmp_path, tiny_file):
    import threading

    distributed = pytest.importorskip("distributed")
    # six cases of N = 600 slots (each a few seconds of Ipopt), two workers; kill one mid-study
    args = ["--scenario", str(tiny_file), "--T", "600", "602", "604", "606", "608", "610", "--schemes", "jtpo",
            "--backends", "nlp", "--starts", "1", "--no-bound", "--no-figures"]
    assert gap.main(args + ["--workers", "1", "--out", str(tmp_path / "local")]) == 0
    out = tmp_path / "dask"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        pids = client.run(os.getpid)
        killed = []

        def kill_one():
            while not (out / JOURNAL).exists() or (out / JOURNAL).read_text().count('{"case"') < 1:
                time.sleep(0.05)
            pid = next(iter(pids.values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

        t = threading.Thread(target=kill_one, daemon=True)
        t.start()
        assert gap.main(args + ["--scheduler", cluster.scheduler_address, "--out", str(out)]) == 0
        t.join(timeout=5)
    assert killed
    state = read_journal(out / JOURNAL)
    assert len(state.cases) == 6 and not state.failed
    for name in TABLES:
        assert (out / name).read_bytes() == (tmp_path / "local" / name).read_bytes(), name
