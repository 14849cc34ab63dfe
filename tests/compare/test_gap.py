"""The comparison harness python -m compare.gap, end to end on tiny studies."""

import csv
import json
import math
import socket

import pytest

import nlpsec
from compare import gap, io, records, study, tables
from compare_fixtures import tiny_file  # noqa: F401  (a fixture)

FIGURE_STEMS = ("fig2_trajectories", "fig3_power_speed", "fig4_aesr_vs_T", "fig5_blocklength_effect",
                "gap_vs_T", "certified_gap_vs_T", "multistart")
ALL_FIGURES = {f"{stem}.{ext}" for stem in FIGURE_STEMS for ext in ("png", "pdf")}
TABLES = ("gap.csv", "gap.json", "gap.md", "against_paper.md")


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory, tiny_file):
    """The study of a user's own scenario file: two T, two L, every scheme and backend
    (nlp, sca, global), 2 starts, in this process; its output folder and what it printed."""
    out = tmp_path_factory.mktemp("tiny")
    argv = ["--scenario", str(tiny_file), "--T", "12", "14", "--L", "400", "1000", "--starts", "2",
            "--workers", "1", "--out", str(out), "--no-figures"]   # the figures: test_every_figure_from_gap_json
    return out, argv


@pytest.fixture(scope="module")
def tiny_run(tiny_study):
    import contextlib
    import io as stdio

    out, argv = tiny_study
    buf = stdio.StringIO()
    with contextlib.redirect_stdout(buf):
        assert gap.main(argv) == 0
    return out, buf.getvalue()


def test_a_users_scenario_gets_nlp_sca_and_global_rows(tiny_run, tiny_file):
    out, printed = tiny_run
    rows = list(csv.DictReader((out / "gap.csv").open()))
    assert list(rows[0]) == io.CSV_COLUMNS
    want = {(s, b) for s in ("jtpo", "poft", "ftp-inf") for b in ("nlp", "sca")} | {("jtpo", "global")}
    for T in ("12", "14"):
        for L in ("400", "1000"):
            assert {(r["scheme"], r["backend"]) for r in rows if (r["T"], r["L"]) == (T, L)} == want
    for r in rows:
        assert r["status"] in (("optimal",) if r["backend"] == "global" else ("local_optimum", "inaccurate"))
        # the tightest certified bound is above every design, so every certified gap is >= 0
        assert float(r["upper_bound"]) >= float(r["aesr"]) > 0.5
        assert r["bound_from"] in ("upper_bound", "global")
        assert float(r["certified_gap"]) == pytest.approx(
            100 * (float(r["upper_bound"]) - float(r["aesr"])) / float(r["upper_bound"]), abs=1e-4)
    doc = json.loads((out / "gap.json").read_text())
    for c in doc["cases"]:   # the tightest of the two certified bounds, no looser
        g = next(r for r in c["rows"] if r["backend"] == "global")
        assert c["rows"][0]["upper_bound"] == min(c["bound"]["value"], g["design_bound"])
    assert [(c["scenario"]["T"], c["scenario"]["L"]) for c in doc["cases"]] == [
        (12.0, 400.0), (12.0, 1000.0), (14.0, 400.0), (14.0, 1000.0)]
    assert doc["cases"][0]["scenario"]["q_start"] == [20.0, 30.0]   # the file's geometry
    assert doc["study"]["command"] == f"python -m compare.gap --scenario {tiny_file} --T 12 14 --L 400 1000 --starts 2"
    assert "4 of 4 cases in" in printed
    assert not list(out.glob(".*tmp*"))  # no temporary files left behind
    # gap.md says which scenario it is, not only the file's name
    assert "The scenario is the paper's with q_start = (20, 30) m, q_end = (20, -30) m." in (out / "gap.md").read_text()


def test_gap_md_opens_with_the_answer(tiny_run):
    out, printed = tiny_run
    md = (out / "gap.md").read_text()
    assert md.index("## The answer") < md.index("## JTPO, every case") < md.index("## POFT and FTP-Inf")
    answer = md[md.index("## The answer"):md.index("## JTPO, every case")]
    for head in ("| L | cases |", "NLP median [%]", "NLP worst [%]", "SCA median [%]", "SCA worst [%]"):
        assert head in answer
    assert answer.count("\n| 400 | 2 |") == 1 and answer.count("\n| 1000 | 2 |") == 1
    # every gap column says what it is measured against; every status says its backend
    assert "NLP below bound [%]" in md and "SCA below JTPO bound [%]" in md and "SCA below NLP [%]" in md
    assert "| status NLP | status SCA | status global |" in md
    assert "joint problem" in md and "nlpsec.upper_bound" in md
    assert "NLP median [%]" in printed   # the terminal gets the answer too


