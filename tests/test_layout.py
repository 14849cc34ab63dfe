"""The package's layout shows the method: no import cycles (function-level imports
included), no private name imported across modules, no function over 120 lines, and the
compiled kernels (numba) only in the processes that bound."""

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("nlpsec", "compare")
MAX_LINES = 120


def _modules(package: str) -> dict[str, pathlib.Path]:
    out = {}
    for f in sorted((ROOT / package).rglob("*.py")):
        name = ".".join(f.relative_to(ROOT).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = f
    return out


def _imports(name: str, path: pathlib.Path, modules: dict) -> list[tuple[str, str]]:
    """(module imported, name imported or "") for every import of ``name``'s source,
    at any depth, restricted to ``modules``."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in modules:
                    out.append((sub, ""))
                elif target in modules:
                    out.append((target, alias.name))
        elif isinstance(node, ast.Import):
            out += [(alias.name, "") for alias in node.names if alias.name in modules]
    return [(t, n) for t, n in out if t != name]


def _cycles(graph: dict[str, set]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, count = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = count[0]
        count[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


@pytest.mark.parametrize("package", PACKAGES)
def test_no_module_imports_one_that_imports_it_back(package):
    modules = _modules(package)
    graph = {m: {t for t, _ in _imports(m, f, modules)} for m, f in modules.items()}
    assert _cycles(graph) == []


@pytest.mark.parametrize("package", PACKAGES)
def test_no_private_name_is_imported_across_modules(package):
    modules = _modules(package)
    crossing = [(m, t, n) for m, f in modules.items() for t, n in _imports(m, f, modules)
                if n.startswith("_") and not n.startswith("__")]
    assert crossing == []


@pytest.mark.parametrize("package", PACKAGES)
def test_no_function_is_longer_than_the_limit(package):
    long = []
    for name, path in _modules(package).items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_LINES:
                    long.append((name, node.name, lines))
    assert long == []


def test_importing_the_package_does_not_load_the_compiled_kernels():
    # the NLP's worker processes import nlpsec; only a process that bounds loads numba
    code = ("import sys, nlpsec, nlpsec.multistart, nlpsec.primal, nlpsec.certificate; "
            "assert 'numba' not in sys.modules, 'numba imported'; "
            "nlpsec.upper_bound; assert 'numba' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=120)
