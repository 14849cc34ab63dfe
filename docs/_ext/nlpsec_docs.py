"""Tables of the nlpsec docs generated from the code and from result files, never typed.

Directives (MyST: ```` ```{nlpsec-headline} ````):

``nlpsec-headline``
    The headline result (how far each backend's design is from the certified optimum)
    from ``results/gap.json``; the README's table is the same text
    (:func:`headline_markdown`; ``python docs/_ext/nlpsec_docs.py --readme`` rewrites it).
``nlpsec-statuses``
    Every status of :data:`nlpsec.solution.STATUSES` with the named sets it belongs to.
``nlpsec-benchmarks``
    One section per ``benchmarks/results/*.json`` file: its provenance (machine, date,
    commit, command) and every list of records in it as a table.
``nlpsec-commands``
    The measured wall time of each documented command, from
    ``benchmarks/results/commands.json`` (written by ``docs/tools/time_commands.py``).

Every directive renders Markdown text through MyST, so the same functions give the
README's Markdown and the docs' tables.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "results"
BENCH_RESULTS = ROOT / "benchmarks" / "results"
#: What a benchmark file must say about where it was measured.
PROVENANCE_KEYS = ("machine", "date", "commit")
README_BEGIN = "<!-- headline: generated from results/gap.json by docs/_ext/nlpsec_docs.py -->"
README_END = "<!-- /headline -->"
QUICKSTART_BEGIN = ("<!-- quickstart: generated from benchmarks/results/commands.json by "
                    "docs/_ext/nlpsec_docs.py -->")
QUICKSTART_END = "<!-- /quickstart -->"
COMMANDS = BENCH_RESULTS / "commands.json"


# ---------------------------------------------------------------------------------------
# Markdown builders (plain functions: the tests and the README use them too)
# ---------------------------------------------------------------------------------------

def md_table(header: list[str], rows: list[list[str]]) -> str:
    """A Markdown pipe table."""
    esc = lambda c: str(c).replace("|", "\\|").replace("\n", " ")  # noqa: E731
    lines = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(esc(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _pct_range(values: list[float]) -> str:
    """The range of ``values`` [%] as text."""
    lo, hi = f"{min(values):.2f}", f"{max(values):.2f}"
    return f"{lo} %" if lo == hi else f"{lo} to {hi} %"


def headline_rows(doc: dict, scheme: str = "jtpo") -> tuple[list[str], list[list[str]]]:
    """Per blocklength L: the range over T of the certified gap, (bound - AESR) / bound,
    of the SCA's (Algorithm 1) and of the NLP's design of ``scheme``; the bound is the
    case's tightest certified upper bound on the optimum of (7), the one the harness's
    tables use (:func:`compare.records.case_bound`)."""
    from compare.records import case_bound, certified_gap

    by_L: dict[float, dict] = {}
    for case in doc["cases"]:
        bound = case_bound(case)
        if bound is None or not bound > 0:
            continue
        L = float(case["scenario"]["L"])
        entry = by_L.setdefault(L, {"T": [], "sca": [], "nlp": []})
        entry["T"].append(float(case["scenario"]["T"]))
        for row in case["rows"]:
            if row["scheme"] == scheme and row["backend"] in ("sca", "nlp") and row.get("aesr") is not None:
                entry[row["backend"]].append(certified_gap(bound, row["aesr"]))
    header = ["L [channel uses]", "T [s]", "SCA (Algorithm 1): certified gap",
              "multi-start NLP: certified gap"]
    rows = []
    for L in sorted(by_L):
        e = by_L[L]
        if not (e["sca"] and e["nlp"]):
            continue
        Ls = "inf" if math.isinf(L) else f"{L:g}"
        rows.append([Ls, f"{min(e['T']):g} to {max(e['T']):g}", _pct_range(e["sca"]), _pct_range(e["nlp"])])
    return header, rows


def headline_markdown(path: Path = RESULTS / "gap.json") -> str:
    """The headline table of the README and the docs, from the study in ``path``."""
    doc = json.loads(Path(path).read_text())
    header, rows = headline_rows(doc)
    return md_table(header, rows)


def replace_block(readme: str, begin: str, end: str, text: str) -> str:
    """``readme`` with the text between the markers ``begin`` and ``end`` replaced."""
    pat = re.compile(re.escape(begin) + r"\n.*?" + re.escape(end), re.S)
    if not pat.search(readme):
        raise ValueError(f"README has no block {begin} ... {end}")
    return pat.sub(lambda m: f"{begin}\n{text}\n{end}", readme, count=1)


def _minutes(seconds: float) -> str:
    half = max(1, round(seconds / 30.0))
    return f"{half / 2:g} min"


def quickstart_markdown(path: Path = COMMANDS) -> str:
    """The README's sentences on what the two Quick start commands produce and how long
    they took, from the measurement of ``docs/tools/time_commands.py``; wrapped at 90."""
    import textwrap

    return textwrap.fill(" ".join(_quickstart_text(path).split()), 90, break_on_hyphens=False)


def _quickstart_text(path: Path) -> str:
    what = ("The first runs the paper's study (T = 40 to 80 s, L = 100, 400 and 1000, every scheme, the\n"
            "SCA, the NLP and the global backend, and the certified bound per case) and writes\n"
            "`results/`: `gap.md`,\n"
            "`gap.json`, `against_paper.md` and the figures. The second runs the test suite.")
    if not Path(path).exists():
        return (what + " Their times\non 2 cores, install included, are not recorded yet: "
                "`python docs/tools/time_commands.py`\nmeasures them.")
    doc = json.loads(Path(path).read_text())
    by_name = {c["name"]: c for c in doc["commands"]}
    machine = doc.get("machine") or {}
    # the 15-minute load average when the run ended covers the run
    load = (machine.get("load_average_after") or machine.get("load_average") or [float("nan")] * 3)[-1]
    study, tests = by_name["quickstart-study"], by_name["quickstart-tests"]
    return (what + f" In a fresh clone on {machine.get('cpus', '?')} cores, install\nincluded, they took "
            f"about {_minutes(study['wall_time'])} and {_minutes(tests['wall_time'])} (a load average of "
            f"{load:.1f} over the run, the commands' own work included;\n`{COMMANDS.relative_to(ROOT)}`, "
            "measured by `python docs/tools/time_commands.py`; more on a busy machine).")


def statuses_markdown() -> str:
    """Each status of :data:`nlpsec.solution.STATUSES` and the named sets it is in."""
    from nlpsec import solution

    sets = {name: getattr(solution, name) for name in ("SOLUTION_PRESENT", "LIMIT_REACHED")}
    rows = [[f"`{s}`"] + ["yes" if s in members else "" for members in sets.values()]
            for s in solution.STATUSES]
    return md_table(["status"] + [f"in `{name}`" for name in sets], rows)


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if math.isinf(value) or math.isnan(value):
            return str(value)
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(_cell(v) for v in value) if len(value) <= 6 else f"({len(value)} values)"
    if isinstance(value, dict):
        return "; ".join(f"{k}: {_cell(v)}" for k, v in value.items())
    return str(value)


def _records_table(records: list[dict]) -> str:
    header: list[str] = []
    for r in records:
        for k in r:
            if k not in header:
                header.append(k)
    return md_table(header, [[_cell(r.get(k)) for k in header] for r in records])


def _is_records(value) -> bool:
    return isinstance(value, list) and value and all(isinstance(v, dict) for v in value)


def benchmark_markdown(path: Path, level: str = "##") -> str:
    """One benchmark file: its provenance, then each list of records in it as a table."""
    doc = json.loads(Path(path).read_text())
    rel = Path(path).resolve().relative_to(ROOT) if Path(path).resolve().is_relative_to(ROOT) else Path(path)
    out = [f"{level} `{rel}`", ""]
    if not isinstance(doc, dict):
        return "\n".join(out + ["The file does not hold a JSON object; nothing to show.", ""])
    missing = [k for k in PROVENANCE_KEYS if k not in doc]
    for key in ("command", *PROVENANCE_KEYS):
        if key in doc:
            out.append(f"- **{key}**: {_cell(doc[key])}")
    if missing:
        out.append(f"- this file does not record: {', '.join(missing)}")
    out.append("")
    tables = [(k, v) for k, v in doc.items() if _is_records(v)]
    for key, value in doc.items():
        if isinstance(value, dict):
            tables += [(f"{key}.{k}", v) for k, v in value.items() if _is_records(v)]
    for name, records in tables:
        out += [f"**{name}**", "", _records_table(records), ""]
    if not tables:
        out.append("The file holds no list of records to tabulate.")
    return "\n".join(out)


def benchmarks_markdown(directory: Path = BENCH_RESULTS) -> str:
    files = sorted(Path(directory).glob("*.json"))
    if not files:
        return ("No benchmark results are in `benchmarks/results/` yet. Each script in "
                "`benchmarks/` writes its own file there (see *How the tables are made* above); "
                "run one and build the docs again.")
    return "\n\n".join(benchmark_markdown(f) for f in files)


def commands_markdown(path: Path = COMMANDS) -> str:
    """The documented commands with their measured wall times."""
    if not Path(path).exists():
        return ("No timings recorded yet: `python docs/tools/time_commands.py` runs each command "
                "in a fresh clone and writes `benchmarks/results/commands.json`.")
    doc = json.loads(Path(path).read_text())
    rows = [[f"`{c['command']}`", c.get("what", ""), f"{c['wall_time']:.0f} s", c.get("status", "")]
            for c in doc["commands"]]
    head = (f"Measured on {_cell(doc.get('machine'))}, {doc.get('date', '')}, commit "
            f"`{str(doc.get('commit', ''))[:12]}`:")
    return head + "\n\n" + md_table(["command", "what it produces", "wall time", "exit"], rows)


# ---------------------------------------------------------------------------------------
# Sphinx glue
# ---------------------------------------------------------------------------------------

_BACKTICKS = re.compile(r"(`+)(?:(?!\1).)+?\1")


def escape_bars(line: str) -> str:
    """``|x|`` written for a norm or an absolute value, as the docstrings do, kept literal:
    reStructuredText would read it as a substitution. Bars inside backquoted spans
    (literals, roles) and the lines of grid tables are left alone."""
    if "|" not in line or line.lstrip().startswith(("|", "+-", "+=")):
        return line
    out, last = [], 0
    for m in _BACKTICKS.finditer(line):
        out.append(line[last:m.start()].replace("|", "\\|"))
        out.append(m.group(0))
        last = m.end()
    out.append(line[last:].replace("|", "\\|"))
    return "".join(out)


_INLINE_TYPE = re.compile(r"^\s*[\w`*.-]+\s*:\s")


def _process_docstring(app, what, name, obj, options, lines):
    lines[:] = [escape_bars(line) for line in lines]
    if what in ("data", "attribute") and lines and _INLINE_TYPE.match(lines[0]):
        # "jtpo: joint ..." is a list of names, not napoleon's "type: description" of an
        # attribute; napoleon reads the first line as that, so it gets an empty comment
        lines[:0] = ["..", ""]


def _markdown_directive(make, depends=lambda: ()):
    """A directive that renders ``make()``'s Markdown (used from MyST pages, whose
    ``nested_parse`` parses Markdown); the page is rebuilt when a file of ``depends()``
    changes."""
    from docutils import nodes
    from docutils.parsers.rst import Directive
    from docutils.statemachine import StringList

    class _Generated(Directive):
        has_content = False

        def run(self):
            env = self.state.document.settings.env
            for path in depends():
                env.note_dependency(str(path))
            source = self.state.document.current_source or "generated"
            container = nodes.container()
            self.state.nested_parse(StringList(make().splitlines(), source=source), self.content_offset, container)
            return container.children

    return _Generated


class _KnownIssues:
    """Drops the warnings listed in ``nlpsec_known_docstring_issues``: (path fragment,
    message start) pairs, each a docstring that is not valid reStructuredText yet."""

    def __init__(self, known):
        self.known = [tuple(k) for k in known]
        self.hits = {k: 0 for k in self.known}

    def filter(self, record) -> bool:
        try:
            message = record.msg % record.args if record.args else str(record.msg)
        except (TypeError, ValueError):
            message = str(record.msg)
        where = str(getattr(record, "location", "") or "")
        for path, start in self.known:
            if path in where and message.startswith(start):
                self.hits[path, start] += 1
                return False
        return True


def _install_known_issues(app):
    import logging

    app._nlpsec_known = filt = _KnownIssues(app.config.nlpsec_known_docstring_issues)
    app._nlpsec_read_all = False
    for handler in logging.getLogger("sphinx").handlers:
        if type(handler).__name__ == "WarningStreamHandler":
            handler.filters.insert(0, filt)  # before the filter that turns warnings into errors


def _note_read(app, env, docnames):
    app._nlpsec_read_all = set(docnames) >= set(env.found_docs)


def _check_known_issues(app, exception):
    """On a build that read every page, an entry of the known issues that matched nothing
    is stale: a warning, so that the list only shrinks."""
    from sphinx.util import logging as sphinx_logging

    filt = getattr(app, "_nlpsec_known", None)
    if exception is not None or filt is None or not app._nlpsec_read_all:
        return
    for (path, start), hits in filt.hits.items():
        if not hits:
            sphinx_logging.getLogger(__name__).warning(
                "nlpsec_known_docstring_issues: (%r, %r) no longer occurs; delete it from docs/conf.py",
                path, start)


def _resolve_reexport(app, env, node, contnode):
    """A Python reference to a name by the package that re-exports it (``nlpsec.Scenario``,
    ``nlpsec.relax.upper_bound``, the names users import) resolves to where the name is
    documented, its defining module (``nlpsec.scenario.Scenario``). Only functions and
    classes (objects with a ``__module__``) of nlpsec and compare: a re-exported constant
    is referred to by its defining module."""
    import importlib

    if node.get("refdomain") != "py":
        return None
    parts = node.get("reftarget", "").split(".")
    if parts[0] not in ("nlpsec", "compare"):
        return None
    for i in range(len(parts) - 1, 0, -1):
        package = ".".join(parts[:i])
        try:
            module = importlib.import_module(package)
        except Exception:   # not a module (or one that fails to import): a shorter prefix may be
            continue
        home = getattr(getattr(module, parts[i], None), "__module__", None)
        if not home or home == package or not home.startswith(parts[0] + "."):
            return None
        target = ".".join([home] + parts[i:])
        return env.get_domain("py").resolve_xref(env, node["refdoc"], app.builder, node["reftype"], target,
                                                 node, contnode)
    return None


def setup(app):
    app.add_config_value("nlpsec_known_docstring_issues", [], "env")
    app.connect("builder-inited", _install_known_issues)
    app.connect("env-before-read-docs", _note_read)
    app.connect("build-finished", _check_known_issues)
    app.connect("autodoc-process-docstring", _process_docstring, priority=100)  # before napoleon
    app.connect("missing-reference", _resolve_reexport)
    app.add_directive("nlpsec-headline", _markdown_directive(headline_markdown, lambda: [RESULTS / "gap.json"]))
    app.add_directive("nlpsec-statuses", _markdown_directive(statuses_markdown))
    app.add_directive("nlpsec-benchmarks", _markdown_directive(benchmarks_markdown,
                                                               lambda: sorted(BENCH_RESULTS.glob("*.json"))))
    app.add_directive("nlpsec-commands", _markdown_directive(commands_markdown,
                                                             lambda: sorted(BENCH_RESULTS.glob("commands.json"))))
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="print or write the generated tables")
    ap.add_argument("--readme", action="store_true",
                    help="rewrite README.md's generated blocks (headline table, Quick start times) in place")
    args = ap.parse_args()
    if args.readme:
        readme = ROOT / "README.md"
        text = replace_block(readme.read_text(), README_BEGIN, README_END, headline_markdown())
        text = replace_block(text, QUICKSTART_BEGIN, QUICKSTART_END, quickstart_markdown())
        readme.write_text(text)
        print(f"rewrote the generated blocks of {readme}")
    else:
        print(headline_markdown())
        print()
        print(quickstart_markdown())
