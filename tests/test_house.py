"""The house rules of the package, read from its source (issue 23): no import cycle, names imported from
where they are defined, no re-export facades, no function longer than 80 lines.

Every import counts, at module level, inside functions and under ``if TYPE_CHECKING:``: a cycle through a
type-only import still ties two modules together for a reader.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "roadpred"
#: the longest function body allowed [lines, def to last line]
MAX_FUNCTION_LINES = 80


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = _modules()


def _imports(path: Path) -> list[tuple[int, str, str | None]]:
    """``(line, module, name or None)`` of every absolute roadpred import in ``path``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, None) for a in node.names if a.name.startswith("roadpred")]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("roadpred"):
            out += [(node.lineno, node.module, a.name) for a in node.names]
    return out


def _owner(dotted: str) -> str | None:
    """The package module that ``dotted`` (a module or a name in one) lives in."""
    while dotted and dotted not in MODULES:
        dotted = dotted.rpartition(".")[0]
    return dotted or None


def _cycles() -> list[list[str]]:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for m, path in MODULES.items():
        for _, module, name in _imports(path):
            target = _owner(f"{module}.{name}" if name else module)
            # a package's own __init__ and its submodules import each other by design
            if target and target != m and not m.startswith(target + ".") and target != "roadpred":
                graph[m].add(target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycle_among_the_package_modules() -> None:
    assert _cycles() == []


def _defined_and_imported(path: Path) -> tuple[set[str], set[str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    defined, imported = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef) and node in tree.body:
            defined.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            defined.add(node.id)
        elif isinstance(node, ast.Import | ast.ImportFrom):
            imported.update((a.asname or a.name).split(".")[0] for a in node.names)
    defined.update(n.name for n in ast.walk(tree) if isinstance(n, ast.ClassDef | ast.FunctionDef)
                   and any(n in getattr(p, "body", []) for p in tree.body if isinstance(p, ast.If | ast.Try)))
    return defined, imported


def test_names_are_imported_from_the_module_that_defines_them() -> None:
    files = [*PACKAGE.rglob("*.py"), *(ROOT / "tests").rglob("*.py"), *(ROOT / "benchmarks").glob("*.py"),
             *(ROOT / "analysis").glob("*.py"), *(ROOT / "examples").glob("*.py")]
    cache: dict[str, tuple[set[str], set[str]]] = {}
    bad = []
    for path in files:
        for line, module, name in _imports(path):
            if name is None or module not in MODULES or MODULES[module].name == "__init__.py" or name == "*":
                continue
            if f"{module}.{name}" in MODULES:
                continue  # a submodule
            defined, imported = cache.setdefault(module, _defined_and_imported(MODULES[module]))
            if name not in defined:
                where = "imported there, not defined" if name in imported else "not there"
                bad.append(f"{path.relative_to(ROOT)}:{line}: {name} from {module} ({where})")
    assert bad == []


def test_imports_in_the_package_are_absolute() -> None:
    # the cycle finder and the defined-where check read absolute imports only; a relative one would hide
    # an edge from both (and from a reader looking for where a name comes from)
    bad = [f"{p.relative_to(ROOT)}:{n.lineno}" for p in PACKAGE.rglob("*.py")
           for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))) if isinstance(n, ast.ImportFrom) and n.level]
    assert bad == []


def test_no_re_export_facade_outside_init_files() -> None:
    bad = [f"{p.relative_to(ROOT)}:{i}" for p in PACKAGE.rglob("*.py") if p.name != "__init__.py"
           for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if "noqa: F401" in line]
    assert bad == []


def test_no_function_longer_than_80_lines() -> None:
    long = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {n} lines")
    assert long == []


def test_the_checks_can_fail(tmp_path) -> None:
    # the cycle finder finds a two-module loop through a function-level import
    global MODULES
    saved = MODULES
    try:
        a, b = tmp_path / "a.py", tmp_path / "b.py"
        a.write_text("from roadpred.b import g\n\ndef f():\n    return g\n")
        b.write_text("def g():\n    from roadpred.a import f\n    return f\n")
        MODULES = {"roadpred.a": a, "roadpred.b": b}
        assert _cycles() == [["roadpred.a", "roadpred.b"]]
    finally:
        MODULES = saved
