"""The layering of docs/architecture.md, kept by a test over every import in the package.

Each package is a layer; an import (at module level or inside a function) may only go to the
same layer or a lower one, the packages import each other in no cycle, and the layers below the
learner never import torch or ray.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "plumetrace"

LAYERS = (
    ("errors", "extras", "seeding", "files", "progress", "memory", "config"),
    ("physics",),
    ("scenarios",),
    ("envs", "wrappers"),
    ("policies",),
    ("reports",),
    ("evaluation",),
    ("learning",),
    ("training",),
    ("experiments",),
    ("cli", "__main__"),
)
"""Low to high: a module may import its own layer and those before it."""

LAYER_OF = {name: rank for rank, names in enumerate(LAYERS) for name in names}
FACADE = "__init__"
"""The package's own __init__ (lazy exports and env registration) may name any layer."""
NO_TORCH_BELOW = LAYER_OF["learning"]
HEAVY = ("torch", "ray", "tensorboard")


def _modules() -> list[tuple[str, Path]]:
    return [(".".join(path.relative_to(PACKAGE).with_suffix("").parts), path) for path in sorted(PACKAGE.rglob("*.py"))]


def _unit(module: str) -> str:
    """The top-level package or module of ``plumetrace.<module>`` (its layer's key)."""
    return module.split(".")[0]


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file, at any depth."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                raise AssertionError(f"{path}:{node.lineno}: relative import; use the absolute name")
            found.append((node.lineno, node.module or ""))
    return found


def _internal(name: str) -> str | None:
    if name == "plumetrace":
        return FACADE
    return name.removeprefix("plumetrace.") if name.startswith("plumetrace.") else None


def test_every_module_has_a_layer():
    units = {_unit(module) for module, _ in _modules()} - {FACADE}
    assert units <= set(LAYER_OF), f"modules without a layer: {sorted(units - set(LAYER_OF))}"


@pytest.mark.parametrize("module,path", _modules(), ids=[m for m, _ in _modules()])
def test_no_import_runs_up(module, path):
    unit = _unit(module)
    if unit == FACADE:
        return
    rank = LAYER_OF[unit]
    upward = []
    for line, name in _imports(path):
        target = _internal(name)
        if target is None:
            if rank < NO_TORCH_BELOW and name.split(".")[0] in HEAVY:
                upward.append(f"line {line}: {name} (no torch/ray below learning)")
            continue
        target_unit = _unit(target)
        if target_unit == FACADE and name == "plumetrace":
            continue  # `import plumetrace` for the version string
        if LAYER_OF.get(target_unit, -1) > rank:
            upward.append(f"line {line}: {name}")
    assert not upward, f"{path.relative_to(PACKAGE.parent)} imports upward: {upward}"


def test_packages_import_each_other_in_no_cycle():
    graph: dict[str, set[str]] = {}
    for module, path in _modules():
        unit = _unit(module)
        if unit == FACADE:
            continue
        for _, name in _imports(path):
            target = _internal(name)
            if target is not None and _unit(target) not in (unit, FACADE):
                graph.setdefault(unit, set()).add(_unit(target))

    def reach(start: str) -> set[str]:
        seen, todo = set(), list(graph.get(start, ()))
        while todo:
            node = todo.pop()
            if node not in seen:
                seen.add(node)
                todo += graph.get(node, ())
        return seen

    cycles = sorted(unit for unit in graph if unit in reach(unit))
    assert not cycles, f"packages in an import cycle: {cycles}"