def test_tables_hold_no_timing(tiny_run):
    out, _ = tiny_run
    for name in TABLES:
        text = (out / name).read_text()
        assert "wall_time" not in text and not any(f"time {b}" in text.lower() for b in ("nlp", "sca", "global"))
    run = json.loads((out / io.RUN_FILE).read_text())
    assert run["commit"] and run["date"] and run["machine"]["cpus"] >= 1
    assert run["timings"]["nlp"]["count"] == 4 * 3 and len(run["cases"]) == 4
    assert all(v >= 0 for c in run["cases"] for v in c["rows_s"].values())


def test_a_rerun_reproduces_the_tables(tiny_study, tiny_run, capsys):
    # byte for byte, timings and provenance aside (they go to run.json); the figures are
    # drawn from these tables (test_a_figure_of_the_same_data_is_the_same_file)
    out, argv = tiny_study
    before = {name: (out / name).read_bytes() for name in TABLES}
    run_before = json.loads((out / io.RUN_FILE).read_text())
    assert gap.main(argv) == 0
    assert {name: (out / name).read_bytes() for name in TABLES} == before
    assert json.loads((out / io.RUN_FILE).read_text())["date"] >= run_before["date"]


@pytest.fixture(scope="module")
def drawn(tiny_run, tmp_path_factory):
    """Every figure of the tiny study, drawn by --replot from its gap.json alone, and what
    that printed."""
    import contextlib
    import io as stdio
    import shutil

    from compare import style

    out, _ = tiny_run
    copy = tmp_path_factory.mktemp("replot")
    shutil.copy(out / "gap.json", copy / "gap.json")
    buf = stdio.StringIO()
    with contextlib.redirect_stdout(buf), pytest.MonkeyPatch.context() as mp:
        mp.setattr(style, "DPI", 50)   # the same figures, cheaper pixels: the sizes in inches are checked
        assert gap.main(["--replot", str(copy)]) == 0   # solves nothing
    return copy, buf.getvalue()


def test_every_figure_from_gap_json(drawn):
    from PIL import Image

    from compare import style

    copy, printed = drawn
    assert "figures not drawn" not in printed   # two L: every figure
    assert ALL_FIGURES | {"against_paper.md"} <= {p.name for p in copy.iterdir()}
    for stem in FIGURE_STEMS:
        w, h = Image.open(copy / f"{stem}.png").size
        width_in = w / 50   # the fixture's DPI
        assert min(abs(width_in - style.ONE_COLUMN), abs(width_in - style.TWO_COLUMN)) < 0.02, (stem, width_in)
    assert (copy / "fig2_trajectories.pdf").read_bytes().startswith(b"%PDF")
    assert style.RC["font.size"] >= 8 and all(v >= 8 for k, v in style.RC.items() if k.endswith("size")
                                              and isinstance(v, (int, float)) and "marker" not in k)


def test_a_figure_of_the_same_data_is_the_same_file(drawn, tmp_path):
    # what keeps a rerun's figures byte for byte (no date in the PDF, nothing random)
    from compare import figures

    from compare import style

    copy, _ = drawn
    doc = json.loads((copy / "gap.json").read_text())
    made = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(style, "DPI", 50)
        figures.fig_gap_vs_T(tmp_path, doc["cases"], made)
    assert made == ["gap_vs_T.png", "gap_vs_T.pdf"]
    for name in made:
        assert (tmp_path / name).read_bytes() == (copy / name).read_bytes(), name


