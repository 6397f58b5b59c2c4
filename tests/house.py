"""The house rules read from the tree (tests/test_house.py): pnpcam's modules, the imports between
them (module level and inside functions; ``if TYPE_CHECKING:`` blocks left out, they never
run) and the dotted ``pnpcam.…`` names its text cites."""

from __future__ import annotations

import ast
import importlib
import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "pnpcam"

@cache
def modules() -> dict[str, Path]:
    """Every module of pnpcam by dotted name (a package by its own name) -> its file."""
    out: dict[str, Path] = {}
    for f in sorted(PACKAGE.rglob("*.py")):
        parts = list(f.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = f
    return out


def _type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    out: list[ast.Import | ast.ImportFrom] = []
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            out.append(node)
        stack.extend(ast.iter_child_nodes(node))
    return out


@cache
def import_graph() -> dict[str, frozenset[str]]:
    """Module -> the pnpcam modules it imports anywhere in its file.  ``from a import b`` is an
    edge to ``a.b`` when that is a module, else to ``a``."""
    mods = modules()
    graph: dict[str, frozenset[str]] = {}
    for name, f in mods.items():
        package = name if f.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in _imports(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names if a.name in mods)
                continue
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, *([base] if base else [])])
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in mods:
                    targets.add(sub)
                elif base in mods:
                    targets.add(base)
        targets.discard(name)
        graph[name] = frozenset(targets)
    return graph


def cycles(graph: dict[str, frozenset[str]]) -> list[list[tuple[str, str]]]:
    """The edges inside each strongly connected component of more than one module (Tarjan), each
    component's edges sorted; components sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    comps: list[set[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(sorted((a, b) for a in c for b in graph[a] if b in c) for c in comps)


#: a dotted name of the package: ``pnpcam.`` and at least one more part
DOTTED = re.compile(r"(?<![\w.])pnpcam(?:\.[A-Za-z_]\w*)+")


def cited_names() -> list[tuple[str, str]]:
    """``(where, name)`` of every dotted ``pnpcam.…`` name in pnpcam's source (docstrings and
    comments included), README.md and docs/*.md."""
    out: list[tuple[str, str]] = []
    files = [*modules().values(), ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    for f in files:
        for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), start=1):
            out.extend((f"{f.relative_to(ROOT)}:{n}", m.group(0)) for m in DOTTED.finditer(line))
    return out


def resolves(name: str) -> bool:
    """Whether ``name`` is a module of pnpcam, or an attribute (chain) of one."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        mod = ".".join(parts[:k])
        if mod not in modules():
            continue
        obj: object = importlib.import_module(mod)
        for attr in parts[k:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False
