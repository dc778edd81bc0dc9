"""The house's layout: one import namespace, layers that import only downwards, no import circle.

The oracle is the source itself, parsed with :mod:`ast`: every ``import`` and ``from ... import``
of every module under ``rled`` (function-level imports included), resolved to the module it names.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from support import rled_modules

ROOT = Path(__file__).resolve().parent.parent

LAYERS: dict[str, int] = {
    "rled.robot_models": 0,
    "rled.controllers": 1,
    "rled.codegen": 2,
    "rled.studies.scenario": 3,
    "rled.studies.simulate": 4,
    "rled.studies.results": 5,
    "rled.studies.sweep": 6,
    "rled.studies.tune": 7,
    "rled.studies.jobs": 8,
    "rled.studies.cli": 9,
}
"""Data flows one way: a module may import its own layer and the layers below it, never above."""


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The rled modules ``name`` imports, resolved (``from pkg import mod`` names the module)."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    targets: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets.update(a.name for a in node.names if a.name.split(".")[0] == "rled")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                source = node.module or ""
            if source.split(".")[0] != "rled":
                continue
            for alias in node.names:
                child = f"{source}.{alias.name}"
                targets.add(child if child in modules else source)
    return {t for t in targets if t in modules and t != name}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = rled_modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _layer(module: str) -> int | None:
    best = None
    for prefix, rank in LAYERS.items():
        if module == prefix or module.startswith(prefix + "."):
            if best is None or len(prefix) > len(best[0]):
                best = (prefix, rank)
    return None if best is None else best[1]


def test_the_scan_sees_the_whole_package(graph):
    assert {"rled.studies.cli", "rled.codegen.mcu.emulator", "rled.robot_models.spatial"} <= set(graph)
    assert "rled.studies.simulate.run" in graph["rled.studies.simulate.convergence"]
    assert all(_layer(m) is not None for m in graph if m not in ("rled", "rled.studies", "rled.__main__")), [
        m for m in graph if _layer(m) is None
    ]


def test_no_module_imports_a_higher_layer(graph):
    upward = [
        f"{module} (layer {_layer(module)}) imports {target} (layer {_layer(target)})"
        for module, targets in graph.items()
        for target in targets
        if _layer(module) is not None and _layer(target) is not None and _layer(target) > _layer(module)
    ]
    assert not upward, "\n".join(upward)


def _circles(graph: dict[str, set[str]]) -> list[str]:
    """Depth-first search for back edges; each circle it closes, as ``a -> b -> a``."""
    state: dict[str, int] = {}
    stack: list[str] = []
    circles: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for target in sorted(graph[node]):
            if state.get(target) == 1:
                circles.append(" -> ".join([*stack[stack.index(target) :], target]))
            elif target not in state:
                visit(target)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    return circles


def test_no_import_circle(graph):
    circles = _circles(graph)
    assert not circles, "\n".join(circles)


def test_the_circle_check_can_fail():
    planted = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _circles(planted) == ["a -> b -> c -> a"]
    assert _circles({"a": {"b"}, "b": set()}) == []


def test_no_two_modules_share_a_name_in_different_packages(graph):
    """A module's own name says what it holds: no ``outputs`` here and ``outputs`` there."""
    by_leaf: dict[str, list[str]] = {}
    for module, path in rled_modules().items():
        if path.name in ("__init__.py", "__main__.py"):
            continue
        by_leaf.setdefault(module.rsplit(".", 1)[1], []).append(module)
    twins = {leaf: names for leaf, names in by_leaf.items() if len(names) > 1}
    assert not twins, twins


def test_submodule_names_are_not_rebound():
    """``import rled.codegen.host_build as m`` gives the module, for every module of the package."""
    import importlib
    import types

    rebound = []
    for module in rled_modules():
        if "." not in module:
            continue
        parent, leaf = module.rsplit(".", 1)
        if leaf == "__main__":
            continue
        importlib.import_module(module)
        value = getattr(importlib.import_module(parent), leaf, None)
        if value is not None and not isinstance(value, types.ModuleType):
            rebound.append(f"{parent}.{leaf} is a {type(value).__name__}, not the module")
    assert not rebound, "\n".join(rebound)
