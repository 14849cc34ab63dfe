"""The comparison harness python -m compare.gap, end to end on tiny studies."""

import csv
import json

import pytest

from compare import gap

EXPECTED_FIGURES = {"fig2_trajectories.png", "fig3_power_speed.png", "fig4_aesr_vs_T.png",
                    "gap_vs_T.png", "certified_gap_vs_T.png", "multistart.png"}


def test_tiny_study_writes_every_file(tmp_path, capsys):
    out = tmp_path / "res"
    rc = gap.main(["--T", "42", "--L", "400", "--starts", "2", "--workers", "2", "--out", str(out)])
    assert rc == 0
    assert {"gap.csv", "gap.json", "gap.md"} <= {p.name for p in out.iterdir()}
    assert EXPECTED_FIGURES <= {p.name for p in out.iterdir()}
    rows = list(csv.DictReader((out / "gap.csv").open()))
    assert list(rows[0]) == gap.CSV_COLUMNS
    assert len(rows) == 3 * 2  # schemes x backends
    assert {(r["scheme"], r["backend"]) for r in rows} == {(s, b) for s in ("jtpo", "poft", "ftp-inf") for b in ("nlp", "sca")}
    for r in rows:
        assert r["status"] in ("optimal", "inaccurate")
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
    assert doc["cases"][0]["scenario"]["T"] == 42.0
    assert "| T [s] |" in (out / "gap.md").read_text()
    assert "jtpo" in capsys.readouterr().out
    assert not list(out.glob(".*tmp*"))  # no temporary files left behind


def test_gap_definition():
    assert gap.gap_pct(1.0, 0.99) == pytest.approx(1.0)
    assert gap.gap_pct(None, 0.5) is None
    assert gap.gap_pct(0.0, 0.0) is None
    assert gap.certified_gap(1.0, 0.98) == pytest.approx(2.0)
    assert gap.certified_gap(None, 0.5) is None and gap.certified_gap(1.0, None) is None


def test_no_bound_leaves_the_columns_empty(tmp_path):
    rc = gap.main(["--T", "42", "--L", "400", "--schemes", "jtpo", "--backends", "sca", "--no-bound",
                   "--no-figures", "--out", str(tmp_path)])
    assert rc == 0
    rows = list(csv.DictReader((tmp_path / "gap.csv").open()))
    assert rows and all(r["upper_bound"] == "" and r["certified_gap"] == "" for r in rows)
    assert "bound" not in json.loads((tmp_path / "gap.json").read_text())["cases"][0]


def test_a_failing_bound_is_a_status(monkeypatch):
    import nlpsec

    def broken(scenario):
        raise RuntimeError("injected")

    monkeypatch.setattr(nlpsec, "upper_bound", broken)
    rec = gap.bound_record(nlpsec.Scenario.paper(T=42.0))
    assert rec["status"] == "solver_error" and rec["value"] is None and "injected" in rec["message"]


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


def test_geometry_study(tmp_path):
    geos = gap.random_geometries(3, seed=1)
    assert len(geos) == 3 and geos[0].bob != geos[1].bob
    assert gap.random_geometries(3, seed=1) == geos
    rc = gap.main(["--T", "42", "--L", "400", "--schemes", "jtpo", "--starts", "2", "--geometries", "2",
                   "--no-figures", "--out", str(tmp_path)])
    assert rc == 0
    doc = json.loads((tmp_path / "gap.json").read_text())
    assert len(doc["geometries"]) == 2
    assert doc["geometry_stats"]["count"] <= 2
    for c in doc["geometries"]:   # random Bob and Eve: the bound still covers every design
        assert all(r["aesr"] <= c["bound"]["value"] for r in c["rows"] if r["aesr"] is not None)


def test_dask_cluster_gives_the_same_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    local, remote = tmp_path / "local", tmp_path / "dask"
    base = ["--T", "42", "--L", "400", "--schemes", "jtpo", "poft", "--starts", "2", "--no-figures", "--no-bound"]
    assert gap.main(base + ["--workers", "1", "--out", str(local)]) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert gap.main(base + ["--scheduler", cluster.scheduler_address, "--out", str(remote)]) == 0

    def values(path):
        return [(r["T"], r["L"], r["scheme"], r["backend"], r["aesr"], r["status"])
                for r in csv.DictReader((path / "gap.csv").open())]

    assert values(local) == values(remote)
