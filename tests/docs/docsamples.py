"""The code samples of the README and the docs pages: found, run and compared.

Conventions of a page (Markdown, as GitHub and MyST both read it):

- a ```` ```python ```` block is a sample; a page's samples run in order, as one script
  (later blocks see earlier names), from an empty directory, the way a user would paste
  them;
- a ```` ```text ```` block right after a sample (only blank lines between) is what that
  sample prints, exactly;
- the lines of a ```` ```bash ```` block are commands: ``python -m nlpsec ...`` and
  ``python -m compare.gap ...`` are parsed by the real argument parsers (and run with
  ``-m slow``), ``python -c ...`` is run, ``python FILE`` and ``pip install -e '.[extra]'``
  must name a file and an extra that exist.

``python tests/docs/docsamples.py --update PAGE...`` rewrites the output blocks of PAGE
with what the samples print now (then read the diff before committing it).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: The pages whose samples are checked: the README and every Markdown page of the docs.
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
PAGES = [p for p in PAGES if "_build" not in p.parts and "auto_tutorials" not in p.parts]
MARK = "<<<nlpsec-sample>>>"
SHELL = {"bash", "sh", "shell", "console"}
#: A page's samples must finish within this [s]; the README's hook allows 60 s too.
TIMEOUT = 120


@dataclass(frozen=True)
class Block:
    lang: str
    text: str
    line: int          # 1-based line of the opening fence
    end: int           # 1-based line of the closing fence
    output: "Block | None" = None


def blocks(text: str) -> list[Block]:
    """Every fenced block of a Markdown text, with each python block's output block."""
    lines = text.splitlines()
    found: list[Block] = []
    i = 0
    while i < len(lines):
        m = re.match(r"^(`{3,})\s*([\w{}.-]*)", lines[i])
        if not m:
            i += 1
            continue
        fence, lang = m.group(1), m.group(2).strip("{}")
        j = i + 1
        while j < len(lines) and not lines[j].startswith(fence):
            j += 1
        found.append(Block(lang, "\n".join(lines[i + 1:j]), i + 1, j + 1))
        i = j + 1
    out: list[Block] = []
    for k, b in enumerate(found):
        if b.lang == "python" and k + 1 < len(found):
            nxt = found[k + 1]
            between = lines[b.end:nxt.line - 1]
            if nxt.lang == "text" and all(not s.strip() for s in between):
                b = Block(b.lang, b.text, b.line, b.end, nxt)
        out.append(b)
    return out


def python_blocks(path: Path) -> list[Block]:
    return [b for b in blocks(Path(path).read_text()) if b.lang == "python"]


def run_page(path: Path, timeout: float = TIMEOUT) -> tuple[list[str], subprocess.CompletedProcess]:
    """Run a page's python blocks as one script in an empty directory; the stdout of
    each block, and the finished process."""
    samples = python_blocks(path)
    script = "".join(f"print({MARK!r}, flush=True)\n{b.text}\n" for b in samples)
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "sample.py").write_text(script)
        env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               "MPLBACKEND": "Agg"}
        proc = subprocess.run([sys.executable, "sample.py"], cwd=tmp, env=env, capture_output=True,
                              text=True, timeout=timeout)
    parts = proc.stdout.split(MARK + "\n")[1:]
    return parts, proc


def normalise(text: str) -> str:
    return "\n".join(line.rstrip() for line in text.strip("\n").splitlines())


