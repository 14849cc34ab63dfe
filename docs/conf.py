"""Sphinx configuration of the nlpsec documentation.

Build: ``python -m sphinx -W --keep-going -b html docs docs/_build/html`` from the
repository's root (``pip install -e '.[docs]'`` first). The test suite builds the same way
(``tests/docs/test_docs_build.py``), so a warning fails the tests.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))          # nlpsec and compare from this checkout
sys.path.insert(0, str(DOCS / "_ext"))  # the local extension

import types  # noqa: E402

import nlpsec  # noqa: E402

# autosummary imports every submodule it lists; ``python -m nlpsec``'s entry module runs
# the CLI when imported, so it is registered as a mock, which autosummary skips
for _name in ("nlpsec.__main__",):
    _mock = types.ModuleType(_name)
    _mock.__sphinx_mock__ = True
    sys.modules[_name] = _mock

project = "nlpsec"
author = "the nlpsec developers"
copyright = "2026, the nlpsec developers"
release = nlpsec.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "sphinxarg.ext",
    "nlpsec_docs",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
# no typographic quotes and dashes: "--scenario" and '.[test]' in prose stay commands a
# reader can copy (Sphinx would print an en dash and curly quotes)
smartquotes = False
root_doc = "index"
exclude_patterns = ["_build", "tutorials/*.py", "tutorials/GALLERY_HEADER.rst",
                    "**/sg_execution_times.rst", "sg_execution_times.rst"]
templates_path = ["_templates"]

# ---- MyST: the pages are Markdown, readable as source in the repository too ----------
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# ---- API reference: generated from the docstrings of whatever modules exist ----------
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_preserve_defaults = True
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_rtype = False

# ---- tutorials: Python scripts executed at every build --------------------------------
sphinx_gallery_conf = {
    "examples_dirs": ["tutorials"],
    "gallery_dirs": ["auto_tutorials"],
    "filename_pattern": r"/tutorial_",
    "ignore_pattern": r"__init__\.py",
    "abort_on_example_error": True,
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "show_memory": False,
    "min_reported_time": 1e9,   # no per-example timings in the pages: they are machine-dependent
    "write_computation_times": False,
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "reset_modules": ("matplotlib",),
}

# ---- HTML ------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"nlpsec {release}"
html_static_path: list[str] = []
html_show_sourcelink = True

nitpicky = False
suppress_warnings: list[str] = []

# Docstrings that are not valid reStructuredText yet: (path, start of the message). Every
# other warning fails the build (tests/docs/test_docs_build.py builds with -W). Delete an
# entry when its docstring is fixed; tests/docs/test_docs_build.py fails on an entry that no
# longer matches anything, so the list only shrinks.
nlpsec_known_docstring_issues = [
    ("compare/report.py:docstring of compare.report", "Unexpected indentation"),
    ("compare/report.py:docstring of compare.report", "Block quote ends without a blank line"),
]
