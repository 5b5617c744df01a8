"""The layout: data flows one way through the packages, and nothing imports a layer above it."""

from __future__ import annotations

import ast
from pathlib import Path

import handpose

SRC = Path(handpose.__file__).parent

# lowest first; a module may import its own layer (no cycle) and those below, never above
LAYERS = [
    {"exceptions", "tolerances", "_version", "_util", "_io", "_resources", "_isolate", "inputs"},
    {"geometry"},
    {"core"},
    {"hand"},
    {"friction"},
    {"sim"},
    {"io"},
    {"pipeline"},
    {"planning"},
    {"cli"},
    {"__init__"},
]


def _modules() -> dict[str, Path]:
    out = {}
    for path in SRC.rglob("*.py"):
        parts = path.relative_to(SRC).with_suffix("").parts
        out[".".join(parts)] = path
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Every handpose module `name` imports: at the top, inside functions, or for types only."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets = []
        if isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{name}: relative import (use absolute handpose.* imports)"
            if node.module and (node.module == "handpose" or node.module.startswith("handpose.")):
                base = node.module.removeprefix("handpose").removeprefix(".")
                targets = [f"{base}.{a.name}".strip(".") for a in node.names]
                targets = [t if t in modules else base for t in targets]
        elif isinstance(node, ast.Import):
            targets = [a.name.removeprefix("handpose.") for a in node.names if a.name.startswith("handpose.")]
        for t in targets:
            t = t or "__init__"
            while t not in modules and "." in t:
                t = t.rsplit(".", 1)[0]
            if t in modules:
                found.add(t)
    found.discard(name)
    return found


def _layer(module: str) -> int:
    top = module.split(".")[0]
    for i, layer in enumerate(LAYERS):
        if top in layer:
            return i
    raise AssertionError(f"{module} is in no layer: add it to LAYERS")


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def test_every_module_has_a_layer():
    """A new package or top-level module must be placed in the layer order above."""
    for name in _graph():
        _layer(name)


def test_no_module_imports_a_layer_above_it():
    """Lower layers never import higher ones, not even for types or inside a function."""
    upward = [f"{a} -> {b}" for a, deps in _graph().items() for b in deps if _layer(b) > _layer(a)]
    assert upward == []


def test_the_import_graph_has_no_cycle():
    """Modules, including those of one package, import each other in one direction only."""
    graph = _graph()
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycles.append(" -> ".join([*stack[stack.index(dep) :], dep]))
            elif dep not in state:
                visit(dep, [*stack, dep])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert cycles == []


def test_the_checker_sees_an_upward_import(tmp_path, monkeypatch):
    """The test above can fail: a core module importing the pipeline is reported."""
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "x.py").write_text("from handpose.pipeline import solve\n")
    (tmp_path / "pipeline.py").write_text("")
    modules = {"core.x": tmp_path / "core" / "x.py", "pipeline": tmp_path / "pipeline.py"}
    deps = _imports("core.x", modules["core.x"], modules)
    assert deps == {"pipeline"} and _layer("pipeline") > _layer("core.x")
