"""The app's architecture: no import circle among the ``app.*`` modules, no module over 400 lines.

The import graph is read from the source (``ast``), not by importing: an edge A → B for every
``import`` / ``from … import`` in module A that names module B (or a name of B) inside ``app``,
at module level or inside a function (a function-level import that closes a circle is still a
circle: it only moves the failure to run time); imports under ``if TYPE_CHECKING:`` are left out.
Importing ``app.x.y`` runs ``app/x/__init__.py`` first, so the packages an import passes through
count as edges too (except the importer's own packages, already being imported).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
APP = ROOT / "app"
MAX_LINES = 400


def app_modules() -> dict[str, Path]:
    """Every module of the ``app`` package by its dotted name (packages by their own name)."""
    out = {}
    for path in sorted(APP.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _type_checking_block(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and (
        (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
        or (isinstance(node.test, ast.Attribute) and node.test.attr == "TYPE_CHECKING"))


def _imports(tree: ast.AST):
    """The Import / ImportFrom nodes of ``tree``, at any depth, outside TYPE_CHECKING blocks."""
    stack = [tree]
    while stack:
        node = stack.pop()
        for child in ast.iter_child_nodes(node):
            if _type_checking_block(child):
                stack.extend(child.orelse)  # the else branch runs
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child
            stack.append(child)


def imported_modules(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The ``app`` modules that importing module ``name`` (at ``path``) may import."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets: set[str] = set()
    for node in _imports(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            targets.update(a.name for a in node.names)
            continue
        base = node.module or ""
        if node.level:
            anchor = package.split(".")
            anchor = anchor[:len(anchor) - (node.level - 1)]
            base = ".".join(anchor + ([base] if base else []))
        targets.add(base)
        targets.update(f"{base}.{a.name}" for a in node.names)  # `from pkg import module`
    own = {".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 1)} | {name}
    out: set[str] = set()
    for t in targets:
        if t not in modules:
            continue
        parts = t.split(".")
        for i in range(1, len(parts) + 1):  # the packages it passes through, then itself
            m = ".".join(parts[:i])
            if m in modules and m not in own:
                out.add(m)
    return out


def import_graph() -> dict[str, set[str]]:
    modules = app_modules()
    return {name: imported_modules(name, path, modules) for name, path in modules.items()}


def cycles(graph: dict[str, set[str]], limit: int = 200) -> list[list[str]]:
    """The elementary circles of ``graph`` (each once, starting at its least module), up to
    ``limit`` of them; found within each strongly connected component."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    comps: list[list[str]] = []

    def strong(v: str) -> None:  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                strong(w)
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
            comps.append(comp)

    for v in sorted(graph):
        if v not in index:
            strong(v)
    found: list[list[str]] = []
    for comp in comps:
        members = set(comp)
        if len(comp) == 1 and comp[0] not in graph.get(comp[0], ()):
            continue
        for start in sorted(members):  # circles whose least module is `start`
            allowed = {m for m in members if m >= start}
            path = [start]

            def walk(v: str) -> None:
                for w in sorted(graph[v] & allowed):
                    if len(found) >= limit:
                        return
                    if w == start:
                        found.append(path + [start])
                    elif w not in path:
                        path.append(w)
                        walk(w)
                        path.pop()

            walk(start)
    return found


def test_the_graph_sees_module_and_function_level_imports():
    g = import_graph()
    assert "app.view.scene" in g and "app.view.aids" in g["app.view.scene"]
    assert cycles({"a": {"b"}, "b": {"c", "a"}, "c": {"a"}}) == [["a", "b", "a"],
                                                                  ["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_among_app_modules():
    found = cycles(import_graph())
    text = "\n".join(" → ".join(c) for c in found)
    print(f"{len(found)} import circle(s) among app modules" + (f":\n{text}" if found else ""))
    assert not found, f"import circles among app modules:\n{text}"


def test_no_app_module_is_over_400_lines():
    long = {name: n for name, path in app_modules().items()
            if (n := len(path.read_text().splitlines())) > MAX_LINES}
    print("modules over", MAX_LINES, "lines:", long or "none")
    assert not long, f"app modules over {MAX_LINES} lines: {long}"