def test_scenario_file_default_out_is_named_after_it(tiny_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert gap.main(["--scenario", str(tiny_file), "--schemes", "jtpo", "--backends", "sca", "--no-bound",
                     "--no-figures"]) == 0
    rows = list(csv.DictReader((tmp_path / "results" / "scenarios" / "tiny" / "gap.csv").open()))
    assert [(r["T"], r["L"], r["backend"]) for r in rows] == [("12", "400", "sca")]   # the file's T and L
    assert not (tmp_path / "results" / "gap.csv").exists()


def test_bad_scenario_files_exit_2_naming_the_option(tmp_path, capsys):
    cases = {"bad.json": ("{nope", "not valid JSON"), "unknown.json": ('{"T": 60, "frob": 1}', "frob"),
             "value.json": ('{"T": -60}', "T must be > 0")}
    for name, (text, match) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(SystemExit) as exc:
            gap.main(["--scenario", str(tmp_path / name), "--out", str(tmp_path / "o")])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "argument --scenario: " in err and match in err, err
    (tmp_path / "ok.json").write_text('{"T": 12, "q_start": [20, 30], "q_end": [20, -30]}')
    with pytest.raises(SystemExit):
        gap.main(["--scenario", str(tmp_path / "ok.json"), "--T", "3", "--out", str(tmp_path / "o")])
    assert "argument --T: " in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_gap_definition():
    assert records.gap_pct(1.0, 0.99) == pytest.approx(1.0)
    assert records.gap_pct(None, 0.5) is None
    assert records.gap_pct(0.0, 0.0) is None
    assert records.certified_gap(1.0, 0.98) == pytest.approx(2.0)
    assert records.certified_gap(None, 0.5) is None and records.certified_gap(1.0, None) is None


def _bounded(value, global_bound=None, aesr=0.9):
    rows = [{"scheme": "jtpo", "backend": "nlp", "aesr": aesr}]
    if global_bound is not None:
        rows.append({"scheme": "jtpo", "backend": "global", "aesr": aesr, "design_bound": global_bound})
    return {"key": ["case", 0], "scenario": {"T": 60.0, "L": 400.0}, "rows": rows,
            "bound": None if value is None else {"value": value, "status": "optimal"}}


def test_gap_md_names_what_differs_from_the_papers_scenario():
    paper = nlpsec.Scenario.paper()
    assert tables._changed_fields(paper.to_dict()) == ""
    assert tables._changed_fields(paper.replace(T=30.0, L=math.inf).to_dict()) == ""   # the grid is said apart
    mine = dict(paper.replace(H=150.0, p_max_dbm=20.000001, xi0_db=55.0).to_dict(), q_start=(20.0, 30.0))
    assert tables._changed_fields(mine) == ("H = 150 m, p_max_dbm = 20.000001 dBm, xi0_db = 55 dB re 1/W, "
                                            "q_start = (20, 30) m")


def test_the_gap_is_against_the_tightest_bound():
    assert records.case_bound(_bounded(1.0, 0.95)) == 0.95
    assert records.bound_source(_bounded(1.0, 0.95)) == "global"
    assert records.case_bound(_bounded(0.95, 1.0)) == 0.95
    assert records.bound_source(_bounded(0.95, 1.0)) == "upper_bound"
    assert records.bound_source(_bounded(0.95, 0.95)) == "upper_bound"   # a tie: the global backend started there
    assert records.bound_source(_bounded(None, 0.95)) == "global"
    assert records.case_bound(_bounded(None)) is None and records.bound_source(_bounded(None)) is None
    case = _bounded(1.0, 0.95)
    records.add_gaps(case)
    assert case["rows"][0]["certified_gap"] == pytest.approx(100 * (0.95 - 0.9) / 0.95)
    (answer,) = records.answer_stats([_bounded(1.0, 0.95, aesr=0.9), _bounded(1.0, None, aesr=0.99)])
    assert answer["certified"]["nlp"]["worst_pct"] == pytest.approx(100 * 0.05 / 0.95)
    assert answer["certified"]["nlp"]["count"] == 2 and answer["bound_from"] == {"global": 1, "upper_bound": 1}
    # the progress line prints the tables' bound, not nlpsec.upper_bound's alone
    assert study.case_line(_bounded(1.0, 0.95)).endswith("; bound 0.95000")


def test_random_scenarios_draw_every_field_in_its_range():
    import math

    from compare import sampler

    geos = sampler.random_geometries(300, seed=1)
    assert sampler.random_geometries(300, seed=1) == geos   # deterministic per seed
    assert sampler.random_geometries(3, seed=2) != geos[:3]
    x0, x1, y0, y1 = sampler.GEOMETRY_BOX
    for s in geos:
        for p in (s.bob, s.eve, s.q_start, s.q_end):
            assert x0 <= p[0] <= x1 and y0 <= p[1] <= y1
        assert math.dist(s.bob, s.eve) >= 1.0 and s.N <= sampler.GEOMETRY_MAX_N
        assert s.H in sampler.H_M and s.v_max in sampler.V_MAX_M_S and s.dt in sampler.DT_S
        assert s.p_max_dbm in sampler.P_MAX_DBM and s.xi0_db in sampler.XI0_DB and s.L in sampler.BLOCKLENGTHS
        assert s.p_max_dbm - 10.0 <= s.p_avg_dbm <= s.p_max_dbm
        assert 1e-6 <= s.eps_bob <= 1e-3 and 1e-3 <= s.eps_eve <= 0.3
        # from the shortest feasible flight to 60 s longer
        assert (s.N - 1) * s.v_max * s.dt >= math.dist(s.q_start, s.q_end)
        assert (s.N - 3) * s.v_max * s.dt < math.dist(s.q_start, s.q_end) + sampler.GEOMETRY_EXTRA_T * s.v_max
    # every choice is drawn, infinite blocklength included, and both ends of each range are reached
    for field, values in (("H", sampler.H_M), ("v_max", sampler.V_MAX_M_S), ("dt", sampler.DT_S),
                          ("p_max_dbm", sampler.P_MAX_DBM), ("xi0_db", sampler.XI0_DB), ("L", sampler.BLOCKLENGTHS)):
        assert {getattr(s, field) for s in geos} == set(values), field
    assert min(s.eps_bob for s in geos) < 3e-6 and max(s.eps_bob for s in geos) > 3e-4
    assert min(s.eps_eve for s in geos) < 3e-3 and max(s.eps_eve for s in geos) > 0.1
    assert set(sampler.SAMPLER_RANGES) >= {"H", "v_max", "dt", "p_max_dbm", "p_avg_dbm", "xi0_db", "eps_bob",
                                           "eps_eve", "L", "T"}


def _geo(bound, **aesr):
    rows = [{"scheme": "jtpo", "backend": b, "aesr": v, "status": "local_optimum"} for b, v in aesr.items()]
    return {"key": ["geometry", 0], "scenario": {"T": 60.0, "L": 400.0}, "rows": rows,
            "bound": {"value": bound, "status": "optimal"}}


def test_geometry_stats_keep_the_zero_optimum_apart():
    cases = [_geo(0.0, nlp=0.0, sca=0.0), _geo(1e-6, nlp=0.0, sca=0.0),   # optimum 0
             _geo(1.0, nlp=0.9995, sca=0.98), _geo(1.0, nlp=0.995, sca=None), _geo(2.0, nlp=2.0, sca=1.5)]
    st = records.geometry_stats(cases)
    assert (st["count"], st["zero_optimum"], st["positive"]) == (5, 2, 3)
    nlp, sca = st["certified_gap_nlp"], st["certified_gap_sca"]
    assert nlp["values_pct"] == pytest.approx([0.05, 0.5, 0.0])
    assert nlp["within_0.1pct"] == pytest.approx(2 / 3) and nlp["within_1pct"] == 1.0
    assert sca["values_pct"] == pytest.approx([2.0, records.NO_DESIGN_GAP, 25.0])   # no design: 100 %
    assert sca["within_1pct"] == 0.0 and sca["worst_pct"] == records.NO_DESIGN_GAP


def test_geometry_study(tmp_path, tiny_file):
    # seed 5: one scenario with optimum 0 and one with a positive optimum, both cheap
    rc = gap.main(["--scenario", str(tiny_file), "--schemes", "jtpo", "--backends", "nlp", "--starts", "1",
                   "--geometries", "2", "--seed", "5", "--workers", "1", "--no-figures", "--out", str(tmp_path)])
    assert rc == 0
    doc = json.loads((tmp_path / "gap.json").read_text())
    assert [c["key"] for c in doc["geometries"]] == [["geometry", 0], ["geometry", 1]]
    st = doc["geometry_stats"]
    assert (st["count"], st["zero_optimum"], st["positive"]) == (2, 1, 1)
    assert st["sampler"] == __import__("compare.sampler", fromlist=["x"]).SAMPLER_RANGES
    for c in doc["geometries"]:   # random radio parameters: the bound still covers every design
        assert all(r["aesr"] <= c["bound"]["value"] for r in c["rows"] if r["aesr"] is not None)
    md = (tmp_path / "gap.md").read_text()
    assert "## Random scenarios (2, jtpo)" in md and "| eps_bob | log-uniform in [1e-6, 0.001] |" in md
    assert "1 of 2 have optimum 0" in md and "| NLP |" in md
    from compare.figures_geometry import fig_geometries_cdf

    assert fig_geometries_cdf(tmp_path, st) == ["geometries_cdf.png", "geometries_cdf.pdf"]
    assert json.loads((tmp_path / io.RUN_FILE).read_text())["geometry_timings"]["nlp"]["count"] == 2


def test_study_order_whatever_the_finishing_order():
    cases = [{"key": k} for k in (["geometry", 1], ["case", 10], ["geometry", 0], ["case", 2])]
    assert [c["key"] for c in records.study_order(cases)] == [["case", 2], ["case", 10], ["geometry", 0],
                                                              ["geometry", 1]]


def test_the_default_study_is_the_papers_sweep_with_global():
    s = study.Study(base=__import__("nlpsec").Scenario.paper().to_dict(), T=study.DEFAULT_T, L=study.DEFAULT_L)
    assert s.backends == ("nlp", "sca", "global") and len(s.tasks()) == 30
    assert s.command() == "python -m compare.gap"
    assert study.Study(base=s.base, T=(60, 42, 60), L=(400,)).T == (42.0, 60.0)   # one form
    assert study.Study(base=s.base, T=(42,), L=(400,), starts=8).command() == (
        "python -m compare.gap --T 42 --L 400 --starts 8")


def test_no_bound_leaves_the_columns_empty(tmp_path, tiny_file):
    rc = gap.main(["--scenario", str(tiny_file), "--schemes", "jtpo", "--backends", "sca", "--no-bound",
                   "--no-figures", "--out", str(tmp_path)])
    assert rc == 0
    rows = list(csv.DictReader((tmp_path / "gap.csv").open()))
    assert rows and all(r["upper_bound"] == "" and r["certified_gap"] == "" for r in rows)
    assert "bound" not in json.loads((tmp_path / "gap.json").read_text())["cases"][0]


def test_a_failing_bound_is_a_status(monkeypatch):
    def broken(scenario, **kw):
        raise RuntimeError("injected")

    monkeypatch.setattr(nlpsec, "upper_bound", broken)
    rec = study.bound_record(study.compute_bound(nlpsec.Scenario.paper(T=42.0)))
    assert rec.status == "solver_error" and rec.value is None and "injected" in rec.message


@pytest.mark.parametrize("argv, match", [
    (["--T", "abc"], "--T: must be a positive number"),
    (["--L", "0"], "--L: must be a number >= 1 or 'inf'"),
    (["--schemes", "joint"], "invalid choice: 'joint'"),
    (["--starts", "0"], "--starts: must be an integer >= 1"),
    (["--T", "5"], "200 m apart"),
    (["--frobnicate"], "unrecognized arguments"),
])
def test_bad_arguments_exit_2_with_one_line(argv, match, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        gap.main(argv + ["--out", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err


def test_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit) as exc:
        gap.main(["--quick", "--out", str(blocker / "sub")])
    assert exc.value.code == 2
    assert "--out" in capsys.readouterr().err


def test_an_unreachable_scheduler_leaves_nothing_behind(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    with socket.socket() as sock:   # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    monkeypatch.setattr(study, "CONNECT_TIMEOUT", "1s")
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exc:
        gap.main(["--quick", "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "argument --scheduler: cannot reach" in err and "check the address" in err
    assert not out.exists()


def test_dask_cluster_gives_the_same_tables(tmp_path, tiny_file):
    distributed = pytest.importorskip("distributed")
    local, remote = tmp_path / "local", tmp_path / "dask"
    base = ["--scenario", str(tiny_file), "--T", "12", "16", "20", "--L", "400", "--schemes", "jtpo",
            "--backends", "nlp", "sca", "--starts", "2", "--no-figures"]
    assert gap.main(base + ["--workers", "1", "--out", str(local)]) == 0
    # one worker thread in this process (Ipopt is not thread-safe: never two at once), so the
    # cluster costs no start-up; test_journal.py runs two worker processes, killing one
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        assert gap.main(base + ["--scheduler", cluster.scheduler_address, "--out", str(remote)]) == 0
    for name in ("gap.csv", "gap.json", "gap.md"):
        assert (local / name).read_bytes() == (remote / name).read_bytes(), name
    assert json.loads((remote / io.RUN_FILE).read_text())["executor"] == f"dask {cluster.scheduler_address}"


def test_replot_without_a_study(tmp_path):
    with pytest.raises(SystemExit) as exc:
        gap.main(["--replot", str(tmp_path)])
    assert exc.value.code == 2


# ----------------------------------------------------------------------------------
# the report against the paper decides from the data, not from typed-in numbers
# ----------------------------------------------------------------------------------
def _case(T, L, aesr, designs=None, bound=None):
    """A synthetic case record: ``aesr`` maps (scheme, backend) to a value; ``designs`` maps a
    scheme to (trajectory, power) for its NLP row."""
    from nlpsec import Scenario

    rows = []
    for (scheme, backend), value in aesr.items():
        q, P = (designs or {}).get(scheme, (None, None)) if backend == "nlp" else (None, None)
        rows.append({"scheme": scheme, "backend": backend, "aesr": value, "status": "optimal",
                     "trajectory": q, "power": P, "starts": [], "active_first": None, "active_last": None,
                     "certified_gap": None if bound is None else 100 * (bound - value) / bound})
    return {"scenario": Scenario.paper(T=T, L=L).to_dict(), "rows": rows,
            "bound": None if bound is None else {"value": bound}}


def _aesr(jtpo, poft, ftp):
    return {("jtpo", "nlp"): jtpo, ("poft", "nlp"): poft, ("ftp-inf", "nlp"): ftp}


def test_report_verdicts_follow_the_table():
    from compare import report

    good = [_case(50, 400, _aesr(1.10, 1.05, 1.00)), _case(60, 400, _aesr(1.20, 1.15, 1.10))]
    assert report.claim_outperforms(good, "poft").verdict == "holds"
    assert report.claim_outperforms(good, "ftp-inf").verdict == "holds"
    assert report.claim_rises_with(good, "T").verdict == "holds"
    assert report.claim_significant(good).verdict == "holds"  # every gain >= 1 %
    assert "4.35 to 4.76 %" in report.claim_outperforms(good, "poft").measured  # 1.20/1.15, 1.10/1.05

    mixed = [_case(50, 400, _aesr(1.10, 1.12, 1.00)), _case(60, 400, _aesr(1.09, 1.15, 1.10))]
    assert report.claim_outperforms(mixed, "poft").verdict == "does not hold"
    assert report.claim_outperforms(mixed, "ftp-inf").verdict == "partly"  # 60 s: 1.09 < 1.10
    assert report.claim_rises_with(mixed, "T").verdict == "partly"          # JTPO falls from 50 to 60 s

    tiny = [_case(50, 400, _aesr(1.001, 1.0, 1.0))]
    assert report.claim_significant(tiny).verdict == "does not hold"
    # the markdown is README-ready: one heading, a table with a row per claim
    md = report.markdown({"cases": good, "provenance": {"command": "python -m compare.gap"}})
    assert md.startswith("## Against the paper\n") and md.count("\n## ") == 0
    assert md.count("| **") == len(report.claims(good))


def test_report_blocklength_effect_from_designs():
    import numpy as np

    from compare import report

    N = 50
    q = np.column_stack([np.linspace(200, 0, N), np.linspace(100, -100, N)])
    P = np.full(N, 0.05)

    def study(shift_m, dP_w):
        return [_case(50, 100, _aesr(1.0, 0.9, 0.8), {"jtpo": (q.tolist(), P.tolist())}),
                _case(50, 1000, _aesr(1.2, 1.1, 1.0), {"jtpo": ((q + [0.0, shift_m]).tolist(), (P + dP_w).tolist())})]

    c = report.claim_blocklength_effect(study(1.5, 0.040))
    assert c.verdict == "holds" and "1.5 m" in c.measured and "40 mW" in c.measured
    assert report.claim_blocklength_effect(study(30.0, 0.040)).verdict == "does not hold"  # paths 30 m apart
    assert report.claim_blocklength_effect(study(1.5, 0.001)).verdict == "does not hold"   # powers 1 mW apart
    assert report.claim_blocklength_effect(study(1.5, 0.040)[:1]).verdict == "not measured"  # one L


def test_readme_section_is_replaced_in_place():
    from compare import report

    readme = "# x\n\n## Results\n\nold\n\n## Against the paper\n\nstale\n\n## Layout\n\nkeep\n"
    new = report.replace_section(readme, "## Against the paper\n\nfresh\n")
    assert "stale" not in new and "fresh" in new and new.index("fresh") < new.index("## Layout")
    assert new.endswith("## Layout\n\nkeep\n")
    assert report.replace_section("# x\n", "## Against the paper\n\nfresh\n").endswith("fresh\n")
