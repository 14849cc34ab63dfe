"""Project files: one version, the license, the citation and the changelog agree."""

import importlib.metadata
import re
import tomllib
from pathlib import Path

import yaml

import nlpsec
from nlpsec import _version

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_one_version():
    assert PYPROJECT["project"]["dynamic"] == ["version"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "nlpsec._version.__version__"}
    assert nlpsec.__version__ == _version.__version__ == importlib.metadata.version("nlpsec")


def test_license_is_mit():
    assert PYPROJECT["project"]["license"] == "MIT"
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "the nlpsec developers" in text


def test_project_urls():
    assert "Documentation" in PYPROJECT["project"]["urls"]


def test_citation_names_the_paper_of_the_readme():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["version"] == nlpsec.__version__ and cff["license"] == "MIT"
    paper = cff["preferred-citation"]
    readme = (ROOT / "README.md").read_text()
    assert f"*{paper['title']}*" in readme
    for author in paper["authors"]:
        assert f"{author['given-names']} {author['family-names']}" in readme


def test_changelog_keeps_a_changelog():
    text = (ROOT / "CHANGELOG.md").read_text()
    headers = re.findall(r"^## \[([^\]]+)\](.*)$", text, re.M)
    assert headers[0][0] == "Unreleased"
    for version, rest in headers[1:]:
        assert re.fullmatch(r"\d+\.\d+\.\d+", version) and re.fullmatch(r" - \d{4}-\d{2}-\d{2}", rest), (version, rest)
    assert any(version == nlpsec.__version__ for version, _ in headers)
    unreleased = text.split("## [Unreleased]", 1)[1].split("\n## [", 1)[0]
    for status in ("local_optimum", "time_limit", '"optimal"'):
        assert status in unreleased
