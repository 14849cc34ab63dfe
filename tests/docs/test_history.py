"""The product speaks to users: no run history in the README, the docs, the examples and
every module, test and benchmark (history lives in CHANGELOG.md and the commit messages)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: Run history: a session, a commit hash, an issue number.
HISTORY = [
    # (pytest's fixture scope "session" is the test framework's word, not history)
    ("the word session", re.compile(r"(?<!scope=\")\bsessions?\b", re.I)),
    ("a commit hash", re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b")),
    ("an issue number", re.compile(r"\bissues? ?#?\d+|#\d+\b", re.I)),
]
FILES = sorted(
    [ROOT / "README.md", ROOT / "CITATION.cff", ROOT / "pyproject.toml", ROOT / ".gitignore"]
    + [p for p in (ROOT / "docs").rglob("*") if p.suffix in (".md", ".py", ".rst", ".html", ".txt")
       and not {"_build", "auto_tutorials", "generated"} & set(p.parts)]
    + list((ROOT / "examples").glob("*.py"))
    + [ROOT / ".ci" / "run"]
    + [p for top in ("nlpsec", "compare", "benchmarks", "tests") for p in (ROOT / top).rglob("*.py")
       if p.name != "test_history.py" and "__pycache__" not in p.parts]
)


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_history(path):
    hits = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        for what, pattern in HISTORY:
            if pattern.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{n}: {what}: {line.strip()[:120]}")
    assert not hits, "\n".join(hits)
