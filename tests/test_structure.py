"""The package's import structure: no circles, nothing imports upward, no private names
taken from another module.

Every ``import`` and ``from ... import`` in the package's source counts, including those
inside functions and under ``TYPE_CHECKING`` (a lazy import is still a dependency).
Each module belongs to a *room*: its folder under ``vpf_gym/`` or, for a loose module,
the module itself; rooms stand on the floors of :data:`FLOORS`, and a room may import
only rooms on lower floors (and itself). Agents that a registry names by string entry
point (Gymnasium's habit) are not imports.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parent.parent / "vpf_gym"

# The house plan's layers, from the bottom up (README "Layout").
FLOORS: dict[str, int] = {
    "config": 0,
    "compiled": 0,
    "stats": 0,
    "draws": 0,
    "paper_fit": 0,
    # the package itself: registers the envs by string entry point, imports config only
    "__init__": 1,
    "kinematics": 1,
    "paths": 1,
    "vision": 2,
    "envs": 3,
    "metrics": 4,
    "agents": 5,
    "mpc_agents": 6,
    "real": 6,
    "rl": 7,
    "experiments": 8,
    "cli": 9,
}


def module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def room(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1:
        return "__init__"
    return parts[1]


def is_package(module: str) -> bool:
    return (PACKAGE.parent / module.replace(".", "/") / "__init__.py").exists()


def imports() -> dict[str, list[tuple[str, str, int]]]:
    """Per module: (imported module, imported name or "", line) of each vpf_gym import."""
    out: dict[str, list[tuple[str, str, int]]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        module = module_name(path)
        found = []
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found += [
                    (a.name, "", node.lineno) for a in node.names if a.name.startswith("vpf_gym")
                ]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                if node.module == "vpf_gym" or node.module.startswith("vpf_gym."):
                    for a in node.names:
                        sub = f"{node.module}.{a.name}"
                        if (
                            is_package(sub)
                            or (PACKAGE.parent / f"{sub.replace('.', '/')}.py").exists()
                        ):
                            found.append((sub, "", node.lineno))
                        else:
                            found.append((node.module, a.name, node.lineno))
        out[module] = found
    return out


IMPORTS = imports()


def test_every_room_has_a_floor():
    rooms = {room(m) for m in IMPORTS}
    assert rooms <= set(FLOORS), f"rooms without a floor: {sorted(rooms - set(FLOORS))}"


def test_nothing_imports_upward():
    upward = [
        f"{m}:{line} imports {target} ({room(m)} on floor {FLOORS[room(m)]} -> "
        f"{room(target)} on floor {FLOORS[room(target)]})"
        for m, found in IMPORTS.items()
        for target, _, line in found
        if room(target) != room(m) and FLOORS[room(target)] >= FLOORS[room(m)]
    ]
    assert not upward, "\n".join(upward)


def test_no_import_circles_between_modules():
    graph = {m: {t for t, _, _ in found if t in IMPORTS and t != m} for m, found in IMPORTS.items()}
    # A package's __init__ re-exporting its own modules is not a circle of the code.
    for m, targets in graph.items():
        graph[m] = {t for t in targets if not (is_package(t) and m.startswith(t + "."))}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    assert not circles, circles


def test_no_private_name_is_imported_from_another_module():
    private = [
        f"{m}:{line} imports {name} from {target}"
        for m, found in IMPORTS.items()
        for target, name, line in found
        if name.startswith("_") and target != m
    ]
    assert not private, "\n".join(private)


@pytest.mark.parametrize("name", ["__init__"])
def test_the_top_level_holds_few_loose_modules(name):
    loose = sorted(p.stem for p in PACKAGE.glob("*.py") if p.stem != name)
    assert len(loose) <= 7, loose
