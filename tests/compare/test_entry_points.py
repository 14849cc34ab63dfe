"""The command lines from the outside: signals, progress lines, option errors, output dirs."""

import json
import os
import selectors
import signal
import subprocess
import sys
import time

import pytest

from compare import gap
from compare_fixtures import tiny_file  # noqa: F401  (a fixture)
from nlpsec import Scenario
from nlpsec.cli import main as cli_main

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ENV = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _default_sigint() -> None:
    """In the child before exec: SIGINT as a terminal user has it. A test run started in the
    background (``cmd &``, nohup) inherits SIGINT ignored, and Python keeps it ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_stops_workers_and_keeps_finished_cases(tmp_path, sig, code, tiny_file):
    # T = 12 s (N = 12) finishes first, in well under a second; T = 600 and 601 s (the
    # bound at N = 600 takes seconds) are still running on both workers when the signal arrives
    proc = subprocess.Popen(
        [sys.executable, "-m", "compare.gap", "--scenario", str(tiny_file), "--T", "12", "600", "601",
         "--schemes", "jtpo", "--backends", "nlp", "--starts", "1", "--workers", "2", "--no-figures",
         "--out", str(tmp_path)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV, cwd=tmp_path,
        preexec_fn=_default_sigint)
    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stderr, selectors.EVENT_READ)
        deadline, err = time.monotonic() + 240, ""
        while "(1/3)" not in err:  # the per-case log line: stderr is not a terminal
            assert time.monotonic() < deadline and proc.poll() is None, err
            if sel.select(timeout=1.0):
                err += proc.stderr.readline()
        workers = _descendants(proc.pid)
        assert len(workers) >= 2
        proc.send_signal(sig)
        t0 = time.monotonic()
        rc = proc.wait(timeout=30)
        while any(_alive(p) for p in workers) and time.monotonic() - t0 < 5.0:
            time.sleep(0.05)
        assert not [p for p in workers if _alive(p)]  # none left within 5 s
        assert rc == code
        err += proc.stderr.read()
        assert "1 of 3 cases finished" in err and "Traceback" not in err
        doc = json.loads((tmp_path / "gap.json").read_text())
        assert [c["scenario"]["T"] for c in doc["cases"]] == [12.0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


# ---- option errors: exit 2, one line naming the option, the same wording in both CLIs --
def _one_line_error(capsys, fn, argv, option):
    with pytest.raises(SystemExit) as exc:
        fn(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert f"error: argument {option}: " in err, err
    return err.split(": error: ", 1)[1]


@pytest.mark.parametrize("argv, option", [(["--seed", "-1"], "--seed"), (["--starts", "0"], "--starts"),
                                          (["--workers", "x"], "--workers"), (["--backend", "frob"], "--backend"),
                                          (["--backend", "global", "--scheme", "poft"], "--scheme"),
                                          (["--eps-eve", "0.5"], "--eps-eve")])
def test_cli_bad_solver_options(capsys, argv, option):
    _one_line_error(capsys, cli_main, ["solve"] + argv, option)


def test_cli_unknown_option_has_the_command_prefix(capsys):
    for command in ("solve", "bound"):
        with pytest.raises(SystemExit) as exc:
            cli_main([command, "--frob"])
        assert exc.value.code == 2
        assert capsys.readouterr().err == f"python -m nlpsec {command}: error: unrecognized arguments: --frob\n"


@pytest.mark.parametrize("argv, option", [
    (["--T", "-1"], "--T"), (["--T", "7"], "--T"), (["--dt", "0.7"], "--dt"), (["--L", "0"], "--L"),
    (["--H", "0"], "--H"), (["--v-max", "nan"], "--v-max"), (["--bob", "1"], "--bob"),
    (["--eve", "x", "0"], "--eve"), (["--q-start", "0", "inf"], "--q-start"),
    (["--p-avg-dbm", "30"], "--p-avg-dbm"), (["--p-max-dbm", "10", "--p-avg-dbm", "15"], "--p-avg-dbm"),
    (["--xi0-db", "inf"], "--xi0-db"), (["--eps-bob", "1"], "--eps-bob"), (["--eps-eve", "0"], "--eps-eve"),
    (["--q-end", "5000", "0"], "--q-end"), (["--scenario", "/nonexistent.json"], "--scenario"),
    (["--json", "/nonexistent/dir/out.json"], "--json"),
])
@pytest.mark.parametrize("command", ["solve", "bound"])
def test_cli_bad_values(capsys, command, argv, option):
    _one_line_error(capsys, cli_main, [command] + argv, option)


def test_same_error_same_words_in_both_clis(capsys):
    for argv in (["--seed", "-1"], ["--starts", "0"], ["--T", "x"], ["--T", "-1"], ["--L", "-3"], ["--workers", "0"]):
        a = _one_line_error(capsys, cli_main, ["solve"] + argv, argv[0])
        b = _one_line_error(capsys, gap.main, argv, argv[0])
        assert a == b


def test_bad_scenario_files(capsys, tmp_path):
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{nope")
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"T": 60, "frob": 1}))
    bad_value = tmp_path / "value.json"
    bad_value.write_text(json.dumps({"T": -60}))
    assert "not valid JSON" in _one_line_error(capsys, cli_main, ["solve", "--scenario", str(bad_json)], "--scenario")
    assert "frob" in _one_line_error(capsys, cli_main, ["solve", "--scenario", str(unknown)], "--scenario")
    assert "T must be > 0" in _one_line_error(capsys, cli_main, ["bound", "--scenario", str(bad_value)], "--scenario")
    # a flag overrides the bad value in the file
    err = _one_line_error(capsys, cli_main, ["solve", "--scenario", str(bad_value), "--T", "60", "--dt", "0.7"], "--T")
    assert "T / dt" in err


def test_gap_bad_values(capsys, tmp_path):
    for argv, option in ((["--geometries", "-1"], "--geometries"), (["--T", "0"], "--T"),
                         (["--T", "7"], "--T"), (["--workers", "0"], "--workers")):
        _one_line_error(capsys, gap.main, argv + ["--out", str(tmp_path)], option)
    blocker = tmp_path / "file"
    blocker.write_text("")
    _one_line_error(capsys, gap.main, ["--out", str(blocker / "sub")], "--out")


# ---- good values --------------------------------------------------------------------
def test_cli_solve_takes_every_scenario_field(tmp_path, capsys):
    base = Scenario.paper(T=30.0, L=1000.0, bob=(10.0, 5.0))
    path = tmp_path / "s.json"
    path.write_text(base.to_json())
    out = tmp_path / "sol.json"
    argv = ["solve", "--backend", "sca", "--scenario", str(path), "--T", "32", "--dt", "0.5", "--H", "90",
            "--v-max", "12", "--p-max-dbm", "18", "--p-avg-dbm", "14", "--xi0-db", "58", "--eps-bob", "1e-4",
            "--eps-eve", "0.02", "--eve", "380", "-10", "--q-start", "150", "80", "--q-end", "160", "-90",
            "--json", str(out)]
    assert cli_main(argv) == 0
    s = Scenario.from_dict(json.loads(out.read_text())["scenario"])
    assert s == Scenario(T=32.0, dt=0.5, H=90.0, v_max=12.0, p_max_dbm=18.0, p_avg_dbm=14.0, xi0_db=58.0,
                         L=1000.0, eps_bob=1e-4, eps_eve=0.02, bob=(10.0, 5.0), eve=(380.0, -10.0),
                         q_start=(150.0, 80.0), q_end=(160.0, -90.0))
    assert "AESR:" in capsys.readouterr().out


def test_cli_solve_json_to_stdout(capsys):
    assert cli_main(["solve", "--backend", "sca", "--T", "20", "--q-start", "0", "50", "--q-end", "0", "-50",
                     "--json", "-"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)  # stdout holds the JSON only
    assert doc["status"] == "local_optimum" and doc["aesr"] > 0
    assert "AESR:" in captured.err


def test_cli_bound(tmp_path, capsys, shared_bounds):   # one bound, three outputs
    small = ["--T", "12", "--q-start", "20", "30", "--q-end", "20", "-30"]
    assert cli_main(["bound", *small]) == 0
    text = capsys.readouterr().out
    assert "bound:" in text and "status: optimal" in text and "lam:" in text and "wall time:" in text
    assert cli_main(["bound", *small, "--json", "-"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["status"] == "optimal" and doc["value"] > 0 and doc["lam"] >= 0
    assert doc["scenario"]["T"] == 12.0
    out = tmp_path / "b.json"
    assert cli_main(["bound", *small, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["value"] == doc["value"]


def test_help_gives_the_ranges_the_scenario_enforces(capsys):
    from nlpsec.scenario import EPS_MAX

    with pytest.raises(SystemExit):
        cli_main(["solve", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert text.count(f"in (0, {EPS_MAX:g})") == 2   # eps_bob and eps_eve
    with pytest.raises(ValueError, match="eps_bob"):
        Scenario.paper(eps_bob=EPS_MAX)


def test_help_prints_each_default_once(capsys):
    for fn, argv in ((gap.main, ["--help"]), (cli_main, ["solve", "--help"]), (cli_main, ["bound", "--help"])):
        with pytest.raises(SystemExit):
            fn(argv)
        text = capsys.readouterr().out
        assert "(default: None)" not in text
        for block in text.split("\n  -"):
            assert block.count("(default") <= 1, block


def test_verbose_logs_the_package(capsys):
    import logging

    assert cli_main(["solve", "--backend", "sca", "-v", "--T", "20", "--q-start", "0", "50", "--q-end", "0", "-50"]) == 0
    assert logging.getLogger("nlpsec").level == logging.DEBUG
    logging.getLogger("nlpsec.test").debug("visible")
    assert "visible" in capsys.readouterr().err
    assert cli_main(["solve", "--backend", "sca", "--T", "20", "--q-start", "0", "50", "--q-end", "0", "-50"]) == 0
    logging.getLogger("nlpsec.test").debug("hidden")
    assert "hidden" not in capsys.readouterr().err
    assert logging.getLogger("nlpsec").level == logging.NOTSET  # left as found for other tests


# ---- output directory -----------------------------------------------------------------
def _out(argv):
    parser = gap.build_parser()
    args = parser.parse_args(argv)
    return gap.output_dir(args, gap.study_from_args(parser, args, argv))


def test_only_the_default_study_writes_to_results(tiny_file):
    assert _out([]) == gap.DEFAULT_OUT
    assert _out(["--T", *map(str, gap.DEFAULT_T), "--backends", "global", "sca", "nlp"]) == gap.DEFAULT_OUT
    for argv in (["--quick"], ["--T", "42"], ["--starts", "8"], ["--seed", "1"], ["--schemes", "jtpo"],
                 ["--backends", "nlp", "sca"], ["--no-bound"], ["--geometries", "3"], ["--time-limit", "5"]):
        assert _out(argv) == gap.QUICK_OUT, argv
    assert str(_out(["--quick", "--out", "elsewhere"])) == "elsewhere"
    assert _out(["--scenario", str(tiny_file)]) == gap.SCENARIOS_OUT / "tiny"


def test_quick_selection_writes_to_results_quick(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert gap.main(["--T", "42", "--L", "400", "--schemes", "jtpo", "--backends", "sca", "--no-bound",
                     "--no-figures"]) == 0
    assert (tmp_path / "results" / "quick" / "gap.csv").exists()
    assert not (tmp_path / "results" / "gap.csv").exists()
