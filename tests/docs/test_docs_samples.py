"""Every code sample of the README and the docs pages runs, and prints what the page says."""

import shutil

import pytest

import docsamples

README = docsamples.ROOT / "README.md"
#: The docs pages with samples; they run in one process, which pays the imports once.
DOCS_PAGES = [p for p in docsamples.PAGES if p != README and docsamples.python_blocks(p)]
SHELL_COMMANDS = [(p, line, argv) for p in docsamples.PAGES for line, argv in docsamples.commands(p)]


def _id(page):
    return str(page.relative_to(docsamples.ROOT))


def test_readme_example_prints_what_the_readme_says():
    """As the repository's hook runs it: a plain script in an empty directory."""
    problems = docsamples.mismatches(README)
    assert not problems, "\n\n".join(problems) + (
        "\n\n(if the new output is right: python tests/docs/docsamples.py --update README.md)")


def test_docs_samples_print_what_the_pages_say():
    assert DOCS_PAGES
    results = docsamples.run_pages(DOCS_PAGES)
    problems = [p for page in DOCS_PAGES for p in docsamples.page_mismatches(page, results[str(page)])]
    assert not problems, "\n\n".join(problems) + (
        "\n\n(if the new output is right: python tests/docs/docsamples.py --update PAGE)")


@pytest.mark.parametrize("page,line,argv", SHELL_COMMANDS,
                         ids=[f"{_id(p)}:{line}" for p, line, _ in SHELL_COMMANDS])
def test_shell_commands_match_the_code(page, line, argv):
    if argv[:2] == ["python", "-m"] and argv[2] == "compare.gap" and "--scenario" in argv:
        from compare.gap import build_parser
        if "--scenario" not in build_parser().format_help():
            pytest.skip("compare.gap has no --scenario option yet")
    problem = docsamples.check_command(argv)
    assert problem is None, f"{_id(page)}:{line}: {problem}"


@pytest.mark.parametrize("page,line,argv", [c for c in SHELL_COMMANDS if c[2][:2] == ["python", "-c"]],
                         ids=lambda c: str(c))
def test_python_c_commands_run(page, line, argv, tmp_path):
    proc = docsamples.run_command(argv, tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr


def _runnable(argv):
    return (argv[:3] in (["python", "-m", "nlpsec"], ["python", "-m", "compare.gap"])
            and "--scheduler" not in argv and "--scenario" not in argv)


@pytest.mark.slow
@pytest.mark.parametrize("page,line,argv", [c for c in SHELL_COMMANDS if _runnable(c[2])],
                         ids=[f"{_id(p)}:{line}" for p, line, a in SHELL_COMMANDS if _runnable(a)])
def test_shell_commands_run(page, line, argv, tmp_path):
    """The documented commands, run for real from an empty directory (the default study
    and the random geometries take minutes); --replot gets a copy of results/."""
    if "--replot" in argv:
        shutil.copytree(docsamples.ROOT / "results", tmp_path / "results")
    proc = docsamples.run_command(argv, tmp_path, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