def mismatches(path: Path) -> list[str]:
    """What is wrong with a page's python samples: a failure, or an output block that is
    not what its sample prints."""
    samples = python_blocks(path)
    if not samples:
        return []
    parts, proc = run_page(path)
    problems = []
    if proc.returncode != 0 or "Traceback" in proc.stderr:
        problems.append(f"{path.name}: the samples failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
        return problems
    for b, printed in zip(samples, parts):
        if b.output is not None and normalise(printed) != normalise(b.output.text):
            problems.append(f"{path.name}:{b.line}: the sample prints\n{printed}\nbut the page says\n"
                            f"{b.output.text}")
    return problems


def _exec_pages(paths: list[str], out: str) -> None:
    """In this process: each page's samples in a namespace and an empty directory of its
    own, the stdout of each block captured; the results as JSON into ``out``. One process
    for many pages pays the solvers' imports once."""
    import contextlib
    import io
    import json
    import traceback

    results = {}
    for path in paths:
        printed, error = [], None
        namespace = {"__name__": "__main__"}
        with tempfile.TemporaryDirectory() as tmp:
            here = os.getcwd()
            os.chdir(tmp)
            try:
                for b in python_blocks(Path(path)):
                    buf = io.StringIO()
                    try:
                        with contextlib.redirect_stdout(buf):
                            exec(compile(b.text, f"{path}:{b.line}", "exec"), namespace)
                    finally:
                        printed.append(buf.getvalue())
            except BaseException:  # noqa: BLE001 - reported as the page's failure
                error = traceback.format_exc()
            finally:
                os.chdir(here)
        results[path] = {"printed": printed, "error": error}
    Path(out).write_text(json.dumps(results))


def run_pages(paths: list[Path], timeout: float = 10 * TIMEOUT) -> dict:
    """Every page's samples in one fresh process (see :func:`_exec_pages`): page ->
    {"printed": [stdout of each block], "error": traceback or None}."""
    import json

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "results.json"
        env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               "MPLBACKEND": "Agg"}
        code = ("import sys; sys.path.insert(0, sys.argv[1]); import docsamples; "
                "docsamples._exec_pages(sys.argv[3:], sys.argv[2])")
        proc = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent), str(out),
                               *map(str, paths)], cwd=tmp, env=env, capture_output=True, text=True,
                              timeout=timeout)
        if proc.returncode != 0 or not out.exists():
            raise RuntimeError(f"the sample runner failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
        return json.loads(out.read_text())


def page_mismatches(path: Path, result: dict) -> list[str]:
    """What is wrong with one page's samples, given its result from :func:`run_pages`."""
    if result["error"]:
        return [f"{path.name}: the samples failed:\n{result['error'][-3000:]}"]
    problems = []
    for b, printed in zip(python_blocks(path), result["printed"]):
        if b.output is not None and normalise(printed) != normalise(b.output.text):
            problems.append(f"{path.name}:{b.line}: the sample prints\n{printed}\nbut the page says\n"
                            f"{b.output.text}")
    return problems


def update(path: Path) -> int:
    """Rewrite the page's output blocks with what the samples print now; the count."""
    samples = python_blocks(path)
    parts, proc = run_page(path)
    if proc.returncode != 0:
        raise SystemExit(f"{path}: the samples failed:\n{proc.stderr}")
    lines = Path(path).read_text().splitlines()
    changed = 0
    for b, printed in reversed(list(zip(samples, parts))):
        if b.output is None:
            continue
        new = normalise(printed).splitlines()
        old = lines[b.output.line:b.output.end - 1]
        if new != old:
            lines[b.output.line:b.output.end - 1] = new
            changed += 1
    Path(path).write_text("\n".join(lines) + "\n")
    return changed


# ---- shell commands ------------------------------------------------------------------

def commands(path: Path) -> list[tuple[int, list[str]]]:
    """(line, argv) of every command in the page's shell blocks (``&&``, ``;``, ``&`` and
    ``|`` separate commands; ``#`` starts a comment)."""
    out = []
    for b in blocks(Path(path).read_text()):
        if b.lang not in SHELL:
            continue
        text = re.sub(r"\\\n", " ", b.text)
        for k, line in enumerate(text.splitlines()):
            argv: list[str] = []
            for tok in shlex.split(line, comments=True) + [";"]:
                if tok in ("&&", ";", "&", "|", "||"):
                    if argv:
                        out.append((b.line + 1 + k, argv))
                    argv = []
                else:
                    argv.append(tok)
    return out


def _python_argv(argv: list[str]) -> list[str] | None:
    return argv[1:] if argv and argv[0] in ("python", "python3") else None


def check_command(argv: list[str]) -> str | None:
    """None if the command is consistent with the code; else what is wrong."""
    rest = _python_argv(argv)
    if argv[:2] == ["pip", "install"]:
        extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
        for tok in argv[2:]:
            m = re.fullmatch(r"\.\[([\w,-]+)\]", tok)
            if m:
                missing = [e for e in m.group(1).split(",") if e not in extras]
                if missing:
                    return f"pyproject.toml has no extra {missing}"
        return None
    if rest is None:
        return None
    if rest[:2] in (["-m", "nlpsec"], ["-m", "compare.gap"]):
        if rest[1] == "nlpsec":
            from nlpsec.cli import build_parser
        else:
            from compare.gap import build_parser
        try:
            build_parser().parse_args(rest[2:])
        except SystemExit as exc:
            return f"the parser refuses {shlex.join(argv)} (exit {exc.code})"
        return None
    if rest and not rest[0].startswith("-"):
        if not (ROOT / rest[0]).exists():
            return f"{rest[0]} does not exist"
    return None


def run_command(argv: list[str], cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, *argv[1:]], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--update", nargs="+", metavar="PAGE", help="rewrite these pages' output blocks")
    args = ap.parse_args()
    for page in args.update or []:
        print(f"{page}: {update(Path(page))} output blocks rewritten")
