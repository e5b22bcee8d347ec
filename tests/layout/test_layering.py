"""The one-way layering of ARCHITECTURE.md: a package imports only from packages to its left, lazy imports too."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: Left to right; each package may import itself and everything before it.
ORDER = ("core", "mapf", "formats", "compiler", "uploader", "analysis", "mapfly")
#: `sim` models the firmware: it knows the core's model at most, never the compiler; the uploader flies it.
ALLOWED = {name: set(ORDER[: i + 1]) for i, name in enumerate(ORDER)}
ALLOWED["sim"] = {"core", "sim"}
ALLOWED["uploader"] |= {"sim"}
ALLOWED["mapfly"] |= {"sim"}
PROJECT = set(ALLOWED)


def imported_packages(path: Path) -> set[tuple[str, int]]:
    """(project package, line) of every import in a file, at any depth (function-level imports included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found |= {(n.split(".")[0], node.lineno) for n in names if n.split(".")[0] in PROJECT}
    return found


def violations(package: str) -> list[str]:
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for imported, line in sorted(imported_packages(path)):
            if imported not in ALLOWED[package]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {imported}")
    return bad


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_a_package_imports_only_from_its_left(package: str) -> None:
    assert (ROOT / package / "__init__.py").is_file()
    assert violations(package) == []


def test_the_check_sees_lazy_imports(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from compiler.verify import verify\n    import uploader.run\n")
    assert imported_packages(f) == {("compiler", 2), ("uploader", 3)}


def test_every_package_is_ranked() -> None:
    packages = {p.parent.name for p in ROOT.glob("*/__init__.py")} - {"tests", "benchmarks"}
    assert packages == PROJECT
