"""The comparison harness python -m compare.gap, end to end on tiny studies."""

import csv
import json

import pytest

from compare import gap, io, records, sampler, study

FIGURE_STEMS = ("fig2_trajectories", "fig3_power_speed", "fig4_aesr_vs_T", "fig5_blocklength_effect",
                "gap_vs_T", "certified_gap_vs_T", "multistart")
ALL_FIGURES = {f"{stem}.{ext}" for stem in FIGURE_STEMS for ext in ("png", "pdf")}
# one L: every figure but fig5, which compares blocklengths
EXPECTED_FIGURES = {name for name in ALL_FIGURES if not name.startswith("fig5")}


def test_tiny_study_writes_every_file(tmp_path, capsys, shared_bounds):
    out = tmp_path / "res"
    rc = gap.main(["--T", "60", "--L", "400", "--starts", "2", "--workers", "2", "--out", str(out)])
    assert rc == 0
    assert {"gap.csv", "gap.json", "gap.md"} <= {p.name for p in out.iterdir()}
    assert EXPECTED_FIGURES <= {p.name for p in out.iterdir()}
    rows = list(csv.DictReader((out / "gap.csv").open()))
    assert list(rows[0]) == io.CSV_COLUMNS
    assert len(rows) == 3 * 2  # schemes x backends
    assert {(r["scheme"], r["backend"]) for r in rows} == {(s, b) for s in ("jtpo", "poft", "ftp-inf") for b in ("nlp", "sca")}
    for r in rows:
        assert r["status"] in ("local_optimum", "inaccurate", "optimal")
        assert float(r["aesr"]) > 0.7
        assert r["gap_pct"] != ""
        # the certified bound is above every design, so every certified gap is >= 0
        assert float(r["upper_bound"]) >= float(r["aesr"])
        assert float(r["certified_gap"]) == pytest.approx(
            100 * (float(r["upper_bound"]) - float(r["aesr"])) / float(r["upper_bound"]), abs=1e-4)
        assert float(r["certified_gap"]) >= 0.0
    doc = json.loads((out / "gap.json").read_text())
    assert doc["cases"][0]["bound"]["status"] == "optimal"
    assert "cert. gap nlp [%]" in (out / "gap.md").read_text()
    assert doc["provenance"]["seed"] == 0 and doc["provenance"]["starts"] == 2
    assert "casadi" in doc["provenance"]["versions"]
    assert doc["cases"][0]["scenario"]["T"] == 60.0
    assert "| T [s] |" in (out / "gap.md").read_text()
    printed = capsys.readouterr().out
    assert "jtpo" in printed
    assert "figures not drawn: blocklength_effect: needs two or more L values" in printed  # said, not silent
    assert (out / "against_paper.md").read_text().startswith("## Against the paper")
    assert not list(out.glob(".*tmp*"))  # no temporary files left behind


def test_gap_definition():
    assert records.gap_pct(1.0, 0.99) == pytest.approx(1.0)
    assert records.gap_pct(None, 0.5) is None
    assert records.gap_pct(0.0, 0.0) is None
    assert records.certified_gap(1.0, 0.98) == pytest.approx(2.0)
    assert records.certified_gap(None, 0.5) is None and records.certified_gap(1.0, None) is None


def test_no_bound_leaves_the_columns_empty(tmp_path):
    rc = gap.main(["--T", "42", "--L", "400", "--schemes", "jtpo", "--backends", "sca", "--no-bound",
                   "--no-figures", "--out", str(tmp_path)])
    assert rc == 0
    rows = list(csv.DictReader((tmp_path / "gap.csv").open()))
    assert rows and all(r["upper_bound"] == "" and r["certified_gap"] == "" for r in rows)
    assert "bound" not in json.loads((tmp_path / "gap.json").read_text())["cases"][0]


