"""compiler/ reads as a package: its modules import one another one way (no cycle, lazy imports too), none uses
another's private names, and no function is over MAX_LINES lines or takes more than MAX_PARAMS parameters."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "compiler"
MAX_LINES = 60
MAX_PARAMS = 6


def _modules() -> dict[str, ast.Module]:
    return {p.stem: ast.parse(p.read_text(), str(p)) for p in sorted(PACKAGE.glob("*.py")) if p.stem != "__init__"}


def _imports(tree: ast.Module) -> dict[str, str]:
    """compiler modules a module imports (at any depth), by the local name each is bound to."""
    found = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "compiler":
            found |= {a.asname or a.name: a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("compiler."):
            found[f"<from {node.module}>"] = node.module.split(".")[1]
    return found


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle of the import graph found by depth-first search (each as the path that closes it)."""
    found, state = [], dict.fromkeys(graph, 0)

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                found.append([*path[path.index(nxt):], nxt])
            elif state.get(nxt) == 0:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for node in graph:
        if state[node] == 0:
            visit(node, [node])
    return found


def test_no_import_cycle_inside_the_compiler() -> None:
    mods = _modules()
    graph = {m: {x for x in _imports(t).values() if x in mods and x != m} for m, t in mods.items()}
    assert cycles(graph) == []


def private_uses(mods: dict[str, ast.Module]) -> list[str]:
    """`module._name` or `from compiler.module import _name` of another compiler module's private names."""
    bad = []
    for m, tree in mods.items():
        bound = {local: mod for local, mod in _imports(tree).items() if mod in mods}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("compiler."):
                bad += [f"{m}: from {node.module} import {a.name}" for a in node.names if a.name.startswith("_")]
            elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in bound
                  and node.attr.startswith("_") and not node.attr.startswith("__")):
                bad.append(f"{m}:{node.lineno} {node.value.id}.{node.attr}")
    return bad


def test_no_module_uses_another_modules_private_names() -> None:
    assert private_uses(_modules()) == []


def oversized(mods: dict[str, ast.Module]) -> list[str]:
    """Functions (methods too) over MAX_LINES lines (docstring included) or over MAX_PARAMS parameters (self, cls
    not counted; *args and **kwargs count one each)."""
    bad = []
    for m, tree in mods.items():
        for node in ast.walk(tree):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            a = node.args
            params = [p.arg for p in a.posonlyargs + a.args + a.kwonlyargs if p.arg not in ("self", "cls")]
            n_params = len(params) + (a.vararg is not None) + (a.kwarg is not None)
            lines = (node.end_lineno or node.lineno) - node.lineno + 1
            if lines > MAX_LINES or n_params > MAX_PARAMS:
                bad.append(f"{m}.{node.name}: {lines} lines, {n_params} parameters")
    return bad


def test_no_function_is_over_sixty_lines_or_six_parameters() -> None:
    assert oversized(_modules()) == []
