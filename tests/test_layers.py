"""The import contract (docs/architecture.md): each layer imports only the layers below it, and no module
imports itself back through others, not even through an import inside a function."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "csm_pipeline"

# Lowest first: a module may import its own layer's modules (without a circle) and any layer below.
LAYERS = (
    ("csm_pipeline", "csm_pipeline.errors", "csm_pipeline.config", "csm_pipeline.shipped", "csm_pipeline.progress"),
    ("csm_pipeline.robots",),
    ("csm_pipeline.tasks",),
    ("csm_pipeline.table",),
    ("csm_pipeline.planning",),
    ("csm_pipeline.world",),
    ("csm_pipeline.execution",),
    ("csm_pipeline.io",),
    ("csm_pipeline.identification",),
    ("csm_pipeline.study",),
    ("csm_pipeline.reports",),
    ("csm_pipeline.recording",),
    ("csm_pipeline.cli", "csm_pipeline.__main__"),
)


def module_name(path: Path, root: Path, package: str) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    parts = parts[:-1] if parts[-1] == "__init__" else parts
    return ".".join((package, *parts))


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Every module of the package under ``root`` and the package's modules it imports, wherever the import
    stands (module level or inside a function); ``from pkg import name`` counts as importing ``pkg.name`` when
    that is a module, else ``pkg``."""
    modules = {module_name(path, root, package): path for path in root.rglob("*.py")}
    compiled = {module_name(path, root, package) for path in root.rglob("*.c")}  # extension modules: no imports
    graph: dict[str, set[str]] = {name: set() for name in compiled}
    modules_or_compiled = modules.keys() | compiled
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    here = name.split(".") if is_package else name.split(".")[:-1]
                    base = ".".join(here[: len(here) - node.level + 1] + ([base] if base else []))
                targets = [
                    f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules_or_compiled else base
                    for alias in node.names
                ]
            else:
                continue
            for target in targets:
                while target and target not in modules_or_compiled:  # `import a.b.c` of a module a.b: count a.b
                    target = target.rpartition(".")[0]
                if target and target != name:
                    edges.add(target)
        graph[name] = edges
    return graph


def layer_of(module: str, layers=LAYERS) -> int:
    """The index of the layer holding ``module`` (the longest matching prefix)."""
    best, index = -1, None
    for i, prefixes in enumerate(layers):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, index = len(prefix), i
    if index is None:
        raise LookupError(f"{module} is in no layer")
    return index


def upward_imports(graph: dict[str, set[str]], layers=LAYERS) -> list[str]:
    """``a -> b`` for every import of a higher layer's module."""
    return sorted(
        f"{a} -> {b}" for a, targets in graph.items() for b in targets if layer_of(b, layers) > layer_of(a, layers)
    )


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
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
            visit(v)
    return found


def test_the_package_has_no_import_circle():
    assert circles(import_graph(PACKAGE_DIR, "csm_pipeline")) == []


def test_no_layer_imports_a_layer_above_it():
    assert upward_imports(import_graph(PACKAGE_DIR, "csm_pipeline")) == []


def test_every_module_is_in_a_layer():
    for module in import_graph(PACKAGE_DIR, "csm_pipeline"):
        layer_of(module)


def _plant(root: Path, files: dict[str, str]) -> Path:
    for relative, text in files.items():
        path = root / "pkg" / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "pkg"


PLANTED_LAYERS = (("pkg.low",), ("pkg.mid",), ("pkg.top",))


@pytest.mark.parametrize(
    "files, circle",
    [
        ({"low.py": "import pkg.mid\n", "mid.py": "from pkg import low\n", "top.py": ""}, ["pkg.low", "pkg.mid"]),
        (
            {"low.py": "", "mid.py": "def f():\n    from pkg.top import g\n", "top.py": "from pkg.mid import f\n"},
            ["pkg.mid", "pkg.top"],
        ),  # through a function-level import
        (
            {
                "low.py": "",
                "mid/__init__.py": "",
                "mid/a.py": "from . import b\n",
                "mid/b.py": "from .a import x\n",
                "top.py": "",
            },
            ["pkg.mid.a", "pkg.mid.b"],
        ),  # within one layer, relative imports
    ],
    ids=["module-level", "function-level", "relative"],
)
def test_a_planted_circle_is_found(tmp_path, files, circle):
    graph = import_graph(_plant(tmp_path, {"__init__.py": "", **files}), "pkg")
    assert circles(graph) == [circle]


def test_a_planted_upward_import_is_found(tmp_path):
    graph = import_graph(
        _plant(
            tmp_path,
            {
                "__init__.py": "",
                "low.py": "def f():\n    import pkg.top\n",
                "mid.py": "from pkg.low import f\n",
                "top.py": "",
            },
        ),
        "pkg",
    )
    layers = (("pkg",), *PLANTED_LAYERS)
    assert circles(graph) == []
    assert upward_imports(graph, layers) == ["pkg.low -> pkg.top"]
