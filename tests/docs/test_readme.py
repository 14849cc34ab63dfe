"""The README: short, its generated blocks equal to what the code makes of the files, its
links alive."""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

import nlpsec_docs  # noqa: E402

README = (ROOT / "README.md").read_text()


def test_readme_is_short():
    assert len(README.splitlines()) <= 150


def _generated(begin, end):
    m = re.search(re.escape(begin) + r"\n(.*?)\n" + re.escape(end), README, re.S)
    assert m, f"README has no block {begin}"
    return m.group(1)


def test_headline_table_is_generated_from_results():
    assert _generated(nlpsec_docs.README_BEGIN, nlpsec_docs.README_END) == nlpsec_docs.headline_markdown(), (
        "the README's headline table differs from results/gap.json: python docs/_ext/nlpsec_docs.py --readme")


def test_quickstart_times_are_generated_from_the_measurement():
    assert _generated(nlpsec_docs.QUICKSTART_BEGIN, nlpsec_docs.QUICKSTART_END) == nlpsec_docs.quickstart_markdown(), (
        "the README's Quick start text differs from benchmarks/results/commands.json: "
        "python docs/_ext/nlpsec_docs.py --readme")


def test_quick_start_is_the_ci_test_command():
    """The README's second Quick start command runs the tests the way .ci/run does."""
    block = README.split("## Quick start", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    first, second = block.strip().splitlines()
    assert first.endswith("pip install -e . && python -m compare.gap")
    ci = (ROOT / ".ci" / "run").read_text()
    test_cmd = second.rsplit("&& ", 1)[1]
    assert test_cmd in ci
    assert "pip install -e '.[test]'" in second and "'.[test]'" in ci


def test_links_point_at_files_that_exist():
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README)
    local = [link for link in links if "://" not in link]
    assert local
    missing = [link for link in local if not (ROOT / link).exists()]
    assert not missing, missing


def test_readme_reaches_tutorial_howto_and_api_in_one_click():
    for target in ("docs/tutorials/tutorial_01_paper_scenario.py", "docs/howto/own-scenario.md",
                   "docs/reference/api.md"):
        assert f"]({target})" in README, target


def test_readme_example_is_the_first_python_block():
    """The repository's hook runs the README's first ```python block as a script: it must
    be the example whose output the README shows."""
    first = README.split("```python\n", 1)[1].split("```", 1)[0]
    assert "nlpsec.solve(" in first and "__main__" not in first
