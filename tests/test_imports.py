"""No import circles among the package's modules.

Every module's imports are read with ast, at module level and inside functions alike (a function-level import
hides a circle from the import machinery, not from the design); importing a module of another package also
imports that package's __init__. Only imports under ``if TYPE_CHECKING:`` are left out: they never run.
"""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "taichi_sph"


def _modules(root: Path) -> dict[str, Path]:
    """{"taichi_sph.physics.eos": path, "taichi_sph.physics": path of its __init__.py, ...}"""
    out = {}
    for path in root.rglob("*.py"):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imported_names(tree: ast.AST, module: str, is_package: bool):
    """Absolute dotted names this module imports (a ``from X import y`` gives both X.y and X)."""
    package = module if is_package else module.rpartition(".")[0]

    def visit(node):
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                yield from visit(child)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package
                for _ in range(node.level - 1):
                    base = base.rpartition(".")[0]
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            yield target
            for alias in node.names:
                yield f"{target}.{alias.name}"
        for child in ast.iter_child_nodes(node):
            yield from visit(child)

    yield from visit(tree)


def import_graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    """module -> the package's modules it imports (the __init__ of each package entered on the way included)."""
    modules = _modules(root)
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        edges = set()
        for target in _imported_names(tree, name, path.name == "__init__.py"):
            parts = target.split(".")
            for k in range(1, len(parts) + 1):  # the target and every package above it that runs on the way
                prefix = ".".join(parts[:k])
                if prefix in modules and prefix != name and not (name + ".").startswith(prefix + "."):
                    edges.add(prefix)
        graph[name] = edges
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def connect(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


def test_the_package_has_no_import_circles():
    graph = import_graph()
    assert {"taichi_sph.config", "taichi_sph.parameters", "taichi_sph.bench", "taichi_sph.cli"} <= set(graph)
    assert "taichi_sph.cli_parser" in graph["taichi_sph.bench"] and "taichi_sph.bench" in graph["taichi_sph.cli"]
    assert circles(graph) == []


def test_the_circle_finder_sees_function_level_and_package_imports(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from . import b\n")
    (package / "b.py").write_text("def f():\n    from .a import x\n")  # a function-level import closes a -> b -> a
    (package / "c.py").write_text("from .sub.d import y\n")
    (package / "sub" / "__init__.py").write_text("from ..c import z\n")  # c -> sub (entered on the way to sub.d) -> c
    (package / "sub" / "d.py").write_text("from . import e\nfrom ..a import w\n")
    (package / "sub" / "e.py").write_text("")
    (package / "typed.py").write_text("from typing import TYPE_CHECKING\n"
                                      "if TYPE_CHECKING:\n    from .untyped import T\n")
    (package / "untyped.py").write_text("from .typed import U\n")  # typed -> untyped only for annotations: no circle
    graph = import_graph(package)
    assert graph["pkg.sub.d"] == {"pkg.sub.e", "pkg.a"}  # its own package's __init__ has already run
    assert sorted(circles(graph)) == [["pkg.a", "pkg.b"], ["pkg.c", "pkg.sub"]]
