"""The shape of the code base: no import cycle, no module over 600 lines, packages by job,
module docstrings that state a contract in at most 15 lines."""

from __future__ import annotations

import ast
from pathlib import Path

from minibus.config.paths import REPO_ROOT

PACKAGES = ("minibus", "services", "hardware_adapters")
MAX_LINES = 600
MAX_DOC_LINES = 15
#: what may sit directly in minibus/: what every package uses, and what a service author imports
TOP_LEVEL = {"__init__.py", "errors.py", "log.py", "service.py"}


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((REPO_ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(REPO_ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _typing_only(tree: ast.AST) -> set[int]:
    """ids of the nodes under ``if TYPE_CHECKING:`` (annotations only, never run)."""
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.dump(node.test):
            skip.update(id(sub) for sub in ast.walk(node))
    return skip


def import_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the project modules it imports anywhere in its body (lazy imports count)."""

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        tree = ast.parse(path.read_text())
        skip = _typing_only(tree)
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            for target in targets:
                found = resolve(target)
                if found and found != name and not name.startswith(found + "."):
                    edges.add(found)
        graph[name] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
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
                found.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_no_import_cycle_among_the_projects_modules():
    assert cycles(import_graph(modules())) == []


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_over_600_lines():
    long = {
        str(p.relative_to(REPO_ROOT)): n
        for p in modules().values()
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert long == {}


def test_minibus_top_level_holds_only_what_every_package_and_service_author_uses():
    top = {p.name for p in (REPO_ROOT / "minibus").glob("*.py")}
    assert top <= TOP_LEVEL, f"put these in a package by job: {sorted(top - TOP_LEVEL)}"


def test_module_docstrings_state_a_contract_in_at_most_15_lines():
    long = {}
    for path in modules().values():
        doc = ast.get_docstring(ast.parse(path.read_text()))
        if doc is None and path.name != "__init__.py" and path.stat().st_size > 0:
            long[str(path.relative_to(REPO_ROOT))] = "no docstring"
        elif doc is not None and len(doc.splitlines()) > MAX_DOC_LINES:
            long[str(path.relative_to(REPO_ROOT))] = len(doc.splitlines())
    assert long == {}