def test_a_failing_bound_is_a_status(monkeypatch):
    import nlpsec

    def broken(scenario, **kw):
        raise RuntimeError("injected")

    monkeypatch.setattr(nlpsec, "upper_bound", broken)
    rec = study.bound_record(study.compute_bound(nlpsec.Scenario.paper(T=42.0)))
    assert rec.status == "solver_error" and rec.value is None and "injected" in rec.message


@pytest.mark.parametrize("argv, match", [
    (["--T", "abc"], "--T: must be a positive number"),
    (["--L", "0"], "--L: must be a positive number or 'inf'"),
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


def test_geometry_study(tmp_path, shared_bounds):
    geos = sampler.random_geometries(3, seed=1)
    assert len(geos) == 3 and geos[0].bob != geos[1].bob
    assert sampler.random_geometries(3, seed=1) == geos
    # in this process (--workers 1), so the paper case's bound is the session's (test_bound's)
    rc = gap.main(["--T", "42", "--L", "400", "--schemes", "jtpo", "--starts", "2", "--geometries", "2",
                   "--workers", "1", "--no-figures", "--out", str(tmp_path)])
    assert rc == 0
    doc = json.loads((tmp_path / "gap.json").read_text())
    assert len(doc["geometries"]) == 2
    assert doc["geometry_stats"]["count"] <= 2
    for c in doc["geometries"]:   # random Bob and Eve: the bound still covers every design
        assert all(r["aesr"] <= c["bound"]["value"] for r in c["rows"] if r["aesr"] is not None)


def test_dask_cluster_gives_the_same_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    local, remote = tmp_path / "local", tmp_path / "dask"
    # one case is one task on the cluster whatever the schemes: one scheme, both backends
    base = ["--T", "42", "--L", "400", "--schemes", "jtpo", "--starts", "2", "--no-figures", "--no-bound"]
    assert gap.main(base + ["--workers", "1", "--out", str(local)]) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert gap.main(base + ["--scheduler", cluster.scheduler_address, "--out", str(remote)]) == 0

    def values(path):
        return [(r["T"], r["L"], r["scheme"], r["backend"], r["aesr"], r["status"])
                for r in csv.DictReader((path / "gap.csv").open())]

    assert values(local) == values(remote)


@pytest.fixture(scope="module")
def two_L_study(tmp_path_factory):
    """A small study away from the paper's cases: T = 50 s, L = 100 and 1000, 2 starts."""
    out = tmp_path_factory.mktemp("two_L")
    assert gap.main(["--T", "50", "--L", "100", "1000", "--starts", "2", "--workers", "2", "--out", str(out)]) == 0
    return out


@pytest.mark.slow  # about 26 s on 2 busy cores: a 2-case study, then a replot
def test_every_figure_for_a_non_default_selection(two_L_study, capsys):
    out = two_L_study
    assert ALL_FIGURES <= {p.name for p in out.iterdir()}
    for name in ALL_FIGURES:
        assert (out / name).stat().st_size > 1000, name
    assert (out / "fig2_trajectories.pdf").read_bytes().startswith(b"%PDF")
    # --replot redraws everything from gap.json alone, without solving
    for name in ALL_FIGURES | {"against_paper.md"}:
        (out / name).unlink()
    assert gap.main(["--replot", str(out)]) == 0
    assert ALL_FIGURES | {"against_paper.md"} <= {p.name for p in out.iterdir()}
    assert "figures not drawn" not in capsys.readouterr().out


@pytest.mark.slow  # shares the study of the test above
def test_figures_print_size_and_fonts(two_L_study):
    from PIL import Image

    from compare import style

    for stem in FIGURE_STEMS:
        w, h = Image.open(two_L_study / f"{stem}.png").size
        width_in = w / style.DPI
        assert min(abs(width_in - style.ONE_COLUMN), abs(width_in - style.TWO_COLUMN)) < 0.02, (stem, width_in)
    assert style.RC["font.size"] >= 8 and all(v >= 8 for k, v in style.RC.items() if k.endswith("size")
                                              and isinstance(v, (int, float)) and "marker" not in k)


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
