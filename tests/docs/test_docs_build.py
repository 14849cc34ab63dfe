"""The documentation builds with warnings as errors, tutorials executed, and it has the
pages a reader looks for.

One test: the build writes generated pages into the source tree, so two builds must
never run at once (pytest-xdist would run a module fixture once per worker)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
#: Written into the source tree by the build (autosummary, sphinx-gallery): removed first,
#: so that the build generates every page from the code as it is and runs every tutorial.
GENERATED = (DOCS / "reference" / "generated", DOCS / "auto_tutorials")


def _build(out):
    for path in GENERATED:
        shutil.rmtree(path, ignore_errors=True)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                           str(DOCS), str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"the docs build failed or warned:\n{proc.stderr[-6000:]}"


PAGES = [
    "auto_tutorials/tutorial_01_paper_scenario.html",
    "auto_tutorials/tutorial_02_own_geometry.html",
    "howto/own-scenario.html", "howto/paper-figures.html", "howto/save-load-warmstart.html",
    "howto/workers-dask.html", "howto/solver-options.html", "howto/troubleshooting.html",
    "reference/api.html", "reference/cli.html", "reference/conventions.html",
    "explanation/model.html", "explanation/algorithm1.html", "explanation/certified-bound.html",
    "explanation/global-backend.html", "explanation/equation-map.html",
    "performance.html", "changelog.html",
]


def test_docs_build(tmp_path):
    _build(tmp_path)
    assert (tmp_path / "index.html").is_file()
    missing = [page for page in PAGES if not (tmp_path / page).is_file()]
    assert not missing, missing
    _tutorial_ran_and_drew(tmp_path)
    _api_follows_the_modules(tmp_path)
    _top_level_names_link(tmp_path)
    _cli_reference_is_the_parsers(tmp_path)


def _tutorial_ran_and_drew(html):
    text = (html / "auto_tutorials/tutorial_01_paper_scenario.html").read_text()
    assert "certified gap" in text and "local_optimum" in text
    images = list((html / "_images").glob("sphx_glr_tutorial_01_*"))
    assert len(images) >= 3, images


def _api_follows_the_modules(html):
    """Every public module of the package has its page, whatever modules exist."""
    import pkgutil

    import nlpsec

    names = ["nlpsec"] + [m.name for m in pkgutil.walk_packages(nlpsec.__path__, "nlpsec.")
                          if not any(part.startswith("_") for part in m.name.split("."))]
    missing = [n for n in names if not (html / "reference" / "generated" / f"{n}.html").is_file()]
    assert not missing, missing


def _top_level_names_link(html):
    """The names users import from nlpsec (nlpsec.Scenario, ...) link to their pages, though
    each is documented in its own module."""
    import re

    import nlpsec

    text = (html / "reference" / "api.html").read_text()
    linked = set(re.findall(r'<a class="reference internal" href="generated/[^"]*#([\w.]+)"', text))
    for name in ("solve", "Scenario", "Solution", "upper_bound", "Bound", "aesr", "check_feasible"):
        home = f"{getattr(nlpsec, name).__module__}.{name}"
        assert home in linked, (name, sorted(linked))


def _cli_reference_is_the_parsers(html):
    from compare.gap import build_parser as gap_parser
    from nlpsec.cli import build_parser

    import argparse

    def flags(parser):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    yield from flags(sub)
            yield from (f for f in action.option_strings if f.startswith("--") and f != "--help")

    text = (html / "reference/cli.html").read_text()
    for parser in (build_parser(), gap_parser()):
        found = list(flags(parser))
        assert found
        missing = [f for f in found if f not in text]
        assert not missing, missing
