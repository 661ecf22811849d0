"""The package's architecture: its import graph reads top to bottom, with no circles.

Every module of ``fpctl`` belongs to a layer (:data:`LAYERS`, bottom first). A
module may import modules of its own layer or of layers below it, never above;
and the graph as a whole has no cycle. Imports inside functions count too: a
lazy import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "fpctl"

#: Bottom first. A module is in the layer of the longest prefix listed here.
LAYERS: list[tuple[str, ...]] = [
    ("fpctl", "fpctl.errors", "fpctl._io", "fpctl._codegen", "fpctl.resources", "fpctl.executors",
     "fpctl.cpu"),  # plumbing
    ("fpctl.config",),  # typed settings: the task and every component's own
    ("fpctl.model", "fpctl.contact", "fpctl.scenario", "fpctl.observation"),  # the arm, the wall, how the plant
    # differs from the task, the order of the observation
    ("fpctl.physics",),  # integration of the plant
    ("fpctl.env",),  # the Gymnasium task, its wrappers, its frame
    ("fpctl.testing",),  # random arms the task accepts, for tests and benchmarks
    ("fpctl.learn",),  # SAC: settings, networks, buffer, algorithm, policy files
    ("fpctl.controllers",),  # one interface, a registry, the control laws
    ("fpctl.metrics", "fpctl.rollout"),  # recording an episode and measuring it
    ("fpctl.plots",),  # figures from plain data
    ("fpctl.compare", "fpctl.tune", "fpctl.train", "fpctl.sweep", "fpctl.robustness", "fpctl.bounds"),  # experiments
    ("fpctl.cli",),  # the command line
]


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The fpctl modules that ``name`` imports, at any depth of its code (lazy imports included).

    ``from fpctl.x import y`` counts as an import of ``fpctl.x.y`` when that is a
    module, else of ``fpctl.x``; importing a submodule also runs its packages'
    ``__init__``, which counts as an import of each enclosing package.
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        for t in targets:
            if t == "fpctl" or t.startswith("fpctl."):
                parts = t.split(".")
                found.update(".".join(parts[:i]) for i in range(1, len(parts) + 1) if ".".join(parts[:i]) in known)
    found.discard(name)
    # A module's own enclosing packages are imported before it; that is not a dependency of its own.
    found -= {".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 1)}
    return found


def _layer(name: str) -> int:
    best, depth = None, -1
    for i, layer in enumerate(LAYERS):
        for prefix in layer:
            if (name == prefix or name.startswith(prefix + ".")) and prefix.count(".") > depth:
                best, depth = i, prefix.count(".")
    if best is None:
        raise AssertionError(f"{name} belongs to no layer: add it to LAYERS in {__file__}")
    return best


def import_graph() -> dict[str, set[str]]:
    """``{module: modules it imports}`` over the whole package."""
    mods = _modules()
    known = set(mods)
    return {name: _imports(name, path, known) for name, path in mods.items()}


def test_every_module_has_a_layer():
    for name in _modules():
        _layer(name)


def test_no_module_imports_a_layer_above_it():
    bad = [f"{src} (layer {_layer(src)}) imports {dst} (layer {_layer(dst)})"
           for src, dsts in sorted(import_graph().items()) for dst in sorted(dsts) if _layer(dst) > _layer(src)]
    assert not bad, "\n".join(bad)


def test_import_graph_has_no_cycle():
    graph = import_graph()
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


def test_the_checker_sees_lazy_and_relative_imports(tmp_path):
    """The graph includes imports inside functions and relative imports (so the checks above can fail)."""
    pkg = tmp_path / "fpctl"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text("def f():\n    from fpctl.b import thing\n    from . import c\n")
    (pkg / "b.py").write_text("")
    (pkg / "sub" / "c.py").write_text("")
    known = {"fpctl", "fpctl.sub", "fpctl.sub.a", "fpctl.b", "fpctl.sub.c"}
    assert _imports("fpctl.sub.a", pkg / "sub" / "a.py", known) == {"fpctl.b", "fpctl.sub.c"}
